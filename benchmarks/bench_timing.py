"""The benchmarks' one timing loop: candidates timed in interleaved rounds, best round kept.

Interleaving makes a ratio between candidates fair on a shared machine (load changes hit
every candidate of a round alike); the fastest round is the least disturbed one.
"""

from __future__ import annotations

import time
from collections.abc import Callable


def interleaved_s(fns: dict[str, Callable[[], object]], rounds: int, budget_s: float,
                  warmup: int = 5, max_calls: int = 1000) -> dict[str, float]:
    """Fastest-round mean time per call [s] of each function.

    Each function is warmed up (`warmup` calls: TorchScript and onnxruntime profile their
    first calls), then one call sizes its rounds to about `budget_s` (3 to `max_calls` calls).
    """
    calls = {}
    for name, fn in fns.items():
        for _ in range(warmup):
            fn()
        t0 = time.perf_counter()
        fn()
        calls[name] = max(3, min(max_calls, int(budget_s / max(time.perf_counter() - t0, 1e-6))))
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(rounds):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(calls[name]):
                fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / calls[name])
    return best
