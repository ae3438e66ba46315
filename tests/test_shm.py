"""The shared-memory transport (`swarmctl.actors.shm`) on its own: layouts, the weight board,
a channel with a real `RolloutWorker.serve` loop on the other end (in a thread), stale
directories. Through Ray and real worker processes: tests/test_distributed.py."""

from __future__ import annotations

import os
import subprocess
import sys
import threading

import numpy as np
import pytest

from swarmctl.actors import shm
from swarmctl.actors.worker import RolloutWorker
from swarmctl.config import load_config
from swarmctl.training import make_learner, resolve_algo

pytestmark = pytest.mark.skipif(not shm.supported(), reason="needs POSIX FIFOs")


def cfg_of(*extra):
    return resolve_algo(load_config(None, ["sac.hidden=[32, 32]", "env.max_steps=20", *extra]), "masac-ca")


def test_layout_round_trip_with_a_variable_row_count():
    layout = shm.Layout.of({"a": np.zeros((4, 3), np.float32), "b": np.zeros(4, bool), "c": np.zeros((4, 2), np.int64)})
    buf = np.zeros(layout.nbytes, np.uint8)
    views = layout.views(buf)
    rng = np.random.default_rng(0)
    full = {"a": rng.normal(size=(4, 3)).astype(np.float32), "b": np.array([1, 0, 1, 1], bool), "c": rng.integers(0, 9, (4, 2))}
    layout.write(views, full)
    got = layout.read(views)
    for k in full:
        np.testing.assert_array_equal(got[k], full[k])
    two = {k: v[:2] if k == "b" else v[:2] + 1 for k, v in full.items()}
    layout.write(views, two, rows=2)
    got = layout.read(views, rows=2)
    assert all(got[k].shape[0] == 2 for k in got)
    np.testing.assert_array_equal(got["c"], full["c"][:2] + 1)
    got["a"][:] = 0  # copies, not views of the buffer
    assert layout.read(views)["a"].any()
    assert all(f.offset % 8 == 0 for f in layout.fields)


def test_layout_refuses_a_mismatched_array():
    layout = shm.Layout.of({"a": np.zeros((4, 3), np.float32)})
    views = layout.views(np.zeros(layout.nbytes, np.uint8))
    with pytest.raises(ValueError, match=r"a is <f8\(4, 3\), expected <f4\(4, 3\)"):
        layout.write(views, {"a": np.zeros((4, 3))})
    with pytest.raises(ValueError, match="expected"):
        layout.write(views, {"a": np.zeros((5, 3), np.float32)})


def test_the_fragment_layout_has_every_field_of_the_records_it_carries():
    from swarmctl.actors.rollout import Transitions
    from swarmctl.env import EpisodeRecords

    layout = shm.fragment_layout(cfg_of("env.wingmen=3", "distributed.fragment_steps=5", "distributed.envs_per_worker=2"))
    assert tuple(f.name for f in layout.transitions.fields) == Transitions._fields
    assert tuple(f.name for f in layout.episodes.fields) == EpisodeRecords._fields
    assert layout.transitions.fields[0].shape == (10, 4, layout.transitions.fields[0].shape[2])
    assert layout.episodes.fields[0].offset == layout.transitions.nbytes  # episodes after transitions


def test_board_publishes_versions_and_refuses_another_layout(tmp_path):
    learner = make_learner(cfg_of(), 2)
    state = learner.policy_state()
    board = shm.Board(tmp_path / "weights.buf", shm.Layout.of(state), create=True)
    reader = shm.Board(tmp_path / "weights.buf", shm.Layout.of(state))
    for v in (1, 2, 3):
        board.publish(v, {k: a + v for k, a in state.items()})
    got_v, got = reader.read(2)
    assert got_v == 3
    for k in state:
        np.testing.assert_array_equal(got[k], state[k] + 3)
    with pytest.raises(RuntimeError, match="version 3, a request asked for 4"):
        reader.read(4)
    other = make_learner(cfg_of("sac.hidden=[16, 16]"), 2).policy_state()
    with pytest.raises(RuntimeError, match="policy layout differs"):
        shm.Board(tmp_path / "weights.buf", shm.Layout.of(other))


def test_a_serving_worker_answers_requests_with_the_newest_weights(tmp_path):
    """The learner's side of a channel against a real `RolloutWorker.serve` loop in a thread."""
    cfg = cfg_of("distributed.fragment_steps=7", "distributed.envs_per_worker=3")
    root = tmp_path / "chan"
    root.mkdir()
    os.mkfifo(root / "done")
    layout = shm.fragment_layout(cfg)
    ch = shm.Channel(root, 0, layout, create=True)
    learner = make_learner(cfg, 2)
    board = shm.Board(root / "weights.buf", shm.Layout.of(learner.policy_state()), create=True)
    board.publish(1, learner.policy_state())
    worker = RolloutWorker(cfg=cfg, worker=0)
    result = {}
    thread = threading.Thread(target=lambda: result.update(sent=worker.serve(str(root), 0)))
    thread.start()
    done_fd = shm.open_fifo(root / "done")
    try:
        replies = []
        for seq in (1, 2, 3):
            if seq == 3:  # a new version: the worker loads it at the fragment boundary
                board.publish(2, {k: v * 0 for k, v in learner.policy_state().items()})
            ch.post(seq, 1 if seq < 3 else 2, explore=seq == 1)
            for _ in range(200):
                shm.drain(done_fd)  # before looking, as the pool does
                if (r := ch.reply(seq)) is not None:
                    break
                shm.wait_readable(done_fd, 0.05)
            assert r is not None, f"no reply to request {seq}"
            replies.append(r)
        assert [r["seq"] for r in replies] == [0, 1, 2] and [r["version"] for r in replies] == [1, 1, 2]
        t = replies[0]["transitions"]
        assert t["obs"].shape == (21, 2, layout.transitions.fields[0].shape[2]) and t["obs"].dtype == np.float32
        # episodes of at most 20 steps in 3 sub-envs over 21 steps: each sub-env ended at least one
        eps = [r["episodes"] for r in replies if r["episodes"] is not None]
        ended = np.concatenate([e["env"] for e in eps])
        assert set(ended.tolist()) == {0, 1, 2} and max(e["steps"].max() for e in eps) <= 20
        # weights of version 2 are all zero: the worker acts with mean 0 actions, tanh(0) = 0
        np.testing.assert_allclose(worker.learner.act(t["obs"][:3], deterministic=True), 0.0, atol=1e-6)
    finally:
        ch.stop()
        thread.join(timeout=10)
    assert not thread.is_alive() and result["sent"] == 3


def test_a_worker_of_another_config_refuses_the_channel(tmp_path):
    root = tmp_path / "chan"
    root.mkdir()
    os.mkfifo(root / "done")
    ch = shm.Channel(root, 0, shm.fragment_layout(cfg_of()), create=True)
    worker = RolloutWorker(cfg=cfg_of("env.wingmen=3"), worker=0)
    shm.Board(root / "weights.buf", shm.Layout.of(worker.learner.policy_state()), create=True).publish(1, worker.learner.policy_state())
    ch.post(1, 1, explore=False)
    with pytest.raises(RuntimeError, match="fragment layout differs"):
        worker.serve(str(root), 0)


def test_stale_directories_of_dead_learners_are_removed(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    gone = tmp_path / f"swarmctl-{int(dead.stdout)}-abcd"
    alive = tmp_path / f"swarmctl-{os.getpid()}-abcd"
    other = tmp_path / "swarmctl-notapid-x"
    for p in (gone, alive, other):
        p.mkdir()
    shm.cleanup_stale(tmp_path)
    assert not gone.exists() and alive.exists() and other.exists()
