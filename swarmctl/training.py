"""In-process training (`swarmctl train --workers 0`): rollout -> replay -> learner -> run store.

    trainer = Trainer.create(cfg, Path("runs/masac-ca-1"))      # or Trainer.resume(path)
    summary = trainer.run(on_episode=print)

Everything random is seeded from `cfg.train.seed`, so the same seed gives bit-identical
episode records. Checkpoints are taken at episode boundaries, after flushing the replay, so a
resumed run continues from a consistent point.
"""

from __future__ import annotations

import shutil
import time
from collections import deque
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from swarmctl.actors.rollout import RandomPolicy, Rollout
from swarmctl.config import REWARDS, SAC_ALGOS, Config, config_from_dict, to_toml
from swarmctl.env import SwarmEnv
from swarmctl.env.observations import obs_dim, plus_layout
from swarmctl.errors import SwarmctlError
from swarmctl.learner.adam import lr_scale
from swarmctl.learner.batch import N_ROLES, sample_batch
from swarmctl.learner.maddpg import MaddpgLearner
from swarmctl.learner.mirror import Mirror
from swarmctl.learner.noise import OUNoise
from swarmctl.learner.replay import Replay
from swarmctl.learner.sac import SacLearner
from swarmctl.store.checkpoints import load_checkpoint, rng_state, save_checkpoint, set_rng_state
from swarmctl.store.runfile import RunFile

REPLAY_CHUNK = 1024  # transitions per replay flush: a crash loses at most this many
FRAGMENT_BATCH = 256  # /fragments rows per HDF5 append (Ray workers)


def resolve_algo(cfg: Config, algo: str) -> Config:
    """`cfg` with train.algo set and, for the SAC variants, the env settings that define them:
    the reward of the same name (maddpg and random keep the config's), and for masac-ca+ its
    observation on the configured layout ("plus" on "paper", "relative-tgo-plan-ttc-plus" on
    "relative-tgo-plan-ttc", "relative-plus" on the other body-frame layouts)."""
    env = cfg.env
    if algo in REWARDS:
        env = replace(env, reward=algo)
    if algo == "masac-ca+":
        env = replace(env, observation=plus_layout(env.observation))
    if cfg.sac.mirror:
        Mirror.for_env(env)  # ConfigError where the task is not mirror-symmetric
    return replace(cfg, env=env, train=replace(cfg.train, algo=algo))


def make_learner(cfg: Config, n_uavs: int) -> SacLearner | MaddpgLearner | None:
    """The learner of `cfg.train.algo` for an N-UAV swarm (None for the random policy)."""
    algo, seed = cfg.train.algo, cfg.train.seed + 1
    dim = obs_dim(cfg.env.observation)
    if algo in SAC_ALGOS:
        return SacLearner(n_uavs=n_uavs, cfg=cfg.sac, seed=seed, obs_dim=dim)
    if algo == "maddpg":
        return MaddpgLearner(n_uavs=n_uavs, cfg=cfg.sac, noise=cfg.train.maddpg_noise, seed=seed, obs_dim=dim)
    return None


@dataclass(frozen=True)
class Progress:
    """The state of a run after an episode ended (what the CLI displays)."""

    episode: int
    total: int
    success_rate: float  # over the last (up to) 100 episodes
    return_leader: float  # mean over the last 100
    return_wingmen: float
    env_steps: int
    updates: int
    elapsed: float  # s of this process
    env_steps_per_s: float
    updates_per_s: float
    replay_fill: float = 0.0  # fraction of the replay's capacity holding data
    # with Ray workers (swarmctl.distributed), else empty / 0:
    worker_steps_per_s: tuple[float, ...] = ()  # env steps per s of each worker's busy time
    policy_lag: float = 0.0  # mean weight versions behind, over the recent fragments
    weight_version: int = 0
    restarts: int = 0


@dataclass(frozen=True)
class Summary:
    """What a finished (or stopped) run reports."""

    run_dir: Path
    episodes: int
    env_steps: int
    updates: int
    success_rate: float
    wall_time: float
    time_split: dict[str, float]  # s in env, inference, update, store


class Trainer:
    """Owns the env, learner, replay and run file of one run directory."""

    def __init__(self, cfg: Config, run_dir: Path, run: RunFile, checkpoint: dict | None):
        self.cfg, self.run_dir, self.file = cfg, run_dir, run
        self.created_dir: bool | None = None  # `create`: whether it made run_dir (None: resumed)
        t = cfg.train
        self.env = SwarmEnv(cfg.env, cfg.reward, n_envs=t.envs, seed=t.seed, auto_reset=False)
        self.n_uavs = self.env.n_uavs
        self.rng = np.random.default_rng(t.seed + 2)  # replay sampling, wingman choice, OU, random policy
        noise = OUNoise(shape=(t.envs, self.n_uavs, 2), sigma=cfg.sac.ou_sigma, theta=cfg.sac.ou_theta, dt=cfg.sac.ou_dt, rng=self.rng)
        self.rollout = Rollout(self.env, noise=noise)
        self.learner = make_learner(cfg, self.n_uavs)
        self._act = RandomPolicy(self.rng) if self.learner is None else (lambda obs: self.learner.act(obs))
        self.replay = Replay(capacity=t.replay_capacity, n_uavs=self.n_uavs, obs_dim=self.env.obs_dim)
        self.replay.attach(run.replay_group())
        self.meta = {"algo": t.algo, "n_uavs": self.n_uavs, "config_toml": to_toml(cfg)}
        self.episodes = self.env_steps = self.updates = 0
        self.fragments = self.restarts = 0  # rows of /fragments and /restarts (Ray workers)
        self.chain_window = t.envs  # rows an n-step chain searches for the next step (sac.n_step)
        self.mirror = Mirror.for_env(cfg.env) if cfg.sac.mirror else None  # sac.mirror
        self._fragment_rows: list[dict] = []  # /fragments rows not written yet (see log_fragment)
        self.credit, self.best = 0.0, -1.0
        self.recent = deque(maxlen=100)  # success of the last 100 episodes
        self.recent_returns = deque(maxlen=100)  # (leader, wingmen) returns
        self.times = dict.fromkeys(("env", "inference", "update", "store"), 0.0)
        self._stats_sum: dict[str, np.ndarray] = {}
        self._stats_n = 0
        self._start, self._steps0, self._updates0, self._on_episode = time.perf_counter(), 0, 0, None
        self.wall_before = 0.0
        if checkpoint is not None:
            self._restore(checkpoint)
        else:  # a new run, or one killed before its first checkpoint: start from nothing
            self.replay.truncate_to(0)
            self.file.truncate(0, fragments=0, restarts=0)
        self.rollout.reset()

    # ------------------------------------------------------------------ construction

    @classmethod
    def create(cls, cfg: Config, run_dir: Path) -> "Trainer":
        """A new run in `run_dir` (which must not hold a run yet)."""
        if (run_dir / "run.h5").exists():
            raise SwarmctlError(f"{run_dir} already holds a run (use --resume to continue it)")
        new_dir = not run_dir.exists()
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "config.toml").write_text(to_toml(cfg))
        run = RunFile.create(run_dir / "run.h5", algo=cfg.train.algo, config_toml=to_toml(cfg))
        try:
            trainer = cls(cfg, run_dir, run, None)
        except BaseException:  # nothing half-made left behind: the same command can be given again
            discard_new_run(run, run_dir, new_dir)
            raise
        trainer.created_dir = new_dir
        return trainer

    def discard(self) -> None:
        """Close and remove a run `create` made that has not trained yet (a failed start), so
        the same command can be given again; a resumed run is only closed."""
        if self.created_dir is None or self.episodes:
            self.file.close()
        else:
            discard_new_run(self.file, self.run_dir, self.created_dir)

    @classmethod
    def resume(cls, run_dir: Path, episodes: int | None = None) -> "Trainer":
        """Continue the run in `run_dir` from its latest checkpoint (to `episodes` if given)."""
        import tomllib

        run = RunFile.open(run_dir / "run.h5", mode="r+")
        try:
            cfg = config_from_dict(tomllib.loads(run.config_toml))
            if episodes is not None:
                cfg = replace(cfg, train=replace(cfg.train, episodes=episodes))
            ckpt_path = run_dir / "checkpoints" / "latest.pt"
            ckpt = load_checkpoint(ckpt_path, expect={"algo": cfg.train.algo, "n_uavs": cfg.env.wingmen + 1}) if ckpt_path.exists() else None
            if ckpt is not None:
                from swarmctl.store.reference import refuse_policy_only

                refuse_policy_only(ckpt, ckpt_path)
            done = int(ckpt["counters"]["episodes"]) if ckpt is not None else 0
            if cfg.train.episodes < done:
                raise SwarmctlError(f"--episodes {cfg.train.episodes} is below the {done} episodes this run already has")
            return cls(cfg, run_dir, run, ckpt)
        except BaseException:
            run.close()
            raise

    def _restore(self, ckpt: dict) -> None:
        c = ckpt["counters"]
        self.episodes, self.env_steps, self.updates = int(c["episodes"]), int(c["env_steps"]), int(c["updates"])
        self.credit, self.best, self.wall_before = float(c["credit"]), float(c["best"]), float(c["wall_time"])
        self.fragments, self.restarts = int(c.get("fragments", 0)), int(c.get("restarts", 0))
        # the time breakdown goes on from where it stopped (checkpoints before session 12 hold none: 0)
        self.times.update({k[len("time_"):]: float(v) for k, v in c.items() if k.startswith("time_")})
        if self.learner is not None:
            self.learner.load_state_dict(ckpt["learner"])
        set_rng_state(self.env.rng, ckpt["rng"]["env"])
        set_rng_state(self.rng, ckpt["rng"]["sample"])
        self.replay.truncate_to(int(c["transitions"]))
        self.file.truncate(self.episodes, fragments=self.fragments, restarts=self.restarts)
        eps = self.file.episodes()
        if "success" in eps:
            self.recent.extend(eps["success"][-100:].astype(bool).tolist())
            self.recent_returns.extend(zip(eps["return_leader"][-100:].tolist(), eps["return_wingmen"][-100:].tolist()))

    def _checkpoint(self, name: str, wall: float) -> None:
        self.replay.flush()
        self.flush_fragments()
        counters = {
            "episodes": self.episodes, "env_steps": self.env_steps, "updates": self.updates,
            "transitions": self.replay.total, "credit": self.credit, "best": self.best, "wall_time": wall,
            "fragments": self.fragments, "restarts": self.restarts, **{f"time_{k}": v for k, v in self.times.items()},
        }
        payload = {
            "meta": self.meta,
            "counters": counters,
            "learner": self.learner.state_dict() if self.learner is not None else {},
            "rng": {"env": rng_state(self.env.rng), "sample": rng_state(self.rng)},
        }
        save_checkpoint(self.run_dir / "checkpoints" / f"{name}.pt", payload)
        self.file.set_counters(**counters)

    # ------------------------------------------------------------------ loop

    def run(self, on_episode: Callable[[Progress], None] | None = None, should_stop: Callable[[], bool] = lambda: False,
            pool=None) -> Summary:
        """Train until `train.episodes` episodes are recorded (or `should_stop()`), then checkpoint.

        pool: a `swarmctl.actors.pool.WorkerPool` to collect experience with Ray workers
        (`swarmctl.distributed`); None steps the env in this process (bit-reproducible).
        """
        self._start, self._steps0, self._updates0 = time.perf_counter(), self.env_steps, self.updates
        self._on_episode = on_episode
        try:
            if pool is None:
                self._loop_local(should_stop)
            else:
                from swarmctl.distributed import distributed_loop

                d = self.cfg.distributed  # fragments of several workers interleave in any order
                self.chain_window = 4 * pool.n * d.envs_per_worker * d.fragment_steps
                distributed_loop(self, pool, should_stop)
        finally:
            wall = self.wall_before + time.perf_counter() - self._start
            if self.episodes:
                self._checkpoint("latest", wall)  # writes the time_* counters too
            else:
                self.file.set_counters(**{f"time_{k}": v for k, v in self.times.items()})
            self.file.close()
        rate = float(np.mean(self.recent)) if self.recent else 0.0
        return Summary(self.run_dir, self.episodes, self.env_steps, self.updates, rate, wall, dict(self.times))

    def _loop_local(self, should_stop: Callable[[], bool]) -> None:
        cfg, t = self.cfg, self.cfg.train
        clock = time.perf_counter
        while self.episodes < t.episodes and not should_stop():
            t0 = clock()
            self.rollout.restart_finished()  # lazily, so a checkpoint never sees the next episode's draw
            batch = self.rollout.step(self.policy, explore=self.exploring())
            t1 = clock()
            self.times["env"] += t1 - t0  # inference is moved out of it in `policy`
            self.insert(batch.transitions)
            if self.learner is not None and len(self.replay) >= t.learning_starts:
                self.credit += t.updates_per_step * len(batch.transitions.obs)
                while self.credit >= 1.0:
                    self.update_once()
                    self.credit -= 1.0
            t2 = clock()
            self.times["update"] += t2 - t1
            if batch.episodes is not None:
                self.record(batch.episodes)
            self.times["store"] += clock() - t2

    # ------------------------------------------------------------------ steps of a loop

    def exploring(self) -> bool:
        """Whether actions get OU noise now (the first `sac.ou_episodes` episodes)."""
        return self.learner is not None and self.episodes < self.cfg.sac.ou_episodes

    def insert(self, transitions) -> None:
        """Add transitions to the replay (flushed to run.h5 every REPLAY_CHUNK) and count them."""
        if self.learner is not None:
            self.replay.add(*transitions)
            self.replay.flush_if_due(REPLAY_CHUNK)
        self.env_steps += len(transitions.obs)

    def update_once(self) -> None:
        """One learner update on a replay sample; its statistics accumulate until the next record.
        With `sac.lr_final` < 1 the learning rates follow the recorded episodes first."""
        if self.cfg.sac.lr_final < 1.0:  # three param-group writes, nothing to cache
            self.learner.set_lr_scale(lr_scale(self.episodes / self.cfg.train.episodes, self.cfg.sac.lr_final))
        stats = self.learner.update(sample_batch(self.replay, self.cfg.sac, self.rng, window=self.chain_window, mirror=self.mirror))
        self.updates += 1
        for key, value in asdict(stats).items():
            self._stats_sum[key] = self._stats_sum.get(key, 0.0) + value
        self._stats_n += 1

    def record(self, rec, extra: Callable[[], dict] | None = None) -> int:
        """Record finished episodes (no more than the run's total: with several envs or workers
        a step can end more than are still wanted), checkpoint when due, report progress.
        Returns the number recorded."""
        t = self.cfg.train
        room = t.episodes - self.episodes
        if room <= 0:
            return 0
        if len(rec) > room:
            rec = type(rec)(*(np.asarray(col)[:room] for col in rec))
        elapsed = time.perf_counter() - self._start
        self._record(rec, self._stats_sum, self._stats_n, elapsed)
        self._stats_sum, self._stats_n = {}, 0
        if self.episodes % t.checkpoint_every < len(rec) or self.episodes >= t.episodes:
            self.checkpoint_now()
        if t.snapshot_every and self.learner is not None and self.episodes % t.snapshot_every < len(rec):
            self.snapshot_now()
        if self._on_episode is not None:
            self._on_episode(self._progress(time.perf_counter() - self._start, extra() if extra else {}))
        return len(rec)

    def log_fragment(self, row: dict) -> None:
        """Queue one /fragments row (scalars); written in batches (FRAGMENT_BATCH rows, and before
        every checkpoint), since an HDF5 append per fragment costs milliseconds."""
        self._fragment_rows.append(row)
        self.fragments += 1
        if len(self._fragment_rows) >= FRAGMENT_BATCH:
            self.flush_fragments()

    def flush_fragments(self) -> None:
        """Write the queued /fragments rows."""
        if self._fragment_rows:
            rows, self._fragment_rows = self._fragment_rows, []
            self.file.append("fragments", {key: np.array([r[key] for r in rows]) for key in rows[0]})

    def checkpoint_now(self) -> None:
        """Write `latest` (and `best` when the success rate over the last 100 is a new high)."""
        wall = self.wall_before + time.perf_counter() - self._start
        self._checkpoint("latest", wall)
        rate = float(np.mean(self.recent)) if self.recent else 0.0
        if len(self.recent) >= min(100, self.cfg.train.episodes) and rate >= self.best:
            self.best = rate
            self._checkpoint("best", wall)

    def snapshot_now(self) -> None:
        """Write checkpoints/snapshots/ep<episodes, 5 digits>.pt: the evaluated policy now (the
        averaged actor where there is one), policy-only; `swarmctl eval --checkpoint ep<N>`."""
        from swarmctl.store.reference import save_policy_only

        counters = {"episodes": self.episodes, "env_steps": self.env_steps, "updates": self.updates}
        path = self.run_dir / "checkpoints" / "snapshots" / f"ep{self.episodes:05d}.pt"
        save_policy_only(path, self.meta, counters, self.learner.policy_state(averaged=True))

    def policy(self, obs: np.ndarray) -> np.ndarray:
        """The acting policy, timed (its time counts as inference, not env)."""
        t0 = time.perf_counter()
        action = self._act(obs)
        dt = time.perf_counter() - t0
        self.times["inference"] += dt
        self.times["env"] -= dt
        return action

    def _record(self, rec, stats_sum: dict, stats_n: int, elapsed: float) -> None:
        k = len(rec)
        cols = {f"{name}": np.asarray(value) for name, value in rec._asdict().items()}
        cols["episode"] = np.arange(self.episodes, self.episodes + k)
        cols["env_steps"] = np.full(k, self.env_steps)
        cols["updates"] = np.full(k, self.updates)
        cols["wall_time"] = np.full(k, self.wall_before + elapsed)
        self.file.append_episodes(cols)
        if self.learner is not None:  # one row per episode, NaN before learning starts
            names = [f.name for f in fields(self.learner.stats_type)]
            nan = np.full(N_ROLES, np.nan, dtype=np.float32)
            cols = {n: np.repeat((stats_sum[n] / stats_n if stats_n else nan)[None], k, axis=0) for n in names}
            cols["updates_in_interval"] = np.full(k, stats_n)
            self.file.append_learner(cols)
        self.episodes += k
        self.recent.extend(rec.success.tolist())
        self.recent_returns.extend(zip(rec.return_leader.tolist(), rec.return_wingmen.tolist()))

    def _progress(self, elapsed: float, extra: dict) -> Progress:
        returns = np.array(self.recent_returns)
        steps0, updates0 = self._steps0, self._updates0
        return Progress(
            episode=self.episodes, total=self.cfg.train.episodes,
            success_rate=float(np.mean(self.recent)),
            return_leader=float(returns[:, 0].mean()),
            return_wingmen=float(returns[:, 1].mean()),
            env_steps=self.env_steps, updates=self.updates, elapsed=elapsed,
            env_steps_per_s=(self.env_steps - steps0) / max(elapsed, 1e-9),
            updates_per_s=(self.updates - updates0) / max(elapsed, 1e-9),
            replay_fill=len(self.replay) / self.replay.capacity,
            **extra,
        )


def torch_threads() -> int:
    """Set torch to the CPU cores this process may use (or to OMP_NUM_THREADS when set, e.g.
    for several trainings sharing a machine); returns the count."""
    import os

    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    n = int(os.environ.get("OMP_NUM_THREADS", n) or n)
    torch.set_num_threads(max(1, n))
    return max(1, n)


def discard_new_run(run: RunFile, run_dir: Path, remove_dir: bool) -> None:
    """Close `run` and delete what `Trainer.create` wrote in `run_dir` (run.h5, config.toml;
    the folder too when `remove_dir`, i.e. create made it)."""
    run.close()
    for name in ("run.h5", "config.toml"):
        (run_dir / name).unlink(missing_ok=True)
    if remove_dir:
        shutil.rmtree(run_dir, ignore_errors=True)
