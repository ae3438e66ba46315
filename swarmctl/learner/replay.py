"""Fixed-capacity replay ring, held in memory for sampling and persisted to HDF5 in chunks.

    replay = Replay(capacity=20_000, n_uavs=2)
    replay.add(obs, action, reward, next_obs, terminated, truncated, valid)   # (n, ...) rows
    sample = replay.sample(128, rng)                                          # ReplaySample

The global state of a transition is its observations concatenated, so only per-UAV
observations are stored. Sampling never touches disk. `attach(group)` binds an h5py group;
`flush()` writes the rows added since the last flush, then the committed-row counter last,
so a writer killed mid-flush leaves a file whose counter still describes complete rows.
"""

from __future__ import annotations

import numpy as np

from swarmctl.actors.rollout import Transitions
from swarmctl.env.observations import OBS_DIM
from swarmctl.errors import SwarmctlError
from swarmctl.learner.nstep import follow_chains

FIELDS = ("obs", "action", "reward", "next_obs", "terminated", "truncated", "valid")


ReplaySample = Transitions  # a sample has the fields of a rollout step


class Replay:
    """Ring buffer of `capacity` transitions for `n_uavs` UAVs with `obs_dim` values per
    observation (keyword-only construction)."""

    def __init__(self, *, capacity: int, n_uavs: int, obs_dim: int = OBS_DIM):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity, self.n_uavs = capacity, n_uavs
        shapes = {
            "obs": ((n_uavs, obs_dim), np.float32),
            "action": ((n_uavs, 2), np.float32),
            "reward": ((n_uavs,), np.float32),
            "next_obs": ((n_uavs, obs_dim), np.float32),
            "terminated": ((n_uavs,), np.bool_),
            "truncated": ((), np.bool_),
            "valid": ((n_uavs,), np.bool_),
        }
        self.data = {k: np.zeros((capacity,) + s, dtype=t) for k, (s, t) in shapes.items()}
        self.position = 0  # next row to write
        self.size = 0  # rows holding data
        self.total = 0  # transitions ever added
        self._group = None
        self._flushed_total = 0

    def __len__(self) -> int:
        return self.size

    def add(self, obs, action, reward, next_obs, terminated, truncated, valid) -> None:
        """Append n transitions: obs, next_obs (n, N, D); action (n, N, 2); reward (n, N);
        terminated (n, N); truncated (n,); valid (n, N). Overwrites the oldest when full."""
        n = len(obs)
        if n > self.capacity:
            raise ValueError(f"cannot add {n} rows to a replay of capacity {self.capacity}")
        rows = (self.position + np.arange(n)) % self.capacity
        for name, value in zip(FIELDS, (obs, action, reward, next_obs, terminated, truncated, valid)):
            self.data[name][rows] = value
        self.position = int((self.position + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)
        self.total += n

    def sample(self, batch_size: int, rng: np.random.Generator) -> ReplaySample:
        """`batch_size` transitions drawn uniformly with replacement."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay")
        idx = rng.integers(0, self.size, batch_size)
        return ReplaySample(*(self.data[name][idx] for name in FIELDS))

    def sample_n_step(
        self, batch_size: int, rng: np.random.Generator, *, n: int, gamma: float, window: int = 1
    ) -> tuple[ReplaySample, np.ndarray]:
        """`batch_size` rows drawn as `sample` draws them, as n-step transitions
        (`swarmctl.learner.nstep`): returns (ReplaySample, discount (B,) float32 = gamma^m).
        window: streams interleaved in the ring (sub-environments times workers)."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay")
        idx = rng.integers(0, self.size, batch_size)
        return follow_chains(self.data, position=self.position, size=self.size, idx=idx, n=n, gamma=gamma, window=window)

    # ------------------------------------------------------------------ HDF5

    def attach(self, group) -> None:
        """Persist into h5py `group` (created or reopened). A group that already holds a replay
        of the same shape is loaded back into memory (resume)."""
        self._group = group
        if "committed" in group.attrs:
            self._load(group)
            return
        for name, arr in self.data.items():
            group.create_dataset(name, shape=arr.shape, dtype=arr.dtype, chunks=(min(1024, self.capacity),) + arr.shape[1:])
        group.attrs["capacity"] = self.capacity
        group.attrs["n_uavs"] = self.n_uavs
        group.attrs["position"] = 0
        group.attrs["size"] = 0
        group.attrs["committed"] = 0  # transitions ever written and complete on disk
        self._flushed_total = 0
        self.flush()

    def _load(self, group) -> None:
        if int(group.attrs.get("capacity", -1)) != self.capacity or int(group.attrs.get("n_uavs", -1)) != self.n_uavs:
            raise SwarmctlError(
                f"replay in run has capacity {group.attrs.get('capacity')} and {group.attrs.get('n_uavs')} UAVs, "
                f"expected {self.capacity} and {self.n_uavs}"
            )
        committed = int(group.attrs["committed"])
        for name in FIELDS:
            if name not in group or group[name].shape != self.data[name].shape:
                raise SwarmctlError(f"replay dataset '{name}' is missing or has the wrong shape")
            self.data[name][...] = group[name][...]
        self.size = min(committed, self.capacity)
        self.position = committed % self.capacity
        self.total = committed
        self._flushed_total = committed

    @property
    def pending(self) -> int:
        """Rows added since the last flush (lost if the process dies now)."""
        return self.total - self._flushed_total

    def flush_if_due(self, chunk: int) -> None:
        """Flush once `chunk` or more rows were added since the last flush."""
        if self.total - self._flushed_total >= chunk:
            self.flush()

    def flush(self) -> None:
        """Write the rows added since the last flush, then the counters (committed last)."""
        if self._group is None:
            return
        new = self.total - self._flushed_total
        if new > 0:
            new = min(new, self.capacity)
            start = (self.position - new) % self.capacity
            spans = [(start, start + new)] if start + new <= self.capacity else [(start, self.capacity), (0, start + new - self.capacity)]
            for lo, hi in spans:
                for name in FIELDS:
                    self._group[name][lo:hi] = self.data[name][lo:hi]
        self._group.attrs["position"] = self.position
        self._group.attrs["size"] = self.size
        self._group.file.flush()
        self._group.attrs["committed"] = self.total
        self._group.file.flush()
        self._flushed_total = self.total

    def truncate_to(self, total: int) -> None:
        """Rewind the counters to `total` transitions (resuming a checkpoint older than the last
        flush). Rows the ring overwrote since then keep their newer contents."""
        if total > self.total:
            raise SwarmctlError(f"checkpoint refers to {total} transitions but the replay has {self.total}")
        self.total = total
        self.position = total % self.capacity
        self.size = min(total, self.capacity)
        self._flushed_total = min(self._flushed_total, total)
