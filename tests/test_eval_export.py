"""`swarmctl eval` and `swarmctl export` on a run made by `swarmctl train` (real CLI, real
run.h5, exported models loaded by onnxruntime / torch.jit / safetensors)."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from swarmctl.cli import app
from swarmctl.policy import load_policy
from swarmctl.sweep import evaluate_grid
from tests.helpers import D

SMALL = ["sac.hidden=[32, 32]", "sac.batch_size=32", "train.learning_starts=32"]
KEYS = {"wingmen", "obstacles", "episodes", "msr", "fkr", "fkr_leader_distance", "duration", "path_length",
        "energy", "collisions", "abruptness", "fail_leader_collision", "fail_leader_out", "fail_timeout", "fail_wingmen",
        "wingmen_lost"}
runner = CliRunner()
REFERENCE = Path(__file__).resolve().parents[1] / "runs" / "reference"
CONFIGS = REFERENCE.parents[1] / "configs"


def cli(*args):
    return runner.invoke(app, list(args))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("runs") / "masac-ca"
    sets = [x for s in SMALL for x in ("--set", s)]
    result = cli("train", "--episodes", "4", "--run", str(run), *sets, "--set", "train.snapshot_every=2")
    assert result.exit_code == 0, result.output
    return run


def tree_digest(folder: Path) -> dict:
    return {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*")) if p.is_file()}


def eval_json(*args) -> list[dict]:
    result = cli("eval", *args, "--json")
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_eval_grid_json_and_stored_results(run_dir):
    out = eval_json("--run", str(run_dir), "--episodes", "20", "--obstacles", "1..3", "--wingmen", "1,2", "--dt", "0.5", "--label", "grid")
    assert [(c["wingmen"], c["obstacles"]) for c in out] == [(k, m) for k in (1, 2) for m in (1, 2, 3)]
    for cell in out:
        assert set(cell) == KEYS and cell["episodes"] == 20
        for rate in ("msr", "fkr", "fkr_leader_distance"):
            assert 0.0 <= cell[rate] <= 1.0
    with h5py.File(run_dir / "run.h5", "r") as f:
        g = f["eval/grid"]
        assert json.loads(g.attrs["summary_json"]) == out
        assert g.attrs["dt"] == 0.5 and g.attrs["episodes"] == 20
        cell = g["w2-o3"]
        assert cell["success"].shape == (20,) and float(cell["success"][...].mean()) == out[-1]["msr"]
        assert int(cell["collisions"][...].sum()) == out[-1]["collisions"]
        for c, name in zip(out, ("w1-o1", "w1-o2", "w1-o3", "w2-o1", "w2-o2", "w2-o3")):
            outcome, fails = g[name]["outcome"][...], [c[k] for k in ("fail_leader_collision", "fail_leader_out", "fail_timeout", "fail_wingmen")]
            assert fails == [int((outcome == code).sum()) for code in (1, 2, 3, 4)]
            assert sum(fails) == round(c["episodes"] * (1 - c["msr"]))
            assert c["wingmen_lost"] == int(g[name]["wingmen_lost"][...].sum())
        traj = cell["trajectory"]
        assert traj["pos"].shape[1:] == (3, 3, 2) and traj["obstacles"].shape[1:] == (3, 3, 2)
        assert traj["pos"].dtype == traj["speed"].dtype == np.float32 and traj["alive"].dtype == bool
        # the stored trajectory is the first episode of the evaluation: same length
        assert traj["pos"].shape[0] - 1 == int(cell["steps"][...][:3].max())


def test_eval_table_shows_each_cell_on_one_line_with_its_failures(run_dir):
    from swarmctl.cli.eval_cmd import failures_text

    args = ["--run", str(run_dir), "--episodes", "20", "--obstacles", "1", "--wingmen", "1,2", "--dt", "0.5", "--no-save"]
    cells = eval_json(*args)
    result = cli("eval", *args)
    assert result.exit_code == 0, result.output
    rows = [line for line in result.stdout.splitlines() if line.startswith("│")]
    assert len(rows) == 2  # captured output is 100 columns wide: no wrapped rows
    for row, c in zip(rows, cells):
        fields = [f.strip() for f in row.strip("│").split("│")]
        assert fields[:4] == [str(c["wingmen"]), "1", "20", f"{c['msr']:.1%}"]
        assert fields[-1] == failures_text(c) and fields[-1] != ""
    assert failures_text({"fail_leader_collision": 4, "fail_leader_out": 0, "fail_timeout": 0, "fail_wingmen": 6}) == "C4 W6"
    assert failures_text({"fail_leader_collision": 0, "fail_leader_out": 0, "fail_timeout": 0, "fail_wingmen": 0}) == "-"


def test_evaluations_stored_without_failure_counts_get_them_from_their_records(run_dir, tmp_path):
    from swarmctl.store.evalstore import load_evals

    run = tmp_path / "old"
    shutil.copytree(run_dir, run)
    out = eval_json("--run", str(run), "--episodes", "20", "--obstacles", "1,2", "--dt", "0.5", "--label", "old")
    fail_keys = ("fail_leader_collision", "fail_leader_out", "fail_timeout", "fail_wingmen", "wingmen_lost")
    with h5py.File(run / "run.h5", "r+") as f:  # as a run evaluated before session 21 stored it
        f["eval/old"].attrs["summary_json"] = json.dumps([{k: v for k, v in c.items() if k not in fail_keys} for c in out])
    with h5py.File(run / "run.h5", "r") as f:
        assert load_evals(f)["old"]["cells"] == out


def test_eval_is_the_same_on_ray_workers(run_dir):
    """One Ray start: a grid with the shield on (the workers fly it too); the workers' plain
    evaluation is checked against in-process in tests/test_distributed.py, and in-process
    repeats in test_eval_no_save_leaves_the_run_untouched_and_gives_the_same_numbers."""
    args = ("--run", str(run_dir), "--episodes", "30", "--obstacles", "2,8", "--dt", "0.5", "--shield", "2", "--label", "ws")
    here = eval_json(*args)
    assert [c["obstacles"] for c in here] == [2, 8]
    assert eval_json(*args, "--workers", "2") == here


def test_eval_no_save_leaves_the_run_untouched_and_gives_the_same_numbers(run_dir, tmp_path):
    args = ("--episodes", "10", "--obstacles", "1", "--dt", "0.5")
    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy)
    before = tree_digest(copy)
    printed = eval_json("--run", str(copy), *args, "--no-save", "--label", "nosave")
    assert tree_digest(copy) == before  # not a byte of the run changed
    saved = eval_json("--run", str(copy), *args, "--label", "saved")
    assert printed == saved and tree_digest(copy) != before


def test_eval_random_policy_and_seed_matters(run_dir, tmp_path):
    a = eval_json("--policy", "random", "--episodes", "30", "--obstacles", "1", "--wingmen", "1", "--dt", "0.5")
    b = eval_json("--policy", "random", "--episodes", "30", "--obstacles", "1", "--wingmen", "1", "--dt", "0.5", "--seed", "7")
    assert a[0]["msr"] == 0.0 and a[0]["episodes"] == 30  # random never succeeds
    assert a != b


def test_eval_perturbed_goal_differs(run_dir):
    base = ("--run", str(run_dir), "--episodes", "20", "--obstacles", "10")  # dt 0.1: episodes outlast frame 80
    plain, perturbed = eval_json(*base, "--label", "p0"), eval_json(*base, "--perturb-goal", "--label", "p1")
    assert plain[0]["duration"] > 80
    assert plain != perturbed


BAD_EVAL = [
    (("--obstacles", "10..1"), "--obstacles"),
    (("--obstacles", "abc"), "--obstacles"),
    (("--wingmen", "0"), "--wingmen"),
    (("--episodes", "0"), "--episodes"),
    (("--scenario", "moon"), "--scenario"),
    (("--checkpoint", "oldest"), "--checkpoint"),
    (("--checkpoint", "ep3"), "no snapshot ep3 (it has 2, ep2..ep4)"),
    (("--shield", "-1"), "--shield"),
    (("--actor", "best"), "--actor"),
    (("--seed", "-5"), "--seed"),
]


@pytest.mark.parametrize("args,needle", BAD_EVAL)
def test_eval_bad_input_is_one_line_and_changes_nothing(run_dir, args, needle):
    before = tree_digest(run_dir)
    result = cli("eval", "--run", str(run_dir), *args)
    assert result.exit_code == 2 and needle in result.output, result.output
    assert len([line for line in result.output.splitlines() if line.startswith("error:")]) == 1
    assert tree_digest(run_dir) == before


def test_eval_with_the_shield_is_labelled_and_stored_with_its_settings(run_dir):
    args = ("--run", str(run_dir), "--episodes", "10", "--obstacles", "6", "--dt", "0.5")
    plain, shielded = eval_json(*args, "--shield", "0"), eval_json(*args, "--shield", "3")
    assert shielded[0]["collisions"] <= plain[0]["collisions"]
    with h5py.File(run_dir / "run.h5", "r") as f:
        assert f["eval/dt0.5-paper-seed12345-shield3-latest"].attrs["shield_horizon"] == 3.0
        assert f["eval/dt0.5-paper-seed12345-latest"].attrs["shield_horizon"] == 0.0
        assert f["eval/dt0.5-paper-seed12345-shield3-latest"].attrs["shield_roles"] == "all"
    shown = " ".join(cli("inspect", str(run_dir)).output.split())  # rich may wrap the titles
    assert "seed 12345, shield 3 s" in shown and "seed 12345, shield 0" not in shown


def test_eval_flies_the_live_actor_on_request_and_labels_it(run_dir):
    args = ("--run", str(run_dir), "--episodes", "10", "--obstacles", "2", "--dt", "0.5")
    averaged, live = eval_json(*args), eval_json(*args, "--actor", "live")
    obs = np.random.default_rng(1).normal(size=(8, 2, D)).astype(np.float32)
    live_pol, avg_pol = load_policy(run_dir, averaged=False), load_policy(run_dir)
    assert not np.allclose(live_pol.act(obs), avg_pol.act(obs))  # two different actors after 4 episodes
    assert live == [r.summary() for r in evaluate_grid(live_pol, [(1, 2)], episodes=10, seed=12345, dt=0.5, keep=0)]
    assert averaged == [r.summary() for r in evaluate_grid(avg_pol, [(1, 2)], episodes=10, seed=12345, dt=0.5, keep=0)]
    with h5py.File(run_dir / "run.h5", "r") as f:
        assert f["eval/dt0.5-paper-seed12345-latest-live"].attrs["actor"] == "live"
        assert f["eval/dt0.5-paper-seed12345-latest"].attrs["actor"] == "averaged"


def test_eval_and_export_refuse_missing_runs(tmp_path):
    result = cli("eval", "--run", str(tmp_path / "nope"))
    assert result.exit_code == 2 and "does not exist" in result.output
    (tmp_path / "empty").mkdir()
    result = cli("eval", "--run", str(tmp_path / "empty"))
    assert result.exit_code == 2 and "no checkpoint" in result.output
    result = cli("export", "--run", str(tmp_path / "empty"), "--out", str(tmp_path / "o"))
    assert result.exit_code == 2 and "no checkpoint" in result.output


def test_policy_snapshots_evaluate_and_export(run_dir, tmp_path):
    from swarmctl.policy import snapshots

    assert snapshots(run_dir) == [2, 4]
    args = ("--episodes", "10", "--obstacles", "2", "--dt", "0.5", "--label", "snap")
    assert eval_json("--run", str(run_dir), "--checkpoint", "ep4", *args) == eval_json("--run", str(run_dir), *args)
    obs = np.random.default_rng(0).normal(size=(8, 2, D)).astype(np.float32)
    at = {which: load_policy(run_dir, which).act(obs) for which in ("ep2", "ep00004", "latest")}
    assert np.array_equal(at["ep00004"], at["latest"])  # the averaged actor after 4 episodes, as latest flies it
    assert not np.allclose(at["ep2"], at["latest"])  # two episodes of updates earlier
    assert load_policy(run_dir, "ep2").episodes_trained == 2
    assert cli("export", "--run", str(run_dir), "--checkpoint", "ep2", "--format", "onnx", "--out", str(tmp_path / "o")).exit_code == 0
    result = cli("inspect", str(run_dir), "--json")
    assert json.loads(result.stdout)["snapshots"] == [2, 4]


def _reference_actions(run_dir: Path, obs: np.ndarray) -> dict[str, np.ndarray]:
    learner = load_policy(run_dir).learner
    full = np.repeat(obs[:, None], 2, axis=1)  # column 0 leader, 1 wingman, same obs
    act = learner.act(full, deterministic=True)
    return {"leader": act[:, 0], "wingman": act[:, 1]}


def test_export_onnx_runs_in_onnxruntime(run_dir, tmp_path):
    ort = pytest.importorskip("onnxruntime")
    result = cli("export", "--run", str(run_dir), "--format", "onnx", "--out", str(tmp_path / "onnx"))
    assert result.exit_code == 0, result.output
    obs = np.random.default_rng(42).uniform(-1.5, 1.5, (257, D)).astype(np.float32)
    ref = _reference_actions(run_dir, obs)
    for role in ("leader", "wingman"):
        sess = ort.InferenceSession(str(tmp_path / "onnx" / f"{role}.onnx"), providers=["CPUExecutionProvider"])
        (inp,), (outp,) = sess.get_inputs(), sess.get_outputs()
        assert inp.name == "obs" and inp.shape[1] == D and outp.name == "action" and outp.shape[1] == 2
        got = sess.run(["action"], {"obs": obs})[0]
        assert got.shape == (257, 2) and np.all(np.abs(got) <= 1.0)
        np.testing.assert_allclose(got, ref[role], atol=1e-5)
    manifest = json.loads((tmp_path / "onnx" / "policy.json").read_text())
    assert manifest["files"] == {"leader": "leader.onnx", "wingman": "wingman.onnx"}
    assert manifest["observation"]["leader"][8:] == ["of", "win", "zero_10", "zero_11", "plan_cos", "plan_sin", "plan_ttc"]
    assert manifest["observation"]["wingman"][10:] == ["leader_speed", "tgo_gap", "plan_cos", "plan_sin", "plan_ttc"]
    assert manifest["observation"]["layout"] == "relative-tgo-plan-ttc"  # the default since session 42
    assert "goal_forward, goal_left" in manifest["observation"]["normalisation"] and "plan_cos, plan_sin" in manifest["observation"]["normalisation"]
    assert manifest["output"]["actor"] == "Polyak average, tau 0.001"
    assert manifest["action"]["scaling"]["wingman"]["acceleration_m_s2"] == 8.0
    assert len(manifest["config_sha256"]) == 64
    assert manifest["shield"]["trained_with_shield"] is False and manifest["shield"]["horizon_s"] == 0.0
    assert "shield" not in result.output  # no note for actors that fly on their own


def test_export_of_a_shielded_policy_says_it_needs_the_shield(tmp_path):
    """The shipped masac-ca-shield flies into zones without the autopilot: policy.json and the CLI say so."""
    run = tmp_path / "masac-ca-shield"
    shutil.copytree(REFERENCE / "masac-ca-shield", run)
    result = cli("export", "--run", str(run), "--format", "safetensors", "--out", str(tmp_path / "st"))
    assert result.exit_code == 0, result.output
    assert "trained behind the geofence shield (2 s, 100 m)" in " ".join(result.output.split())
    shield = json.loads((tmp_path / "st" / "policy.json").read_text())["shield"]
    assert shield == {"trained_with_shield": True, "horizon_s": 2.0, "margin_m": 100.0, "roles": "all", "note": shield["note"]}
    assert "swarmctl.env.shield" in shield["note"]


def test_every_plan_target_is_described_in_the_export_manifest():
    from swarmctl.config import PLAN_TARGETS
    from swarmctl.export import PLAN_TARGET_WORDS

    assert set(PLAN_TARGET_WORDS) == set(PLAN_TARGETS)


def test_export_manifest_says_when_the_plan_sine_saturates(tmp_path):
    # env.plan_saturate (session 40) changes what plan_sin means: policy.json says so, and not without it
    words = {}
    for sat in ("false", "true"):
        run, out = tmp_path / f"run-{sat}", tmp_path / f"st-{sat}"
        result = cli("train", "--episodes", "1", "--run", str(run), "--config", str(CONFIGS / "planner.toml"),
                     "--set", "env.max_steps=20", "--set", f"env.plan_saturate={sat}")
        assert result.exit_code == 0, result.output
        result = cli("export", "--run", str(run), "--format", "safetensors", "--out", str(out))
        assert result.exit_code == 0, result.output
        words[sat] = json.loads((out / "policy.json").read_text())["observation"]["normalisation"]["plan_cos, plan_sin"]
    assert "where plan_cos < 0" not in words["false"] and "plan_sin is +-1 (the turn's side) where plan_cos < 0" in words["true"]


def test_export_torchscript_and_safetensors_load_in_their_runtimes(run_dir, tmp_path):
    import torch
    from safetensors.numpy import load_file

    obs = np.random.default_rng(1).uniform(-1, 1, (64, D)).astype(np.float32)
    ref = _reference_actions(run_dir, obs)
    assert cli("export", "--run", str(run_dir), "--format", "torchscript", "--out", str(tmp_path / "ts")).exit_code == 0
    assert cli("export", "--run", str(run_dir), "--format", "safetensors", "--out", str(tmp_path / "st")).exit_code == 0
    for role in ("leader", "wingman"):
        model = torch.jit.load(str(tmp_path / "ts" / f"{role}.pt"))
        with torch.no_grad():
            np.testing.assert_allclose(model(torch.from_numpy(obs)).numpy(), ref[role], atol=1e-5)
        t = load_file(str(tmp_path / "st" / f"{role}.safetensors"))
        x = np.maximum(obs @ t["net.0.weight"].T + t["net.0.bias"], 0)
        x = np.maximum(x @ t["net.2.weight"].T + t["net.2.bias"], 0)
        np.testing.assert_allclose(np.tanh(x @ t["net.4.weight"].T + t["net.4.bias"]), ref[role], atol=1e-5)


def test_export_bad_input(run_dir, tmp_path):
    before = tree_digest(run_dir)
    result = cli("export", "--run", str(run_dir), "--format", "xyz", "--out", str(tmp_path / "x"))
    assert result.exit_code == 2 and "--format" in result.output
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    result = cli("export", "--run", str(run_dir), "--out", str(blocker / "sub"))
    assert result.exit_code == 2 and "cannot write" in result.output
    assert tree_digest(run_dir) == before


def test_reference_copy_is_small_evaluable_and_not_resumable(run_dir, tmp_path):
    from swarmctl.store.reference import write_reference

    ref = tmp_path / "reference" / "masac-ca"
    write_reference(run_dir, ref)
    with h5py.File(ref / "run.h5", "r") as f:
        assert "replay" not in f and len(f["episodes/episode"]) == 4
    full = (run_dir / "checkpoints" / "latest.pt").stat().st_size
    assert (ref / "checkpoints" / "latest.pt").stat().st_size < full / 4
    args = ("--episodes", "20", "--obstacles", "2", "--dt", "0.5", "--label", "ref")
    assert eval_json("--run", str(ref), *args) == eval_json("--run", str(run_dir), *args)  # same actors
    assert cli("export", "--run", str(ref), "--format", "onnx", "--out", str(tmp_path / "o")).exit_code == 0
    result = cli("train", "--resume", "--run", str(ref), "--episodes", "6")
    assert result.exit_code == 2 and "policy-only" in result.output


def test_compact_restores_an_evaluated_copy_smaller_with_the_same_contents(run_dir, tmp_path):
    from swarmctl.errors import SwarmctlError
    from swarmctl.store.evalstore import load_evals
    from swarmctl.store.reference import compact, write_reference

    ref = tmp_path / "copy"
    write_reference(run_dir, ref, flown_with=["env.shield_horizon=2"])  # as the -sat copies: evaluated afresh
    for label in ("a", "b", "a"):
        assert cli("eval", "--run", str(ref), "--episodes", "4", "--wingmen", "1,2", "--label", label).exit_code == 0
    with h5py.File(ref / "run.h5", "r") as f:
        evals, episodes = load_evals(f), f["episodes/success"][...]
    before, after = compact(ref / "run.h5")
    assert after < before and after == (ref / "run.h5").stat().st_size
    with h5py.File(ref / "run.h5", "r") as f:
        assert load_evals(f) == evals and np.array_equal(f["episodes/success"][...], episodes)
        assert f["eval/a/w2-o1/trajectory/pos"].dtype == np.float32 and f.attrs["flown_with"] == "env.shield_horizon=2"
    assert not list(tmp_path.glob("copy/.run.h5*"))  # no temporary left
    assert eval_json("--run", str(ref), "--episodes", "2", "--no-save")[0]["episodes"] == 2
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "run.h5").write_bytes(b"garbage")
    with pytest.raises(SwarmctlError, match="not a readable HDF5"):
        compact(tmp_path / "bad" / "run.h5")
    assert (tmp_path / "bad" / "run.h5").read_bytes() == b"garbage"


def test_reference_flown_with_env_settings(run_dir, tmp_path):
    # session 40: a reference copy flown under changed env settings carries them in every config
    # it holds, keeps the trained one, drops the evaluations flown without them, and flies exactly
    # as the original run does with those settings (here the shield, which `eval --shield` also sets)
    from swarmctl.errors import SwarmctlError
    from swarmctl.store.reference import write_reference

    eval_json("--run", str(run_dir), "--episodes", "1", "--dt", "1", "--label", "before")
    ref = tmp_path / "reference" / "shielded"
    write_reference(run_dir, ref, flown_with=["env.shield_horizon=2", "env.shield_fraction=1.0"])
    assert load_policy(ref).cfg.env.shield_horizon == 2.0
    assert "shield_horizon = 2.0" in (ref / "config.toml").read_text()
    with h5py.File(ref / "run.h5", "r") as f, h5py.File(run_dir / "run.h5", "r") as g:
        assert "eval" not in f and "eval" in g
        assert f.attrs["flown_with"] == "env.shield_horizon=2; env.shield_fraction=1.0"
        assert f.attrs["trained_config_toml"] == g.attrs["config_toml"] != f.attrs["config_toml"]
    shown = cli("inspect", str(ref))
    assert shown.exit_code == 0 and "flown with" in shown.output and "env.shield_horizon=2" in " ".join(shown.output.split())
    args = ("--episodes", "2", "--obstacles", "2", "--dt", "1", "--no-save")
    assert eval_json("--run", str(ref), *args) == eval_json("--run", str(run_dir), *args, "--shield", "2")
    for bad, words in ((["train.episodes=5"], "env.* settings only"), (["env.observation=paper"], "observation's width"),
                       (["env.plan_sat=1"], "env.plan_sat: unknown config key")):
        with pytest.raises(SwarmctlError, match=words.replace("*", r"\*")):
            write_reference(run_dir, ref, flown_with=bad)
        assert load_policy(ref).cfg.env.shield_horizon == 2.0  # the copy there is left as it was


def test_eval_set_flies_a_run_under_env_settings(tmp_path):
    # `swarmctl eval --set env.plan_saturate=true` on the plain planner reference flies exactly as
    # the -sat copy shipped with that setting (session 40), stores the setting with the
    # evaluation, and refuses what the actors cannot fly (one line, exit 2, run.h5 untouched)
    plain, sat = tmp_path / "plain", tmp_path / "sat"
    shutil.copytree(REFERENCE / "masac-ca+-plan", plain)
    shutil.copytree(REFERENCE / "masac-ca+-plan-sat", sat)
    args = ("--episodes", "3", "--wingmen", "2", "--obstacles", "3", "--dt", "1", "--seed", "5")
    flown = eval_json("--run", str(plain), *args, "--set", "env.plan_saturate=true", "--label", "flown")
    assert flown == eval_json("--run", str(sat), *args, "--no-save")
    assert flown != eval_json("--run", str(plain), *args, "--no-save")  # the setting changes these episodes
    with h5py.File(plain / "run.h5", "r") as f:
        assert f["eval/flown"].attrs["flown_with"] == "env.plan_saturate=true"
    before = tree_digest(plain)
    for bad, words in (("train.episodes=3", "env.* settings only"), ("env.observation=paper", "observation's width"),
                       ("env.nokey=1", "env.nokey: unknown config key"), ("env.plan_saturate", "section.key=value")):
        result = cli("eval", "--run", str(plain), "--episodes", "1", "--set", bad)
        assert result.exit_code == 2 and words in result.output and len(result.output.strip().splitlines()) == 1, result.output
    assert tree_digest(plain) == before


@pytest.mark.parametrize("ref", sorted(p.parent.parent.name for p in REFERENCE.glob("*/checkpoints/latest.pt")))
def test_shipped_reference_runs_evaluate(ref, tmp_path):
    copy = tmp_path / ref  # evaluate a copy: the test must not write into the repository
    shutil.copytree(REFERENCE / ref, copy)
    out = eval_json("--run", str(copy), "--episodes", "5", "--obstacles", "1", "--wingmen", "1,3")
    assert [c["wingmen"] for c in out] == [1, 3] and all(c["episodes"] == 5 for c in out)


def test_pick_ranks_runs_on_the_validation_seed_and_copies_the_best(run_dir, tmp_path):
    other = tmp_path / "other"
    sets = [x for s in SMALL for x in ("--set", s)]
    assert cli("train", "--episodes", "2", "--seed", "3", "--run", str(other), *sets).exit_code == 0
    dest = tmp_path / "best"
    result = cli("pick", str(run_dir), str(other), "--wingmen", "1,2", "--episodes", "6", "--copy", str(dest), "--json")
    assert result.exit_code == 0, result.output
    ranked = json.loads(result.stdout.strip().splitlines()[-1])
    assert sorted(r["run"] for r in ranked) == sorted([str(run_dir), str(other)])
    assert ranked[0]["score"] >= ranked[1]["score"] and all(len(r["msr"]) == 2 for r in ranked)
    for r in ranked:  # the same numbers `swarmctl eval` gives on seed 9001, stored under /eval/validation
        msr = [c["msr"] for c in eval_json("--run", r["run"], "--wingmen", "1,2", "--episodes", "6", "--seed", "9001", "--label", "check")]
        assert msr == r["msr"] and abs(r["score"] - np.mean(msr)) < 1e-12
        with h5py.File(Path(r["run"]) / "run.h5", "r") as f:
            assert f["eval/validation"].attrs["seed"] == 9001
    with h5py.File(dest / "run.h5", "r") as f:
        assert "replay" not in f
    best = Path(ranked[0]["run"])
    obs = np.random.default_rng(1).normal(size=(4, 2, D)).astype(np.float32)
    assert np.array_equal(load_policy(dest).act(obs), load_policy(best).act(obs))


def test_pick_by_fkr_ranks_the_eligible_runs_by_formation_keeping_flown_with_a_setting(run_dir, tmp_path):
    shipped = tmp_path / "shipped"  # a trained policy (high MSR) beside the barely trained run_dir
    shutil.copytree(Path(__file__).parents[1] / "runs" / "reference" / "masac-ca", shipped)
    args = [str(shipped), str(run_dir), "--wingmen", "1,2", "--episodes", "6", "--by", "fkr", "--set", "env.shield_horizon=2",
            "--label", "fk"]
    result = cli("pick", *args, "--json")
    assert result.exit_code == 0, result.output
    ranked = json.loads(result.stdout.strip().splitlines()[-1])
    assert all(r["eligible"] for r in ranked) and ranked[0]["table4_fkr"] >= ranked[1]["table4_fkr"]
    for r in ranked:  # `swarmctl eval --set`'s numbers on the validation seed, stored with the setting
        check = eval_json("--run", r["run"], "--wingmen", "1,2", "--episodes", "6", "--seed", "9001", "--set", "env.shield_horizon=2",
                          "--no-save")
        assert [c["msr"] for c in check] == r["msr"] and abs(np.mean([c["fkr"] for c in check]) - r["table4_fkr"]) < 1e-12
        with h5py.File(Path(r["run"]) / "run.h5", "r") as f:
            assert f["eval/fk"].attrs["flown_with"] == "env.shield_horizon=2"
    msr = {r["run"]: min(r["msr"]) for r in ranked}
    assert msr[str(shipped)] >= 0.5 > msr[str(run_dir)]
    # a threshold only the shipped policy meets puts it first, whatever its FKR; --copy carries the setting
    dest = tmp_path / "best"
    result = cli("pick", *args, "--min-msr", "0.5", "--copy", str(dest), "--json")
    assert result.exit_code == 0, result.output
    first, second = json.loads(result.stdout.strip().splitlines()[-1])
    assert first["run"] == str(shipped) and first["eligible"] and not second["eligible"]
    with h5py.File(dest / "run.h5", "r") as f:
        assert f.attrs["flown_with"] == "env.shield_horizon=2"
    # a threshold no run meets (the barely trained run alone): --copy refuses with one line, copies nothing
    result = cli("pick", str(run_dir), *args[2:], "--min-msr", "1", "--copy", str(tmp_path / "none"))
    assert result.exit_code == 2 and "no run meets --min-msr 1" in result.output and not (tmp_path / "none").exists(), result.output


def test_pick_robust_adds_the_robustness_rows_to_the_score(run_dir):
    result = cli("pick", str(run_dir), "--wingmen", "1", "--robust", "1,2", "--episodes", "4", "--label", "val2", "--json")
    assert result.exit_code == 0, result.output
    (r,) = json.loads(result.stdout.strip().splitlines()[-1])
    assert r["robust_wingmen"] == [1, 2] and len(r["robust_msr"]) == 2
    assert abs(r["score"] - np.mean(r["msr"] + r["robust_msr"])) < 1e-12
    # the rows are `swarmctl eval`'s robustness test on the validation seed, stored as <label>-robust
    check = eval_json("--run", str(run_dir), "--wingmen", "1,2", "--obstacles", "10", "--perturb-goal", "--episodes", "4",
                      "--seed", "9001", "--no-save")
    assert [c["msr"] for c in check] == r["robust_msr"] and [c["obstacles"] for c in check] == [10, 10]
    with h5py.File(run_dir / "run.h5", "r") as f:
        attrs = f["eval/val2-robust"].attrs
        assert attrs["seed"] == 9001 and bool(attrs["perturb_goal"]) and not bool(f["eval/val2"].attrs["perturb_goal"])


@pytest.mark.parametrize("args,needle", [
    (("--episodes", "0"), "--episodes"),
    (("--wingmen", "0"), "--wingmen"),
    (("--robust", "0"), "--robust"),
    (("--label", "a/b"), "--label"),
    (("--seed", "-1"), "--seed"),
    (("--by", "speed"), "--by"),
    (("--min-msr", "99"), "--min-msr"),
    (("--set", "train.episodes=3"), "env.* settings only"),
    (("--copy", "{run}"), "already exists"),
    (("{run}",), "given twice"),
    (("{missing}",), "does not exist"),
])
def test_pick_bad_input_is_one_line_and_changes_nothing(run_dir, tmp_path, args, needle):
    before = tree_digest(run_dir)
    args = [a.format(run=run_dir, missing=tmp_path / "nope") for a in args]
    result = cli("pick", str(run_dir), *args)
    assert result.exit_code == 2 and needle in result.output, result.output
    assert len([line for line in result.output.splitlines() if line.startswith("error:")]) == 1
    assert tree_digest(run_dir) == before
