"""Two sweeps' evaluations of the same metrics, paired by seed: means and B - A with a t interval.

Reads ``<sweep>/**/<eval>/metrics.json`` (``--eval``: the evaluation folder below each run,
e.g. ``eval_c172x_seed7/subset=test`` for `eval.py run=... data.root=.../c172x_seed7
subset=test`), the run's seed from its own ``metrics.json``, and prints a markdown table: each
variant's seed mean and the paired difference with its two-sided 95 % Student t interval over
the seeds (training seeds only: the test episodes are fixed).

    python docs/results_data/paired_seeds.py SW/E5ss SW/E5sr --eval eval_c172x_seed7/subset=test
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
from pathlib import Path

from scipy import stats

METRICS = ("one_step_rmse", "rollout_rmse@0.5s", "rollout_rmse@2s", "rollout_rmse@5s",
           "rollout_rmse@10s", "rollout_rmse@20s", "rollout_pos_rmse_m", "ms_rollout_rmse@20s",
           "ms_rollout_pos_rmse_m", "picp95")


def by_seed(sweep: Path, eval_dir: str) -> dict[int, dict]:
    """Seed -> the evaluation's metrics, for every run below `sweep` that has `eval_dir`."""
    out = {}
    for f in sorted(sweep.glob(f"**/{eval_dir}/metrics.json")):
        run = f.parents[len(Path(eval_dir).parts)]
        seed = int(json.loads((run / "metrics.json").read_text())["run/seed"])
        out[seed] = json.loads(f.read_text())
    return out


def main() -> None:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--eval", default="eval", help="evaluation folder below each run")
    ap.add_argument("--prefix", default="test/", help="metric key prefix in metrics.json")
    args = ap.parse_args()
    a, b = by_seed(args.a, args.eval), by_seed(args.b, args.eval)
    seeds = sorted(set(a) & set(b))
    if len(seeds) < 2:
        raise SystemExit(f"paired_seeds: {len(seeds)} seed(s) in both sweeps; need 2 or more")
    name_a, name_b = args.a.name, args.b.name
    print(f"seeds {seeds}; {args.eval}\n")
    print(f"| metric | {name_a} | {name_b} | {name_b} - {name_a} [seed t 95 %] |")
    print("|---|---|---|---|")
    t = stats.t.ppf(0.975, len(seeds) - 1)
    for m in METRICS:
        key = args.prefix + m
        if not all(key in a[s] and key in b[s] for s in seeds):
            continue
        d = [b[s][key] - a[s][key] for s in seeds]
        half = t * statistics.stdev(d) / math.sqrt(len(d))
        mean = statistics.fmean(d)
        print(f"| {m} | {statistics.fmean(a[s][key] for s in seeds):.4g} | "
              f"{statistics.fmean(b[s][key] for s in seeds):.4g} | {mean:+.3g} "
              f"[{mean - half:+.3g}, {mean + half:+.3g}] |")


if __name__ == "__main__":
    main()
