"""Shared-memory transport between the learner and rollout workers on the same node.

With Ray's own transport every fragment costs the learner a task call, a `ray.wait`, a
`ray.get` and (with a broadcast per update) a `ray.put` of the weights, a few ms per 1-step
fragment on this machine, and Ray's processes take CPU from the learner's cores
(docs/scaling.md). Workers on the learner's node skip all of that: they run one long
`RolloutWorker.serve` call and exchange fixed-layout numpy arrays through files in
`/dev/shm` (tmpfs, so memory, not disk):

    <dir>/w<i>.buf    worker i's channel: a header (request, reply) and one fragment slot
    <dir>/weights.buf the weight board: two slots of the flattened `policy_state()` arrays
    <dir>/w<i>.req    FIFO, learner -> worker i: "a request is posted" (one byte)
    <dir>/done        FIFO, workers -> learner: "a fragment is ready" (one byte)

The protocol is the Ray transport's request/reply, so the training loop, the rate limiter and
the policy-lag bound are the same: the learner posts a request (sequence number, weight
version, explore) and pokes the worker's FIFO; the worker loads the newest weights if the
request's version is newer than its own and says so in its header (the ordered schedule
waits for that before it writes a newer version, so each request gets exactly its own),
steps its env, writes the fragment's arrays and then the reply's sequence number (a reader
that sees the number sees the arrays: stores are not reordered on x86-64, and the FIFO write
orders them elsewhere), and pokes the learner. Nobody spins (but the ordered schedule's
short wait for that acknowledgement): both sides block in `select` on their FIFO. Weights
are written into the slot of `version % 2` between two stamps (a seqlock); a reader who finds the stamps changed under it
reads again. Nothing here is pickled: the layouts are computed on both sides from the config.

A worker that dies (or raises) ends its `serve` call with an error; the pool notices it
through that call's ObjectRef and restarts the worker, which attaches to the same channel.
"""

from __future__ import annotations

import hashlib
import os
import select
import shutil
import tempfile
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from swarmctl.config import TERMS, Config

HEADER = 16  # int64 words at the start of a channel / board file


@dataclass(frozen=True)
class Field:
    """One array of a layout: name, shape, dtype (a numpy dtype string), byte offset."""

    name: str
    shape: tuple[int, ...]
    dtype: str
    offset: int


class Layout:
    """Named arrays packed one after the other (8-byte aligned) from byte `start` (by default
    right after a `HEADER`-word header).

    `Layout.of({"a": np.zeros((2, 3), np.float32), ...})` takes names, shapes and dtypes from
    example arrays; `views(buf)` maps them onto a byte buffer; `write(views, arrays, rows)`
    copies arrays in, whose first axis may be shorter than the layout's (`rows` of them, for
    variable counts such as finished episodes); `read(views, rows)` returns copies.
    """

    def __init__(self, fields: list[tuple[str, tuple[int, ...], str]], *, start: int = HEADER * 8):
        out, off = [], start
        for name, shape, dtype in fields:
            out.append(Field(name, tuple(int(s) for s in shape), np.dtype(dtype).str, off))
            off += -(-int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize // 8) * 8
        self.fields, self.nbytes = tuple(out), off
        self.fingerprint = int.from_bytes(hashlib.sha256(repr(self.fields).encode()).digest()[:7], "little")

    @staticmethod
    def of(arrays: dict[str, np.ndarray]) -> "Layout":
        """The layout of `arrays` (name -> array), in the dict's order."""
        return Layout([(k, np.shape(v), np.asarray(v).dtype.str) for k, v in arrays.items()])

    def views(self, buf: np.ndarray) -> dict[str, np.ndarray]:
        """Arrays viewing `buf` (a uint8 array of at least `nbytes`), by name."""
        return {f.name: np.ndarray(f.shape, f.dtype, buffer=buf, offset=f.offset) for f in self.fields}

    def write(self, views: dict[str, np.ndarray], arrays: dict[str, np.ndarray], rows: int | None = None) -> None:
        """Copy `arrays` into `views` (from `views()`); ValueError on a name, dtype or shape mismatch."""
        for f in self.fields:
            a = np.asarray(arrays[f.name])
            want = f.shape if rows is None else (rows,) + f.shape[1:]
            if a.dtype.str != f.dtype or a.shape != want:
                raise ValueError(f"shared-memory layout: {f.name} is {a.dtype.str}{a.shape}, expected {f.dtype}{want}")
            views[f.name][: want[0] if want else None] = a

    def read(self, views: dict[str, np.ndarray], rows: int | None = None) -> dict[str, np.ndarray]:
        """Copies of the arrays in `views` (the first `rows` rows of each, if given)."""
        return {k: np.array(v if rows is None else v[:rows]) for k, v in views.items()}


def fragment_layout(cfg: Config) -> "FragmentLayout":
    """The layout of one worker's fragment for `cfg`: T n transitions of N UAVs (obs D values;
    the fields of `swarmctl.actors.rollout.Transitions`), and room for T n finished episodes
    (the fields of `swarmctl.env.EpisodeRecords`; at most one per sub-env per step)."""
    from swarmctl.env.observations import obs_dim

    d = cfg.distributed
    m, n_uavs, dim, k = d.fragment_steps * d.envs_per_worker, cfg.env.wingmen + 1, obs_dim(cfg.env.observation), len(TERMS)
    f4, f8, i8, b1 = "<f4", "<f8", "<i8", "|b1"
    fields = [
        ("obs", (m, n_uavs, dim), f4), ("action", (m, n_uavs, 2), f4), ("reward", (m, n_uavs), f4),
        ("next_obs", (m, n_uavs, dim), f4), ("terminated", (m, n_uavs), b1), ("truncated", (m,), b1),
        ("valid", (m, n_uavs), b1),
    ]
    records = [("env", i8), ("outcome", "|i1"), ("success", b1), ("steps", i8), ("fkr", f8), ("fkr_leader_distance", f8),
               ("path_length", f8), ("energy", f8), ("abruptness", f8), ("collisions", i8), ("arrival_gap", f8),
               ("wingmen_arrived", i8), ("wingmen_lost", i8), ("return_leader", f8), ("return_wingmen", f8)]
    transitions = Layout(fields)
    episodes = [(name, (m,), dt) for name, dt in records] + [("terms_leader", (m, k), f8), ("terms_wingmen", (m, k), f8)]
    return FragmentLayout(transitions, Layout(episodes, start=transitions.nbytes))


class FragmentLayout(NamedTuple):
    """A fragment slot: the transitions' arrays, then the finished episodes' (after them)."""

    transitions: Layout
    episodes: Layout

    @property
    def nbytes(self) -> int:
        """Bytes of one fragment slot: a header, the transitions, then the episode records (their end offset)."""
        return self.episodes.nbytes

    @property
    def fingerprint(self) -> int:
        """One int for both layouts: worker and learner check they agree before any fragment."""
        return self.transitions.fingerprint ^ self.episodes.fingerprint


# channel header words (int64)
REQ_SEQ, REQ_VERSION, REQ_EXPLORE, STOP, DONE_SEQ, FRAG_VERSION, FRAG_SEQ, FRAG_EPISODES, FINGERPRINT, TAKEN = range(10)
ENV_TIME, INFERENCE_TIME = 12, 13  # float64 words of the same header
# board header words: the published version, then each slot's stamp (version, -1 while written)
PUBLISHED, STAMP0, BOARD_FINGERPRINT = 0, 1, 3


def shm_root() -> Path:
    """Where channels live: /dev/shm (memory) when it exists and is writable, else the temp dir."""
    p = Path("/dev/shm")
    return p if p.is_dir() and os.access(p, os.W_OK) else Path(tempfile.gettempdir())


def supported() -> bool:
    """FIFOs and `select` on them (POSIX) on an x86-64 CPU, whose store order the protocol
    relies on (docs/scaling.md); elsewhere the pool keeps Ray's transport."""
    import platform

    return hasattr(os, "mkfifo") and os.name == "posix" and platform.machine().lower() in ("x86_64", "amd64")


def _map(path: Path) -> np.ndarray:
    return np.memmap(path, dtype=np.uint8, mode="r+")


def open_fifo(path: Path) -> int:
    """A file descriptor for both ends of the FIFO at `path`, non-blocking (O_RDWR: opening
    never blocks, and a FIFO whose other side is gone never reports EOF)."""
    return os.open(path, os.O_RDWR | os.O_NONBLOCK)


def poke(fd: int) -> None:
    """Write the one-byte signal to a FIFO (a full FIFO already holds a pending signal)."""
    try:
        os.write(fd, b"\0")
    except BlockingIOError:
        pass


def drain(fd: int) -> None:
    """Consume the pending signals of a FIFO."""
    try:
        while os.read(fd, 4096):
            pass
    except BlockingIOError:
        pass


def wait_readable(fd: int, timeout: float) -> bool:
    """Block until `fd` has a signal or `timeout` s passed; True if signalled."""
    return bool(select.select([fd], [], [], max(timeout, 0.0))[0])


def cleanup_stale(root: Path | None = None) -> None:
    """Remove channel directories left by learners that no longer run (a SIGKILLed driver)."""
    for p in (root or shm_root()).glob("swarmctl-*-*"):
        try:
            pid = int(p.name.split("-")[1])
            os.kill(pid, 0)
        except (ValueError, IndexError):
            continue
        except ProcessLookupError:
            shutil.rmtree(p, ignore_errors=True)
        except PermissionError:  # another user's live process
            continue


class Board:
    """The weight board: two slots of a `Layout` (the flattened `policy_state()`), seqlocked."""

    def __init__(self, path: Path, layout: Layout, *, create: bool = False):
        self.layout = layout
        if create:
            with open(path, "wb") as f:
                f.truncate(HEADER * 8 + 2 * layout.nbytes)
        self.buf = _map(path)
        self.head = np.ndarray((HEADER,), np.int64, buffer=self.buf)
        if create:
            self.head[:] = -1
            self.head[BOARD_FINGERPRINT] = layout.fingerprint
        elif int(self.head[BOARD_FINGERPRINT]) != layout.fingerprint:
            raise RuntimeError("shared-memory weight board: the learner's policy layout differs from this worker's")
        self.slots = [layout.views(self.buf[HEADER * 8 + s * layout.nbytes:]) for s in (0, 1)]

    def publish(self, version: int, state: dict[str, np.ndarray]) -> None:
        """Write `state` as `version` into slot version % 2, then publish it (learner side)."""
        s = version % 2
        self.head[STAMP0 + s] = -1
        self.layout.write(self.slots[s], state)
        self.head[STAMP0 + s] = version
        self.head[PUBLISHED] = version

    def read(self, at_least: int) -> tuple[int, dict[str, np.ndarray]]:
        """The newest published weights (version >= `at_least`): (version, copies of the arrays)."""
        for _ in range(1000):
            v = int(self.head[PUBLISHED])
            if v < at_least:
                raise RuntimeError(f"weight board holds version {v}, a request asked for {at_least}")
            s = v % 2
            state = self.layout.read(self.slots[s])
            if int(self.head[STAMP0 + s]) == v:  # not rewritten while we copied it
                return v, state
        raise RuntimeError("weight board: could not read a consistent version")


class Channel:
    """Worker i's request/reply channel with a fragment slot (`fragment_layout`)."""

    def __init__(self, root: Path, index: int, layout: FragmentLayout, *, create: bool = False):
        self.layout = layout
        path = root / f"w{index}.buf"
        if create:
            with open(path, "wb") as f:
                f.truncate(layout.nbytes)
            os.mkfifo(root / f"w{index}.req")
        self.buf = _map(path)
        self.head = np.ndarray((HEADER,), np.int64, buffer=self.buf)
        self.fhead = np.ndarray((HEADER,), np.float64, buffer=self.buf)
        if create:  # no request, no reply yet
            self.head[:] = 0
            self.head[FINGERPRINT] = layout.fingerprint
        elif self.buf.size < layout.nbytes or int(self.head[FINGERPRINT]) != layout.fingerprint:
            raise RuntimeError("shared-memory channel: the learner's fragment layout differs from this worker's")
        self.tviews, self.eviews = layout.transitions.views(self.buf), layout.episodes.views(self.buf)
        self.req_fd = open_fifo(root / f"w{index}.req")
        self.done_fd = open_fifo(root / "done")

    def close(self) -> None:
        """Close this side's FIFO descriptors (the files stay until the directory is removed)."""
        for fd in (self.req_fd, self.done_fd):
            try:
                os.close(fd)
            except OSError:
                pass

    # learner side
    def post(self, seq: int, version: int, explore: bool) -> None:
        """Post request `seq` (1, 2, ...) for a fragment acted with weights >= `version`."""
        self.head[REQ_VERSION], self.head[REQ_EXPLORE] = version, int(explore)
        self.head[REQ_SEQ] = seq
        poke(self.req_fd)

    def stop(self) -> None:
        """Ask the worker's `serve` loop to return."""
        self.head[STOP] = 1
        poke(self.req_fd)

    def resume(self) -> None:
        """Clear a stop request (before the next `serve` call)."""
        self.head[STOP] = 0

    def taken(self) -> int:
        """The newest request whose weights the worker has loaded (or found current)."""
        return int(self.head[TAKEN])

    def reply(self, seq: int) -> dict | None:
        """Request `seq`'s reply if it is in: header values and copies of the arrays; else None."""
        if int(self.head[DONE_SEQ]) != seq:
            return None
        k = int(self.head[FRAG_EPISODES])
        return {"version": int(self.head[FRAG_VERSION]), "seq": int(self.head[FRAG_SEQ]),
                "transitions": self.layout.transitions.read(self.tviews),
                "episodes": self.layout.episodes.read(self.eviews, rows=k) if k else None, "env_time": float(self.fhead[ENV_TIME]),
                "inference_time": float(self.fhead[INFERENCE_TIME])}

    # worker side
    def take(self, seq: int) -> None:
        """Tell the learner request `seq`'s weights are loaded: it may overwrite the board."""
        self.head[TAKEN] = seq

    def wait_request(self, done: int, timeout: float) -> tuple[int, int, bool] | None:
        """Block until a request numbered above `done` is posted: (seq, version, explore); None
        on timeout; StopIteration when asked to stop."""
        while True:
            if int(self.head[STOP]):
                raise StopIteration
            seq = int(self.head[REQ_SEQ])
            if seq > done:
                return seq, int(self.head[REQ_VERSION]), bool(self.head[REQ_EXPLORE])
            if not wait_readable(self.req_fd, timeout):
                return None
            drain(self.req_fd)

    def put(self, seq: int, *, version: int, frag_seq: int, transitions: dict, episodes: dict | None,
            env_time: float, inference_time: float) -> None:
        """Write request `seq`'s fragment, then its reply number, then poke the learner."""
        self.layout.transitions.write(self.tviews, transitions)
        k = 0 if episodes is None else len(next(iter(episodes.values())))
        if k:
            self.layout.episodes.write(self.eviews, episodes, rows=k)
        self.head[FRAG_VERSION], self.head[FRAG_SEQ], self.head[FRAG_EPISODES] = version, frag_seq, k
        self.fhead[ENV_TIME], self.fhead[INFERENCE_TIME] = env_time, inference_time
        self.head[DONE_SEQ] = seq
        poke(self.done_fd)


def make_root() -> Path:
    """A fresh channel directory for this learner process (with the learner's `done` FIFO)."""
    root = shm_root()
    cleanup_stale(root)
    path = root / f"swarmctl-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    path.mkdir(mode=0o700)
    os.mkfifo(path / "done")
    return path
