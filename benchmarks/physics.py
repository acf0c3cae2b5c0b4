"""Time the physics prior against the frozen reference (the first implementation).

    python benchmarks/physics.py                 # 2 threads, float32, batch 1/10/256
    python benchmarks/physics.py --threads 1 --rounds 9
    python benchmarks/physics.py --attitude      # + Heun vs Euler attitude on a JSBSim flight

Each case alternates the fast and the reference code over `--rounds` rounds and keeps the
fastest round of each (other processes on a shared machine only ever add time), so the
ratio is measured under the same conditions. The reference is `ReferencePrior` and
`reference_kinematic_step` of tests/test_physics.py, a plain transcription of the code
before the rewrite (the tests pin the fast code to it).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench_timing import interleaved_s  # noqa: E402  (benchmarks/, the script's folder)

from tests.test_physics import (  # noqa: E402  (the repo root must be on the path first)
    DT,
    ReferencePrior,
    _cfg_plain,
    _manoeuvre,
    _wide_batch,
    reference_kinematic_step,
)
from ustar.physics import C172Prior, kinematic_step, rk4_step  # noqa: E402


def per_call_us(fns: dict[str, Callable[[], object]], rounds: int,
                budget_s: float = 0.05) -> dict[str, float]:
    """Fastest-round mean time per call [us] of each function, rounds interleaved."""
    return {k: v * 1e6 for k, v in interleaved_s(fns, rounds, budget_s, warmup=3,
                                                max_calls=2000).items()}


def cases(batch: int) -> dict[str, tuple[Callable[[], object], Callable[[], object]]]:
    """Case -> (reference call, fast call) at `batch`, float32."""
    cfg = _cfg_plain()
    fast, ref = C172Prior(**cfg), ReferencePrior(cfg, torch.float32)
    learn = C172Prior(**_cfg_plain(trainable=True))
    coeff = learn.coefficients.detach().clone().requires_grad_()
    ref_learn = ReferencePrior(cfg, torch.float32, coefficients=coeff)
    x, c, w = _wide_batch(batch, torch.float32)
    xg = x.clone().requires_grad_()
    nxt = x[:, :6] * 1.001

    def backward(f: Callable[..., torch.Tensor]) -> None:
        f(xg, c, w).square().sum().backward()

    return {
        "forward": (lambda: ref(x, c, w), lambda: fast(x, c, w)),
        "forward+backward (grad to state)": (lambda: backward(ref), lambda: backward(fast)),
        "forward+backward, trainable": (lambda: backward(ref_learn), lambda: backward(learn)),
        "rk4_step": (lambda: rk4_step(ref, x, c, w, DT), lambda: rk4_step(fast, x, c, w, DT)),
        "kinematic_step (heun)": (lambda: reference_kinematic_step(x, nxt, DT),
                                  lambda: kinematic_step(x, nxt, DT)),
    }


def timing_table(rounds: int) -> list[tuple[str, int, float, float]]:
    """(case, batch, reference us, fast us) for forward, forward+backward, rk4, kinematics."""
    rows = []
    for batch in (1, 10, 256):
        for case, (before, after) in cases(batch).items():
            t = per_call_us({"before": before, "after": after}, rounds)
            rows.append((case, batch, t["before"], t["after"]))
    return rows


def attitude_schemes() -> None:
    """One-step attitude error of kinematic_step on a JSBSim flight, given the true d'."""
    prior = C172Prior(**_cfg_plain()).double()
    with tempfile.TemporaryDirectory() as tmp:
        flight = _manoeuvre(Path(tmp), prior, seconds=10.0)
    x = torch.as_tensor(flight["states"], dtype=torch.float64)
    print("\nOne-step attitude error vs JSBSim (10 s manoeuvre, 500 steps), rad:")
    print("| scheme | phi max | theta max | psi max | RMS (all) | position max [m] |")
    print("|---|---|---|---|---|---|")
    for scheme in ("heun", "euler"):
        one = kinematic_step(x[:-1], x[1:, :6], DT, attitude_scheme=scheme)
        err = (one[:, 6:9] - x[1:, 6:9]).abs()
        pos = (one[:, 9:12] - x[1:, 9:12]).abs().max()
        print(f"| {scheme} | {err[:, 0].max():.2e} | {err[:, 1].max():.2e} | "
              f"{err[:, 2].max():.2e} | {err.square().mean().sqrt():.2e} | {pos:.2e} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--attitude", action="store_true",
                        help="also compare the attitude schemes on a JSBSim flight")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, float32, "
          f"best of {args.rounds} interleaved rounds; us per call")
    print("| case | batch | before | after | speed-up |")
    print("|---|---|---|---|---|")
    for case, batch, before, after in timing_table(args.rounds):
        print(f"| {case} | {batch} | {before:.0f} | {after:.0f} | {before / after:.1f}x |")
    if args.attitude:
        attitude_schemes()


if __name__ == "__main__":
    main()
