"""The matrix-product floor of one learner update: what `benchmarks/learner.py` compares against.

One update is profiled (`torch.profiler`, shapes recorded) to list every batched matrix
product it runs, forward and backward (`aten::bmm`, `aten::baddbmm`, `aten::mm`,
`aten::addmm`); those products alone, on contiguous random operands of the same shapes and
the same thread count, are then timed. No update can be faster than its own products on
this CPU, so `floor_updates_per_s` bounds the learner's rate from above, and
`gflop_per_update` / time gives the matmul throughput the CPU reaches at these shapes.
"""

from __future__ import annotations

from typing import Any, Callable

import torch

MATMULS = ("aten::bmm", "aten::baddbmm", "aten::mm", "aten::addmm")


def update_products(step: Callable[[], Any]) -> list[tuple[tuple[int, ...], tuple[int, ...]]]:
    """The (a, b) operand shapes of every matrix product `step()` runs, in order.

    a is (E, M, K) or (M, K), b (E, K, N) or (K, N); the bias of baddbmm / addmm is dropped
    (it costs an add, not a product). Products nested in another product are counted once.
    """
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
        step()
    out = []
    for ev in prof.events():
        if ev.name not in MATMULS:
            continue
        parent, nested = ev.cpu_parent, False
        while parent is not None:
            nested |= parent.name in MATMULS
            parent = parent.cpu_parent
        if nested:
            continue
        shapes = [tuple(s) for s in ev.input_shapes if s]
        a, b = shapes[-2], shapes[-1]  # (bias,) a, b
        out.append((a, b))
    return out


def gflop(products: list[tuple[tuple[int, ...], tuple[int, ...]]]) -> float:
    """Floating-point operations of the products (2 M K N per matrix), in GFLOP."""
    total = 0
    for a, b in products:
        e = a[0] if len(a) == 3 else 1
        total += 2 * e * a[-2] * a[-1] * b[-1]
    return total / 1e9


def products_step(products: list[tuple[tuple[int, ...], tuple[int, ...]]], seed: int = 0) -> Callable[[], None]:
    """A step() running exactly these products on fixed random operands (outputs allocated
    fresh, as in an update)."""
    gen = torch.Generator().manual_seed(seed)
    ops = [(torch.randn(a, generator=gen), torch.randn(b, generator=gen)) for a, b in products]

    def step() -> None:
        for a, b in ops:
            torch.bmm(a, b) if a.dim() == 3 else torch.mm(a, b)

    return step
