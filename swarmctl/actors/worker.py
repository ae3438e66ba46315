"""A rollout worker: a batched env, a local CPU snapshot of the policy, fixed-length fragments.

`RolloutWorker` is a plain class; `swarmctl.actors.pool.WorkerPool` runs it as a Ray actor.
Each `sample` call steps its `envs_per_worker` sub-environments `fragment_steps` times with
the newest weights it was handed and returns the transitions as stacked numpy arrays
(never Python objects per step) with the episodes that ended in the fragment. Episodes
continue across fragments; an episode is reported once, in the fragment where it ends.
"""

from __future__ import annotations

import os
import time
from dataclasses import replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from swarmctl.actors.rollout import RandomPolicy, Rollout, Transitions
from swarmctl.config import Config
from swarmctl.env import EpisodeRecords, SwarmEnv
from swarmctl.learner.noise import OUNoise


class Fragment(NamedTuple):
    """What a worker sends per `sample` call.

    worker: worker index; version: weight version the actions were drawn with;
    transitions: T * n transitions in time-major order (arrays (T n, N, ...), see
    `Transitions`); episodes: the episodes that ended in the fragment (or None);
    env_time, inference_time: s spent stepping and acting; incarnation: restarts of this slot;
    seq: the fragment's number within this incarnation (0, 1, ...).
    """

    worker: int
    incarnation: int
    seq: int
    version: int
    transitions: Transitions
    episodes: EpisodeRecords | None
    env_time: float
    inference_time: float


def worker_seed(seed: int, worker: int, incarnation: int, stream: int = 0) -> int:
    """A 63-bit seed for worker `worker`'s `incarnation`-th start, independent of the others;
    `stream` > 0 (a resumed run: the episodes it had) gives the workers other episodes than
    the run's start."""
    key = [seed, 7, worker, incarnation] + ([stream] if stream else [])
    return int(np.random.SeedSequence(key).generate_state(2, np.uint64)[0] >> np.uint64(1))


class RolloutWorker:
    """Keyword-only: cfg (the run's Config), worker (index), incarnation (restarts so far),
    stream (`worker_seed`: 0 for a fresh run, the episodes done for a resumed one)."""

    def __init__(self, *, cfg: Config, worker: int, incarnation: int = 0, stream: int = 0):
        import torch

        from swarmctl.training import make_learner

        torch.set_num_threads(1)  # a worker is one env stream; the learner owns the cores
        self.cfg, self.worker, self.incarnation = cfg, worker, incarnation
        seed = worker_seed(cfg.train.seed, worker, incarnation, stream)
        n = cfg.distributed.envs_per_worker
        self.env = SwarmEnv(cfg.env, cfg.reward, n_envs=n, seed=seed, auto_reset=False)
        self.rng = np.random.default_rng(seed + 1)
        noise = OUNoise(shape=(n, self.env.n_uavs, 2), sigma=cfg.sac.ou_sigma, theta=cfg.sac.ou_theta, dt=cfg.sac.ou_dt, rng=self.rng)
        self.rollout = Rollout(self.env, noise=noise)
        self.rollout.reset()
        self.learner = make_learner(replace(cfg, train=replace(cfg.train, seed=seed)), self.env.n_uavs)
        self.act = RandomPolicy(self.rng) if self.learner is None else self.learner.act
        self.version = -1
        self.seq = 0
        self._fail_next = False

    def ready(self) -> dict:
        """Where the worker runs: {"pid", "node"} (also proves it started)."""
        import ray

        return {"pid": os.getpid(), "node": ray.get_runtime_context().get_node_id() if ray.is_initialized() else ""}

    def sample(self, weights: list, version: int, explore: bool) -> Fragment:
        """One fragment. weights: [ObjectRef or dict] of the learner's `policy_state()` for
        `version` (wrapped in a list so Ray passes the reference, fetched only when new)."""
        if self._fail_next:
            self._fail_next = False
            raise RuntimeError("fault injected by fail_next()")
        if version > self.version:
            if self.learner is not None and weights[0] is not None:
                state = weights[0]
                if not isinstance(state, dict):
                    import ray

                    state = ray.get(state)
                self.learner.load_policy_state(state)
            self.version = version
        return self._fragment(explore)

    def _fragment(self, explore: bool) -> Fragment:
        steps, t_inf, t0 = [], 0.0, time.perf_counter()
        episodes = []

        def policy(obs: np.ndarray) -> np.ndarray:
            nonlocal t_inf
            t = time.perf_counter()
            out = self.act(obs)
            t_inf += time.perf_counter() - t
            return out

        for _ in range(self.cfg.distributed.fragment_steps):
            self.rollout.restart_finished()
            batch = self.rollout.step(policy, explore=explore)
            steps.append(batch.transitions)
            if batch.episodes is not None:
                episodes.append(batch.episodes)
        transitions = Transitions(*(np.concatenate(field) for field in zip(*steps)))
        total = time.perf_counter() - t0
        self.seq += 1
        return Fragment(
            self.worker, self.incarnation, self.seq - 1, max(self.version, 0), transitions,
            EpisodeRecords.concat(episodes) if episodes else None, total - t_inf, t_inf,
        )

    def serve(self, root: str, after: int) -> int:
        """Answer the learner's requests numbered above `after` through the shared-memory
        channel in `root` (`swarmctl.actors.shm`) until asked to stop; returns the fragments
        sent. Raises (ending the call with an error the pool sees) on a fault, as `sample` would."""
        from swarmctl.actors import shm

        ch = shm.Channel(Path(root), self.worker, shm.fragment_layout(self.cfg))
        board = None if self.learner is None else shm.Board(Path(root) / "weights.buf", shm.Layout.of(self.learner.policy_state()))
        done, sent = after, 0
        try:
            while True:
                try:
                    req = ch.wait_request(done, timeout=1.0)
                except StopIteration:
                    return sent
                if req is None:
                    continue
                done, version, explore = req
                if self._fail_next:
                    self._fail_next = False
                    raise RuntimeError("fault injected by fail_next()")
                if version > self.version:
                    if board is not None:
                        got, state = board.read(version)
                        self.learner.load_policy_state(state)
                        version = got
                    self.version = version
                ch.take(done)
                frag = self._fragment(explore)
                ch.put(done, version=frag.version, frag_seq=frag.seq, transitions=frag.transitions._asdict(),
                       episodes=None if frag.episodes is None else frag.episodes._asdict(),
                       env_time=frag.env_time, inference_time=frag.inference_time)
                sent += 1
        finally:
            ch.close()

    def evaluate(self, weights: dict | None, env_cfg, n: int, seed: int) -> EpisodeRecords:
        """One evaluation chunk (`swarmctl.evaluation.run_chunk`) with the deterministic policy
        of `weights` (the learner's `policy_state()`; None: this worker's random policy)."""
        from swarmctl.evaluation import run_chunk

        if weights is None or self.learner is None:
            return run_chunk(None, env_cfg, self.cfg.reward, n, seed)
        self.learner.load_policy_state(weights)
        self.version = -1  # the next `sample` reloads the training weights
        return run_chunk(lambda obs: self.learner.act(obs, deterministic=True), env_cfg, self.cfg.reward, n, seed)

    def fail_next(self) -> None:
        """Fault injection (tests, chaos drills): the next `sample` raises, as a broken env would."""
        self._fail_next = True
