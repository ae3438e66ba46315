"""The diagnostic scripts under scripts/: they run, and do what their docstrings say."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import make_env, scenario

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

from heuristic_wingman import heuristic_wingmen  # noqa: E402

# A leader flying straight east to the goal; the wingman starts 1.1 km behind and south of
# its slot (300 m east of the leader), heading north at 400 m/s; the zone is out of the way.
CHASE = scenario(
    leader={"x": 2000.0, "y": 4000.0, "heading": 0.0, "speed": 150.0},
    wingmen=[{"x": 1500.0, "y": 3000.0, "heading": 1.5708, "speed": 400.0}],
    goal={"x": 6500.0, "y": 4000.0},
    obstacles=[{"x": 2000.0, "y": 7000.0, "radius": 200.0}],
)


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
    out = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "heuristic_wingman.py"), str(ROOT / "runs" / "reference" / "masac-ca"),
         "--episodes", "10", "--seed", "5"],
        capture_output=True, text=True, timeout=300, check=True,
    )
    rows = [json.loads(line) for line in out.stdout.splitlines()]
    assert [r["wingman"] for r in rows] == ["learned", "heuristic"]
    for r in rows:
        assert r["episodes"] == 10 and sum(r["outcomes"].values()) == 10
        assert 0.0 <= r["msr"] <= 1.0
    # the same leader flies the same episodes: its observation has no wingman in it, so its
    # collisions do not depend on which wingman flies with it
    assert rows[0]["outcomes"]["leader_collision"] == rows[1]["outcomes"]["leader_collision"]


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
    out = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "evaluate_checkpoint.py"), str(ROOT / "runs" / "reference" / "masac-ca"),
         "--episodes", "20", "--seed", "7", "--wingmen", "3", "--dt", "1"],
        capture_output=True, text=True, timeout=300, check=True,
    )
    r = json.loads(out.stdout)
    o, f = r["outcomes"], r["wingman_failures"]
    assert r["episodes"] == 20 and sum(o.values()) == 20
    # every episode whose leader arrived is a success or wingmen_late, and has 3 wingmen counted
    assert f["of"] == 3 * (o["success"] + o["wingmen_late"])
    failed = f["early"] + f["late"] + f["missed"] + f["lost"]
    assert o["wingmen_late"] <= failed <= 3 * o["wingmen_late"]


def test_results_best_seed_picks_on_the_validation_evaluation():
    from results import best_seed

    def run(table4, validation=None):
        evals = {"table4": {"cells": [{"msr": m, "fkr": 0.0} for m in table4]}}
        if validation is not None:
            evals["validation"] = {"cells": [{"msr": m, "fkr": 0.0} for m in validation]}
        return {"evals": evals}

    # seed 1 is best on the reported seed, seed 0 on the validation seed: the pick is seed 0
    assert best_seed({0: run([0.90, 0.90], [0.97, 0.95]), 1: run([0.99, 0.98], [0.93, 0.94])}) == 0
    # a group without validation evaluations everywhere falls back to Table 4
    assert best_seed({0: run([0.90, 0.90], [0.97, 0.95]), 1: run([0.99, 0.98])}) == 1
    assert best_seed({}) is None
