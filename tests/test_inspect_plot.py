"""`swarmctl inspect`, `plot` and `compare` on runs made by `swarmctl train` and `eval`
(real CLI, real run.h5; figures checked by the data their artists carry)."""

from __future__ import annotations

import json
import shutil
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from swarmctl import plots
from swarmctl.cli import app

SMALL = ["sac.hidden=[32, 32]", "sac.batch_size=32", "train.learning_starts=32", "env.max_steps=80"]
SETS = [x for s in SMALL for x in ("--set", s)]
runner = CliRunner()


def cli(*args):
    return runner.invoke(app, list(args))


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> list[Path]:
    base = tmp_path_factory.mktemp("runs")
    out = []
    for seed in (0, 1):
        run = base / f"s{seed}"
        assert cli("train", "--episodes", "5", "--seed", str(seed), "--run", str(run), *SETS).exit_code == 0
        r = cli("eval", "--run", str(run), "--episodes", "10", "--obstacles", "1..3", "--dt", "0.5", "--label", "sweep")
        assert r.exit_code == 0, r.output
        out.append(run)
    return out


def one_line_error(result, needle):
    assert result.exit_code == 2, result.output
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and needle in errors[0], result.output


def test_inspect_json_matches_the_run_file(runs):
    r = cli("inspect", str(runs[0]), "--json", "--bins", "5")
    assert r.exit_code == 0, r.output
    info = json.loads(r.stdout)
    with h5py.File(runs[0] / "run.h5", "r") as f:
        success = f["episodes/success"][...]
        assert info["progress"]["episodes"] == len(success) == 5
        assert info["replay"]["committed"] == f["replay"].attrs["committed"]
    assert [b["success"] for b in info["progress"]["bins"]] == [float(x) for x in success]
    assert {c["name"] for c in info["checkpoints"]} == {"latest", "best"}
    assert info["evals"]["sweep"]["attrs"]["episodes"] == 10
    assert info["config"]["wingmen"] == 1 and info["algo"] == "masac-ca"
    assert info["config"]["critic_norm"] is True and info["config"]["policy_avg_tau"] == 0.001  # the defaults
    tables = cli("inspect", str(runs[0] / "run.h5"))  # the rich tables, from the file itself
    assert tables.exit_code == 0 and "layer-normalised" in tables.stdout


def test_inspect_progress_counts_come_from_the_final_counters(runs, tmp_path):
    run = tmp_path / "copy"
    shutil.copytree(runs[0], run)
    with h5py.File(run / "run.h5", "r") as f:
        last_updates, final = int(f["episodes/updates"][-1]), int(f["counters"].attrs["updates"])
    assert json.loads(cli("inspect", str(run), "--json").stdout)["progress"]["updates"] == final
    with h5py.File(run / "run.h5", "r+") as f:  # a learner that went on updating after the last episode
        f["counters"].attrs["updates"] = last_updates + 2
    assert json.loads(cli("inspect", str(run), "--json").stdout)["progress"]["updates"] == last_updates + 2
    with h5py.File(run / "run.h5", "r+") as f:  # counters from before the last episode: the record wins
        f["counters"].attrs["episodes"] = 4
    assert json.loads(cli("inspect", str(run), "--json").stdout)["progress"]["updates"] == last_updates


def test_inspect_a_live_run_and_a_killed_one(tmp_path):
    run = tmp_path / "live"
    cmd = [sys.executable, "-m", "swarmctl", "train", "--episodes", "300", "--run", str(run), *SETS]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env={**os.environ, "OMP_NUM_THREADS": "1"})
    try:
        deadline, seen = time.time() + 120, 0
        while time.time() < deadline and seen < 3:
            if (run / "run.h5").exists():
                r = cli("inspect", str(run), "--json")
                assert r.exit_code == 0, r.output  # while the trainer writes
                seen = json.loads(r.stdout)["progress"]["episodes"]
            time.sleep(0.5)
        assert seen >= 3
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    r = cli("inspect", str(run), "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["progress"]["episodes"] >= seen


def test_inspect_refuses_what_is_not_a_run(tmp_path, runs):
    one_line_error(cli("inspect", str(tmp_path / "missing")), "does not exist")
    text = tmp_path / "notes.h5"
    text.write_text("hello")
    one_line_error(cli("inspect", str(text)), "not a readable HDF5")
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.arange(3)
    one_line_error(cli("inspect", str(other)), "not a swarmctl run")
    truncated = tmp_path / "truncated.h5"
    data = (runs[0] / "run.h5").read_bytes()
    truncated.write_bytes(data[: len(data) // 3])
    one_line_error(cli("inspect", str(truncated)), str(truncated))


def test_plot_curves_carry_the_mean_and_band_of_the_runs(runs, tmp_path):
    fig = plots.plot_curves(runs, window=2)
    rets = []
    for run in runs:
        with h5py.File(run / "run.h5", "r") as f:
            rets.append(f["episodes/return_wingmen"][...])
    ma = np.stack([plots.moving_average(r, 2) for r in rets])
    np.testing.assert_allclose(fig.axes[1].lines[0].get_ydata(), ma.mean(0))
    band = fig.axes[1].collections[0].get_paths()[0].vertices[:, 1]
    np.testing.assert_allclose(band.max(), (ma.mean(0) + ma.std(0)).max())
    np.testing.assert_allclose(plots.moving_average(np.array([1.0, 3.0, 5.0]), 2), [1.0, 2.0, 4.0])
    out = tmp_path / "curves.png"
    assert cli("plot", *map(str, runs), "--kind", "curves", "--out", str(out), "--window", "2").exit_code == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_trajectory_coordination_and_sweep_show_the_stored_data(runs, tmp_path):
    with h5py.File(runs[0] / "run.h5", "r") as f:
        cell = f["eval/sweep/w1-o2"]
        steps = int(cell["steps"][0])
        pos = cell["trajectory/pos"][: steps + 1, 0]
        speed = cell["trajectory/speed"][: steps + 1, 0]
        cells = json.loads(f["eval/sweep"].attrs["summary_json"])
    fig = plots.plot_trajectory(runs[0], label="sweep", cell="w1-o2", episode=0)
    np.testing.assert_allclose(fig.axes[0].lines[0].get_xydata(), pos[:, 0])  # the leader's path
    assert len(fig.axes[0].patches) == 2  # two zones
    fig = plots.plot_coordination(runs[0], label="sweep", cell="w1-o2", episode=0)
    np.testing.assert_allclose(fig.axes[1].lines[1].get_ydata(), speed[:, 1])
    np.testing.assert_allclose(fig.axes[2].lines[0].get_ydata(), np.linalg.norm(pos[:, 1] - pos[:, 0], axis=-1))
    fig = plots.plot_sweep(runs, label="sweep")
    np.testing.assert_array_equal(fig.axes[0].lines[0].get_ydata(), [c["collisions"] for c in cells])
    np.testing.assert_array_equal(fig.axes[1].lines[0].get_xdata(), [1, 2, 3])
    for kind in ("trajectory", "coordination", "sweep"):
        out = tmp_path / f"{kind}.png"
        r = cli("plot", str(runs[0]), "--kind", kind, "--out", str(out))
        assert r.exit_code == 0, r.output
        assert out.stat().st_size > 1000


def test_plot_bad_input(runs, tmp_path):
    one_line_error(cli("plot", str(runs[0]), "--kind", "pie", "--out", str(tmp_path / "a.png")), "--kind")
    one_line_error(cli("plot", str(runs[0]), "--kind", "trajectory", "--cell", "w9-o9", "--out", str(tmp_path / "a.png")), "w9-o9")
    one_line_error(cli("plot", str(runs[0]), "--out", str(tmp_path / "a.txt")), ".png")
    blocker = tmp_path / "file"
    blocker.write_text("x")
    one_line_error(cli("plot", str(runs[0]), "--out", str(blocker / "a.png")), "cannot write")


def test_compare_puts_runs_side_by_side(runs, tmp_path):
    r = cli("compare", *map(str, runs), "--json")
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    assert [d["run"] for d in data] == [str(p) for p in runs] and all(d["label"] == "sweep" for d in data)
    with h5py.File(runs[1] / "run.h5", "r") as f:
        assert data[1]["cells"] == json.loads(f["eval/sweep"].attrs["summary_json"])
    table = cli("compare", *map(str, runs))
    assert table.exit_code == 0
    rows = [line for line in table.output.splitlines() if "] " in line and "%" in line]
    n_cells = len(data[0]["cells"])
    assert len(rows) == n_cells * len(runs)  # one row per cell and run
    assert max(len(line) for line in table.output.splitlines()) <= 80  # readable on a plain terminal
    bare = tmp_path / "bare"
    assert cli("train", "--episodes", "1", "--run", str(bare), *SETS).exit_code == 0
    one_line_error(cli("compare", str(runs[0]), str(bare)), "no stored evaluation")
