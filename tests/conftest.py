"""Test-wide settings: one torch thread (small networks run fastest so, and results do not
depend on the machine's core count)."""

import torch

torch.set_num_threads(1)
