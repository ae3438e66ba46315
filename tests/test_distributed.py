"""Training with Ray rollout workers on a real local Ray: consistency, weight versions, policy
lag, worker faults (ray.kill, SIGKILL, an exception in the env)."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from swarmctl.config import load_config
from swarmctl.store.runfile import RunFile
from swarmctl.training import Trainer, resolve_algo

ray = pytest.importorskip("ray")
from swarmctl.actors.pool import WorkerPool  # noqa: E402

SMALL = [
    "sac.hidden=[32, 32]", "sac.batch_size=32", "train.learning_starts=32", "env.max_steps=60",
    "train.checkpoint_every=3", "distributed.fragment_steps=10", "distributed.broadcast_every=5",
]


def cfg_of(episodes=8, algo="masac-ca", *extra):
    return resolve_algo(load_config(None, SMALL + [f"train.episodes={episodes}", *extra]), algo)


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    os.environ.setdefault("RAY_worker_niceness", "0")  # as swarmctl's own local Ray (actors/pool.py)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    yield
    ray.shutdown()


def train(tmp_path, cfg, n_workers=2, on_episode=None, before=None):
    tr = Trainer.create(cfg, tmp_path / "run")
    pool = WorkerPool(cfg, n_workers)
    transport, root = pool.transport, pool.shm_root
    try:
        if before is not None:
            before(pool)
        summary = tr.run(on_episode=(lambda p: on_episode(p, pool)) if on_episode else None, pool=pool)
    finally:
        pool.shutdown()
    assert root is None or not root.exists()  # the shared-memory files are gone
    run = RunFile.open(tmp_path / "run" / "run.h5")
    try:
        groups = {g: {k: v[...] for k, v in run.f[g].items()} for g in ("episodes", "fragments", "restarts") if g in run.f}
        groups["counters"] = dict(run.f["counters"].attrs)
        groups["committed"] = int(run.f["replay"].attrs["committed"])
    finally:
        run.close()
    groups["transport"] = transport
    return summary, groups


def assert_consistent(g: dict, episodes: int) -> None:
    eps, frags, c = g["episodes"], g["fragments"], g["counters"]
    np.testing.assert_array_equal(eps["episode"], np.arange(episodes))  # each episode once, in order
    assert c["episodes"] == episodes
    # fragments: every one inserted once, none lost: their sizes add up to the env steps and the replay
    assert frags["transitions"].sum() == c["env_steps"] == c["transitions"] == g["committed"]
    assert frags["episodes"].sum() == episodes
    keys = set(zip(frags["worker"].tolist(), frags["incarnation"].tolist(), frags["seq"].tolist()))
    assert len(keys) == len(frags["seq"])  # no duplicates
    for w, inc in {(w, i) for w, i, _ in keys}:
        seqs = sorted(s for ww, ii, s in keys if (ww, ii) == (w, inc))
        assert seqs == list(range(len(seqs)))  # within an incarnation, no gaps
    # the ratio holds: one update per transition once learning started (32), less what is still owed
    before_learning = c["transitions"] - c["updates"] - c["credit"]
    assert 0 <= before_learning < 32


TRANSPORTS = [("auto", "shm"), ("ray", "ray")]  # (distributed.transport, what the local workers use)


@pytest.mark.parametrize("deterministic", ["true", "false"], ids=["ordered", "free"])
@pytest.mark.parametrize("transport,used", TRANSPORTS)
def test_two_workers_write_a_consistent_run(tmp_path, transport, used, deterministic):
    summary, g = train(tmp_path, cfg_of(8, "masac-ca", f"distributed.transport={transport}", f"distributed.deterministic={deterministic}"))
    assert g["transport"] == used
    assert summary.episodes == 8
    assert_consistent(g, 8)
    frags = g["fragments"]
    assert set(frags["worker"].tolist()) == {0, 1}  # both workers contributed
    counts = np.bincount(frags["worker"], minlength=2)  # and fairly: the longest idle asks first
    assert counts.min() >= counts.sum() // 4, counts
    assert frags["version"].max() > 1  # weights were broadcast and picked up
    for w in (0, 1):  # a worker's weights only move forward
        v = frags["version"][frags["worker"] == w]
        assert np.all(np.diff(v) >= 0)
    assert np.all(frags["lag"] >= 0) and frags["lag"].max() <= 8
    assert g["counters"]["restarts"] == 0 and "restarts" not in g


@pytest.mark.parametrize("deterministic", ["true", "false"], ids=["ordered", "free"])
def test_policy_lag_bound_holds(tmp_path, deterministic):
    _, g = train(tmp_path, cfg_of(6, "masac-ca", "distributed.max_policy_lag=1", "distributed.broadcast_every=2",
                                  f"distributed.deterministic={deterministic}"))
    assert g["fragments"]["lag"].max() <= 1
    assert g["fragments"]["version"].max() > 3


@pytest.mark.parametrize("transport,used", TRANSPORTS)
def test_killed_workers_are_replaced_and_training_finishes(tmp_path, transport, used):
    killed = []

    def chaos(progress, pool):
        if progress.episode >= 2 and not killed:
            killed.append("ray.kill")
            ray.kill(pool.slots[0].actor, no_restart=False)
        elif progress.episode >= 5 and len(killed) == 1:
            killed.append("SIGKILL")
            os.kill(pool.slots[1].pid, signal.SIGKILL)

    # 20 episodes: each replacement must still deliver fragments after its restart (a few s)
    # for the incarnation check below
    summary, g = train(tmp_path, cfg_of(20, "masac-ca", f"distributed.transport={transport}"), on_episode=chaos)
    assert g["transport"] == used
    assert killed == ["ray.kill", "SIGKILL"]
    assert summary.episodes == 20
    assert_consistent(g, 20)
    assert g["counters"]["restarts"] == 2
    assert sorted(g["restarts"]["worker"].tolist()) == [0, 1]
    # replaced workers came back as new incarnations, resynced to the newest weights
    frags = g["fragments"]
    for w in (0, 1):
        late = frags["incarnation"][frags["worker"] == w]
        assert late.max() == 1


def test_an_exception_in_a_workers_env_restarts_it(tmp_path):
    summary, g = train(tmp_path, cfg_of(5), before=lambda pool: ray.get(pool.slots[1].actor.fail_next.remote()))
    assert summary.episodes == 5
    assert g["counters"]["restarts"] == 1
    assert b"fault injected" in g["restarts"]["reason"][0]
    assert_consistent(g, 5)


@pytest.mark.parametrize("algo", ["random", "maddpg"])
def test_other_algorithms_run_on_workers(tmp_path, algo):
    summary, g = train(tmp_path, cfg_of(4, algo), n_workers=1)
    assert summary.episodes == 4
    np.testing.assert_array_equal(g["episodes"]["episode"], np.arange(4))
    assert (g["counters"]["updates"] > 0) == (algo != "random")


def test_parallel_evaluation_matches_in_process(tmp_path):
    from dataclasses import replace

    from swarmctl.evaluation import evaluate
    from swarmctl.training import make_learner

    cfg = cfg_of(2)
    learner = make_learner(cfg, 2)
    env_cfg = replace(cfg.env, dt=0.5)
    here = evaluate(lambda obs: learner.act(obs, deterministic=True), env_cfg, cfg.reward, episodes=60, seed=3)
    rand_here = evaluate(None, env_cfg, cfg.reward, episodes=60, seed=3)
    pool = WorkerPool(cfg, 2)
    try:
        there = pool.evaluate(learner.policy_state(), env_cfg, episodes=60, seed=3)
        rand_there = pool.evaluate(None, env_cfg, episodes=60, seed=3)
    finally:
        pool.shutdown()
    assert len(there) == 60
    for a, b in ((here, there), (rand_here, rand_there)):
        for name in a._fields:
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert not np.array_equal(here.steps, rand_here.steps)


def test_workers_evaluate_between_fragments_and_serve_again(tmp_path):
    """After training (the workers serving fragments through shared memory) the same pool
    evaluates as in-process does, then answers fragment requests again."""
    from dataclasses import replace

    from swarmctl.evaluation import evaluate

    cfg = cfg_of(3)
    tr = Trainer.create(cfg, tmp_path / "run")
    pool = WorkerPool(cfg, 2)
    try:
        assert pool.transport == "shm"
        tr.run(pool=pool)
        assert all(s.serving is not None for s in pool.slots)
        while pool.in_flight():  # requests the training no longer needed
            pool.collect(timeout=5.0)
        env_cfg = replace(cfg.env, dt=0.5)
        here = evaluate(lambda obs: tr.learner.act(obs, deterministic=True), env_cfg, cfg.reward, episodes=20, seed=5)
        there = pool.evaluate(tr.learner.policy_state(), env_cfg, episodes=20, seed=5)
        np.testing.assert_array_equal(here.steps, there.steps)
        np.testing.assert_array_equal(here.outcome, there.outcome)
        seqs = {s.index: s.req_seq for s in pool.slots}
        for i in (0, 1):
            pool.submit(i, explore=False)
        got = []
        while len(got) < 2:
            got += pool.collect(timeout=5.0)
        assert sorted(i for i, _ in got) == [0, 1]
        assert all(not isinstance(f, str) and f.version == pool.version for _, f in got)
        assert all(s.req_seq == seqs[s.index] + 1 for s in pool.slots)
    finally:
        pool.shutdown()


def test_never_records_more_episodes_than_the_total(tmp_path):
    # 4 envs per worker and 10-step fragments: fragments often end several episodes at once
    summary, g = train(tmp_path, cfg_of(5, "masac-ca", "distributed.envs_per_worker=4", "env.max_steps=12"))
    assert summary.episodes == 5
    assert_consistent(g, 5)


def test_n_step_chains_cross_interleaved_worker_fragments(tmp_path):
    cfg = cfg_of(4, "masac-ca", "distributed.fragment_steps=1", "distributed.broadcast_every=1", "sac.n_step=3")
    tr = Trainer.create(cfg, tmp_path / "run")
    pool = WorkerPool(cfg, 2)
    try:
        summary = tr.run(pool=pool)
    finally:
        pool.shutdown()
    assert summary.episodes == 4 and summary.updates > 0
    sample, discount = tr.replay.sample_n_step(512, np.random.default_rng(0), n=3, gamma=0.9, window=tr.chain_window)
    # all but the rows near an episode's end or the newest rows chain three steps through the other worker's rows
    assert (np.isclose(discount, 0.9**3)).mean() > 0.8
    one = tr.replay.sample_n_step(512, np.random.default_rng(0), n=3, gamma=0.9, window=1)[1]
    assert (np.isclose(one, 0.9**3)).mean() < (np.isclose(discount, 0.9**3)).mean()


def test_both_transports_deliver_the_same_fragments(tmp_path):
    """With the weights fixed (no updates: learning never starts), each worker's fragments are
    a deterministic stream; shared memory and Ray's transport must deliver it bit for bit."""
    import h5py

    streams = {}
    for transport in ("auto", "ray"):
        cfg = cfg_of(6, "masac-ca", "train.learning_starts=100000", "sac.ou_episodes=1000", f"distributed.transport={transport}")
        _, g = train(tmp_path / transport, cfg)
        frags = g["fragments"]
        with h5py.File(tmp_path / transport / "run" / "run.h5", "r") as f:
            replay = {k: v[...] for k, v in f["replay"].items()}
        ends = np.cumsum(frags["transitions"])
        per_worker = {}
        for w, seq, n, end, eps in zip(frags["worker"], frags["seq"], frags["transitions"], ends, frags["episodes"]):
            assert frags["version"].max() == 1  # one broadcast, before the first request
            per_worker.setdefault(int(w), []).append((int(seq), {k: v[end - n:end] for k, v in replay.items()}, int(eps)))
        streams[g["transport"]] = per_worker
    compared = 0
    for w in (0, 1):
        a, b = streams["shm"][w], streams["ray"][w]
        k = min(len(a), len(b))  # how many fragments each worker sent depends on timing
        assert k >= 2
        compared += k
        for (sa, ra, ea), (sb, rb, eb) in zip(a[:k], b[:k]):
            assert sa == sb and ea == eb
            for name in ra:
                np.testing.assert_array_equal(ra[name], rb[name], err_msg=f"worker {w} fragment {sa} {name}")
    assert compared >= 8


def _learning_record(tmp_path, name, *extra):
    import h5py

    _, g = train(tmp_path / name, cfg_of(6, "masac-ca", *extra))
    assert_consistent(g, 6)
    with h5py.File(tmp_path / name / "run" / "run.h5", "r") as f:
        learner = {k: v[...] for k, v in f["learner"].items()} if "learner" in f else {}
    return g, learner


def test_the_deterministic_schedule_repeats_a_run_exactly(tmp_path):
    """distributed.deterministic (the default): the same seed and number of workers give the
    same episodes, fragments and learner statistics, whatever the timing and the transport."""
    fast = ["distributed.fragment_steps=1", "distributed.broadcast_every=1"]
    a, la = _learning_record(tmp_path, "a", *fast)
    b, lb = _learning_record(tmp_path, "b", *fast, "distributed.transport=ray")  # other timing too
    assert a["transport"] == "shm" and b["transport"] == "ray"
    assert a["counters"]["updates"] > 100 and a["fragments"]["version"].max() > 100
    assert a["episodes"].keys() == b["episodes"].keys()
    for name in a["episodes"]:
        if name != "wall_time":
            np.testing.assert_array_equal(a["episodes"][name], b["episodes"][name], err_msg=name)
    for name in ("worker", "seq", "version", "lag"):
        np.testing.assert_array_equal(a["fragments"][name], b["fragments"][name], err_msg=name)
    assert la.keys() == lb.keys() and la
    for name in la:
        if "time" not in name and "per_s" not in name:
            np.testing.assert_array_equal(la[name], lb[name], err_msg=name)
    frags = a["fragments"]
    np.testing.assert_array_equal(frags["worker"], np.arange(len(frags["worker"])) % 2)  # round robin
    # two fragments in flight: each is acted with the weights after the updates for the one before it
    assert set(frags["lag"][frags["version"] > 1].tolist()) == {2}


def test_a_resumed_runs_workers_draw_other_episodes_than_its_start():
    """`swarmctl train --resume` with workers passes the episodes done as the workers' stream:
    a fresh run's workers (stream 0) repeat, a resumed run's do not start over."""
    from swarmctl.actors.worker import RolloutWorker

    cfg = cfg_of(2)
    first = [RolloutWorker(cfg=cfg, worker=0, stream=s).sample([None], 0, False).transitions.obs for s in (0, 0, 40)]
    np.testing.assert_array_equal(first[0], first[1])
    assert not np.array_equal(first[0], first[2])
