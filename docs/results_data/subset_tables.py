r"""Tables 5, 7 and 8 over training seeds: one variant across the subsets, seed means.

Reads each run's ``RUN/eval/metrics.json`` (the evaluation `train.py` ends with) and prints
markdown tables whose cells are the mean over the runs (training seeds) with the two-sided
95 % Student t interval over them (`ustar.eval.stats.seed_summary`; the test episodes are
fixed, so the interval says what a new training seed could change). ``--baseline RUN`` (the
deterministic prior E1) adds a table of the differences against it per subset, marked
"wins"/"loses" where the interval excludes 0.

    python docs/results_data/subset_tables.py T10/E5_seed{42,142,242,342,442} \
        --baseline T10/E1_seed42 [--csv OUT.csv]
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from ustar.eval.stats import SeedSummary, seed_summary

SUBSETS = ("test", "ood_wind", "ood_param", "ood_delay")
TABLES = {
    "Table 5: one-step and rollout": (
        ("one_step_rmse", "one-step [norm.]"), ("rmse_velocity_mps", "velocity [m/s]"),
        ("rmse_rates_radps", "rates [rad/s]"), ("rollout_pos_rmse_m", "rollout pos. [m]"),
        ("ms_rollout_pos_rmse_m", "multi-start pos. [m]"), ("rollout_rmse@20s", "20 s [norm.]"),
        ("diverged_episodes", "diverged")),
    "Table 7: rollout RMSE over [0, h] [norm.]": tuple(
        (f"rollout_rmse@{h}", f"{h}") for h in ("0.5s", "1s", "2s", "5s", "10s", "20s")),
    "Table 8: one-step uncertainty, all states (raw / calibrated on val)": (
        ("nll", "NLL"), ("picp95", "PICP95"), ("picp95_cal", "PICP95 cal."),
        ("mpiw95", "MPIW95"), ("mpiw95_cal", "MPIW95 cal."),
        ("calibration_error", "cal. error"), ("calibration_error_cal", "cal. error cal.")),
    "Table 8, dynamic states u..r (raw / calibrated on val)": (
        ("picp95/dynamic", "PICP95"), ("picp95_cal/dynamic", "PICP95 cal."),
        ("calibration_error/dynamic", "cal. error"),
        ("calibration_error_cal/dynamic", "cal. error cal.")),
}
# the baseline comparison: where the prior stands against the variant under shift
AGAINST = (("one_step_rmse", "one-step"), ("rollout_rmse@5s", "over 5 s"),
           ("rollout_rmse@20s", "over 20 s"), ("rollout_pos_rmse_m", "rollout pos. [m]"),
           ("ms_rollout_pos_rmse_m", "multi-start pos. [m]"))
GATED = ("u", "v", "w", "p", "q", "r")
GATE_ROWS = (("test/gate_mean_{}", "mean gate, test"),
             ("ood_wind/gate_mean_{}", "mean gate, ood_wind"),
             ("test/residual_fraction_{}", "residual fraction, test"),
             ("ood_wind/gate_spearman_wind_{}", "Spearman(gate, wind speed), ood_wind"))


def load(run: Path) -> dict:
    """The run's own evaluation metrics (RUN/eval/metrics.json)."""
    path = run / "eval" / "metrics.json"
    if not path.is_file():
        raise SystemExit(f"{path}: no evaluation; run `python eval.py run={run}` first")
    return json.loads(path.read_text())


def cell(s: SeedSummary) -> str:
    """'mean [low, high]' over seeds (the mean alone for one run)."""
    if s.n < 2:
        return f"{s.mean:.4g}"
    return f"{s.mean:.4g} [{s.ci_low:.4g}, {s.ci_high:.4g}]"


def main() -> None:
    """Print the tables; write every (subset, metric, seed mean, interval) as CSV."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+", help="run folders of one variant")
    ap.add_argument("--baseline", type=Path, default=None, help="a deterministic run (E1)")
    ap.add_argument("--gate", action="store_true", help="also the gate table (E5's Figure 13)")
    ap.add_argument("--csv", type=Path, default=None)
    a = ap.parse_args()
    runs = [load(r) for r in a.runs]
    rows = []
    print(f"{len(runs)} runs; cells: mean [95 % t interval over the runs' training seeds]\n")
    for title, keys in TABLES.items():
        print(f"**{title}**\n")
        print("| subset | " + " | ".join(label for _, label in keys) + " |")
        print("|---|" + "---|" * len(keys))
        for sub in SUBSETS:
            out = []
            for key, _ in keys:
                vals = [m[f"{sub}/{key}"] for m in runs if f"{sub}/{key}" in m]
                if not vals:
                    out.append("–")
                    continue
                s = seed_summary(vals)
                out.append(cell(s))
                rows.append([sub, key, s.n, s.mean, s.ci_low, s.ci_high])
            print(f"| {sub} | " + " | ".join(out) + " |")
        print()
    if a.gate:
        lam = [json.loads((r / "metrics.json").read_text())["gate/lambda"] for r in a.runs]
        print(f"**Gate** (final lambda {cell(seed_summary(lam))})\n")
        print("| | " + " | ".join(GATED) + " |")
        print("|---|" + "---|" * len(GATED))
        for pattern, label in GATE_ROWS:
            vals = [[m[pattern.format(x)] for m in runs if pattern.format(x) in m] for x in GATED]
            print(f"| {label} | "
                  + " | ".join(cell(seed_summary(v)) if v else "–" for v in vals) + " |")
        print()
    if a.baseline is not None:
        base = load(a.baseline)
        print("**Against the baseline run: variant - baseline, [t interval over seeds]**\n")
        print("| subset | " + " | ".join(label for _, label in AGAINST) + " |")
        print("|---|" + "---|" * len(AGAINST))
        for sub in SUBSETS:
            out = []
            for key, _ in AGAINST:
                k = f"{sub}/{key}"
                if k not in base:
                    out.append("–")
                    continue
                s = seed_summary([m[k] - base[k] for m in runs if k in m])
                verdict = (" wins" if s.ci_high < 0 else " loses" if s.ci_low > 0 else "")
                out.append(f"{s.mean:+.3g} [{s.ci_low:+.3g}, {s.ci_high:+.3g}]{verdict} "
                           f"(baseline {base[k]:.4g})")
                rows.append([sub, f"{key} - baseline", s.n, s.mean, s.ci_low, s.ci_high])
            print(f"| {sub} | " + " | ".join(out) + " |")
    if a.csv is not None:
        with open(a.csv, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["subset", "metric", "n", "mean", "ci_low", "ci_high"])
            w.writerows(rows)


if __name__ == "__main__":
    main()
