"""`swarmctl train --workers N` through the real CLI in subprocesses: a `ray start --head`
cluster joined with --address, SIGINT and SIGKILL of the driver with --resume, bad input."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from swarmctl.store.checkpoints import load_checkpoint
from swarmctl.store.runfile import RunFile
from tests.helpers import run_all

pytest.importorskip("ray")

SMALL = [
    "sac.hidden=[32, 32]", "sac.batch_size=32", "train.learning_starts=32", "env.max_steps=60",
    "train.checkpoint_every=2", "distributed.fragment_steps=10",
]
SETS = [x for s in SMALL for x in ("--set", s)]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "RAY_worker_niceness": "0"}


def swarmctl(*args, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "swarmctl", "train", *args], capture_output=True, text=True, timeout=timeout, env=ENV)


def episodes_of(run_dir: Path) -> dict:
    run = RunFile.open(run_dir / "run.h5")
    try:
        return {**run.episodes(), "_counters": dict(run.f["counters"].attrs)}
    finally:
        run.close()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def assert_one_line_error(result, needle: str) -> None:
    assert result.returncode == 2, (result.returncode, result.stderr[-2000:])
    lines = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and needle in lines[0], result.stderr
    assert "Traceback" not in result.stderr


def test_bad_worker_flags_are_one_line_errors_and_touch_nothing(tmp_path):
    run = tmp_path / "run"
    port = free_port()  # nobody listens there
    flags = [
        (("--workers", "-1"), "--workers"),
        (("--workers", "2", "--cpus-per-worker", "0"), "--cpus-per-worker"),
        (("--workers", "0", "--address", "auto"), "--address"),
        (("--workers", "2", "--address", f"127.0.0.1:{port}"), "nobody listens"),
        (("--workers", "2", "--address", "no-port-here"), "--address"),
    ]
    t0 = time.perf_counter()
    results = run_all([[sys.executable, "-m", "swarmctl", "train", *args, "--run", str(run)] for args, _ in flags], timeout=60)
    for result, (_, needle) in zip(results, flags, strict=True):
        assert_one_line_error(result, needle)
    assert time.perf_counter() - t0 < 60  # bounded, no hang
    assert not run.exists()


def stop_cluster(temp_dir: str) -> None:
    """Stop only the Ray cluster whose processes name `temp_dir` (`ray stop` would also kill
    every other Ray on the machine, e.g. a user's training)."""
    def ours() -> list[int]:
        pids = []
        for proc in Path("/proc").glob("[0-9]*"):
            try:
                if temp_dir.encode() in (proc / "cmdline").read_bytes():
                    pids.append(int(proc.name))
            except OSError:
                pass
        return pids

    for sig, wait in ((signal.SIGTERM, 10.0), (signal.SIGKILL, 5.0)):
        for pid in ours():
            try:
                os.kill(pid, sig)
            except OSError:
                pass
        deadline = time.time() + wait
        while ours() and time.time() < deadline:
            time.sleep(0.2)
    shutil.rmtree(temp_dir, ignore_errors=True)


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="stops its cluster through /proc")
def test_address_joins_a_ray_start_head_cluster(tmp_path):
    import tempfile

    ray_bin = shutil.which("ray") or str(Path(sys.executable).with_name("ray"))
    port = free_port()
    temp_dir = tempfile.mkdtemp(prefix="swarmctl-ray-", dir="/tmp")  # short: Ray's socket paths live under it
    start = subprocess.run(
        [ray_bin, "start", "--head", f"--port={port}", "--num-cpus=2", "--include-dashboard=false", "--disable-usage-stats",
         f"--temp-dir={temp_dir}"],
        capture_output=True, text=True, timeout=120, env=ENV,
    )
    assert start.returncode == 0, start.stderr[-2000:]
    try:
        run = tmp_path / "run"
        result = swarmctl("--workers", "2", "--address", f"127.0.0.1:{port}", "--episodes", "4", "--run", str(run), *SETS)
        assert result.returncode == 0, result.stderr[-3000:]
        eps = episodes_of(run)
        np.testing.assert_array_equal(eps["episode"], np.arange(4))
        assert eps["_counters"]["fragments"] > 0
        # workers the cluster has no room for (2 x 2 CPUs of 2): a bounded one-line error, and
        # the run folder this command made is gone, so the same command can be given again
        crowded = tmp_path / "crowded"
        result = swarmctl("--workers", "2", "--cpus-per-worker", "2", "--address", f"127.0.0.1:{port}", "--episodes", "4",
                          "--run", str(crowded), *SETS, "--set", "distributed.start_timeout=3")
        assert_one_line_error(result, "did not start within 3 s")
        assert not crowded.exists()
    finally:
        stop_cluster(temp_dir)


def _start_and_wait(run: Path, at_least: int, *, resume: bool = False) -> subprocess.Popen:
    """`swarmctl train --workers 2` of 400 episodes (or `--resume` of `run`) in the background,
    returned once its latest checkpoint holds `at_least` episodes."""
    cmd = [sys.executable, "-m", "swarmctl", "train", "--workers", "2", "--run", str(run)]
    cmd += ["--resume"] if resume else ["--episodes", "400", *SETS]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=ENV)
    ck = run / "checkpoints" / "latest.pt"
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if ck.exists():
            try:
                if load_checkpoint(ck)["counters"]["episodes"] >= at_least:
                    break
            except Exception:  # being replaced right now
                pass
        time.sleep(0.2)
    assert proc.poll() is None, proc.stderr.read()[-2000:]
    return proc


def test_sigint_stops_cleanly_a_killed_driver_resumes_and_every_episode_is_kept_once(tmp_path):
    """SIGINT: exit 130, a readable run and a checkpoint at its last episode; the resumed run's
    driver then dies by SIGKILL mid-run, and the next --resume finishes with none lost or twice."""
    run = tmp_path / "run"
    proc = _start_and_wait(run, at_least=3)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err
    done = episodes_of(run)
    n = len(done["episode"])
    assert 3 <= n < 400 and load_checkpoint(run / "checkpoints" / "latest.pt")["counters"]["episodes"] == n
    np.testing.assert_array_equal(done["episode"], np.arange(n))

    proc = _start_and_wait(run, at_least=n + 2, resume=True)  # continues to the run's 400
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    ck = load_checkpoint(run / "checkpoints" / "latest.pt")["counters"]
    assert ck["episodes"] >= n + 2
    result = swarmctl("--resume", "--run", str(run), "--workers", "2", "--episodes", str(ck["episodes"] + 3))
    assert result.returncode == 0, result.stderr[-2000:]
    eps = episodes_of(run)
    np.testing.assert_array_equal(eps["episode"], np.arange(ck["episodes"] + 3))  # none lost, none twice
    assert eps["_counters"]["transitions"] >= ck["transitions"]
