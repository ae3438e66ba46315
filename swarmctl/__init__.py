"""swarmctl: cooperative path planning for UAV swarms with MASAC-CA (Hu et al., Symmetry 2025)."""

__version__ = "0.1.0"
