"""The central learner's loop with Ray rollout workers (`swarmctl train --workers N`).

Workers (`swarmctl.actors.worker`) roll out the env with a snapshot of the policy and send
fixed-length fragments; this loop, in the driver, inserts them into the HDF5-backed replay,
performs the updates that are due (`train.updates_per_step` per inserted transition, as
in-process) and broadcasts the actors' weights every `distributed.broadcast_every` updates
(version + 1; the write to shared memory or `ray.put` is made at the next request). The
learner pauses before a broadcast that would leave a fragment in flight more than
`max_policy_lag` versions behind. A worker whose request fails is replaced and resynced;
`/restarts` in run.h5 counts it.

Two schedules (`distributed.deterministic`):

* ordered (the default, `ordered_loop`): fragment k is asked of worker k mod N, inserted k-th
  and acted with the weights of a fixed point of the schedule, so a run with N workers is
  reproducible from its seed as an in-process run is (not equal to it: N workers step
  N x `envs_per_worker` sub-environments with their own seeds and act with weights a
  fragment's updates old);
* free (`free_loop`): first come, first served with the newest weights, a samples-per-insert
  rate limiter (`swarmctl.learner.ratelimit`) keeping the ratio; the interleaving, so the run,
  depends on timing.

Checkpoints are written whenever a replay chunk is committed, so a crashed learner loses at
most the transitions since the last chunk and `--resume` continues from there.
"""

from __future__ import annotations

import time
from collections import deque
from typing import TYPE_CHECKING, Callable

import numpy as np

from swarmctl.learner.ratelimit import RateLimiter

if TYPE_CHECKING:
    from swarmctl.actors.pool import WorkerPool
    from swarmctl.training import Trainer

UPDATE_BURST = 8  # updates between polls of the workers


def lag_allows_update(pool: "WorkerPool", since_broadcast: int) -> bool:
    """May the learner update now? Not if the broadcast that update makes would leave a request
    in flight more than `distributed.max_policy_lag` versions behind."""
    d = pool.cfg.distributed
    oldest = pool.min_issued_version()
    broadcast_next = since_broadcast + 1 >= d.broadcast_every
    return oldest is None or not broadcast_next or pool.version + 1 - oldest <= d.max_policy_lag


class _Feed:
    """What both loops do with the workers' replies: restart a failed worker, insert a
    fragment into the replay, log and record it, commit replay chunks with a checkpoint."""

    def __init__(self, tr: "Trainer", pool: "WorkerPool"):
        self.tr, self.pool = tr, pool
        self.lags: deque = deque(maxlen=4 * pool.n)
        self.learn = tr.learner is not None
        self.policy = tr.learner.policy_state if self.learn else (lambda: None)
        tr.times.setdefault("wait", 0.0)

    def extra(self) -> dict:
        """The progress fields only workers have: env steps per s of busy time per worker,
        mean policy lag (weight versions), the newest version, restarts so far."""
        pool = self.pool
        rates = tuple(s.steps / s.busy_time if s.busy_time > 0 else 0.0 for s in pool.slots)
        return {"worker_steps_per_s": rates, "policy_lag": float(np.mean(self.lags)) if self.lags else 0.0,
                "weight_version": pool.version, "restarts": self.tr.restarts}

    def restart(self, i: int, reason: str) -> None:
        """Count worker `i`'s failure in run.h5 and replace it."""
        tr = self.tr
        slot = self.pool.slots[i]
        tr.file.append("restarts", {"worker": [i], "incarnation": [slot.incarnation], "episode": [tr.episodes],
                                    "wall_time": [tr.wall_before + time.perf_counter() - tr._start], "reason": [reason.encode()[:200]]})
        tr.restarts += 1
        self.pool.restart(i, reason)

    def take(self, i: int, res, on_insert: Callable[[int], None]) -> None:
        """Insert worker `i`'s fragment `res`; `on_insert(n)` accounts for its n transitions
        before the replay chunk (and the credit with it) may be checkpointed."""
        from swarmctl.training import REPLAY_CHUNK

        tr, t = self.tr, self.tr.cfg.train
        n = len(res.transitions.reward)
        lag = self.pool.version - res.version
        self.lags.append(lag)
        tr.insert(res.transitions)
        on_insert(n)
        n_eps = 0 if res.episodes is None else min(len(res.episodes), t.episodes - tr.episodes)  # recorded below
        tr.log_fragment({
            "worker": i, "incarnation": res.incarnation, "seq": res.seq, "version": res.version,
            "lag": lag, "transitions": n, "episodes": n_eps, "env_time": res.env_time,
            "inference_time": res.inference_time, "learner_updates": tr.updates,
        })
        tr.times["env"] += res.env_time
        tr.times["inference"] += res.inference_time
        if n_eps:
            tr.record(res.episodes, self.extra)
        if self.learn and tr.replay.pending >= REPLAY_CHUNK:
            tr.checkpoint_now()  # commits the chunk and the state that goes with it


def distributed_loop(tr: "Trainer", pool: "WorkerPool", should_stop: Callable[[], bool]) -> None:
    """Train `tr` with experience from `pool` until its episode total or `should_stop()`:
    `ordered_loop` when `distributed.deterministic`, else `free_loop`."""
    (ordered_loop if tr.cfg.distributed.deterministic else free_loop)(tr, pool, should_stop)


def ordered_loop(tr: "Trainer", pool: "WorkerPool", should_stop: Callable[[], bool]) -> None:
    """The deterministic schedule: fragment k (0, 1, ...) is asked of worker k mod N and
    inserted k-th; after each insert the learner does the updates due (`train.updates_per_step`
    per transition, as in process) and then asks for the next fragment with the new weights,
    keeping D fragments in flight (D = N, or fewer if `max_policy_lag` says so; the others keep
    the learner busy meanwhile, so a fragment is D - 1 fragments' updates old). With D = 1 the
    next fragment is asked for before the updates (the worker steps while the learner
    updates) when the lag bound allows. Every decision follows from counters, not from timing,
    so the run depends on the seed and N alone; a worker restart breaks that (its new
    incarnation draws other episodes)."""
    t, d = tr.cfg.train, tr.cfg.distributed
    feed = _Feed(tr, pool)
    frag = d.fragment_steps * d.envs_per_worker
    versions_per_fragment = frag * t.updates_per_step / d.broadcast_every if feed.learn else 0.0
    depth = max(1, min(pool.n, 1 + int(d.max_policy_lag // max(versions_per_fragment, 1e-9))))
    early = depth == 1 and versions_per_fragment <= d.max_policy_lag  # ask before the updates
    owner: dict[int, int] = {}  # worker -> the fragment number it is working on
    ready: dict[int, tuple[int, object]] = {}  # fragment number -> (worker, fragment), arrived early
    next_insert = next_submit = 0
    since_broadcast = 0
    clock = time.perf_counter

    def submit_due() -> None:  # keep `depth` fragments in flight (or ready) beyond the inserted ones
        nonlocal next_submit
        while next_submit < next_insert + depth and tr.episodes < t.episodes:
            w = next_submit % pool.n
            owner[w] = next_submit
            next_submit += 1
            pool.submit(w, explore=tr.exploring())

    def credit(n: int) -> None:
        if feed.learn and len(tr.replay) >= t.learning_starts:
            tr.credit += t.updates_per_step * n

    pool.broadcast(feed.policy)
    submit_due()
    while tr.episodes < t.episodes and not should_stop():
        t0 = clock()
        for i, res in pool.collect(timeout=0.0 if next_insert in ready else 1.0):
            if isinstance(res, str):
                if should_stop():
                    continue
                feed.restart(i, res)
                lost = owner.get(i, -1)
                if lost >= next_insert and lost not in ready:  # resubmitted to the new incarnation
                    pool.submit(i, explore=tr.exploring())
            else:
                ready[owner[i]] = (i, res)
        t1 = clock()
        tr.times["wait"] += t1 - t0
        if next_insert not in ready:
            continue
        i, res = ready.pop(next_insert)
        next_insert += 1
        feed.take(i, res, credit)
        if early:
            submit_due()
        t2 = clock()
        tr.times["store"] += t2 - t1
        while feed.learn and tr.credit >= 1.0 and lag_allows_update(pool, since_broadcast):
            tr.update_once()
            tr.credit -= 1.0
            since_broadcast += 1
            if since_broadcast >= d.broadcast_every:
                pool.broadcast(feed.policy)
                since_broadcast = 0
        tr.times["update"] += clock() - t2
        submit_due()


def free_loop(tr: "Trainer", pool: "WorkerPool", should_stop: Callable[[], bool]) -> None:
    """First come, first served: fragments are inserted as they arrive, requests carry the
    newest weights, and the rate limiter keeps the update-to-data ratio; faster, but the
    interleaving (so the run) depends on timing."""
    t, d = tr.cfg.train, tr.cfg.distributed
    feed = _Feed(tr, pool)
    frag = d.fragment_steps * d.envs_per_worker  # transitions per fragment
    ratio = t.updates_per_step
    tolerance = max(d.rate_tolerance * pool.n * frag * ratio, pool.n * frag * ratio + 1.0)
    limiter = RateLimiter(updates_per_insert=ratio, min_size=t.learning_starts, tolerance=tolerance, owed=tr.credit)
    limiter.learning = feed.learn and len(tr.replay) >= t.learning_starts
    learn, policy = feed.learn, feed.policy
    pool.broadcast(policy)
    since_broadcast = 0
    clock = time.perf_counter

    def request() -> None:  # keep the workers busy, within the rate limit
        for i in pool.idle():
            if limiter.can_request((pool.in_flight() + 1) * frag):
                pool.submit(i, explore=tr.exploring())

    def inserted(n: int) -> None:
        limiter.inserted(n if learn else 0, len(tr.replay))
        tr.credit = limiter.owed

    while tr.episodes < t.episodes and not should_stop():
        request()
        may_update = learn and limiter.can_update() and lag_allows_update(pool, since_broadcast)
        t0 = clock()
        results = pool.collect(timeout=0.0 if may_update else 1.0)
        t1 = clock()
        tr.times["wait"] += t1 - t0
        for i, res in results:
            if isinstance(res, str):
                if should_stop():  # shutting down (Ctrl-C may reach the workers too): no restarts
                    continue
                feed.restart(i, res)
                continue
            feed.take(i, res, inserted)
        if results and tr.episodes < t.episodes:
            request()  # the workers step while the learner updates (the weights of before these updates)
        t2 = clock()
        tr.times["store"] += t2 - t1
        burst = 0
        while learn and burst < UPDATE_BURST and limiter.can_update() and lag_allows_update(pool, since_broadcast):
            tr.update_once()
            limiter.updated()
            burst += 1
            since_broadcast += 1
            if since_broadcast >= d.broadcast_every:
                pool.broadcast(policy)
                since_broadcast = 0
        tr.times["update"] += clock() - t2
        tr.credit = limiter.owed
