"""`runs/<name>/run.h5`: the resolved config, per-episode records, learner statistics, the replay.

Layout (docs/run-format.md): root attributes `format`, `swarmctl_version`, `algo`,
`config_toml`, `created`; group `episodes/` with one 1-D (or 2-D) dataset per field of
`EpisodeRecords` plus `episode`, `wall_time`, `env_steps`, `updates`; group `learner/` with
per-episode means of the update statistics; group `replay/` (see `Replay.attach`); group
`counters` attributes. Every append is followed by a flush, so a killed writer leaves a
readable file. Readers go through `read_run`, which retries a read that caught a live
writer halfway through a flush.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable, Mapping, TypeVar

import h5py
import numpy as np

from swarmctl import __version__
from swarmctl.errors import SwarmctlError

FORMAT = "swarmctl-run-1"
T = TypeVar("T")
# what h5py raises on a file whose metadata is half written (e.g. "addr overflow", bad heap)
_TORN_READ = (OSError, RuntimeError, KeyError, ValueError)


def _append(group: h5py.Group, name: str, values: np.ndarray) -> None:
    values = np.asarray(values)
    if name not in group:
        group.create_dataset(name, shape=(0,) + values.shape[1:], maxshape=(None,) + values.shape[1:], dtype=values.dtype, chunks=True)
    ds = group[name]
    n = ds.shape[0]
    ds.resize(n + len(values), axis=0)
    ds[n:] = values


class RunFile:
    """An open run.h5 (use `create` or `open`)."""

    def __init__(self, f: h5py.File):
        self.f = f

    @property
    def path(self) -> Path:
        """Where the file lives."""
        return Path(self.f.filename)

    @classmethod
    def create(cls, path: Path, *, algo: str, config_toml: str, meta: Mapping[str, Any] | None = None) -> "RunFile":
        """A new run file at `path` (must not exist)."""
        if path.exists():
            raise SwarmctlError(f"{path} already exists")
        path.parent.mkdir(parents=True, exist_ok=True)
        f = h5py.File(path, "w")
        f.attrs["format"] = FORMAT
        f.attrs["swarmctl_version"] = __version__
        f.attrs["algo"] = algo
        f.attrs["config_toml"] = config_toml
        f.attrs["created"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        for key, value in (meta or {}).items():
            f.attrs[key] = value
        f.create_group("episodes")
        f.create_group("learner")
        f.create_group("counters")
        f.flush()
        return cls(f)

    @classmethod
    def open(cls, path: Path, mode: str = "r") -> "RunFile":
        """An existing run file; SwarmctlError if missing, unreadable or not a swarmctl run."""
        if not path.is_file():
            raise SwarmctlError(f"no run file at {path}")
        try:
            # readers do not lock, so a live run can be inspected while training writes it
            f = h5py.File(path, mode, locking=False) if mode == "r" else h5py.File(path, mode)
        except OSError as err:
            if mode != "r" and "permission denied" in str(err).lower():
                raise SwarmctlError(f"{path} cannot be written (permission denied)") from None
            if mode != "r" and "unable to lock" in str(err).lower():  # not "sblock" of a truncated file
                raise SwarmctlError(f"{path} is open for writing by another process (is a training still running?)") from None
            raise SwarmctlError(f"{path} is not a readable HDF5 file ({err.__class__.__name__}: {err})") from None
        fmt = f.attrs.get("format")
        if fmt != FORMAT:
            f.close()
            raise SwarmctlError(f"{path} is not a swarmctl run (format {fmt!r})")
        return cls(f)

    # ------------------------------------------------------------------ content

    @property
    def algo(self) -> str:
        """The run's algorithm (`masac-ca`, `masac`, `maddpg`, `random`)."""
        return str(self.f.attrs["algo"])

    @property
    def config_toml(self) -> str:
        """The resolved configuration as TOML text."""
        return str(self.f.attrs["config_toml"])

    def replay_group(self) -> h5py.Group:
        """The `/replay` group (created on first use)."""
        return self.f.require_group("replay")

    def n_episodes(self) -> int:
        """Episodes recorded so far."""
        eps = self.f["episodes"]
        return int(eps["episode"].shape[0]) if "episode" in eps else 0

    def append_episodes(self, columns: Mapping[str, np.ndarray]) -> None:
        """Append rows: every column has the same length (bools stored as uint8)."""
        group = self.f["episodes"]
        for name, values in columns.items():
            values = np.asarray(values)
            _append(group, name, values.astype(np.uint8) if values.dtype == np.bool_ else values)
        self.f.flush()

    def append_learner(self, columns: Mapping[str, np.ndarray]) -> None:
        """Append rows of learner statistics (one row per logging interval)."""
        self.append("learner", columns)

    def append(self, group_name: str, columns: Mapping[str, np.ndarray]) -> None:
        """Append rows to the 1-D (or n-D) datasets of group `group_name` (created on first use)."""
        group = self.f.require_group(group_name)
        for name, values in columns.items():
            _append(group, name, np.asarray(values))
        self.f.flush()

    def rows(self, group_name: str) -> int:
        """Rows in group `group_name` (the length of its first dataset; 0 if absent)."""
        group = self.f.get(group_name)
        return int(next(iter(group.values())).shape[0]) if group is not None and len(group) else 0

    def truncate(self, episodes: int, **groups: int) -> None:
        """Drop episode and learner rows past the first `episodes`, and rows of any other group
        past its given count (e.g. fragments=120): resuming an older checkpoint."""
        limits = {"episodes": episodes, "learner": episodes, **groups}
        for group_name, keep in limits.items():
            group = self.f.get(group_name)
            for name in group if group is not None else ():
                if group[name].shape[0] > keep:
                    group[name].resize(keep, axis=0)
        self.f.flush()

    def set_counters(self, **values: Any) -> None:
        """Write `/counters` attributes (and flush)."""
        for key, value in values.items():
            self.f["counters"].attrs[key] = value
        self.f.flush()

    def episodes(self) -> dict[str, np.ndarray]:
        """Every episode column as an array."""
        return read_group(self.f["episodes"])

    def close(self) -> None:
        """Flush (if writable) and close (idempotent)."""
        if self.f.id.valid:
            if self.f.mode != "r":
                self.f.flush()
            self.f.close()


def read_group(group: h5py.Group) -> dict[str, np.ndarray]:
    """Every dataset of `group` as an in-memory array, by name.

    Looks each one up by name: h5py's `group.items()` yields None for a link whose object a
    live writer has not finished writing, where `group[name]` raises KeyError, which
    `read_run` treats as a torn read and retries.
    """
    return {name: group[name][...] for name in group}


def _signature(path: Path) -> tuple[int, int] | None:
    try:
        st = path.stat()
    except OSError:
        return None
    return st.st_size, st.st_mtime_ns


def read_run(path: Path, fn: Callable[[RunFile], T], *, patience_s: float = 5.0, still_s: float = 0.25) -> T:
    """`fn(run)` on the run file at `path` opened read-only, and its result.

    Readers take no lock, so a read can land in the middle of a live writer's flush and see
    half-written metadata (h5py raises e.g. "addr overflow"). Such a read is retried as long
    as the file keeps changing, for up to `patience_s` seconds; a file that stays the same
    for `still_s` seconds and still cannot be read (truncated, corrupt) is a SwarmctlError
    naming it at once. A SwarmctlError raised by `fn` itself is passed through untouched.
    """
    if not path.is_file():
        raise SwarmctlError(f"no run file at {path}")
    start = time.monotonic()
    last_sig, still_since = _signature(path), time.monotonic()
    while True:
        try:
            run = RunFile.open(path, mode="r")  # a torn superblock reads as "not a readable HDF5 file"
        except SwarmctlError as err:
            failure: Exception = err
        else:
            try:
                return fn(run)
            except SwarmctlError:
                raise
            except _TORN_READ as err:
                failure = SwarmctlError(f"{path} could not be read ({err.__class__.__name__}: {err})")
            finally:
                run.close()
        now, sig = time.monotonic(), _signature(path)
        if sig != last_sig:
            last_sig, still_since = sig, now
        if now - start > patience_s or now - still_since >= still_s:
            raise failure
        time.sleep(0.05)
