"""Helpers shared by the benchmark scripts: medians, compact JSON, machine facts."""

from __future__ import annotations

import gc
import os
import platform
import statistics
import time
from typing import Any, Callable, TypeVar

import numpy as np

T = TypeVar("T")


def summarize(rates: list[float]) -> dict[str, Any]:
    """Median, range and relative inter-quartile range of repeated rate measurements."""
    q = np.percentile(rates, [25, 75]) if len(rates) > 1 else [rates[0], rates[0]]
    med = statistics.median(rates)
    return {"median": med, "min": min(rates), "max": max(rates), "iqr_rel": float((q[1] - q[0]) / med) if med else 0.0}


def verdict(ok: bool) -> str:
    """A target's verdict as rich markup: green MET or red NOT MET."""
    return "[green]MET[/green]" if ok else "[red]NOT MET[/red]"


def rounded(obj: Any, digits: int = 6) -> Any:
    """obj with every float rounded to `digits` significant digits (for a compact JSON)."""
    if isinstance(obj, float):
        return float(f"{obj:.{digits}g}")
    if isinstance(obj, dict):
        return {k: rounded(v, digits) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [rounded(v, digits) for v in obj]
    return obj


def usable_cpus() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def machine_info() -> dict[str, Any]:
    """Facts about the machine a benchmark ran on."""
    return {
        "cpu_count": os.cpu_count(),
        "cpus_usable": usable_cpus(),
        "load_avg_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
    }


def timed(run: Callable[[float], T], budget: float) -> T:
    """run(budget), with the garbage collector paused (as `timeit` does); returns what run returns."""
    gc.collect()
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        return run(budget)
    finally:
        if was_enabled:
            gc.enable()


def time_boxed(step: Callable[[], Any]) -> Callable[[float], tuple[int, float]]:
    """A run(budget) calling step() until `budget` seconds have passed (at least once);
    it returns (calls, seconds)."""

    def run(budget: float) -> tuple[int, float]:
        clock = time.perf_counter
        n = 0
        t0 = clock()
        while True:
            step()
            n += 1
            elapsed = clock() - t0
            if elapsed >= budget:
                return n, elapsed

    return run
