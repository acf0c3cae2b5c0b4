"""Training wall time and peak memory per run, and each variant's time against a baseline's.

Reads ``time/train_s`` and ``resources/peak_rss_mb`` from every run's ``metrics.json`` below
the given sweep folders, pairs runs by seed and prints a markdown table with the ratio to
the baseline variant's run of the same seed (and the ratio of the seed means).

    python docs/results_data/train_times.py SWEEP_E5 SWEEP_E5S SWEEP_E5SS --baseline E5
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path


def main() -> None:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweeps", nargs="+", type=Path)
    ap.add_argument("--baseline", default="E5")
    a = ap.parse_args()
    runs: dict[str, dict[int, dict]] = {}
    for sweep in a.sweeps:
        for f in sorted(sweep.glob("**/metrics.json")):
            if f.parent.name == "eval" or "eval" in f.parts[len(sweep.parts):]:
                continue
            m = json.loads(f.read_text())
            if "time/train_s" in m:
                runs.setdefault(str(m["run/name"]), {})[int(m["run/seed"])] = m
    base = runs.get(a.baseline, {})
    seeds = sorted({s for r in runs.values() for s in r})
    print("| variant | " + " | ".join(f"seed {s} [s]" for s in seeds)
          + f" | mean [s] | / {a.baseline} (of the means) | peak RSS [MB] |")
    print("|---|" + "---|" * (len(seeds) + 3))
    for name, by_seed in runs.items():
        cells = []
        for s in seeds:
            m = by_seed.get(s)
            if m is None:
                cells.append("–")
                continue
            t = m["time/train_s"]
            ratio = (f" ({t / base[s]['time/train_s']:.2f}x)" if s in base and name != a.baseline
                     else "")
            cells.append(f"{t:.0f}{ratio}")
        mean = statistics.mean(m["time/train_s"] for m in by_seed.values())
        base_mean = (statistics.mean(m["time/train_s"] for m in base.values()) if base
                     else float("nan"))
        peak = max((m.get("resources/peak_rss_mb", float("nan")) for m in by_seed.values()),
                   default=float("nan"))
        print(f"| {name} | " + " | ".join(cells)
              + f" | {mean:.0f} | {mean / base_mean:.2f} | {peak:.0f} |")


if __name__ == "__main__":
    main()
