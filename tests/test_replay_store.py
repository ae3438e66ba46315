"""Replay (in memory + HDF5), run file and checkpoints: round trips and damaged files."""

from __future__ import annotations

import subprocess
import sys
import time

import h5py
import numpy as np
import pytest
import torch

from swarmctl.errors import SwarmctlError
from swarmctl.learner.replay import FIELDS, Replay
from swarmctl.store.checkpoints import load_checkpoint, rng_state, save_checkpoint, set_rng_state
from swarmctl.store.runfile import RunFile, read_group, read_run


def rows(rng, n, n_uavs=2):
    obs = rng.standard_normal((n, n_uavs, 10)).astype(np.float32)
    return (
        obs, rng.uniform(-1, 1, (n, n_uavs, 2)), rng.standard_normal((n, n_uavs)), obs + 1.0,
        rng.random((n, n_uavs)) < 0.1, rng.random(n) < 0.1, rng.random((n, n_uavs)) < 0.9,
    )


def test_add_sample_and_wrap():
    rep = Replay(capacity=10, n_uavs=2)
    rng = np.random.default_rng(0)
    first = rows(rng, 7)
    rep.add(*first)
    assert len(rep) == 7 and rep.position == 7
    second = rows(rng, 5)
    rep.add(*second)
    assert len(rep) == 10 and rep.position == 2 and rep.total == 12
    np.testing.assert_array_equal(rep.data["obs"][:2], second[0][3:])  # the oldest rows were overwritten
    np.testing.assert_array_equal(rep.data["obs"][2:7], first[0][2:7])
    s = rep.sample(64, rng)
    assert s.obs.shape == (64, 2, 10) and s.truncated.shape == (64,) and s.obs.dtype == np.float32
    stored = {tuple(r) for r in rep.data["obs"].reshape(10, -1)}
    assert all(tuple(r) in stored for r in s.obs.reshape(64, -1))


def test_persist_and_reload(tmp_path):
    rng = np.random.default_rng(1)
    with h5py.File(tmp_path / "r.h5", "w") as f:
        rep = Replay(capacity=10, n_uavs=2)
        rep.attach(f.create_group("replay"))
        for _ in range(4):
            rep.add(*rows(rng, 4))
            rep.flush()
        assert f["replay"].attrs["committed"] == 16
        snapshot = {k: v.copy() for k, v in rep.data.items()}
    with h5py.File(tmp_path / "r.h5", "r+") as f:
        again = Replay(capacity=10, n_uavs=2)
        again.attach(f["replay"])
        assert (again.total, again.position, len(again)) == (16, 6, 10)
        for k in FIELDS:
            np.testing.assert_array_equal(again.data[k], snapshot[k])


def test_unflushed_rows_are_not_committed(tmp_path):
    rng = np.random.default_rng(2)
    with h5py.File(tmp_path / "r.h5", "w") as f:
        rep = Replay(capacity=100, n_uavs=2)
        rep.attach(f.create_group("replay"))
        rep.add(*rows(rng, 10))
        rep.flush()
        rep.add(*rows(rng, 10))  # never flushed: a crash here loses only these
    with h5py.File(tmp_path / "r.h5", "r") as f:
        assert f["replay"].attrs["committed"] == 10


def test_replay_shape_mismatch_is_refused(tmp_path):
    with h5py.File(tmp_path / "r.h5", "w") as f:
        Replay(capacity=10, n_uavs=2).attach(f.create_group("replay"))
        with pytest.raises(SwarmctlError, match="capacity"):
            Replay(capacity=10, n_uavs=3).attach(f["replay"])


def test_run_file_round_trip_and_truncate(tmp_path):
    run = RunFile.create(tmp_path / "run.h5", algo="masac-ca", config_toml="[env]\n")
    run.append_episodes({"episode": np.arange(3), "success": np.array([True, False, True]), "terms": np.ones((3, 10))})
    run.append_episodes({"episode": np.arange(3, 5), "success": np.array([False, False]), "terms": np.zeros((2, 10))})
    run.truncate(4)
    eps = run.episodes()
    np.testing.assert_array_equal(eps["episode"], [0, 1, 2, 3])
    assert eps["terms"].shape == (4, 10) and run.n_episodes() == 4
    run.close()
    again = RunFile.open(tmp_path / "run.h5")
    assert again.algo == "masac-ca" and again.config_toml == "[env]\n"
    again.close()


def test_damaged_run_files_are_refused(tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not an hdf5 file at all")
    with pytest.raises(SwarmctlError, match="not a readable HDF5"):
        RunFile.open(bad)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.attrs["format"] = "something-else"
    with pytest.raises(SwarmctlError, match="not a swarmctl run"):
        RunFile.open(other)
    with pytest.raises(SwarmctlError, match="no run file"):
        RunFile.open(tmp_path / "missing.h5")


WRITER = """
import sys, numpy as np
from pathlib import Path
from swarmctl.store.runfile import RunFile
run = RunFile.open(Path(sys.argv[1]), mode="r+")
for i in range(10**9):
    run.append_episodes({"episode": np.array([i]), "success": np.array([True]), "x": np.random.rand(1, 7)})
    run.append("learner", {f"k{i % 13}": np.random.rand(3)})
    run.set_counters(episodes=i)
"""


def test_read_run_never_fails_on_a_file_being_written(tmp_path):
    # an unlocked read of a live file lands in a half-written flush every few hundred reads
    path = tmp_path / "live.h5"
    RunFile.create(path, algo="masac-ca", config_toml="").close()
    writer = subprocess.Popen([sys.executable, "-c", WRITER, str(path)])

    def read(run):
        return {**read_group(run.f["episodes"]), **read_group(run.f["learner"])}, dict(run.f["counters"].attrs)

    try:
        give_up = time.time() + 60  # the writer imports torch first: slow on a loaded machine
        while "episode" not in read_run(path, read)[0]:
            assert writer.poll() is None and time.time() < give_up, "the writer never wrote an episode"
            time.sleep(0.05)
        reads, deadline = 0, time.time() + 10
        while time.time() < deadline and reads < 300:
            eps, _ = read_run(path, read)
            assert len(eps["episode"]) > 0
            reads += 1
        assert writer.poll() is None and reads > 100
    finally:
        writer.kill()
        writer.wait()


def test_read_run_fails_fast_on_a_damaged_file_and_passes_user_errors_through(tmp_path):
    path = tmp_path / "run.h5"
    RunFile.create(path, algo="masac-ca", config_toml="").close()
    calls = []

    def torn(run):
        calls.append(1)
        raise RuntimeError("Unable to get group info (addr overflow)")

    t0 = time.monotonic()
    with pytest.raises(SwarmctlError, match=r"run.h5 could not be read \(RuntimeError: Unable to get group info"):
        read_run(path, torn)
    assert time.monotonic() - t0 < 2 and 2 <= len(calls) <= 10  # a file that does not change is not waited on

    def refuse(run):
        calls.append(1)
        raise SwarmctlError("no episodes")

    calls.clear()
    with pytest.raises(SwarmctlError, match="^no episodes$"):
        read_run(path, refuse)
    assert len(calls) == 1
    truncated = tmp_path / "truncated.h5"
    truncated.write_bytes(path.read_bytes()[:100])
    with pytest.raises(SwarmctlError, match="not a readable HDF5"):
        read_run(truncated, refuse)
    with pytest.raises(SwarmctlError, match="no run file"):
        read_run(tmp_path / "missing.h5", refuse)


def test_checkpoint_round_trip_and_safety(tmp_path):
    rng = np.random.default_rng(5)
    rng.random(3)
    payload = {"meta": {"algo": "masac-ca", "n_uavs": 2}, "w": torch.arange(4.0), "rng": rng_state(rng), "n": 3}
    path = tmp_path / "ck" / "latest.pt"
    save_checkpoint(path, payload)
    assert not list(path.parent.glob(".*tmp*"))  # the temporary file was renamed away
    data = load_checkpoint(path, expect={"algo": "masac-ca", "n_uavs": 2})
    torch.testing.assert_close(data["w"], torch.arange(4.0))
    fresh = np.random.default_rng(0)
    set_rng_state(fresh, data["rng"])
    assert fresh.random() == rng.random()
    with pytest.raises(SwarmctlError, match="n_uavs=2"):
        load_checkpoint(path, expect={"n_uavs": 3})
    truncated = tmp_path / "trunc.pt"
    truncated.write_bytes(path.read_bytes()[:100])
    with pytest.raises(SwarmctlError, match="corrupt"):
        load_checkpoint(truncated)


class Evil:
    """Any class: unpickling it would run code of the file's choosing."""


def test_checkpoints_refuse_pickled_objects(tmp_path):
    path = tmp_path / "evil.pt"
    torch.save({"format": "swarmctl-checkpoint-1", "x": Evil()}, path)
    with pytest.raises(SwarmctlError, match="corrupt or not a checkpoint"):
        load_checkpoint(path)
