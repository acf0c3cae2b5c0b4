"""One-step PICP95 and calibration error per state group, raw and calibrated, over seeds.

Reads each run's evaluation metrics below a sweep (``<run>/<eval>/metrics.json``; ``--eval``
names the evaluation folder, e.g. ``eval_c172x_seed7/subset=test`` for a fresh dataset) and
prints a markdown table: mean ± SD [95 % Student t interval] over the runs (the training
seeds; the test episodes are fixed), for every subset and group found.

    python docs/results_data/calibration_seeds.py SWEEP --variant E5 [--eval eval] [--label own]

``--rollout`` prints the rollout intervals instead (`rollout_picp95[_cal]@h/<group>`, the
sampled evaluation's keys; docs/uncertainty.md "Rollout uncertainty") at each horizon.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ustar.eval.stats import seed_summary

GROUPS = ("dynamic", "velocity", "rates", "attitude", "position")
SUBSETS = ("test", "ood_wind", "ood_param", "ood_delay")
COLUMNS = ("picp95", "picp95_cal", "calibration_error", "calibration_error_cal")
ROLLOUT_GROUPS = ("velocity", "position", "dynamic")
HORIZONS = ("1s", "2s", "5s", "20s")


def cell(values: list[float]) -> str:
    """Mean ± SD [t interval], three decimals; the mean alone for one value."""
    if len(values) < 2:
        return f"{values[0]:.3f}" if values else "–"
    x = seed_summary(values)
    return f"{x.mean:.3f} ± {x.sd:.3f} [{x.ci_low:.3f}, {x.ci_high:.3f}]"


def main() -> None:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep", type=Path)
    ap.add_argument("--variant", required=True, help="runs whose metrics name this variant")
    ap.add_argument("--eval", default="eval", help="evaluation folder below each run")
    ap.add_argument("--label", default="own", help="the data column's text")
    ap.add_argument("--rollout", action="store_true", help="the rollout intervals instead")
    a = ap.parse_args()
    runs = []
    for f in sorted(a.sweep.glob(f"*/{a.eval}/metrics.json")):
        m = json.loads(f.read_text())
        if m.get("run/name") == a.variant:
            runs.append(m)
    seeds = sorted(int(m["run/seed"]) for m in runs)
    print(f"{a.variant}, {len(runs)} runs (seeds {', '.join(map(str, seeds))}), "
          f"evaluation folder `{a.eval}`\n")
    if a.rollout:
        print_rollout(runs, a.label)
        return
    print("| data | subset | group | PICP95 raw | PICP95 calibrated | calibration error raw "
          "| calibrated |")
    print("|---|---|---|---|---|---|---|")
    for subset in SUBSETS:
        for group in GROUPS:
            cols = [[m[k] for m in runs if (k := f"{subset}/{c}/{group}") in m
                     and m[k] is not None] for c in COLUMNS]
            if not any(cols):
                continue
            print(f"| {a.label} | {subset} | {group} | " + " | ".join(cell(v) for v in cols)
                  + " |")


def print_rollout(runs: list[dict], label: str) -> None:
    """Rollout PICP95 raw / calibrated per subset, group and horizon."""
    print("| data | subset | group | " + " | ".join(f"PICP95 at {h}, raw / calibrated"
                                                     for h in HORIZONS) + " |")
    print("|---|---|---|" + "---|" * len(HORIZONS))
    for subset in SUBSETS:
        for group in ROLLOUT_GROUPS:
            out = []
            for h in HORIZONS:
                raw, cal = ([m[k] for m in runs if (k := f"{subset}/rollout_picp95{t}@{h}/{group}")
                             in m and m[k] is not None] for t in ("", "_cal"))
                out.append(f"{short(raw)} / {cell(cal)}")
            if any(o != "– / –" for o in out):
                print(f"| {label} | {subset} | {group} | " + " | ".join(out) + " |")


def short(values: list[float]) -> str:
    """The mean alone, three decimals."""
    return f"{sum(values) / len(values):.3f}" if values else "–"


if __name__ == "__main__":
    main()
