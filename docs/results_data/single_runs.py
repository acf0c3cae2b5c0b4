r"""Single runs side by side, each against a reference run on the same episodes.

For one run per variant (no seed interval is possible): each run's value of every metric
on one subset and, for every run but the reference, its difference from the reference with
a 95 % paired bootstrap interval over that subset's episodes (`ustar.eval.stats`, the
aggregate's [episodes] interval: what a new draw of test episodes could change, not what a
new training seed could). A difference whose interval lies below 0 is marked "wins", above
0 "loses". Each argument is LABEL=EVAL_DIR, an evaluation folder holding metrics.json and
per_episode.csv; LABEL=FILE.json adds a column from a metrics.json alone (no interval).

    python docs/results_data/single_runs.py E1=RUN_E1/eval "E5sr full=RUN/eval" \
        --reference E1 [--subset test]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

# docs/results_data/ is the script's folder, so on the path
from against_e1 import fmt

from ustar.eval.stats import episode_statistic, paired_bootstrap

METRICS = (("one_step_rmse", "one-step RMSE [norm.]"),
           ("rollout_rmse@2s", "rollout RMSE over [0, 2 s] [norm.]"),
           ("rollout_rmse@5s", "rollout RMSE over [0, 5 s] [norm.]"),
           ("rollout_rmse@10s", "rollout RMSE over [0, 10 s] [norm.]"),
           ("rollout_rmse@20s", "rollout RMSE over [0, 20 s] [norm.]"),
           ("rollout_pos_rmse_m", "rollout pos. RMSE, per-axis RMS [m]"),
           ("ms_rollout_rmse@20s", "multi-start 20 s RMSE [norm.]"),
           ("ms_rollout_pos_rmse_m", "multi-start pos. RMSE, per-axis RMS [m]"),
           ("picp95", "one-step PICP95 (raw)"),
           ("picp95_cal", "one-step PICP95 (calibrated)"))


def episodes(folder: Path, subset: str) -> dict[str, dict[str, float]]:
    """per_episode.csv of `subset`: episode id -> metric -> value (NaN where empty)."""
    rows: dict[str, dict[str, float]] = {}
    with (folder / "per_episode.csv").open() as f:
        for row in csv.DictReader(f):
            if row["subset"] == subset:
                rows[row["episode"]] = {k: float(v) if v not in ("", None) else math.nan
                                        for k, v in row.items() if k not in ("subset",
                                                                             "episode")}
    return rows


def main() -> None:
    """Print the markdown table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="LABEL=EVAL_DIR or LABEL=metrics.json")
    ap.add_argument("--reference", required=True, help="the label differences are taken to")
    ap.add_argument("--subset", default="test")
    args = ap.parse_args()
    runs = dict(r.split("=", 1) for r in args.runs)
    if args.reference not in runs:
        raise SystemExit(f"--reference {args.reference} is none of the labels {list(runs)}")
    metrics, per_episode = {}, {}
    for label, where in runs.items():
        path = Path(where)
        file = path if path.suffix == ".json" else path / "metrics.json"
        metrics[label] = json.loads(file.read_text())
        if path.suffix != ".json":
            per_episode[label] = episodes(path, args.subset)
    ref = per_episode.get(args.reference)
    if ref is None:
        raise SystemExit(f"the reference {args.reference} needs an evaluation folder "
                         "(per_episode.csv), not a metrics.json")
    others = [label for label in runs if label != args.reference]
    head = ["metric", *runs, *(f"{o} - {args.reference} [episodes]" for o in others
                               if o in per_episode)]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for key, name in METRICS:
        values = [metrics[label].get(f"{args.subset}/{key}") for label in runs]
        if all(v is None for v in values):
            continue
        cells = [name, *(fmt(v) for v in values)]
        for other in others:
            if other not in per_episode:
                continue
            mine = per_episode[other]
            ids = [e for e in ref if e in mine]
            if len(ids) != len(ref) or key not in ref[ids[0]] or key not in mine[ids[0]]:
                cells.append("–")
                continue
            b = paired_bootstrap([mine[e][key] for e in ids], [ref[e][key] for e in ids],
                                 episode_statistic(key))
            verdict = " wins" if b.ci_high < 0 else " loses" if b.ci_low > 0 else ""
            if key.startswith("picp"):  # coverage: closer to the nominal is better
                verdict = ""
            cells.append(f"{b.estimate:+.4g} [{b.ci_low:+.4g}, {b.ci_high:+.4g}]{verdict}")
        print("| " + " | ".join(cells) + " |")
    print(f"\n[episodes]: 95 % paired bootstrap over the {len(ref)} {args.subset} episodes "
          "(2000 resamples, seed 0), one run per label: no interval over training seeds.")


if __name__ == "__main__":
    main()
