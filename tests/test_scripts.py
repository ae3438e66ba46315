"""The diagnostic scripts under scripts/: they run, and do what their docstrings say."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from swarmctl.cli import app
from tests.helpers import make_env, run_all, scenario

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

from failure_study import KINDS  # noqa: E402
from formation_bound import Planner, plan  # noqa: E402
from heuristic_wingman import heuristic_wingmen  # noqa: E402

# A leader flying straight east to the goal; the wingman starts 1.1 km behind and south of
# its slot (300 m east of the leader), heading north at 400 m/s; the zone is out of the way.
CHASE = scenario(
    leader={"x": 2000.0, "y": 4000.0, "heading": 0.0, "speed": 150.0},
    wingmen=[{"x": 1500.0, "y": 3000.0, "heading": 1.5708, "speed": 400.0}],
    goal={"x": 6500.0, "y": 4000.0},
    obstacles=[{"x": 2000.0, "y": 7000.0, "radius": 200.0}],
)


def script_on_reference(script: str, *args: str) -> str:
    """stdout of `python scripts/<script> runs/reference/masac-ca ARGS` (it must exit 0)."""
    cmd = [sys.executable, str(ROOT / "scripts" / script), str(ROOT / "runs" / "reference" / "masac-ca"), *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=True).stdout


@pytest.mark.parametrize("observation", ["paper", "relative"])
def test_hand_written_wingman_joins_its_slot_and_arrives_with_the_leader(observation):
    env = make_env(auto_reset=False, observation=observation)
    obs = env.reset(scenario=CHASE)
    slot_dist = []
    while not env.done.all():
        act = np.zeros((1, 2, 2), dtype=np.float32)  # leader: straight on at constant speed
        act[:, 1:] = heuristic_wingmen(obs[:, 1:], env.slot_offset, env.cfg, env.cfg.dt, 1500.0)
        res = env.step(act)
        obs = res.next_obs
        slot_dist.append(float(np.hypot(*(env.pos[0, 1] - env.pos[0, 0] - env.slot_offset[0]))))
        if res.episodes is not None:
            rec = res.episodes
    assert min(slot_dist[:20]) < 150.0  # inside sigma of its slot before the final approach
    assert slot_dist[0] > 500.0
    assert bool(rec.success[0]), rec.outcome


def test_heuristic_wingman_script_compares_both_wingmen_on_the_same_episodes():
    out = script_on_reference("heuristic_wingman.py", "--episodes", "10", "--seed", "5")
    rows = [json.loads(line) for line in out.splitlines()]
    assert [r["wingman"] for r in rows] == ["learned", "heuristic"]
    for r in rows:
        assert r["episodes"] == 10 and sum(r["outcomes"].values()) == 10
        assert 0.0 <= r["msr"] <= 1.0
    # the same leader flies the same episodes: its observation has no wingman in it, so its
    # collisions do not depend on which wingman flies with it
    assert rows[0]["outcomes"]["leader_collision"] == rows[1]["outcomes"]["leader_collision"]


def test_formation_planner_joins_the_slot_and_holds_it_behind_a_known_leader():
    # the leader flies straight east at 150 m/s; its wingman starts 800 m behind its slot
    # (300 m east of the leader) at 200 m/s, heading east; dt 0.1 s, zone and goal far away
    env = make_env(auto_reset=False, dt=0.1)
    env.reset(scenario=scenario(
        leader={"x": 2000.0, "y": 4000.0, "heading": 0.0, "speed": 150.0},
        wingmen=[{"x": 1500.0, "y": 4000.0, "heading": 0.0, "speed": 200.0}],
        goal={"x": 9000.0, "y": 4000.0},
        obstacles=[{"x": 2000.0, "y": 7000.0, "radius": 200.0}],
    ))
    planner, rng = Planner(horizon=40, segment=5, samples=64), np.random.default_rng(0)
    mean, slot_dist = np.zeros((1, 1, 8, 2)), []
    for t in range(300):
        if t % planner.segment == 0:
            future = env.pos[:, :1] + 15.0 * np.arange(1, planner.horizon + 1)[None, :, None] * np.array([1.0, 0.0])
            cur = plan(env, future, np.array([10_000]), np.array([t]), mean, planner, rng)
            mean = np.concatenate([cur[:, :, 1:], cur[:, :, -1:]], axis=2)
        env.step(np.concatenate([np.zeros((1, 1, 2)), cur[:, :, 0]], axis=1))
        slot_dist.append(float(np.hypot(*(env.pos[0, 1] - env.pos[0, 0] - env.slot_offset[0]))))
    assert slot_dist[0] > 500.0
    assert not env.done[0] and env.alive[0].all()
    # 650 m to close with 8 m/s^2 (speed up, then slow back to the leader's 150 m/s): about
    # 16 s at best; then held
    assert np.mean(np.array(slot_dist[200:]) < 150.0) >= 0.9, slot_dist[::10]


def test_formation_bound_script_plans_the_learned_swarms_episodes():
    r = json.loads(script_on_reference("formation_bound.py", "--wingmen", "1", "--episodes", "4", "--seed", "5", "--samples", "64"))
    assert r["wingmen"] == 1 and r["episodes"] == 4 and r["target"] == "slot"
    learned, planned = r["learned"], r["planner"]
    for key in ("msr", "fkr", "fkr_leader_distance"):
        assert 0.0 <= learned[key] <= 1.0 and 0.0 <= planned[key] <= 1.0
    assert planned["fkr"] <= planned["fkr_after_joining"] + 1e-9
    assert sum(b["episodes"] for b in r["by_start_speed"].values()) == 4
    # a wingman that knows the leader's path keeps the slot longer than the learned one
    assert planned["fkr"] > learned["fkr"] + 0.1


def test_wingman_failures_names_each_way_a_wingman_breaks_success():
    from evaluate_checkpoint import wingman_failures

    # 4 episodes x (leader + 3 wingmen); T_max = 100 steps; episode 3's leader never arrived
    arrive = np.array([[200, 95, 250, -1], [200, 150, 300, 200], [200, -1, 199, 299], [-1, 50, -1, -1]])
    alive = np.array([[1, 1, 1, 1], [1, 1, 1, 0], [1, 1, 1, 1], [1, 1, 1, 1]], dtype=bool)
    dist = np.full(arrive.shape, 300.0)
    dist[0, 3], dist[2, 1] = 600.0, 800.0
    out = wingman_failures(arrive, alive, dist, window_steps=100.0 - 1e-9)
    assert out == {"early": 1, "late": 1, "missed": 2, "missed_goal_distance_m": 700.0, "lost": 1, "of": 9}


def test_evaluate_checkpoint_script_accounts_for_every_failed_wingman():
    r = json.loads(script_on_reference("evaluate_checkpoint.py", "--episodes", "20", "--seed", "7", "--wingmen", "3", "--dt", "1"))
    o, f = r["outcomes"], r["wingman_failures"]
    assert r["episodes"] == 20 and sum(o.values()) == 20
    # every episode whose leader arrived is a success or wingmen_late, and has 3 wingmen counted
    assert f["of"] == 3 * (o["success"] + o["wingmen_late"])
    failed = f["early"] + f["late"] + f["missed"] + f["lost"]
    assert o["wingmen_late"] <= failed <= 3 * o["wingmen_late"]


def test_failure_study_sorts_the_failed_episodes_of_swarmctl_evals_episodes():
    out = script_on_reference("failure_study.py", "--wingmen", "3", "--obstacles", "10", "--perturb-goal", "--episodes", "60", "--seed", "8",
                              "--trace", "2")
    r = json.loads(out.splitlines()[-1])
    res = CliRunner().invoke(app, ["eval", "--run", str(ROOT / "runs" / "reference" / "masac-ca"), "--wingmen", "3", "--obstacles", "10",
                                   "--perturb-goal", "--episodes", "60", "--seed", "8", "--shield", "0", "--no-save", "--json"])
    cell = json.loads(res.stdout.strip().splitlines()[-1])[0]
    assert r["success"] == cell["msr"] and r["leader_zone"] == cell["fail_leader_collision"] and r["timeout"] == cell["fail_timeout"]
    kinds = [r[k] for k in KINDS]
    # every episode the wingmen failed has at least one kind, and a kind counts an episode once
    assert cell["fail_wingmen"] <= sum(kinds) and max(kinds) <= cell["fail_wingmen"]
    assert cell["fail_wingmen"] > 0  # the default policy loses wingmen among ten zones
    for kind, n in zip(KINDS, kinds):
        per = r["per_wingman"][kind]
        assert len(per) == 3 and n <= sum(per) <= 3 * n
    assert len(r["early_by_s"]) == sum(r["per_wingman"]["wingman_early"]) and all(x >= 10.0 - 1e-6 for x in r["early_by_s"])
    # --trace 2: 3 records (2, 1, 0 s before) per wingman lost in a zone, in any episode; the last
    # one is within a step's flight (dt 0.1 s) of a rim, and this layout has no planner columns
    traces = r["traces"]
    assert len(traces) % 3 == 0 and len(traces) >= 3 * sum(r["per_wingman"]["wingman_zone"]) > 0
    assert [t["s_before"] for t in traces[:3]] == [2, 1, 0]
    assert all(t["rim_m"] <= 0.1 * t["speed"] + 1e-3 for t in traces[2::3]) and "plan_cos_sin_ttc" not in traces[0]


def test_escapable_tells_starts_no_command_can_save_from_the_others():
    from failure_study import escapable

    env = make_env(auto_reset=False, dt=0.1)  # evaluation's step; 1 leader + 1 wingman; the zone of radius 200 m at x 6500
    uav = lambda x, heading, speed: {"x": x, "y": 4000.0, "heading": heading, "speed": speed}  # noqa: E731
    cases = {  # wingman start -> escapable
        "30 m from the rim, at it, full speed": (uav(6270.0, 0.0, 500.0), False),
        "30 m from the rim, away from it": (uav(6270.0, math.pi, 500.0), True),
        "320 m from the rim, at it, full speed: a hard turn clears it": (uav(5980.0, 0.0, 500.0), True),
        "120 m from the rim, at it, slow": (uav(6180.0, 0.0, 100.0), True),
    }
    for name, (wingman, expected) in cases.items():
        env.reset(scenario=scenario(wingmen=[wingman]))
        assert escapable(env).tolist() == [[True, expected]], name  # the leader starts 1.3 km off
    coarse = make_env(auto_reset=False)  # training's 1 s step: its first second is flown straight, 500 m
    coarse.reset(scenario=scenario(wingmen=[uav(5980.0, 0.0, 500.0)]))
    assert escapable(coarse).tolist() == [[True, False]]


def stored(**rows) -> dict:
    """Evaluations as scripts/results.py reads them: label (a keyword, _ for -) -> cells with
    these MSR fractions (FKR 0.1)."""
    return {label.replace("_", "-"): {"cells": [{"msr": m, "fkr": 0.1} for m in msr]} for label, msr in rows.items() if msr is not None}


def test_results_best_seed_picks_on_the_validation_evaluation():
    from results import best_seed

    def run(table4, validation=None):
        return {"evals": stored(table4=table4, validation=validation)}

    # seed 1 is best on the reported seed, seed 0 on the validation seed: the pick is seed 0
    assert best_seed({0: run([0.90, 0.90], [0.97, 0.95]), 1: run([0.99, 0.98], [0.93, 0.94])}) == 0
    # a group without validation evaluations everywhere falls back to Table 4
    assert best_seed({0: run([0.90, 0.90], [0.97, 0.95]), 1: run([0.99, 0.98])}) == 1
    assert best_seed({}) is None


def test_results_best_seed_counts_the_robustness_rows_where_every_run_has_them():
    from results import best_seed, run_score

    def run(validation, robust=None):
        return {"evals": stored(validation=validation, validation_robust=robust)}

    # both saturate Table 4's rows; seed 1 flies the zones better: it is the pick
    tied = {0: run([1.0, 1.0], [0.96, 0.89]), 1: run([1.0, 1.0], [1.0, 0.98])}
    assert best_seed(tied) == 1
    assert run_score(tied[1]["evals"], ("validation", "validation-robust")) == (np.mean([1.0, 1.0, 1.0, 0.98]), 0.1)
    # Table 4's rows decide where one run lacks the robustness rows (seed 0 wins the tie-break)
    assert best_seed({0: run([1.0, 1.0], [0.5, 0.5]), 1: run([1.0, 1.0])}) == 0
    assert best_seed({0: run([0.98, 1.0], [1.0, 1.0]), 1: run([1.0, 1.0])}) == 1
    assert run_score(tied[0]["evals"], ("validation", "missing")) is None


def test_results_reads_label_at_tag_as_the_same_runs_flown_another_way():
    from results import best_seed, markdown, split_flown

    evals = stored(table4=[1.0, 0.98], validation=[0.97, 0.96]) | {
        f"{label}@sat": ev for label, ev in stored(table4=[1.0, 1.0], validation=[1.0, 0.99]).items()}
    groups = split_flown("masac-ca-default", evals)
    assert sorted(groups) == ["masac-ca-default", "masac-ca-default@sat"]
    assert sorted(groups["masac-ca-default@sat"]) == ["table4", "validation"]
    assert [c["msr"] for c in groups["masac-ca-default@sat"]["table4"]["cells"]] == [1.0, 1.0]
    assert split_flown("random", {}) == {"random": {}}
    # both groups render their own rows and pick their own seed
    cells = lambda msr: [{"wingmen": k + 1, "msr": m, "fkr": 0.1, "duration": 200.0, "path_length": 5e3, "energy": 150.0,
                          "collisions": 0.0, "abruptness": 0.0} for k, m in enumerate(msr)]
    data = {g: {0: {"evals": {"table4": {"cells": cells([0.9, 0.8])}, "validation": {"cells": cells(v)}}, "wall_time": 300.0,
                    "success_last_100": 0.97, "episodes": 800},
                1: {"evals": {"table4": {"cells": cells([0.9, 0.8])}, "validation": {"cells": cells(w)}}, "wall_time": 310.0,
                    "success_last_100": 0.98, "episodes": 800}}
            for g, v, w in (("masac-ca-default", [0.99, 0.9], [0.9, 0.9]), ("masac-ca-default@sat", [0.9, 0.9], [1.0, 1.0]))}
    assert best_seed(data["masac-ca-default"]) == 0 and best_seed(data["masac-ca-default@sat"]) == 1
    table = markdown(data)
    assert "| masac-ca-default@sat | 2 | 2 | 80.0 ± 0.0 |" in table and "masac-ca-default: 0, masac-ca-default@sat: 1" in table
    trainings = table.split("### Trainings")[1]
    assert "| masac-ca-default | 1 | 800 | 98% | 310 |" in trainings and "@sat" not in trainings.split("Best seed")[0]


def test_ship_reference_compares_runs_on_the_validation_rows_both_carry():
    from ship_reference import compare

    new, shipped = stored(validation=[1.0, 1.0], validation_robust=[1.0, 0.98]), stored(validation=[1.0, 0.99], validation_robust=[0.99, 0.95])
    mine, theirs, labels = compare(new, shipped)
    assert labels == ("validation", "validation-robust") and mine > theirs and mine[0] == np.mean([1.0, 1.0, 1.0, 0.98])
    # a shipped run without robustness rows is compared on Table 4's rows alone
    mine, theirs, labels = compare(new, stored(validation=[1.0, 1.0]))
    assert labels == ("validation",) and mine == theirs
    assert compare(new, {}) == (None, None, ())


@pytest.mark.parametrize("combine", ["mean", "median"])
def test_an_ensemble_of_copies_of_one_run_flies_as_that_run(combine):
    # the same run twice: the mean and the median of equal actions are those actions
    ref = str(ROOT / "runs" / "reference" / "masac-ca")
    cmd = [sys.executable, str(ROOT / "scripts" / "eval_study.py"), "ensemble", ref, ref, "--episodes", "20", "--seed", "3", "--combine", combine]
    r = json.loads(subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=True).stdout.splitlines()[-1])
    assert r["runs"] == 2 and r["msr_alone"][0] == r["msr_alone"][1] == r["msr_ensemble"]


def test_tgo_study_reports_the_wingmans_timing_and_counts_only_failures_as_early_or_late():
    r = json.loads(script_on_reference("tgo_study.py", "--episodes", "30", "--seed", "5", "--dt", "1").splitlines()[-1])
    assert r["tgo_cap"] == 10.0 and r["dt"] == 1.0
    for share in ("success", "wingman_arrived", "gap_beyond_cap", "wingman_heading_away", "wingman_at_min_speed"):
        assert 0.0 <= r[share] <= 1.0
    # an arrival a window or more off the leader's fails the episode
    assert r["early"] + r["late"] <= round((1.0 - r["success"]) * 30)
    assert 100.0 <= r["wingman_speed_median"] <= 500.0 and 100.0 <= r["leader_speed_median"] <= 200.0
    assert r["wingman_goal_distance_at_leader_arrival_median"] >= 0.0


def test_ship_reference_keeps_a_better_shipped_run_unless_told_to_replace(tmp_path):
    """scripts/ship_reference.py pools a group with its *-floor1 runs under one name and never
    replaces a shipped reference by a run that is worse on the validation seed (the shipped
    references carry their `validation` evaluation)."""
    import shutil

    from ship_reference import validation_score

    ref = ROOT / "runs" / "reference"
    worse, better = sorted([ref / "masac", ref / "masac-ca-compiled"], key=validation_score)
    assert validation_score(worse) < validation_score(better)
    root, dest = tmp_path / "repro", tmp_path / "reference"
    shutil.copytree(worse, root / "masac-ca-s0")
    shutil.copytree(better, root / "masac-ca-floor1-s3")  # pooled with masac-ca
    cmd = [sys.executable, str(ROOT / "scripts" / "ship_reference.py"), str(root), "--dest", str(dest)]

    def shipped_from() -> Path:
        config = (dest / "masac-ca" / "config.toml").read_text()
        return next(src for src in (worse, better) if (src / "config.toml").read_text() == config)

    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=True).stdout
    assert "masac-ca: " + str(root / "masac-ca-floor1-s3") in out and sorted(p.name for p in dest.iterdir()) == ["masac-ca"]
    assert shipped_from() == better
    shutil.rmtree(root / "masac-ca-floor1-s3")  # now the folder's best is worse than the shipped one
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=True).stdout
    assert "masac-ca: kept" in out and shipped_from() == better
    out = subprocess.run([*cmd, "--replace"], capture_output=True, text=True, timeout=300, check=True).stdout
    assert "masac-ca: " + str(root / "masac-ca-s0") in out and shipped_from() == worse


def _study_runs(tmp_path: Path, studies: dict[str, tuple[str, ...]]) -> dict[str, tuple[dict, dict]]:
    """Two episodes of configs/shield.toml with untrained actors (no updates: learning starts
    past the run) per entry of `studies` (name -> scripts/shield_study.py flags; none: swarmctl
    itself), run side by side; returns name -> (episode records, replay arrays) and the study's
    JSON line (or {})."""
    cmds = []
    for name, study in studies.items():
        train = ["train", "--workers", "0", "--config", str(ROOT / "configs" / "shield.toml"), "--seed", "4",
                 "--episodes", "2", "--run", str(tmp_path / name), "--set", "sac.hidden=[32, 32]",
                 "--set", "train.learning_starts=100000"]
        cmds.append([sys.executable, str(ROOT / "scripts" / "shield_study.py"), *study, *train] if study else
                    [sys.executable, "-m", "swarmctl", *train])
    out = {}
    for (name, study), res in zip(studies.items(), run_all(cmds, timeout=300)):
        assert res.returncode == 0, res.stderr
        with h5py.File(tmp_path / name / "run.h5", "r") as f:
            n = int(f["replay"].attrs["size"])
            data = {k: f["episodes"][k][:] for k in ("steps", "outcome", "return_leader", "return_wingmen")}
            data |= {f"replay_{k}": f["replay"][k][:n] for k in ("action", "obs")}
        out[name] = data, (json.loads(res.stdout.strip().splitlines()[-1]) if study else {})
    return out


def test_shield_study_relabels_the_flown_actions_and_turns_the_shield_off(tmp_path):
    runs = _study_runs(tmp_path, {"plain": (), "relabel": ("--relabel",), "off": ("--relabel", "--shield-off-after", "1"),
                                  "cost": ("--cost-after", "1", "1000"), "roles": ("--roles-after", "1", "leader")})
    plain, _ = runs["plain"]
    relabel, rl = runs["relabel"]
    for key in ("steps", "outcome", "return_leader", "return_wingmen", "replay_obs"):  # the same flights
        np.testing.assert_array_equal(relabel[key], plain[key])
    changed = (relabel["replay_action"] != plain["replay_action"]).any(axis=-1)  # (rows, N): commands replaced
    assert rl["relabel"] and rl["episodes"] == 2 and rl["shield_overrides"] == int(changed.sum()) > 0
    first = int(plain["steps"][0])  # rows of the first episode
    both, off = runs["off"]
    assert off["shield_off_after"] == 1
    np.testing.assert_array_equal(both["replay_action"][:first], relabel["replay_action"][:first])
    assert off["shield_overrides"] == int(changed[:first].sum())  # none relabelled once the shield is off
    assert both["steps"][0] == plain["steps"][0]
    priced, cost = runs["cost"]  # the same flights, a price from episode 2
    assert cost["cost_after"] == 1 and cost["cost"] == 1000.0
    np.testing.assert_array_equal(priced["replay_obs"], plain["replay_obs"])
    for role in ("return_leader", "return_wingmen"):
        assert priced[role][0] == plain[role][0]  # no price in episode 1
    paid = (plain["return_leader"][1] - priced["return_leader"][1] + plain["return_wingmen"][1] - priced["return_wingmen"][1]) / 1000.0
    assert abs(paid - round(paid)) < 0.01 and 0 < round(paid) <= cost["shield_overrides"]  # 1000 per overridden UAV-step
    lead, roles = runs["roles"]  # episode 2: the wingmen unshielded
    assert roles["roles_after"] == 1 and roles["roles"] == "leader"
    np.testing.assert_array_equal(lead["replay_action"][:first], plain["replay_action"][:first])
    assert lead["steps"][0] == plain["steps"][0] and lead["return_wingmen"][0] == plain["return_wingmen"][0]


def test_shield_teacher_collects_every_override_and_steps_the_actors(tmp_path):
    run = tmp_path / "teach"
    train = ["train", "--workers", "0", "--config", str(ROOT / "configs" / "shield.toml"), "--seed", "4", "--episodes", "2",
             "--run", str(run), "--set", "sac.hidden=[32, 32]", "--set", "train.learning_starts=50"]
    res = subprocess.run([sys.executable, str(ROOT / "scripts" / "shield_teacher.py"), "--min-rows", "1", "--batch", "8", *train],
                         capture_output=True, text=True, timeout=300, check=True)
    out = json.loads(res.stdout.strip().splitlines()[-1])
    with h5py.File(run / "run.h5", "r") as f:
        updates = int(f["episodes"]["steps"][:].sum()) - 50 + 1  # one update per env step once 50 rows are in
    assert out["episodes"] == 2 and sum(out["overridden_rows"]) == out["shield_overrides"] > 0
    assert 0 < out["supervised_steps"] <= updates and all(np.isfinite(out["loss_last_1000"]))
    bad_args = (["--lr-scale", "0", "train"], ["--batch", "x", "train"], ["--min-rows", "2", "eval"], ["train", "--workers", "2"])
    for bad in run_all([[sys.executable, str(ROOT / "scripts" / "shield_teacher.py"), *args] for args in bad_args]):
        assert bad.returncode == 2 and bad.stderr.startswith("error: ") and len(bad.stderr.strip().splitlines()) == 1, bad.args


def test_shield_study_refuses_what_it_cannot_patch():
    bad_args = (["--relabel", "train", "--workers", "2"], ["--relabel", "train", "--workers=1"], ["--relabel", "eval"],
                ["--shield-off-after", "0", "train"], ["--cost-after", "5", "x", "train"],
                ["--roles-after", "5", "pilots", "train"], ["--roles-after", "5"], ["train"])
    for res in run_all([[sys.executable, str(ROOT / "scripts" / "shield_study.py"), *args] for args in bad_args]):
        assert res.returncode == 2 and res.stderr.startswith("error: ") and len(res.stderr.strip().splitlines()) == 1, res.args


@pytest.mark.parametrize("ref, n_plan", [("masac-ca+", 0), ("masac-ca+-plan", 3)])
def test_failure_trace_reports_the_planner_columns_only_where_the_layout_has_them(ref, n_plan):
    # relative-plus (16 values) has the slot and nearest UAV at columns 10-15, no planner;
    # relative-tgo-plan-ttc-plus has the planner's cos, sin and urgency at 12-14
    from failure_study import study

    r = study(ROOT / "runs" / "reference" / ref, wingmen=5, obstacles=10, perturb_goal=False, episodes=20, seed=3, shield=0.0,
              trace=0)
    assert r["traces"], "no wingman lost in a zone: pick another seed"
    assert all(len(t.get("plan_cos_sin_ttc", [])) == n_plan for t in r["traces"])


def test_plan_following_splits_early_wingmen_and_refuses_runs_without_the_planner():
    ref = ROOT / "runs" / "reference"
    cmd = [sys.executable, str(ROOT / "scripts" / "plan_following.py"), str(ref / "masac-ca-plan"), "--wingmen", "2", "--episodes", "6"]
    (line,) = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=True).stdout.strip().splitlines()
    out = json.loads(line)
    assert out["wingmen"] == 2 and out["episodes"] == 6
    steps = out["early"]["steps"] + out["not_early"]["steps"]
    assert out["early"]["steps"] > 0 and out["not_early"]["steps"] > 0 and steps <= 6 * 2 * 2000
    for part in ("early", "not_early"):
        assert 0 <= out[part]["off_ahead"] <= 1 and -1 <= out[part]["toward_plan"] <= 1 and -1 <= out[part]["accel"] <= 1
    assert out["not_early"]["toward_plan"] > 0  # wingmen that are not early turn toward the planner's side
    bad = subprocess.run([sys.executable, str(ROOT / "scripts" / "plan_following.py"), str(ref / "masac-ca")],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and bad.stderr.strip().splitlines() == [
        f"error: {ref / 'masac-ca'}: observation 'relative-tgo' has no planner columns"]

