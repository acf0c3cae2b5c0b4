"""Issue #15 section 4's table: E1, E3, E4, E5 at each prior-fidelity level (test split).

Reads ``eval/metrics.json`` of every run folder below each level's folder and prints the
seed mean ± SD per variant and level, plus E2 (no prior: the same at every level).

    python docs/results_data/fidelity_table.py --exact R/E1 R/E5 R/fid_exact --e2 R/E2 \
        --moderate R/fid_moderate --coarse R/fid_coarse
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

KEYS = ("one_step_rmse", "rollout_rmse@2s", "rollout_rmse@5s", "rollout_rmse@20s",
        "rollout_pos_rmse_m")


def runs(folders: list[Path]) -> dict[str, list[dict]]:
    """{variant: [eval metrics of each seed]} below `folders`."""
    out: dict[str, list[dict]] = {}
    for folder in folders:
        for metrics in sorted(folder.glob("**/eval/metrics.json")):
            if metrics.parent.parent.name.startswith("eval"):
                continue  # a cross-mode or other-dataset evaluation below a run's eval/
            m = json.loads(metrics.read_text())
            out.setdefault(str(m["run/name"]), []).append(m)
    return out


def cell(values: list[float]) -> str:
    """Mean ± SD (n), or the one value."""
    if len(values) == 1:
        return f"{values[0]:.4g}"
    return f"{statistics.mean(values):.4g} ± {statistics.stdev(values):.2g} (n={len(values)})"


def main() -> None:
    """Print the markdown table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for level in ("exact", "moderate", "coarse"):
        ap.add_argument(f"--{level}", type=Path, nargs="+", default=[])
    ap.add_argument("--e2", type=Path, nargs="+", default=[])
    a = ap.parse_args()
    print("| level | variant | " + " | ".join(KEYS) + " |")
    print("|---|---|" + "---|" * len(KEYS))
    for level in ("exact", "moderate", "coarse"):
        found = runs(getattr(a, level))
        for variant in ("E1", "E3", "E4", "E5"):
            if variant in found:
                vals = [cell([m[f"test/{k}"] for m in found[variant]]) for k in KEYS]
                print(f"| {level} | {variant} | " + " | ".join(vals) + " |")
    e2 = runs(a.e2).get("E2")
    if e2:
        vals = [cell([m[f"test/{k}"] for m in e2]) for k in KEYS]
        print("| (any) | E2 | " + " | ".join(vals) + " |")


if __name__ == "__main__":
    main()
