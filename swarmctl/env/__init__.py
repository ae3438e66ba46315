"""The swarm simulator: a batched numpy core (`SwarmEnv`) and a PettingZoo adapter (`parallel_env`)."""

from swarmctl.env.core import StepResult, SwarmEnv
from swarmctl.env.metrics import OUTCOMES, EpisodeRecords
from swarmctl.env.observations import OBS_DIM
from swarmctl.env.scenarios import Layout, layout_from_placement


def parallel_env(wingmen: int = 1, **overrides):
    """A PettingZoo ParallelEnv for one episode at a time (see `swarmctl.env.pettingzoo`)."""
    from swarmctl.env.pettingzoo import SwarmParallelEnv

    return SwarmParallelEnv(wingmen=wingmen, **overrides)


__all__ = [
    "OBS_DIM",
    "OUTCOMES",
    "EpisodeRecords",
    "Layout",
    "StepResult",
    "SwarmEnv",
    "layout_from_placement",
    "parallel_env",
]
