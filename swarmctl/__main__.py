"""`python -m swarmctl` runs the CLI."""

from swarmctl.cli import main

main()
