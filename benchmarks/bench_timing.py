"""The benchmarks' one timing loop: candidates timed in interleaved rounds, best round kept.

Interleaving makes a ratio between candidates fair on a shared machine (load changes hit
every candidate of a round alike); the fastest round is the least disturbed one.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

import torch


def synced(device: torch.device) -> float:
    """The clock, once `device` has finished what was queued (CUDA runs asynchronously)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    return time.perf_counter()


def device_or_exit(name: str, script: str) -> torch.device:
    """`name` as a device; exits with status 2 and one line where torch sees no CUDA GPU."""
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        print(f"{script}: --device {name}: torch sees no CUDA GPU on this machine; use "
              "--device cpu", file=sys.stderr)
        raise SystemExit(2)
    return device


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
