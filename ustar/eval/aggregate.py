"""Seed aggregation of SPEC §4 "Seeds": evaluated runs -> Tables 9/10 and Figures 12/14.

`aggregate(root)` finds every run folder below `root` (any depth), reads the variant and
seed from its ``config.yaml`` and its evaluation from ``eval/metrics.json``, and writes

- ``summary.csv``: one row per variant x metric (n, mean, SD, Student t interval over
  seeds, the episode-bootstrap interval over test episodes, and the paired differences
  against the reference (E5) and the baseline (E1) with paired t and paired bootstrap
  intervals);
- ``summary.md``: Table 9 (the representative seed's values, with diverged and surviving
  episodes per horizon), Table 10 (mean ± SD [t interval] over seeds) and its episode-
  bootstrap intervals, the rollout error at and over each horizon (whole-episode and
  multi-start), the position error per axis and as Euclidean norm, paired differences
  against the reference and the baseline, the best variant per seed, per-metric coverage
  (n of the runs) and the runs that were skipped;
- ``fig12_variant_comparison.png`` and ``fig14_seed_intervals.png``.

Runs are found by `ustar.runs.find_runs`; the rendering is `ustar.eval.summary`. A run without
``eval/metrics.json`` is listed as skipped with the reason, never dropped. A missing,
``null`` or non-finite metric value (a diverged run) is left out of that metric's
statistics, and every statistic reports the n it rests on.

A `deterministic` variant (untrained, E1) with a single run is the same model at every
seed: its one value stands for every seed in Table 9, in the rankings and in the paired
differences (each seed of the other variant against it), and it has no seed interval.
The episode bootstrap reads ``eval/per_episode.csv`` (docs/evaluation.md "Statistics").
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ustar.data.episodes import atomic_write_text
from ustar.eval.figures import OUTLIER_RATIO
from ustar.eval.stats import (
    BootstrapSummary,
    SeedSummary,
    best_variant_per_seed,
    episode_bootstrap,
    episode_statistic,
    paired_bootstrap,
    seed_summary,
)
from ustar.eval.summary import (
    FIG12_NAME,
    FIG14_NAME,
    figure12,
    figure14,
    is_table_key,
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
    "boot_low", "boot_high", "n_episodes", "diff_boot_estimate", "diff_boot_low",
    "diff_boot_high", "diff_n_episodes", "base_mean_diff", "base_diff_ci_low",
    "base_diff_ci_high", "base_n_pairs", "base_diff_boot_estimate", "base_diff_boot_low",
    "base_diff_boot_high", "base_diff_n_episodes",
)
PER_EPISODE = Path("eval") / "per_episode.csv"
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


def _seed_pairs(table: dict[str, dict[int, float]], v: str, ref: str,
                fixed: set[str]) -> list[float]:
    """Per-seed differences ``v - ref``, paired on seeds or against a fixed variant's one value.

    On the seeds both have, or, where one side is a fixed (deterministic, one-run) variant, its
    one value against every seed of the other.
    """
    a, b = table.get(v, {}), table.get(ref, {})
    if not a or not b:
        return []
    if v in fixed:
        x = next(iter(a.values()))
        return [x - b[s] for s in sorted(b)]
    if ref in fixed:
        y = next(iter(b.values()))
        return [a[s] - y for s in sorted(a)]
    return [a[s] - b[s] for s in sorted(set(a) & set(b))]


def _read_per_episode(folder: Path) -> dict[tuple[str, int], dict[str, str]]:
    """A run's ``eval/per_episode.csv`` rows by (subset, episode id); {} if it has none."""
    path = folder / PER_EPISODE
    if not path.is_file():
        return {}
    with open(path, newline="") as fh:
        return {(r["subset"], int(r["episode"])): r for r in csv.DictReader(fh)}


def _number(text: str | None) -> float:
    try:
        x = float(text) if text not in (None, "", "None") else NAN
    except ValueError:
        return NAN
    return x


def _episode_matrices(runs: Sequence[Any], per_episode: dict[Path, dict], metric: str
                      ) -> tuple[list[int], dict[str, np.ndarray]]:
    """{variant: (seeds, episodes) per-episode values of `metric`} on their common episodes.

    The episodes are those every run with that column has (``<subset>/<column>`` -> column of
    the subset's rows).
    """
    if "/" not in metric:
        return [], {}
    subset, column = metric.split("/", 1)
    rows = {r.folder: {e: row for (s, e), row in per_episode[r.folder].items()
                       if s == subset and column in row} for r in runs}
    having = [r for r in runs if rows[r.folder]]
    if not having:
        return [], {}
    common = sorted(set.intersection(*(set(rows[r.folder]) for r in having)))
    out: dict[str, list[list[float]]] = {}
    for r in having:
        out.setdefault(r.variant, []).append([_number(rows[r.folder][e][column])
                                              for e in common])
    return common, {v: np.asarray(x) for v, x in out.items()} if common else {}


def _csv_value(x: Any) -> str:
    return repr(float(x)) if isinstance(x, float) else str(x)


def aggregate(root: PathLike, out_dir: PathLike | None = None,
              metrics: Sequence[str] = DEFAULT_METRICS, reference: str = "E5",
              baseline: str = "E1", deterministic: Sequence[str] = ("E1",),
              bootstrap_resamples: int = 2000, bootstrap_seed: int = 0,
              confidence: float = 0.95, representative_seed: int = 42,
              hatched: Sequence[str] = ("E6", "E7", "E8"), star_margin: float = 0.03,
              outlier_ratio: float = OUTLIER_RATIO, dpi: int = 120) -> dict[str, Any]:
    """Aggregate the evaluated runs below `root` over seeds and write the summary files.

    Args:
        root: folder searched for run folders (see `find_runs`).
        out_dir: where the outputs go (default: `root`).
        metrics: metric keys of ``eval/metrics.json`` to summarise (a single string is
            one key).
        reference: variant subtracted in the paired differences (SPEC §4: E5).
        baseline: a second variant the paired differences are also taken against (E1,
            the physics prior).
        deterministic: variants that do not depend on the seed (untrained); one run of
            such a variant stands for every seed (module docstring).
        bootstrap_resamples: the episode bootstrap's number of resamples.
        bootstrap_seed: the episode bootstrap's seed.
        confidence: level of the Student t intervals (SPEC §4: 0.95).
        representative_seed: seed of Table 9 and Figure 12 (the paper's 42); if no run has
            it, the smallest evaluated seed is used.
        hatched: variants drawn hatched in Figure 12 (the paper: the operator variants).
        star_margin: Figure 12 stars a panel's minimum when it lies at least this fraction
            below the second-lowest bar (the paper: 0.03).
        outlier_ratio: Figures 12 and 14 cut a panel's scale above this multiple of its median
            (its value printed), so one outlier does not flatten the others.
        dpi: PNG resolution.

    Returns:
        A dict with ``runs`` (evaluated `RunRecord`s), ``skipped`` (the others),
        ``variants`` (natural order), ``repeated`` (variants with >= 2 evaluated seeds),
        ``fixed`` (deterministic variants with one run), ``seeds``,
        ``representative_seed``, ``values`` ({metric: {variant: {seed: value}}}, finite
        values only), ``summary`` ({metric: {variant: SeedSummary}}), ``differences``
        ({metric: {variant: SeedSummary of variant - reference}}, a summary with n = 0
        where no seed pairs up), ``baseline_differences`` (the same against `baseline`),
        ``bootstrap`` ({metric: {variant: BootstrapSummary}} over test episodes),
        ``bootstrap_differences`` and ``bootstrap_baseline_differences`` ({metric:
        {variant: BootstrapSummary of variant - reference / baseline}}, paired on the
        episodes), ``episodes`` ({metric: episode ids resampled}), ``extra`` ({key:
        {variant: SeedSummary}} of the horizon, survival and position keys of the
        markdown tables), ``best`` ({metric: {seed: variant}}, among every variant with a
        value at that seed, for metrics with a direction), ``rows`` (the CSV rows as
        dicts) and ``files`` ({"csv", "md", "fig12", "fig14"}: written paths; a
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

    fixed = {v for v in variants if v in set(deterministic) and n_runs[v] == 1}
    per_episode = {r.folder: _read_per_episode(r.folder) for r in runs}
    boot_args = {"confidence": confidence, "resamples": int(bootstrap_resamples),
                 "seed": int(bootstrap_seed)}

    summary: dict[str, dict[str, SeedSummary]] = {}
    differences: dict[str, dict[str, SeedSummary]] = {}
    base_diff: dict[str, dict[str, SeedSummary]] = {}
    boot: dict[str, dict[str, BootstrapSummary]] = {}
    boot_diff: dict[str, dict[str, BootstrapSummary]] = {}
    boot_base: dict[str, dict[str, BootstrapSummary]] = {}
    episodes: dict[str, list[int]] = {}
    best: dict[str, dict[int, str]] = {}
    rows: list[dict[str, Any]] = []
    for m in metrics:
        table = values[m]
        summary[m] = {v: _summary([table[v][s] for s in sorted(table[v])], confidence)
                      for v in variants}
        differences[m], base_diff[m] = {}, {}
        for against, diffs in ((reference, differences[m]), (baseline, base_diff[m])):
            if against in table:
                for v in variants:
                    if v != against:
                        diffs[v] = _summary(_seed_pairs(table, v, against, fixed), confidence)
        episodes[m], mats = _episode_matrices(runs, per_episode, m)
        kind = episode_statistic(m)
        boot[m] = {v: episode_bootstrap(x, kind, **boot_args) for v, x in mats.items()}
        boot_diff[m], boot_base[m] = {}, {}
        for against, diffs in ((reference, boot_diff[m]), (baseline, boot_base[m])):
            if against in mats:
                for v, x in mats.items():
                    if v != against:
                        diffs[v] = paired_bootstrap(x, mats[against], kind, **boot_args)
        direction = metric_direction(m)
        if direction is not None:
            # a fixed variant's one value competes at every seed
            ranked = {v: ({s: next(iter(table[v].values())) for s in seeds}
                          if v in fixed and table[v] else table[v]) for v in variants}
            best[m] = best_variant_per_seed(ranked, lower_is_better=direction == "min")
        for v in variants:
            s, d, e = summary[m][v], differences[m].get(v), base_diff[m].get(v)
            b, bd, be = boot[m].get(v), boot_diff[m].get(v), boot_base[m].get(v)
            rows.append({
                "variant": v, "metric": m, "n": s.n, "n_runs": n_runs[v], "mean": s.mean,
                "sd": s.sd, "ci_low": s.ci_low, "ci_high": s.ci_high,
                "mean_diff": d.mean if d else NAN, "diff_ci_low": d.ci_low if d else NAN,
                "diff_ci_high": d.ci_high if d else NAN, "n_pairs": d.n if d else 0,
                "boot_low": b.ci_low if b else NAN, "boot_high": b.ci_high if b else NAN,
                "n_episodes": b.episodes if b else 0,
                "diff_boot_estimate": bd.estimate if bd else NAN,
                "diff_boot_low": bd.ci_low if bd else NAN,
                "diff_boot_high": bd.ci_high if bd else NAN,
                "diff_n_episodes": bd.episodes if bd else 0,
                "base_mean_diff": e.mean if e else NAN,
                "base_diff_ci_low": e.ci_low if e else NAN,
                "base_diff_ci_high": e.ci_high if e else NAN, "base_n_pairs": e.n if e else 0,
                "base_diff_boot_estimate": be.estimate if be else NAN,
                "base_diff_boot_low": be.ci_low if be else NAN,
                "base_diff_boot_high": be.ci_high if be else NAN,
                "base_diff_n_episodes": be.episodes if be else 0,
            })
    extra = {k: {v: _summary([r.metrics[k] for r in runs if r.variant == v
                              and math.isfinite(r.metrics.get(k, NAN))], confidence)
                 for v in variants}
             for k in sorted({k for r in runs for k in r.metrics if is_table_key(k)})}

    out.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    writer.writerows([_csv_value(row[c]) for c in CSV_COLUMNS] for row in rows)
    csv_path, md_path = out / "summary.csv", out / "summary.md"
    files: dict[str, Path | None] = {"csv": csv_path, "md": md_path}
    atomic_write_text(csv_path, buf.getvalue())

    by_key = {(r.variant, r.seed): r for r in runs}
    for v in fixed:  # the deterministic variant's one run stands for the shown seed
        by_key.setdefault((v, rep_seed), next(r for r in runs if r.variant == v))
    files["fig12"] = figure12(out / FIG12_NAME, variants, by_key, metrics, rep_seed,
                              reference, hatched, star_margin, outlier_ratio, dpi)
    files["fig14"] = figure14(out / FIG14_NAME, repeated, summary, metrics, confidence, dpi,
                              fixed, outlier_ratio)

    result: dict[str, Any] = {
        "runs": runs, "skipped": skipped, "variants": variants, "repeated": repeated,
        "fixed": sorted(fixed, key=variant_key), "seeds": seeds,
        "representative_seed": rep_seed, "values": values, "summary": summary,
        "differences": differences, "baseline_differences": base_diff, "bootstrap": boot,
        "bootstrap_differences": boot_diff, "bootstrap_baseline_differences": boot_base,
        "episodes": episodes, "extra": extra, "best": best, "rows": rows, "files": files,
        "resamples": int(bootstrap_resamples),
    }
    atomic_write_text(md_path, summary_markdown(base, result, metrics, reference, confidence,
                                             n_runs, by_key, baseline))
    return result


