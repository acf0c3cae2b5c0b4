"""Seed aggregation of SPEC §4 "Seeds": evaluated runs -> Tables 9/10 and Figures 12/14.

`aggregate(root)` finds every run folder below `root` (any depth), reads the variant and
seed from its ``config.yaml`` and its evaluation from ``eval/metrics.json``, and writes

- ``summary.csv``: one row per variant x metric (n, mean, SD, Student t interval, and the
  paired difference against the reference variant with its paired t interval);
- ``summary.md``: Table 9 (the representative seed's values), Table 10 (mean ± SD [t
  interval] over seeds), paired differences against the reference, the best variant per
  seed, per-metric coverage (n of the runs) and the runs that were skipped;
- ``fig12_variant_comparison.png`` and ``fig14_seed_intervals.png``.

Runs are found by `ustar.runs.find_runs`; the rendering is `ustar.eval.summary`. A run without
``eval/metrics.json`` is listed as skipped with the reason, never dropped. A missing,
``null`` or non-finite metric value (a diverged run) is left out of that metric's
statistics, and every statistic reports the n it rests on.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ustar.data.episodes import atomic_write_text
from ustar.eval.stats import SeedSummary, best_variant_per_seed, seed_summary
from ustar.eval.summary import (
    FIG12_NAME,
    FIG14_NAME,
    figure12,
    figure14,
    metric_direction,
    summary_markdown,
)
from ustar.runs import CONFIG_FILE, EVAL_METRICS, PathLike, RunError, find_runs, variant_key

__all__ = ["CSV_COLUMNS", "DEFAULT_METRICS", "AggregateError", "aggregate"]

DEFAULT_METRICS: tuple[str, ...] = (
    "test/one_step_rmse",
    "test/rollout_pos_rmse_m",
    "test/rollout_rmse@20s",
    "test/picp95",
    "cost/one_step_ms_b256",
)
CSV_COLUMNS: tuple[str, ...] = (
    "variant", "metric", "n", "n_runs", "mean", "sd", "ci_low", "ci_high",
    "mean_diff", "diff_ci_low", "diff_ci_high", "n_pairs",
)
NAN = math.nan


class AggregateError(RunError):
    """Evaluated runs that cannot be aggregated (none evaluated, non-numeric metrics)."""


def _summary(values: Sequence[float], confidence: float) -> SeedSummary:
    """`seed_summary`, but a single value gives its mean with NaN SD and interval."""
    if len(values) == 1:
        return SeedSummary(n=1, mean=float(values[0]), sd=NAN, ci_low=NAN, ci_high=NAN,
                           confidence=confidence)
    if not values:
        return SeedSummary(n=0, mean=NAN, sd=NAN, ci_low=NAN, ci_high=NAN,
                           confidence=confidence)
    return seed_summary(values, confidence)


def _csv_value(x: Any) -> str:
    return repr(float(x)) if isinstance(x, float) else str(x)


def aggregate(root: PathLike, out_dir: PathLike | None = None,
              metrics: Sequence[str] = DEFAULT_METRICS, reference: str = "E5",
              confidence: float = 0.95, representative_seed: int = 42,
              hatched: Sequence[str] = ("E6", "E7", "E8"), star_margin: float = 0.03,
              outlier_ratio: float = 3.0, dpi: int = 120) -> dict[str, Any]:
    """Aggregate the evaluated runs below `root` over seeds and write the summary files.

    Args:
        root: folder searched for run folders (see `find_runs`).
        out_dir: where the outputs go (default: `root`).
        metrics: metric keys of ``eval/metrics.json`` to summarise (a single string is
            one key).
        reference: variant subtracted in the paired differences (SPEC §4: E5).
        confidence: level of the Student t intervals (SPEC §4: 0.95).
        representative_seed: seed of Table 9 and Figure 12 (the paper's 42); if no run has
            it, the smallest evaluated seed is used.
        hatched: variants drawn hatched in Figure 12 (the paper: the operator variants).
        star_margin: Figure 12 stars a panel's minimum when it lies at least this fraction
            below the second-lowest bar (the paper: 0.03).
        outlier_ratio: Figure 12 cuts a bar above this multiple of its panel's median
            (its value printed), so one outlier does not flatten the others.
        dpi: PNG resolution.

    Returns:
        A dict with ``runs`` (evaluated `RunRecord`s), ``skipped`` (the others),
        ``variants`` (natural order), ``repeated`` (variants with >= 2 evaluated seeds),
        ``seeds``, ``representative_seed``, ``values`` ({metric: {variant: {seed: value}}},
        finite values only), ``summary`` ({metric: {variant: SeedSummary}}),
        ``differences`` ({metric: {variant: SeedSummary of variant - reference}}, a
        summary with n = 0 where no seed pairs up), ``best`` ({metric: {seed: variant}},
        among the repeated variants, for metrics with a direction), ``rows`` (the CSV
        rows as dicts) and ``files`` ({"csv", "md", "fig12", "fig14"}: written paths; a
        figure with nothing to draw is None).

    Raises:
        AggregateError: see `find_runs`; also when no run below `root` is evaluated, or a
            requested metric holds a non-numeric value.
        ValueError: for an empty `metrics` or a confidence outside (0, 1).
    """
    if isinstance(metrics, str):  # one key, not its characters
        metrics = [metrics]
    if not metrics:
        raise ValueError("aggregate needs at least one metric key, got an empty list")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    metrics = list(dict.fromkeys(metrics))
    base = Path(root)
    out = Path(out_dir) if out_dir is not None else base
    records = find_runs(base)
    runs = [r for r in records if r.evaluated]
    skipped = [r for r in records if not r.evaluated]
    if not runs:
        found = f"{len(skipped)} run folder(s), none with {EVAL_METRICS.as_posix()}" \
            if skipped else f"no folder with {CONFIG_FILE}"
        raise AggregateError(f"nothing to aggregate below {base}: {found}; run "
                             "`python eval.py` on the runs first")
    for r in runs:
        bad = sorted(set(metrics) & set(r.non_numeric))
        if bad:
            raise AggregateError(f"{r.folder / EVAL_METRICS}: metric(s) {bad} are not numbers "
                                 f"(e.g. {r.metrics.get(bad[0])!r}); fix the evaluation output")

    variants = sorted({r.variant for r in runs}, key=variant_key)
    seeds = sorted({r.seed for r in runs})
    n_runs = {v: sum(r.variant == v for r in runs) for v in variants}
    repeated = [v for v in variants if n_runs[v] >= 2]
    rep_seed = representative_seed if representative_seed in seeds else seeds[0]

    # {metric: {variant: {seed: value}}}, finite values only: a missing, null or diverged
    # value lowers that metric's n instead of poisoning its mean
    values: dict[str, dict[str, dict[int, float]]] = {
        m: {v: {} for v in variants} for m in metrics}
    for r in runs:
        for m in metrics:
            x = r.metrics.get(m, NAN)
            if math.isfinite(x):
                values[m][r.variant][r.seed] = x

    summary: dict[str, dict[str, SeedSummary]] = {}
    differences: dict[str, dict[str, SeedSummary]] = {}
    best: dict[str, dict[int, str]] = {}
    rows: list[dict[str, Any]] = []
    for m in metrics:
        table = values[m]
        summary[m] = {v: _summary([table[v][s] for s in sorted(table[v])], confidence)
                      for v in variants}
        differences[m] = {}
        if reference in table:
            ref = table[reference]
            for v in variants:
                if v == reference:
                    continue
                pairs = sorted(set(table[v]) & set(ref))
                differences[m][v] = _summary([table[v][s] - ref[s] for s in pairs], confidence)
        direction = metric_direction(m)
        if direction is not None and repeated:
            best[m] = best_variant_per_seed({v: table[v] for v in repeated},
                                            lower_is_better=direction == "min")
        for v in variants:
            s, d = summary[m][v], differences[m].get(v)
            rows.append({
                "variant": v, "metric": m, "n": s.n, "n_runs": n_runs[v], "mean": s.mean,
                "sd": s.sd, "ci_low": s.ci_low, "ci_high": s.ci_high,
                "mean_diff": d.mean if d else NAN, "diff_ci_low": d.ci_low if d else NAN,
                "diff_ci_high": d.ci_high if d else NAN, "n_pairs": d.n if d else 0,
            })

    out.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    writer.writerows([_csv_value(row[c]) for c in CSV_COLUMNS] for row in rows)
    csv_path, md_path = out / "summary.csv", out / "summary.md"
    files: dict[str, Path | None] = {"csv": csv_path, "md": md_path}
    atomic_write_text(csv_path, buf.getvalue())

    by_key = {(r.variant, r.seed): r for r in runs}
    files["fig12"] = figure12(out / FIG12_NAME, variants, by_key, metrics, rep_seed,
                              reference, hatched, star_margin, outlier_ratio, dpi)
    files["fig14"] = figure14(out / FIG14_NAME, repeated, summary, metrics, confidence, dpi)

    result: dict[str, Any] = {
        "runs": runs, "skipped": skipped, "variants": variants, "repeated": repeated,
        "seeds": seeds, "representative_seed": rep_seed, "values": values,
        "summary": summary, "differences": differences, "best": best, "rows": rows,
        "files": files,
    }
    atomic_write_text(md_path, summary_markdown(base, result, metrics, reference, confidence,
                                             n_runs, by_key))
    return result


