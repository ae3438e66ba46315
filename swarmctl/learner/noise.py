"""Ornstein-Uhlenbeck exploration noise (Section 5.1: sigma 0.1, theta 0.1, dt 0.01), batched."""

from __future__ import annotations

import numpy as np


class OUNoise:
    """Temporally correlated noise x' = x + theta (mu - x) dt + sigma sqrt(dt) N(0, 1), per element.

    shape: e.g. (n_envs, n_uavs, 2); rng: numpy Generator. `reset(rows)` zeroes the state of
    finished episodes.
    """

    def __init__(self, *, shape: tuple[int, ...], sigma: float, theta: float, dt: float, rng: np.random.Generator, mu: float = 0.0):
        self.sigma, self.theta, self.dt, self.mu = sigma, theta, dt, mu
        self.rng = rng
        self.state = np.full(shape, mu, dtype=np.float64)

    def __call__(self) -> np.ndarray:
        """Advance one step and return the noise, same shape as the state."""
        self.state += self.theta * (self.mu - self.state) * self.dt + self.sigma * np.sqrt(self.dt) * self.rng.standard_normal(self.state.shape)
        return self.state.copy()

    def reset(self, rows: np.ndarray | slice = slice(None)) -> None:
        """Restart the process (at mu) for the given leading-axis rows."""
        self.state[rows] = self.mu
