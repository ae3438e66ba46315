"""Ray rollout workers as a pool: spawn workers, broadcast, collect, restart (Ray itself:
`swarmctl.actors.cluster`).

    pool = WorkerPool(cfg, n_workers=2, address=None)       # a local Ray, or join a cluster
    pool.broadcast(learner.policy_state)                      # version + 1; one ray.put at the next submit
    pool.submit(i, explore=False)                             # ask worker i for a fragment
    for worker, fragment_or_error in pool.collect(timeout=1.0): ...
    pool.restart(i)                                           # replace a dead/broken worker
    pool.shutdown()

A worker whose task fails (killed process, exception in its env) is replaced by
`restart`, which starts a fresh actor (new seed, same slot) and hands it the newest weights
with its first request.

Transport: a worker on the learner's node (all of them on one machine) answers requests
through shared memory (`swarmctl.actors.shm`: one long `serve` call, no Ray call per
fragment); a worker elsewhere, or every worker with `distributed.transport = "ray"`, through
Ray tasks and objects. The requests, replies and versions are the same either way.
"""

from __future__ import annotations

import os
import shutil
import time
from dataclasses import dataclass
from typing import Callable

from swarmctl.actors.cluster import start_ray
from swarmctl.config import Config
from swarmctl.errors import SwarmctlError


@dataclass
class WorkerSlot:
    """One worker position in the pool: its actor, restarts, and rate bookkeeping."""

    index: int
    actor: object = None
    incarnation: int = 0
    pid: int = 0
    busy: object = None  # the request in flight, if any (its ObjectRef; True through shared memory)
    issued_version: int = -1
    steps: int = 0
    busy_time: float = 0.0
    node: str = ""
    channel: object = None  # a `shm.Channel` when the worker answers through shared memory
    serving: object = None  # the ObjectRef of its `serve` call while that runs
    req_seq: int = 0  # shared-memory requests posted so far
    last_submit: int = -1  # pool-wide number of its latest request: `idle` serves the longest idle first


class WorkerPool:
    """`n_workers` Ray actors running `RolloutWorker` for `cfg` (keyword-only address: None for
    a local Ray, else `auto`, `host:port` or `ray://host:port`; stream: 0, or for a resumed
    run the episodes it had, so that its workers draw episodes the run has not seen)."""

    def __init__(self, cfg: Config, n_workers: int, *, address: str | None = None, stream: int = 0):
        import ray

        from swarmctl.actors.worker import RolloutWorker

        self.cfg, self.n, self.stream = cfg, n_workers, stream
        self._submits = 0  # requests made so far (orders `idle`)
        d = cfg.distributed
        self.owns_ray = not ray.is_initialized()  # started (or joined) here: shutdown() disconnects
        self.startup_time = start_ray(address, n_workers, d.cpus_per_worker)
        self._cls = ray.remote(num_cpus=d.cpus_per_worker, max_restarts=0)(RolloutWorker)
        self.slots = [WorkerSlot(i) for i in range(n_workers)]
        self.version, self._weights, self._pending = 0, None, None
        self.restarts = 0
        self.shm_root, self._board, self._board_version, self._ref_version = None, None, -1, -1
        self._state, self._state_version, self._health_at = None, -1, 0.0
        t0 = time.perf_counter()
        for slot in self.slots:
            self._spawn(slot)
        self._await_ready(self.slots)
        self._open_channels(d.transport)
        self.spawn_time = time.perf_counter() - t0

    def _open_channels(self, transport: str) -> None:
        """Shared-memory channels for the workers on this (the learner's) node."""
        import ray

        from swarmctl.actors import shm

        here = ray.get_runtime_context().get_node_id()
        local = [s for s in self.slots if s.node == here]
        if transport != "auto" or not local or not shm.supported():
            return
        self.shm_root = shm.make_root()
        layout = shm.fragment_layout(self.cfg)
        for slot in local:
            slot.channel = shm.Channel(self.shm_root, slot.index, layout, create=True)
        self._done_fd = shm.open_fifo(self.shm_root / "done")

    @property
    def transport(self) -> str:
        """"shm", "ray" or "mixed": how the workers' fragments reach the learner."""
        kinds = {"shm" if s.channel is not None else "ray" for s in self.slots}
        return kinds.pop() if len(kinds) == 1 else "mixed"

    # ------------------------------------------------------------------ lifecycle

    def _spawn(self, slot: WorkerSlot) -> None:
        slot.actor = self._cls.remote(cfg=self.cfg, worker=slot.index, incarnation=slot.incarnation, stream=self.stream)
        slot.busy, slot.issued_version, slot.serving = None, -1, None

    def _await_ready(self, slots: list[WorkerSlot]) -> None:
        import ray

        refs = [s.actor.ready.remote() for s in slots]
        timeout = self.cfg.distributed.start_timeout
        done, pending = ray.wait(refs, num_returns=len(refs), timeout=timeout)
        if pending:
            raise SwarmctlError(
                f"{len(pending)} of {len(refs)} workers did not start within {timeout:.0f} s "
                f"(does the cluster have {self.cfg.distributed.cpus_per_worker:g} free CPUs per worker?)"
            )
        for slot, ref in zip(slots, refs):
            try:
                info = ray.get(ref)
                slot.pid, slot.node = int(info["pid"]), info["node"]
            except ray.exceptions.RayError as err:
                raise SwarmctlError(f"worker {slot.index} failed to start: {str(err).splitlines()[0]}") from None

    def restart(self, i: int, reason: str) -> None:
        """Replace worker `i` by a fresh actor (next incarnation); SwarmctlError past max_restarts."""
        import ray

        slot = self.slots[i]
        self.restarts += 1
        if self.restarts > self.cfg.distributed.max_restarts:
            raise SwarmctlError(f"workers failed {self.restarts} times (distributed.max_restarts); last: {reason}")
        try:
            ray.kill(slot.actor, no_restart=True)
        except Exception:  # already gone
            pass
        slot.incarnation += 1
        self._spawn(slot)
        self._await_ready([slot])
        if slot.channel is not None and slot.node != ray.get_runtime_context().get_node_id():
            slot.channel.close()  # restarted on another node: Ray's transport from now on
            slot.channel = None

    def shutdown(self, *, ray_too: bool | None = None) -> None:
        """Kill the workers; then disconnect from (or stop the local) Ray if this pool started
        it (or if `ray_too`)."""
        import ray

        if self.shm_root is not None:
            for slot in self.slots:
                if slot.channel is not None:
                    slot.channel.stop()
                    slot.channel.close()
            os.close(self._done_fd)
            shutil.rmtree(self.shm_root, ignore_errors=True)
            self.shm_root = None
        if not ray.is_initialized():
            return
        for slot in self.slots:
            try:
                ray.kill(slot.actor, no_restart=True)
            except Exception:  # already gone
                pass
        if self.owns_ray if ray_too is None else ray_too:
            ray.shutdown()

    # ------------------------------------------------------------------ data flow

    def broadcast(self, policy_state: Callable[[], dict | None]) -> int:
        """Publish a new weight version (returns its number). `policy_state` makes the weights
        (the learner's `policy_state`); it runs, with one write to the shared-memory weight
        board or one `ray.put`, only when the next request is submitted, so updates between two
        requests cost one write and the request gets the newest weights."""
        self.version += 1
        self._pending = policy_state
        return self.version

    def _materialise(self, shared: bool) -> None:
        """Make the newest version's weights available: on the board (`shared`) or as a Ray object."""
        import ray

        from swarmctl.actors import shm

        if self._pending is not None:
            self._state, self._state_version, self._pending = self._pending(), self.version, None
        if self._state is None:
            self._weights = None
            return
        if shared and self._board_version != self._state_version:
            if self.cfg.distributed.deterministic:
                self._await_taken()  # a request in flight must get the version it was issued with
            if self._board is None:
                self._board = shm.Board(self.shm_root / "weights.buf", shm.Layout.of(self._state), create=True)
            self._board.publish(self._state_version, self._state)
            self._board_version = self._state_version
        if not shared and self._ref_version != self._state_version:
            self._weights, self._ref_version = ray.put(self._state), self._state_version

    def _await_taken(self, timeout: float = 60.0) -> None:
        """Wait until every shared-memory request in flight has loaded its weights (so that the
        board's next version cannot reach it); a worker that dies meanwhile is not waited for."""
        import ray

        deadline = time.perf_counter() + timeout
        for slot in self.slots:
            if slot.channel is None or slot.busy is None:
                continue
            spins = 0
            while slot.channel.taken() < slot.req_seq and time.perf_counter() < deadline:
                spins += 1
                if spins % 64 == 0 and slot.serving is not None and ray.wait([slot.serving], timeout=0)[0]:
                    break  # its serve call ended: `collect` reports the error
                time.sleep(0.0002)

    def evaluate(self, policy_state: dict | None, env_cfg, *, episodes: int, seed: int):
        """Evaluation episodes (`swarmctl.evaluation.evaluate`) spread over the idle workers; the
        same records as in-process, whatever the number of workers."""
        import ray

        from swarmctl.env import EpisodeRecords
        from swarmctl.evaluation import chunk_plan

        if self.in_flight():
            raise RuntimeError("evaluate needs idle workers")
        self._stop_serving()
        weights = None if policy_state is None else ray.put(policy_state)
        refs = [self.slots[k % self.n].actor.evaluate.remote(weights, env_cfg, n, s) for k, (n, s) in enumerate(chunk_plan(episodes, seed))]
        return EpisodeRecords.concat(ray.get(refs))

    def submit(self, i: int, *, explore: bool) -> None:
        """Ask idle worker `i` for a fragment, acted with the newest weights."""
        slot = self.slots[i]
        self._materialise(shared=slot.channel is not None)
        slot.issued_version = self.version
        self._submits += 1
        slot.last_submit = self._submits
        if slot.channel is None:
            slot.busy = slot.actor.sample.remote([self._weights], self.version, explore)
            return
        if slot.serving is None:
            slot.channel.resume()
            slot.serving = slot.actor.serve.remote(str(self.shm_root), slot.req_seq)
        slot.req_seq += 1
        slot.channel.post(slot.req_seq, self.version, explore)
        slot.busy = True

    def idle(self) -> list[int]:
        """Indices of the workers with no request in flight, the longest idle first (so that the
        rate limiter's turns go round and no worker starves behind a faster one)."""
        return [s.index for s in sorted(self.slots, key=lambda s: s.last_submit) if s.busy is None]

    def in_flight(self) -> int:
        """Requests in flight."""
        return sum(s.busy is not None for s in self.slots)

    def min_issued_version(self) -> int | None:
        """The oldest weight version among the requests in flight (None if none)."""
        versions = [s.issued_version for s in self.slots if s.busy is not None]
        return min(versions) if versions else None

    def collect(self, timeout: float) -> list[tuple[int, object]]:
        """Finished requests within `timeout` s: (worker index, Fragment or the error's text)."""
        from swarmctl.actors import shm

        if not any(s.busy is not None and s.channel is not None for s in self.slots):
            return self._collect_ray(timeout)  # only Ray's transport in flight: one ray.wait
        deadline = time.perf_counter() + timeout
        while True:
            shm.drain(self._done_fd)  # before looking, so that a reply after the look wakes us
            out = self._collect_shm() + self._collect_ray(0.0)
            now = time.perf_counter()
            if now >= self._health_at or (not out and now >= deadline):
                out += self._check_serving()
                self._health_at = now + 0.5
            left = deadline - now
            if out or left <= 0 or not self.in_flight():
                return out
            ray_busy = any(s.busy is not None and s.channel is None for s in self.slots)
            shm.wait_readable(self._done_fd, min(left, 0.005 if ray_busy else 0.25))

    def _collect_shm(self) -> list[tuple[int, object]]:
        from swarmctl.actors.rollout import Transitions
        from swarmctl.actors.worker import Fragment
        from swarmctl.env import EpisodeRecords

        out = []
        for slot in self.slots:
            if slot.channel is None or slot.busy is None:
                continue
            r = slot.channel.reply(slot.req_seq)
            if r is None:
                continue
            slot.busy = None
            frag = Fragment(slot.index, slot.incarnation, r["seq"], r["version"], Transitions(**r["transitions"]),
                            None if r["episodes"] is None else EpisodeRecords(**r["episodes"]), r["env_time"], r["inference_time"])
            self._account(slot, frag)
            out.append((slot.index, frag))
        return out

    def _check_serving(self) -> list[tuple[int, str]]:
        """Errors of shared-memory workers whose `serve` call ended (a dead or failed worker)."""
        import ray

        serving = {s.serving: s for s in self.slots if s.serving is not None}
        if not serving:
            return []
        done, _ = ray.wait(list(serving), num_returns=len(serving), timeout=0)
        out = []
        for ref in done:
            slot = serving[ref]
            slot.busy = slot.serving = None
            try:
                ray.get(ref)
                out.append((slot.index, "RuntimeError: the worker stopped serving"))
            except ray.exceptions.RayError as err:
                out.append((slot.index, _error_text(err)))
        return out

    def _stop_serving(self) -> None:
        """End the shared-memory `serve` calls (before other calls to those actors)."""
        import ray

        for slot in self.slots:
            if slot.serving is not None:
                slot.channel.stop()
                try:
                    ray.get(slot.serving, timeout=30)
                except (ray.exceptions.RayError, ray.exceptions.GetTimeoutError):
                    pass
                slot.serving = None

    def _collect_ray(self, timeout: float) -> list[tuple[int, object]]:
        import ray

        busy = {s.busy: s for s in self.slots if s.busy is not None and s.channel is None}
        if not busy:
            return []
        refs = list(busy)
        # a poll (timeout 0) takes whatever is ready in one call; a blocking wait returns at the
        # first result, then takes whatever else is ready by then
        done, _ = ray.wait(refs, num_returns=1 if timeout > 0 else len(refs), timeout=timeout)
        if timeout > 0 and done and len(refs) > 1:
            done, _ = ray.wait(refs, num_returns=len(refs), timeout=0)
        out = []
        for ref in done:
            slot = busy[ref]
            slot.busy = None
            try:
                frag = ray.get(ref)
            except ray.exceptions.RayError as err:
                out.append((slot.index, _error_text(err)))
                continue
            self._account(slot, frag)
            out.append((slot.index, frag))
        return out

    @staticmethod
    def _account(slot: WorkerSlot, frag) -> None:
        slot.steps += len(frag.transitions.reward)
        slot.busy_time += frag.env_time + frag.inference_time


def _error_text(err: Exception) -> str:
    return f"{type(err).__name__}: {str(err).strip().splitlines()[-1][:200]}"
