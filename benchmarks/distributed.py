"""Throughput of training with 0, 1 and 2 Ray rollout workers, and Ray's start-up time.

    python benchmarks/distributed.py            # readable lines, then the JSON on the last line
    python benchmarks/distributed.py --json     # only the JSON object (one line)
    python benchmarks/distributed.py --quick    # smoke test: small networks, short windows

For each worker count it trains the default config (MASAC-CA, 1 leader + 1 wingman, one
update per env step) in a temporary run directory for `--budget` s after a warm-up
(learning started, first fragments in) and counts env steps and learner updates in that
window; `--repeats` windows per mode, interleaved (0, 1, 2, 0, 1, 2, ...) so that drift on a
noisy machine hits every mode alike; the MEDIAN is reported. `--workers 0` is the
in-process loop of `swarmctl train --workers 0`; N >= 1 the Ray loop of `--workers N` on a
local Ray started by the benchmark (`ray_startup_s`: `ray.init`; `workers_startup_s`: the
actors up and ready). Workers on the learner's node answer through shared memory
(`transport` "shm"); `--set distributed.transport=ray` times Ray's own transport instead.

* updates_per_s[N], env_steps_per_s[N]: medians over the windows;
* learner_ratio[N] = updates_per_s[N] / updates_per_s[0]: the learner must not starve with
  workers (target >= 0.9 at the same update-to-data ratio);
* policy_lag_mean[N]: weight versions a fragment was behind when inserted.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine_info, rounded  # noqa: E402

from swarmctl.config import load_config  # noqa: E402
from swarmctl.training import Trainer, resolve_algo, torch_threads  # noqa: E402


def window(n_workers: int, budget: float, warmup: float, sets: list[str], pool_cache: dict, address: str | None = None) -> dict:
    """Train for warmup + budget s with `n_workers` workers; rates over the last `budget` s."""
    cfg = resolve_algo(load_config(None, sets + ["train.episodes=100000"]), "masac-ca")
    with tempfile.TemporaryDirectory() as tmp:
        tr = Trainer.create(cfg, Path(tmp) / "run")
        pool = None
        if n_workers:
            from swarmctl.actors.pool import WorkerPool

            t0 = time.perf_counter()
            pool = WorkerPool(cfg, n_workers, address=address)
            pool_cache.setdefault(n_workers, []).append({"ray": pool.startup_time, "workers": pool.spawn_time, "total": time.perf_counter() - t0,
                                                         "transport": pool.transport})
        marks: dict[str, tuple] = {}
        t_start = time.perf_counter()

        def should_stop() -> bool:
            now = time.perf_counter() - t_start
            if "a" not in marks and now >= warmup and tr.updates > 0:
                marks["a"] = (now, tr.updates, tr.env_steps)
            if "a" in marks and now >= marks["a"][0] + budget:
                marks["b"] = (now, tr.updates, tr.env_steps)
                return True
            return False

        try:
            tr.run(should_stop=should_stop, pool=pool)
        finally:
            if pool is not None:
                pool.shutdown(ray_too=True)
        (ta, ua, sa), (tb, ub, sb) = marks["a"], marks["b"]
        lag = None
        if n_workers:
            import h5py

            with h5py.File(Path(tmp) / "run" / "run.h5", "r") as f:
                lag = float(f["fragments/lag"][...].mean())
        return {"updates_per_s": (ub - ua) / (tb - ta), "env_steps_per_s": (sb - sa) / (tb - ta), "lag": lag}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print only the JSON object")
    ap.add_argument("--quick", action="store_true", help="smoke test: small networks, short windows")
    ap.add_argument("--budget", type=float, default=None, help="s per measured window (default 20; quick 2)")
    ap.add_argument("--repeats", type=int, default=None, help="windows per mode (default 3; quick 1)")
    ap.add_argument("--workers", default="0,1,2", help="worker counts to compare (0 must be first)")
    ap.add_argument("--address", default=None, help="join this Ray cluster (e.g. one from `ray start --head`)")
    ap.add_argument("--updates-per-step", type=float, default=1.0, help="update-to-data ratio (train.updates_per_step)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="config override, as `swarmctl train --set` (repeatable), e.g. distributed.fragment_steps=25")
    args = ap.parse_args()
    budget = args.budget or (2.0 if args.quick else 20.0)
    repeats = args.repeats or (1 if args.quick else 3)
    warmup = 1.0 if args.quick else 5.0
    sets = ["sac.hidden=[32, 32]", "sac.batch_size=32"] if args.quick else []
    sets.append(f"train.updates_per_step={args.updates_per_step}")
    sets += args.sets
    modes = [int(x) for x in args.workers.split(",")]
    threads = torch_threads()
    machine = machine_info()  # before timing: load_avg shows other jobs
    results: dict[int, list[dict]] = {n: [] for n in modes}
    startup: dict[int, list[dict]] = {}
    for _ in range(repeats):
        for n in modes:
            r = window(n, budget, warmup, sets, startup, args.address)
            results[n].append(r)
            if not args.json:
                print(f"workers {n}: {r['updates_per_s']:.1f} updates/s, {r['env_steps_per_s']:.1f} env steps/s", flush=True)
    med = {n: {k: statistics.median(r[k] for r in results[n]) for k in ("updates_per_s", "env_steps_per_s")} for n in modes}
    base = med[modes[0]]["updates_per_s"]
    out = {
        "benchmark": "distributed",
        "config": f"default (MASAC-CA, 1+1, updates_per_step {args.updates_per_step:g})" + (" with 32-32 networks (quick)" if args.quick else ""),
        "address": args.address, "overrides": args.sets,
        "budget_s": budget, "repeats": repeats, "torch_threads": threads,
        "updates_per_s": {str(n): med[n]["updates_per_s"] for n in modes},
        "env_steps_per_s": {str(n): med[n]["env_steps_per_s"] for n in modes},
        "learner_ratio": {str(n): med[n]["updates_per_s"] / base for n in modes},
        "policy_lag_mean": {str(n): statistics.median(r["lag"] for r in results[n]) for n in modes if n},
        "ray_startup_s": statistics.median(s["ray"] for v in startup.values() for s in v) if startup else None,
        "workers_startup_s": {str(n): statistics.median(s["workers"] for s in v) for n, v in startup.items()},
        "transport": {str(n): sorted({s["transport"] for s in v}) for n, v in startup.items()},
        "runs": {str(n): results[n] for n in modes},
        "machine": machine,
    }
    print(json.dumps(rounded(out)))


if __name__ == "__main__":
    main()
