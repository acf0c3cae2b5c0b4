"""One-step PICP95 and calibration error per state group, raw and calibrated, over seeds.

Reads each run's evaluation metrics below a sweep (``<run>/<eval>/metrics.json``; ``--eval``
names the evaluation folder, e.g. ``eval_c172x_seed7/subset=test`` for a fresh dataset) and
prints a markdown table: mean ± SD [95 % Student t interval] over the runs (the training
seeds; the test episodes are fixed), for every subset and group found.

    python docs/results_data/calibration_seeds.py SWEEP --variant E5 [--eval eval] [--label own]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ustar.eval.stats import seed_summary

GROUPS = ("dynamic", "velocity", "rates", "attitude", "position")
SUBSETS = ("test", "ood_wind", "ood_param", "ood_delay")
COLUMNS = ("picp95", "picp95_cal", "calibration_error", "calibration_error_cal")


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
    a = ap.parse_args()
    runs = []
    for f in sorted(a.sweep.glob(f"*/{a.eval}/metrics.json")):
        m = json.loads(f.read_text())
        if m.get("run/name") == a.variant:
            runs.append(m)
    seeds = sorted(int(m["run/seed"]) for m in runs)
    print(f"{a.variant}, {len(runs)} runs (seeds {', '.join(map(str, seeds))}), "
          f"evaluation folder `{a.eval}`\n")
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


if __name__ == "__main__":
    main()
