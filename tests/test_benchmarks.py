"""The benchmark scripts run and print their JSON contract (their figures are not asserted)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from tests.helpers import D

ROOT = Path(__file__).resolve().parents[1]


def quick_json(script: str, *extra: str) -> dict:
    """Run benchmarks/<script> --json --quick (one torch thread) and parse its last line."""
    proc = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / script), "--json", "--quick", *extra],
        capture_output=True, text=True, timeout=300, cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_env_benchmark_quick_prints_json_contract():
    out = quick_json("env.py")
    assert out["uav_steps_per_s_1024"] > 0 and out["speedup_vs_loop_1024"] > 0
    combos = {(r["n_envs"], r["wingmen"], r["obstacles"]) for r in out["results"]}
    assert combos == {(n, w, o) for n in (1, 64, 1024) for w in (1, 4) for o in (1, 10)}
    assert out["memory"]["linear"] is True


def test_learner_benchmark_quick_prints_json_contract():
    # --no-compile: each cold torch.compile is 30-45 s of the suite, and tests/test_fused_update.py
    # already compiles the update (and checks it against the fused one)
    out = quick_json("learner.py", "--no-compile", "--repeats", "1", "--budget", "0.1")
    rates = (
        "joint_updates_per_s", "update_only_per_s", "naive_updates_per_s", "speedup_vs_naive",
        "joint_updates_per_s_4_wingmen", "update_only_per_s_4_wingmen", "naive_updates_per_s_4_wingmen",
        "speedup_vs_naive_4_wingmen", "matmul_floor_updates_per_s", "matmul_gflop_per_s",
        "joint_updates_per_s_autograd", "speedup_vs_autograd", "joint_updates_per_s_autograd_4_wingmen",
        "joint_updates_per_s_bf16", "joint_updates_per_s_plain_critics",
    )
    for key in rates:
        assert isinstance(out[key], (int, float)) and out[key] > 0, key
    assert out["compile_s"] == {} and not [key for key in out if "compiled" in key]
    for key in ("meets_updates_target", "meets_speedup_target", "meets_speedup_target_4_wingmen"):
        assert isinstance(out[key], bool), key
    assert out["torch_threads"] >= 1 and out["batch_size"] == 128 and out["repeats"] == 1 and out["budget_s"] == 0.1
    assert out["statistic"] == "median" and out["quick"] is True and "machine" in out
    assert [(r["wingmen"], r["naive_agents"]) for r in out["results"]] == [(1, 2), (4, 5)]
    # the products of one joint update at 1 + 1, counted from the profile: Q0/Q1, V, target V
    # and actor forward (5 stacks x 3 layers) and their backward passes; about 0.6 GFLOP
    assert out["results"][0]["matmul_products"] >= 15 and 0.4 < out["gflop_per_update"] < 0.9
    assert out["observation_dim"] == D
    assert out["backward"] == "fused"  # the default update; the autograd reference is timed beside it


def test_distributed_benchmark_quick_prints_json_contract():
    out = quick_json("distributed.py", "--budget", "0.5", "--workers", "0,2")  # one Ray start, not two
    for key in ("updates_per_s", "env_steps_per_s", "learner_ratio"):
        assert set(out[key]) == {"0", "2"} and all(v > 0 for v in out[key].values()), key
    assert out["learner_ratio"]["0"] == 1.0 and out["budget_s"] == 0.5
    assert out["ray_startup_s"] > 0 and set(out["workers_startup_s"]) == {"2"}
    assert out["transport"] == {"2": ["shm"]}  # a local Ray: shared memory


def test_eval_benchmark_quick_prints_json_contract():
    out = quick_json("eval.py", "--episodes", "1")
    assert set(out["wingmen"]) == {"1", "4"}
    for r in out["wingmen"].values():
        assert r["batched_s"] > 0 and r["loop_s"] > 0 and r["speedup"] > 0
