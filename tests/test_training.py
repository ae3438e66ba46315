"""In-process training end to end: determinism, checkpoint/resume, SIGKILL, bad input, baselines."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmctl.cli import app
from swarmctl.config import load_config
from swarmctl.store.checkpoints import load_checkpoint
from swarmctl.store.runfile import RunFile
from swarmctl.training import Trainer, resolve_algo
from tests.helpers import D

SMALL = ["sac.hidden=[32, 32]", "sac.batch_size=32", "train.learning_starts=32", "env.max_steps=60", "train.checkpoint_every=3"]
WALL_CLOCK = {"wall_time"}  # the only columns allowed to differ between identical runs


def small_cfg(algo="masac-ca", episodes=6, *extra):
    return resolve_algo(load_config(None, SMALL + [f"train.episodes={episodes}", *extra]), algo)


def episodes_of(run_dir: Path) -> dict[str, np.ndarray]:
    run = RunFile.open(run_dir / "run.h5")
    try:
        return run.episodes()
    finally:
        run.close()


def assert_same_records(a: dict, b: dict) -> None:
    assert set(a) == set(b)
    for name in set(a) - WALL_CLOCK:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


@pytest.mark.parametrize("algo", ["masac-ca", "maddpg"])
def test_same_seed_gives_bit_identical_episode_records(tmp_path, algo):
    # run b also keeps policy snapshots: they read the weights and draw nothing, so the same records
    Trainer.create(small_cfg(algo), tmp_path / "a").run()
    Trainer.create(small_cfg(algo, 6, "train.snapshot_every=2"), tmp_path / "b").run()
    a, b = episodes_of(tmp_path / "a"), episodes_of(tmp_path / "b")
    assert_same_records(a, b)
    assert len(a["episode"]) == 6 and (a["updates"][-1] > 0)
    from swarmctl.policy import load_policy, snapshots

    assert snapshots(tmp_path / "a") == [] and snapshots(tmp_path / "b") == [2, 4, 6]
    obs = np.random.default_rng(0).normal(size=(5, 2, D)).astype(np.float32)
    assert np.array_equal(load_policy(tmp_path / "b", "ep6").act(obs), load_policy(tmp_path / "a").act(obs))


def test_other_seed_differs(tmp_path):
    Trainer.create(small_cfg(), tmp_path / "a").run()
    Trainer.create(small_cfg("masac-ca", 6, "train.seed=1"), tmp_path / "b").run()
    assert not np.array_equal(episodes_of(tmp_path / "a")["steps"], episodes_of(tmp_path / "b")["steps"])


def test_resume_continues_identically(tmp_path):
    Trainer.create(small_cfg(episodes=9), tmp_path / "straight").run()
    Trainer.create(small_cfg(episodes=6), tmp_path / "split").run()
    ck = load_checkpoint(tmp_path / "split" / "checkpoints" / "latest.pt")
    assert ck["counters"]["episodes"] == 6
    first = Trainer.resume(tmp_path / "split", episodes=9)
    before = dict(first.times)  # the first part's time breakdown, restored from the checkpoint
    assert before["update"] > 0 and before == {k: ck["counters"][f"time_{k}"] for k in before}
    summary = first.run()
    assert_same_records(episodes_of(tmp_path / "straight"), episodes_of(tmp_path / "split"))
    # the breakdown of a resumed run covers both parts, as its wall time does
    assert all(summary.time_split[k] >= before[k] for k in before) and summary.time_split["update"] > before["update"]
    run = RunFile.open(tmp_path / "split" / "run.h5")
    try:
        assert run.f["counters"].attrs["time_update"] == summary.time_split["update"]
    finally:
        run.close()


def test_learning_rates_decay_over_the_episodes_and_resume_keeps_the_schedule(tmp_path):
    decay = ("sac.lr_final=0.1",)
    Trainer.create(small_cfg("masac-ca", 9, *decay), tmp_path / "straight").run()
    Trainer.create(small_cfg("masac-ca", 9), tmp_path / "constant").run()
    split = Trainer.create(small_cfg("masac-ca", 9, *decay), tmp_path / "split")
    split.run(should_stop=lambda: split.episodes >= 6)
    ck = load_checkpoint(tmp_path / "split" / "checkpoints" / "latest.pt")
    assert ck["counters"]["episodes"] == 6
    # the rates of the 6th episode's updates (5 recorded before it): 1 - 0.9 * 5 / 9 of Table 1's
    lrs = {k: ck["learner"][k]["param_groups"][0]["lr"] for k in ("actor_opt", "qf_opt", "vf_opt", "alpha_opt")}
    assert lrs == pytest.approx({"actor_opt": 1e-3 * 0.5, "qf_opt": 3e-3 * 0.5, "vf_opt": 3e-3 * 0.5, "alpha_opt": 3e-4})
    Trainer.resume(tmp_path / "split").run()
    straight = episodes_of(tmp_path / "straight")
    assert_same_records(straight, episodes_of(tmp_path / "split"))
    final = load_checkpoint(tmp_path / "straight" / "checkpoints" / "latest.pt")["learner"]
    assert final["actor_opt"]["param_groups"][0]["lr"] == pytest.approx(1e-3 * 0.2)  # 1 - 0.9 * 8 / 9
    constant = load_checkpoint(tmp_path / "constant" / "checkpoints" / "latest.pt")["learner"]
    assert constant["actor_opt"]["param_groups"][0]["lr"] == 1e-3
    assert not np.array_equal(constant["actor"]["weights.0"], final["actor"]["weights.0"])


def test_checkpoint_restores_identical_actions(tmp_path):
    trainer = Trainer.create(small_cfg(episodes=4), tmp_path / "r")
    trainer.run()
    obs = np.random.default_rng(0).standard_normal((5, 3, D)).astype(np.float32)
    expected = trainer.learner.act(obs, deterministic=True)
    again = Trainer.resume(tmp_path / "r")
    np.testing.assert_array_equal(again.learner.act(obs, deterministic=True), expected)
    again.file.close()


def test_evaluation_flies_the_averaged_actor_and_resume_keeps_it(tmp_path):
    from swarmctl.policy import load_policy

    Trainer.create(small_cfg("masac-ca", 6, "sac.policy_avg_tau=0.05"), tmp_path / "straight").run()
    Trainer.create(small_cfg("masac-ca", 3, "sac.policy_avg_tau=0.05"), tmp_path / "split").run()
    Trainer.resume(tmp_path / "split", episodes=6).run()
    obs = np.random.default_rng(0).standard_normal((5, 2, D)).astype(np.float32)
    straight, split = load_policy(tmp_path / "straight"), load_policy(tmp_path / "split")
    np.testing.assert_array_equal(split.act(obs), straight.act(obs))  # the average survives a resume
    trainer = Trainer.resume(tmp_path / "straight")
    avg = trainer.learner.actor_avg
    assert not np.array_equal(trainer.learner.act(obs, deterministic=True), straight.act(obs))
    trainer.learner.actor.load_state_dict(avg.state_dict())
    np.testing.assert_array_equal(trainer.learner.act(obs, deterministic=True), straight.act(obs))
    trainer.file.close()


def test_random_policy_run_records_episodes(tmp_path):
    summary = Trainer.create(small_cfg("random", 5), tmp_path / "r").run()
    eps = episodes_of(tmp_path / "r")
    assert summary.updates == 0 and len(eps["episode"]) == 5
    np.testing.assert_array_equal(eps["episode"], np.arange(5))


def test_masac_uses_the_baseline_reward():
    assert small_cfg("masac").env.reward == "masac"
    assert small_cfg("masac-ca").env.reward == "masac-ca"


# ----------------------------------------------------------------------------- CLI


def cli(*args):
    return CliRunner().invoke(app, ["train", *args])


def test_cli_train_writes_run_and_resumes(tmp_path):
    run = tmp_path / "run"
    sets = [x for s in SMALL for x in ("--set", s)]
    result = cli("--episodes", "4", "--run", str(run), *sets)
    assert result.exit_code == 0, result.output
    assert (run / "run.h5").exists() and (run / "checkpoints" / "latest.pt").exists() and (run / "config.toml").exists()
    result = cli("--resume", "--run", str(run), "--episodes", "6")
    assert result.exit_code == 0, result.output
    np.testing.assert_array_equal(episodes_of(run)["episode"], np.arange(6))
    f = RunFile.open(run / "run.h5")
    try:  # learner statistics: one row per episode, aligned with /episodes
        assert {name: ds.shape[0] for name, ds in f.f["learner"].items()} == dict.fromkeys(f.f["learner"], 6)
        assert f.f["learner"]["alpha"].shape == (6, 2)
    finally:
        f.close()


def test_cli_train_says_when_bf16_is_emulated(tmp_path):
    from swarmctl.learner.nets import native_bf16

    sets = [x for s in SMALL + ["sac.backward=autograd", "sac.bf16=true"] for x in ("--set", s)]
    result = cli("--episodes", "1", "--run", str(tmp_path / "run"), *sets)
    assert result.exit_code == 0, result.output
    # the warning appears exactly on CPUs without native bfloat16 (this one's answer decides)
    assert ("no native bfloat16" in result.output) == (not native_bf16()), result.output
    plain = cli("--episodes", "1", "--run", str(tmp_path / "plain"), *[x for s in SMALL for x in ("--set", s)])
    assert plain.exit_code == 0 and "bfloat16" not in plain.output


def one_line_error(result, needle):
    assert result.exit_code == 2, result.output
    lines = [l for l in result.output.strip().splitlines() if l.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0], result.output
    assert "Traceback" not in result.output


def test_cli_bad_input_is_one_line_exit_2(tmp_path):
    one_line_error(cli("--episodes", "0"), "--episodes")
    one_line_error(cli("--episodes", "-3"), "--episodes")
    one_line_error(cli("--workers", "-1"), "--workers")
    one_line_error(cli("--config", str(tmp_path / "missing.toml")), "not found")
    bad = tmp_path / "bad.toml"
    bad.write_text("[train]\nepisodez = 3\n")
    one_line_error(cli("--config", str(bad)), "train.episodez")
    one_line_error(cli("--resume", "--run", str(tmp_path / "empty")), "holds no run")
    one_line_error(cli("--algo", "ppo"), "--algo")


def test_cli_damaged_runs_are_refused_and_left_alone(tmp_path):
    run = tmp_path / "run"
    sets = [x for s in SMALL for x in ("--set", s)]
    assert cli("--episodes", "3", "--run", str(run), *sets).exit_code == 0
    ck = run / "checkpoints" / "latest.pt"
    original = ck.read_bytes()
    ck.write_bytes(original[:1000])  # truncated checkpoint
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    one_line_error(cli("--resume", "--run", str(run), "--episodes", "5"), "corrupt")
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before
    ck.write_bytes(original)
    one_line_error(cli("--resume", "--run", str(run), "--episodes", "2"), "below the 3 episodes")
    h5 = (run / "run.h5").read_bytes()
    (run / "run.h5").write_bytes(h5[: len(h5) // 3])  # truncated: damaged, not "open by another process"
    one_line_error(cli("--resume", "--run", str(run), "--episodes", "5"), "truncated file")
    (run / "run.h5").write_bytes(b"garbage")
    one_line_error(cli("--resume", "--run", str(run), "--episodes", "5"), "not a readable HDF5")
    one_line_error(cli("--run", str(run), "--episodes", "5"), "already")


def test_resume_of_a_run_another_process_writes_is_refused(tmp_path):
    run = tmp_path / "run"
    assert cli("--episodes", "2", "--run", str(run), *[x for s in SMALL for x in ("--set", s)]).exit_code == 0
    writer = RunFile.open(run / "run.h5", mode="r+")  # a training of it still running (HDF5's file lock)
    try:
        result = subprocess.run([sys.executable, "-m", "swarmctl", "train", "--resume", "--run", str(run), "--episodes", "3"],
                                capture_output=True, text=True, timeout=120)
    finally:
        writer.close()
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr[-2000:]
    assert [line for line in result.stderr.splitlines() if line.startswith("error:")] == [
        f"error: {run / 'run.h5'} is open for writing by another process (is a training still running?)"]


def test_cli_checkpoint_from_another_configuration_is_refused(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    sets = [x for s in SMALL for x in ("--set", s)]
    assert cli("--episodes", "3", "--run", str(a), *sets).exit_code == 0
    assert cli("--episodes", "3", "--run", str(b), "--wingmen", "2", *sets).exit_code == 0
    (b / "checkpoints" / "latest.pt").write_bytes((a / "checkpoints" / "latest.pt").read_bytes())
    one_line_error(cli("--resume", "--run", str(b), "--episodes", "4"), "n_uavs")


def test_resume_after_sigkill(tmp_path):
    run = tmp_path / "run"
    sets = [x for s in SMALL + ["train.checkpoint_every=2"] for x in ("--set", s)]
    cmd = [sys.executable, "-m", "swarmctl", "train", "--episodes", "14", "--run", str(run), *sets]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ck = run / "checkpoints" / "latest.pt"
    deadline = time.time() + 240
    while time.time() < deadline and not (ck.exists() and load_checkpoint(ck)["counters"]["episodes"] >= 4):
        time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done_at_kill = load_checkpoint(ck)["counters"]["episodes"]
    assert 4 <= done_at_kill < 14
    result = subprocess.run([sys.executable, "-m", "swarmctl", "train", "--resume", "--run", str(run)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    eps = episodes_of(run)
    np.testing.assert_array_equal(eps["episode"], np.arange(14))  # none lost, none twice


def test_several_envs_stop_at_the_total(tmp_path):
    summary = Trainer.create(small_cfg("masac-ca", 5, "train.envs=4", "env.max_steps=12"), tmp_path / "run").run()
    assert summary.episodes == 5
    np.testing.assert_array_equal(episodes_of(tmp_path / "run")["episode"], np.arange(5))
