"""The central learner's loop with Ray rollout workers (`swarmctl train --workers N`).

Workers (`swarmctl.actors.worker`) roll out the env with a snapshot of the policy and send
fixed-length fragments; this loop, in the driver, inserts them into the HDF5-backed replay,
performs the updates the rate limiter says are due (`train.updates_per_step` per inserted
transition, as in-process) and broadcasts the actors' weights every
`distributed.broadcast_every` updates (version + 1; the `ray.put` is made at the next request). Workers pick up the newest
version at fragment boundaries; the learner pauses before a broadcast that would leave a
fragment in flight more than `max_policy_lag` versions behind. A worker whose request fails
is replaced and resynced; `/restarts` in run.h5 counts it.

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


def distributed_loop(tr: "Trainer", pool: "WorkerPool", should_stop: Callable[[], bool]) -> None:
    """Train `tr` with experience from `pool` until its episode total or `should_stop()`."""
    from swarmctl.training import REPLAY_CHUNK

    t, d = tr.cfg.train, tr.cfg.distributed
    frag = d.fragment_steps * d.envs_per_worker  # transitions per fragment
    ratio = t.updates_per_step
    tolerance = max(d.rate_tolerance * pool.n * frag * ratio, pool.n * frag * ratio + 1.0)
    limiter = RateLimiter(updates_per_insert=ratio, min_size=t.learning_starts, tolerance=tolerance, owed=tr.credit)
    limiter.learning = tr.learner is not None and len(tr.replay) >= t.learning_starts
    learn = tr.learner is not None
    policy = tr.learner.policy_state if learn else (lambda: None)
    pool.broadcast(policy)
    since_broadcast, lags = 0, deque(maxlen=4 * pool.n)
    tr.times.setdefault("wait", 0.0)
    clock = time.perf_counter

    def extra() -> dict:
        rates = tuple(s.steps / s.busy_time if s.busy_time > 0 else 0.0 for s in pool.slots)
        return {"worker_steps_per_s": rates, "policy_lag": float(np.mean(lags)) if lags else 0.0,
                "weight_version": pool.version, "restarts": tr.restarts}

    def lag_allows_update() -> bool:
        oldest = pool.min_issued_version()
        broadcast_next = since_broadcast + 1 >= d.broadcast_every
        return oldest is None or not broadcast_next or pool.version + 1 - oldest <= d.max_policy_lag

    def feed() -> None:  # keep the workers busy, within the rate limit
        for i in pool.idle():
            if limiter.can_request((pool.in_flight() + 1) * frag):
                pool.submit(i, explore=tr.exploring())

    while tr.episodes < t.episodes and not should_stop():
        feed()
        may_update = learn and limiter.can_update() and lag_allows_update()
        t0 = clock()
        results = pool.collect(timeout=0.0 if may_update else 1.0)
        t1 = clock()
        tr.times["wait"] += t1 - t0
        for i, res in results:
            if isinstance(res, str):
                if should_stop():  # shutting down (Ctrl-C may reach the workers too): no restarts
                    continue
                slot = pool.slots[i]
                tr.file.append("restarts", {"worker": [i], "incarnation": [slot.incarnation], "episode": [tr.episodes],
                                            "wall_time": [tr.wall_before + clock() - tr._start], "reason": [res.encode()[:200]]})
                tr.restarts += 1
                pool.restart(i, res)
                continue
            n = len(res.transitions.reward)
            lag = pool.version - res.version
            lags.append(lag)
            tr.insert(res.transitions)
            limiter.inserted(n if learn else 0, len(tr.replay))
            n_eps = 0 if res.episodes is None else min(len(res.episodes), t.episodes - tr.episodes)  # recorded below
            tr.log_fragment({
                "worker": i, "incarnation": res.incarnation, "seq": res.seq, "version": res.version,
                "lag": lag, "transitions": n, "episodes": n_eps, "env_time": res.env_time,
                "inference_time": res.inference_time, "learner_updates": tr.updates,
            })
            tr.times["env"] += res.env_time
            tr.times["inference"] += res.inference_time
            if n_eps:
                tr.record(res.episodes, extra)
            if learn and tr.replay.pending >= REPLAY_CHUNK:
                tr.credit = limiter.owed
                tr.checkpoint_now()  # commits the chunk and the state that goes with it
        if results and tr.episodes < t.episodes:
            feed()  # the workers step while the learner updates (the weights of before these updates)
        t2 = clock()
        tr.times["store"] += t2 - t1
        burst = 0
        while learn and burst < UPDATE_BURST and limiter.can_update() and lag_allows_update():
            tr.update_once()
            limiter.updated()
            burst += 1
            since_broadcast += 1
            if since_broadcast >= d.broadcast_every:
                pool.broadcast(policy)
                since_broadcast = 0
        tr.times["update"] += clock() - t2
        tr.credit = limiter.owed
