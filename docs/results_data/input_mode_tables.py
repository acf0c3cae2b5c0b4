"""Issue #14's tables: each run in its training input mode and in the other one.

Reads the run folders of the five-seed sweeps (``RUN/eval/metrics.json`` for the run's own
mode, ``RUN/eval/inputs=<states>+<wind>/metrics.json`` for the cross-mode evaluation that
``python eval.py run=RUN evaluation.inputs.states=...`` writes) and prints markdown tables of
the seed means and the paired differences with their 95 % Student t intervals over the
training seeds. Also writes the numbers as CSV (``--csv``).

    python docs/results_data/input_mode_tables.py --root /work/sweeps/R \
        --csv docs/results_data/input_modes_quick.csv

``--keys``: other metrics than the default four (the multi-start ``ms_rollout_rmse@20s``
exists in every input mode since 2026-12-25; older observed-mode evaluations lack it).
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from ustar.eval.stats import seed_summary

KEYS = ("one_step_rmse", "rollout_rmse@2s", "rollout_rmse@5s", "rollout_rmse@20s")
SUBSETS = ("test", "ood_noise")
MODE_DIR = {"clean": "inputs=clean+true", "observed": "inputs=observed+true"}


def metrics(run: Path, trained: str, evaluated: str) -> dict | None:
    """A run's metrics in the `evaluated` state mode (its own eval/ or a cross-mode one)."""
    folder = run / "eval" / ("" if trained == evaluated else MODE_DIR[evaluated])
    # eval.py subset=[test,ood_noise] writes below a subset=... folder
    for path in (folder / "metrics.json", *sorted(folder.glob("subset=*/metrics.json"))):
        if path.is_file():
            return json.loads(path.read_text())
    return None


def wind_metrics(run: Path, wind: str) -> dict | None:
    """A clean-trained run's metrics under another wind mode (cross-mode evaluation)."""
    folder = run / "eval" / f"inputs=clean+{wind}"
    for path in (folder / "metrics.json", *sorted(folder.glob("subset=*/metrics.json"))):
        if path.is_file():
            return json.loads(path.read_text())
    return None


def seeds_of(sweep: Path) -> dict[int, Path]:
    """{seed: run folder} of a sweep folder (Hydra's job folders name their seed)."""
    out = {}
    for run in sorted(p for p in sweep.iterdir() if (p / "config.yaml").is_file()):
        seed = int(str(run.name).split("seed=")[1].split(",")[0]) if "seed=" in run.name else 42
        out[seed] = run
    return out


def main() -> None:
    """Print the tables; write the CSV."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, required=True, help="folder of the sweeps")
    ap.add_argument("--csv", type=Path, default=None)
    ap.add_argument("--keys", nargs="+", default=list(KEYS),
                    help="the metrics (without the subset), e.g. add ms_rollout_rmse@20s")
    a = ap.parse_args()
    keys = tuple(a.keys)
    rows = []
    cells: dict[tuple[str, str, str, str], list[float]] = {}
    runs = {("E1", "clean"): {42: a.root / "E1"}}
    for variant in ("E2", "E5"):  # a variant whose sweeps are absent is left out
        for trained, folder in (("clean", variant), ("observed", f"{variant}_observed")):
            if (a.root / folder).is_dir():
                runs[(variant, trained)] = seeds_of(a.root / folder)
    for (variant, trained), by_seed in runs.items():
        for evaluated in ("clean", "observed"):
            for seed, run in by_seed.items():
                m = metrics(run, trained, evaluated)
                if m is None:
                    continue
                for sub in SUBSETS:
                    for k in keys:
                        if f"{sub}/{k}" in m:
                            cells.setdefault((variant, trained, evaluated, f"{sub}/{k}"),
                                             []).append((seed, m[f"{sub}/{k}"]))
    print("| variant | trained on | evaluated on | seeds | subset | " + " | ".join(keys) + " |")
    print("|---|---|---|---|---|" + "---|" * len(keys))
    for variant, trained in runs:
        for evaluated in ("clean", "observed"):
            for sub in SUBSETS:
                vals = [cells.get((variant, trained, evaluated, f"{sub}/{k}"), []) for k in keys]
                if not any(vals):
                    continue
                n = len(vals[0])
                means = [sum(v for _, v in c) / len(c) if c else float("nan") for c in vals]
                print(f"| {variant} | {trained} | {evaluated} | {n} | {sub} | "
                      + " | ".join(f"{x:.4g}" for x in means) + " |")
                for k, c in zip(keys, vals):
                    for seed, v in c:
                        rows.append([variant, trained, evaluated, sub, k, seed, v])
    # paired differences over seeds: what observed inputs cost, what observed training wins back
    print("\nPaired differences, 95 % t interval over training seeds:\n")
    print("| comparison | subset | " + " | ".join(keys) + " |")
    print("|---|---|" + "---|" * len(keys))
    pairs = []
    for variant in sorted({v for v, _ in runs if v != "E1"}):
        pairs += [(f"{variant} clean-trained: observed - clean inputs",
                   (variant, "clean", "observed"), (variant, "clean", "clean")),
                  (f"{variant} on observed inputs: observed-trained - clean-trained",
                   (variant, "observed", "observed"), (variant, "clean", "observed")),
                  (f"{variant} on clean inputs: observed-trained - clean-trained",
                   (variant, "observed", "clean"), (variant, "clean", "clean"))]
    for label, left, right in pairs:
        for sub in SUBSETS:
            out = []
            for k in keys:
                lv = dict(cells.get((*left, f"{sub}/{k}"), []))
                rv = dict(cells.get((*right, f"{sub}/{k}"), []))
                common = sorted(set(lv) & set(rv))
                if len(common) < 2:
                    out.append("–")
                    continue
                s = seed_summary([lv[c] - rv[c] for c in common])
                out.append(f"{s.mean:+.3g} [{s.ci_low:+.3g}, {s.ci_high:+.3g}] (n={len(common)})")
            print(f"| {label} | {sub} | " + " | ".join(out) + " |")
    # wind modes: the clean-trained E5 runs fed an estimated wind or none (cross-mode)
    print("\nE5 clean-trained, wind modes (paired against its own true-wind evaluation):\n")
    print("| wind | subset | seeds | " + " | ".join(keys) + " |")
    print("|---|---|---|" + "---|" * len(keys))
    for wind in ("estimated", "withheld"):
        for sub in ("test", "ood_wind"):
            out, n = [], 0
            for k in keys:
                diffs = []
                for seed, run in runs.get(("E5", "clean"), {}).items():
                    own = metrics(run, "clean", "clean")
                    other = wind_metrics(run, wind)
                    if own is None or other is None or f"{sub}/{k}" not in other:
                        continue
                    diffs.append(other[f"{sub}/{k}"] - own[f"{sub}/{k}"])
                    rows.append(["E5", "clean", f"wind={wind}", sub, k, seed,
                                 other[f"{sub}/{k}"]])
                n = len(diffs)
                if n < 2:
                    out.append("–")
                    continue
                d = seed_summary(diffs)
                out.append(f"{d.mean:+.3g} [{d.ci_low:+.3g}, {d.ci_high:+.3g}]")
            if n:
                print(f"| {wind} | {sub} | {n} | " + " | ".join(out) + " |")
    if a.csv is not None:
        with a.csv.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["variant", "trained", "evaluated", "subset", "metric", "seed", "value"])
            w.writerows(rows)


if __name__ == "__main__":
    main()
