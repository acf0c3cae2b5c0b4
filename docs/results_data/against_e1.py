"""A compact "against the prior" table from an aggregate's summary.csv (eval.py aggregate=).

For each metric: E1's value, each variant's seed mean, and its paired difference against E1
with the two intervals of summary.csv: [seed t] over training seeds and [episodes], the
paired episode bootstrap over the test episodes. A difference whose two intervals both lie
below 0 is marked "wins", both above 0 "loses". Coverage (``picp*``) gets no verdict: it is
best at its nominal level, so the sign of a difference says nothing about which is better
(``ustar.eval.summary.metric_direction``).

    python docs/results_data/against_e1.py SWEEP/summary.csv --variants E5 E9
    python docs/results_data/against_e1.py SUMMARY --variants E5s --baseline E5 --reference

``--reference``: the differences against the aggregate's reference variant (E5; summary.csv's
``mean_diff`` columns) instead of its baseline (E1; the ``base_`` columns). ``--compact``: one
row per variant and one column per metric, each cell the difference and its verdict ("wins"
or "loses" when both intervals exclude 0; "wins on seeds" / "loses on seeds" when only the
seed interval does; coverage cells carry no verdict), the intervals left to summary.md.
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

from ustar.eval.summary import metric_direction


def fmt(x: float) -> str:
    """Four significant digits, or a dash."""
    return "–" if x is None or math.isnan(x) else f"{x:.4g}"


def main() -> None:
    """Print the markdown table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("summary", type=Path)
    ap.add_argument("--variants", nargs="+", required=True)
    ap.add_argument("--baseline", default="E1", help="the variant named in the table")
    ap.add_argument("--reference", action="store_true",
                    help="read the differences against the reference (E5), not the baseline")
    ap.add_argument("--compact", action="store_true",
                    help="variants as rows, each cell the difference and its verdict")
    a = ap.parse_args()
    rows = list(csv.DictReader(a.summary.open()))
    value = {(r["variant"], r["metric"]): r for r in rows}
    metrics = list(dict.fromkeys(r["metric"] for r in rows))

    def num(r: dict, k: str) -> float:
        return float(r[k]) if r.get(k) not in (None, "", "nan") else float("nan")

    p = "" if a.reference else "base_"
    if a.compact:
        shown = [m for m in metrics if any((v, m) in value for v in a.variants)
                 and not all(math.isnan(num(value[(v, m)], f"{p}mean_diff"))
                             for v in a.variants if (v, m) in value)]
        print(f"| variant - {a.baseline} | "
              + " | ".join(m.removeprefix("test/") for m in shown) + " |")
        print("|---|" + "---|" * len(shown))
        for v in a.variants:
            cells = []
            for m in shown:
                r = value.get((v, m))
                d = float("nan") if r is None else num(r, f"{p}mean_diff")
                if math.isnan(d):
                    cells.append("–")
                    continue
                if metric_direction(m) is None:
                    cells.append(f"{d:+.3g}")
                    continue
                lo, hi = num(r, f"{p}diff_ci_low"), num(r, f"{p}diff_ci_high")
                blo, bhi = num(r, f"{p}diff_boot_low"), num(r, f"{p}diff_boot_high")
                word = ("**wins**" if hi < 0 and bhi < 0 else "**loses**" if lo > 0 and blo > 0
                        else "wins on seeds" if hi < 0 else "loses on seeds" if lo > 0
                        else "tie")
                cells.append(f"{d:+.3g} {word}")
            print(f"| {v} | " + " | ".join(cells) + " |")
        return
    head = [f"{a.baseline}"] + [f"{v} mean" for v in a.variants] + [
        f"{v} - {a.baseline} [seed t] [episodes]" for v in a.variants]
    print("| metric (test) | " + " | ".join(head) + " |")
    print("|---|" + "---|" * len(head))
    for m in metrics:
        base = value.get((a.baseline, m))
        if base is None:
            continue
        cells = [fmt(num(base, "mean"))]
        diffs = []
        for v in a.variants:
            r = value.get((v, m))
            cells.append(fmt(num(r, "mean")) if r else "–")
            if r is None or math.isnan(num(r, f"{p}mean_diff")):
                diffs.append("–")
                continue
            lo, hi = num(r, f"{p}diff_ci_low"), num(r, f"{p}diff_ci_high")
            blo, bhi = num(r, f"{p}diff_boot_low"), num(r, f"{p}diff_boot_high")
            verdict = ("" if metric_direction(m) is None
                       else "wins" if hi < 0 and bhi < 0 else "loses" if lo > 0 and blo > 0
                       else "")
            # the paired bootstrap keeps only the episodes both sides have: where that drops
            # some, its own estimate and episode count go beside its interval
            paired = (f"{num(r, f'{p}diff_boot_estimate'):+.3g} on "
                      f"{int(num(r, f'{p}diff_n_episodes'))} episodes "
                      if num(r, f"{p}diff_n_episodes") < num(r, "n_episodes") else "")
            diffs.append(f"{num(r, f'{p}mean_diff'):+.3g} [{lo:+.3g}, {hi:+.3g}] "
                         f"{paired}[{blo:+.3g}, {bhi:+.3g}] {verdict}".rstrip())
        print(f"| {m.removeprefix('test/')} | " + " | ".join(cells + diffs) + " |")


if __name__ == "__main__":
    main()
