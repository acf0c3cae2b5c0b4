"""Seed aggregation of SPEC §4 "Seeds": evaluated runs -> Tables 9/10 and Figures 12/14.

`aggregate(root)` finds every run folder below `root` (any depth), reads the variant and
seed from its ``config.yaml`` and its evaluation from ``eval/metrics.json``, and writes

- ``summary.csv``: one row per variant x metric (n, mean, SD, Student t interval, and the
  paired difference against the reference variant with its paired t interval);
- ``summary.md``: Table 9 (the representative seed's values), Table 10 (mean ± SD [t
  interval] over seeds), paired differences against the reference, the best variant per
  seed, per-metric coverage (n of the runs) and the runs that were skipped;
- ``fig12_variant_comparison.png`` and ``fig14_seed_intervals.png``.

A *run folder* is a directory holding ``config.yaml``; the search does not descend into a
run folder (its own ``eval/`` or ``checkpoints/`` are not further runs) nor into hidden
directories (Hydra's ``.hydra/config.yaml`` is a copy of the same config). A run without
``eval/metrics.json`` is listed as skipped with the reason, never dropped. A missing,
``null`` or non-finite metric value (a diverged run) is left out of that metric's
statistics, and every statistic reports the n it rests on.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ustar.data.episodes import atomic_write_text
from ustar.eval.figures import plot_seed_intervals, plot_variant_comparison, save_figure
from ustar.eval.stats import SeedSummary, best_variant_per_seed, clear_minimum, seed_summary

__all__ = [
    "CSV_COLUMNS",
    "DEFAULT_METRICS",
    "FIG12_NAME",
    "FIG14_NAME",
    "TABLE10_METRICS",
    "AggregateError",
    "RunRecord",
    "aggregate",
    "find_runs",
    "metric_direction",
]

DEFAULT_METRICS: tuple[str, ...] = (
    "test/one_step_rmse",
    "test/rollout_pos_rmse_m",
    "test/rollout_rmse@20s",
    "test/picp95",
    "cost/one_step_ms_b256",
)
# the three columns of the paper's Table 10 and the three panels of Figure 14
TABLE10_METRICS: tuple[str, ...] = (
    "test/one_step_rmse",
    "test/rollout_pos_rmse_m",
    "test/rollout_rmse@20s",
)
CSV_COLUMNS: tuple[str, ...] = (
    "variant", "metric", "n", "n_runs", "mean", "sd", "ci_low", "ci_high",
    "mean_diff", "diff_ci_low", "diff_ci_high", "n_pairs",
)
CONFIG_FILE = "config.yaml"
METRICS_FILE = Path("eval") / "metrics.json"
FIG12_NAME = "fig12_variant_comparison.png"
FIG14_NAME = "fig14_seed_intervals.png"
NAN = math.nan

PathLike = str | os.PathLike[str]


class AggregateError(ValueError):
    """A run folder that cannot be aggregated (bad config, bad metrics, duplicate run)."""


@dataclass(frozen=True)
class RunRecord:
    """One run folder.

    Attributes:
        variant: the config's ``name`` (e.g. "E5").
        seed: the config's ``seed``.
        folder: the run folder (holding ``config.yaml``).
        metrics: the numeric entries of ``eval/metrics.json``; ``null`` reads as NaN.
            Empty for a skipped run.
        skipped: why the run is not aggregated (no evaluation), or None.
        non_numeric: keys of ``eval/metrics.json`` whose value is not a number.
        code: the commit the evaluation ran at (``code/git_commit``, "+dirty" when the
            checkout had uncommitted changes), or "unrecorded".
    """

    variant: str
    seed: int
    folder: Path
    metrics: dict[str, float] = field(default_factory=dict)
    skipped: str | None = None
    non_numeric: tuple[str, ...] = ()
    code: str = "unrecorded"

    @property
    def evaluated(self) -> bool:
        """True if the run has an evaluation to aggregate."""
        return self.skipped is None


def metric_direction(metric: str) -> str | None:
    """"min" if lower is better, None if the metric has no best (PICP targets its nominal).

    Every metric of SPEC §4 that the aggregation ranks is an error or a cost, so lower is
    better; coverage (``picp*``) is best at its nominal level, not at an extreme.
    """
    return None if metric.rsplit("/", 1)[-1].startswith("picp") else "min"


def _variant_key(name: str) -> tuple[Any, ...]:
    # natural order: E2 < E10
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", name))


def _read_config(path: Path) -> tuple[str, int]:
    try:
        cfg = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise AggregateError(f"cannot read run config {path}: {err}") from err
    if not isinstance(cfg, Mapping):
        raise AggregateError(f"run config {path} is not a mapping (got {type(cfg).__name__}); "
                             "expected the resolved training config with `name` and `seed`")
    name, seed = cfg.get("name"), cfg.get("seed")
    if not isinstance(name, str) or not name:
        raise AggregateError(f"run config {path}: key `name` (the variant, e.g. E5) must be a "
                             f"non-empty string, got {name!r}; write the resolved training "
                             "config (train.py does) or remove the folder")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise AggregateError(f"run config {path}: key `seed` must be an integer, got "
                             f"{seed!r}; write the resolved training config (train.py does)")
    return name, seed


def _code_label(raw: Mapping[str, Any]) -> str:
    """The provenance of an evaluation (see `ustar.provenance`) as one short label."""
    commit = raw.get("code/git_commit")
    if not isinstance(commit, str) or not commit:
        return "unrecorded"
    return commit[:12] + ("+dirty" if raw.get("code/git_dirty") else "")


def _read_metrics(path: Path) -> tuple[dict[str, float], tuple[str, ...], str]:
    try:
        raw = json.loads(path.read_text())  # json accepts NaN/Infinity literals too
    except (OSError, json.JSONDecodeError) as err:
        raise AggregateError(f"cannot read evaluation metrics {path}: {err}; rerun "
                             "`python eval.py` on that run") from err
    if not isinstance(raw, Mapping):
        raise AggregateError(f"evaluation metrics {path} must be a flat JSON object of "
                             f"numbers, got {type(raw).__name__}")
    metrics: dict[str, float] = {}
    other = []
    for key, value in raw.items():
        if value is None:
            metrics[key] = NAN
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            metrics[key] = float(value)
        else:
            other.append(key)
    return metrics, tuple(sorted(other)), _code_label(raw)


def find_runs(root: PathLike, unique: bool = True) -> list[RunRecord]:
    """Every run folder below `root`, evaluated or not.

    Args:
        root: a multirun (or any) folder; run folders may sit at any depth.
        unique: refuse two evaluated runs with the same (variant, seed) (aggregation
            needs one value per pair; a caller that picks runs itself passes False).

    Returns:
        Records sorted by (variant, seed, folder); unevaluated ones carry `skipped`.

    Raises:
        FileNotFoundError: if `root` is not a directory.
        AggregateError: for an unreadable or incomplete ``config.yaml``, an unreadable
            ``eval/metrics.json``, or two evaluated runs with the same (variant, seed).
    """
    base = Path(root)
    if not base.is_dir():
        raise FileNotFoundError(f"aggregate root {base} is not a directory; pass the multirun "
                                "folder, e.g. aggregate=outputs/multirun/<date>")
    records = []
    for here, dirs, files in os.walk(base):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        if CONFIG_FILE not in files:
            continue
        dirs[:] = []  # a run folder's subfolders are its own outputs, not further runs
        folder = Path(here)
        variant, seed = _read_config(folder / CONFIG_FILE)
        metrics_path = folder / METRICS_FILE
        if metrics_path.is_file():
            metrics, other, code = _read_metrics(metrics_path)
            records.append(RunRecord(variant, seed, folder, metrics, None, other, code))
        else:
            records.append(RunRecord(variant, seed, folder,
                                     skipped=f"no {METRICS_FILE.as_posix()} (not evaluated)"))
    records.sort(key=lambda r: (_variant_key(r.variant), r.seed, str(r.folder)))
    if not unique:
        return records
    seen: dict[tuple[str, int], RunRecord] = {}
    for rec in records:
        if not rec.evaluated:
            continue
        key = (rec.variant, rec.seed)
        if key in seen:
            raise AggregateError(
                f"two evaluated runs of variant {rec.variant!r} with seed {rec.seed}: "
                f"{seen[key].folder} and {rec.folder}; remove or move one of them out of {base}"
            )
        seen[key] = rec
    # an unevaluated twin of an evaluated run (e.g. a crashed first attempt) stays listed
    return [replace(r, skipped=f"{r.skipped}; evaluated twin: {seen[(r.variant, r.seed)].folder}")
            if not r.evaluated and (r.variant, r.seed) in seen else r for r in records]


def _summary(values: Sequence[float], confidence: float) -> SeedSummary:
    """`seed_summary`, but a single value gives its mean with NaN SD and interval."""
    if len(values) == 1:
        return SeedSummary(n=1, mean=float(values[0]), sd=NAN, ci_low=NAN, ci_high=NAN,
                           confidence=confidence)
    if not values:
        return SeedSummary(n=0, mean=NAN, sd=NAN, ci_low=NAN, ci_high=NAN,
                           confidence=confidence)
    return seed_summary(values, confidence)


def _fmt(x: float, digits: int = 4) -> str:
    return "–" if not math.isfinite(x) else f"{x:.{digits}g}"


def _fmt_summary(s: SeedSummary | None, n_runs: int) -> str:
    if s is None or s.n == 0:
        return f"– (n=0/{n_runs})"
    n = f"n={s.n}" if s.n == n_runs else f"n={s.n}/{n_runs}"
    if s.n == 1:
        return f"{_fmt(s.mean)} ({n})"
    return f"{_fmt(s.mean)} ± {_fmt(s.sd, 3)} [{_fmt(s.ci_low)}, {_fmt(s.ci_high)}] ({n})"


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return [*lines, ""]


def _rel(path: Path, base: Path) -> str:
    try:
        return path.relative_to(base).as_posix() or "."
    except ValueError:
        return str(path)


def _csv_value(x: Any) -> str:
    return repr(float(x)) if isinstance(x, float) else str(x)


def aggregate(root: PathLike, out_dir: PathLike | None = None,
              metrics: Sequence[str] = DEFAULT_METRICS, reference: str = "E5",
              confidence: float = 0.95, representative_seed: int = 42,
              hatched: Sequence[str] = ("E6", "E7", "E8"), star_margin: float = 0.03,
              dpi: int = 120) -> dict[str, Any]:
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
        found = f"{len(skipped)} run folder(s), none with {METRICS_FILE.as_posix()}" \
            if skipped else f"no folder with {CONFIG_FILE}"
        raise AggregateError(f"nothing to aggregate below {base}: {found}; run "
                             "`python eval.py` on the runs first")
    for r in runs:
        bad = sorted(set(metrics) & set(r.non_numeric))
        if bad:
            raise AggregateError(f"{r.folder / METRICS_FILE}: metric(s) {bad} are not numbers "
                                 f"(e.g. {r.metrics.get(bad[0])!r}); fix the evaluation output")

    variants = sorted({r.variant for r in runs}, key=_variant_key)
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
    files["fig12"] = _figure12(out / FIG12_NAME, variants, by_key, metrics, rep_seed,
                              reference, hatched, star_margin, dpi)
    files["fig14"] = _figure14(out / FIG14_NAME, repeated, summary, metrics, confidence, dpi)

    result: dict[str, Any] = {
        "runs": runs, "skipped": skipped, "variants": variants, "repeated": repeated,
        "seeds": seeds, "representative_seed": rep_seed, "values": values,
        "summary": summary, "differences": differences, "best": best, "rows": rows,
        "files": files,
    }
    atomic_write_text(md_path, _markdown(base, result, metrics, reference, confidence,
                                             n_runs, by_key))
    return result


def _figure12(path: Path, variants: Sequence[str], by_key: Mapping[tuple[str, int], RunRecord],
              metrics: Sequence[str], seed: int, reference: str, hatched: Sequence[str],
              star_margin: float, dpi: int) -> Path | None:
    """Fig. 12: the representative seed's error metrics (log scale) and runtime.

    As in the paper: the reference (E5) bars are outlined in black, the `hatched` variants
    are hatched, and a star marks a panel's minimum that is at least `star_margin` below
    the second-lowest bar (a clear winner at that seed).
    """
    shown = [v for v in variants if (v, seed) in by_key]
    errors = [m for m in metrics if metric_direction(m) == "min" and not m.startswith("cost/")]
    runtime_key = next((m for m in metrics if m.startswith("cost/")), None)

    def column(m: str) -> np.ndarray:
        return np.array([by_key[(v, seed)].metrics.get(m, NAN) for v in shown])

    panels = {m: column(m) for m in errors if np.isfinite(column(m)).any()}
    runtime = column(runtime_key) if runtime_key is not None else None
    if runtime is not None and not np.isfinite(runtime).any():
        runtime = None
    if not shown or (not panels and runtime is None):
        return None
    fig = plot_variant_comparison(path, shown, panels, runtime_ms=runtime,
                                  title=f"Variant comparison, seed {seed}")
    if runtime is not None and runtime_key is not None:
        fig.axes[-1].set_title(f"{runtime_key} [ms]", fontsize=9, pad=12)
    columns = [*panels.values(), *([runtime] if runtime is not None else [])]
    for ax, values in zip(fig.axes, columns):
        bars = ax.patches
        for i, variant in enumerate(shown):
            if variant == reference:
                bars[i].set_edgecolor("black")
                bars[i].set_linewidth(1.5)
            if variant in hatched:
                bars[i].set_hatch("//")
        star = clear_minimum(values, star_margin)
        if star is not None:
            # above the value label, which sits on top of the bar
            ax.annotate("\u2605", (star, values[star]), xytext=(0, 9), textcoords="offset points",
                        ha="center", va="bottom", fontsize=11, color="black")
    return save_figure(fig, path, dpi=dpi)


def _figure14(path: Path, repeated: Sequence[str], summary: Mapping[str, Mapping[str, SeedSummary]],
              metrics: Sequence[str], confidence: float, dpi: int) -> Path | None:
    """Fig. 14: seed means with t intervals of the repeated variants, Table 10's metrics."""
    keys = [m for m in TABLE10_METRICS if m in metrics] or \
        [m for m in metrics if metric_direction(m) == "min"]
    panels = {}
    for m in keys:
        s = [summary[m][v] for v in repeated]
        if any(x.n >= 2 for x in s):
            panels[m] = (np.array([x.mean for x in s]), np.array([x.ci_low for x in s]),
                         np.array([x.ci_high for x in s]))
    if not repeated or not panels:
        return None
    fig = plot_seed_intervals(path, repeated, panels,
                              title=f"Seed means with {confidence:.0%} t intervals")
    # as in the paper: the first panel on a local scale to resolve small one-step
    # differences, the others (errors of metres and long horizons) from zero
    for ax in fig.axes[1:]:
        ax.set_ylim(bottom=0.0)
    return save_figure(fig, path, dpi=dpi)


def _markdown(base: Path, res: Mapping[str, Any], metrics: Sequence[str], reference: str,
              confidence: float, n_runs: Mapping[str, int],
              by_key: Mapping[tuple[str, int], RunRecord]) -> str:
    variants, repeated, seeds = res["variants"], res["repeated"], res["seeds"]
    summary, differences, best = res["summary"], res["differences"], res["best"]
    rep = res["representative_seed"]
    level = f"{confidence:.0%}".replace("%", " %")
    lines = [f"# Seed aggregation of {base}", "",
             f"{len(res['runs'])} evaluated run(s) of {len(variants)} variant(s), seeds "
             f"{', '.join(map(str, seeds))}; {len(res['skipped'])} skipped. Intervals: "
             f"two-sided {level} Student t on n - 1 degrees of freedom; SD with n - 1.", ""]

    lines += [f"## Table 9: representative seed {rep}", ""]
    rows = [[v] + [_fmt(by_key[(v, rep)].metrics.get(m, NAN)) for m in metrics]
            for v in variants if (v, rep) in by_key]
    lines += _md_table(["variant", *metrics], rows)

    lines += [f"## Table 10: mean ± SD [{level} t interval] over seeds", ""]
    t10 = [m for m in TABLE10_METRICS if m in metrics] or list(metrics)
    rows = [[v] + [_fmt_summary(summary[m][v], n_runs[v]) for m in t10] for v in variants]
    lines += _md_table(["variant", *t10], rows)
    others = [m for m in metrics if m not in t10]
    if others:
        lines += ["### Other metrics", ""]
        rows = [[v] + [_fmt_summary(summary[m][v], n_runs[v]) for m in others]
                for v in variants]
        lines += _md_table(["variant", *others], rows)
    singles = [v for v in variants if n_runs[v] == 1]
    if singles:
        lines += [f"Single-seed variant(s) {', '.join(singles)}: mean only (n=1), no SD or "
                  "interval; left out of the best-per-seed ranking and Figure 14.", ""]

    lines += [f"## Paired differences against {reference} (variant - {reference})", ""]
    if reference not in variants:
        lines += [f"Reference variant {reference} has no evaluated run: no paired "
                  "differences.", ""]
    else:
        rows = []
        for v in variants:
            if v == reference:
                continue
            row = [v]
            for m in metrics:
                d = differences[m][v]
                if d.n == 0:
                    row.append("– (no shared seed)")
                elif d.n == 1:
                    row.append(f"{_fmt(d.mean, 3)} (1 pair)")
                else:
                    row.append(f"{_fmt(d.mean, 3)} [{_fmt(d.ci_low, 3)}, {_fmt(d.ci_high, 3)}]"
                               f" ({d.n} pairs)")
            rows.append(row)
        lines += _md_table(["variant", *metrics], rows)

    lines += ["## Best variant per seed", ""]
    ranked = [m for m in metrics if m in best]
    if ranked:
        lines += [f"Lowest value among the variants with two or more seeds "
                  f"({', '.join(repeated)}); a missing or diverged value never wins.", ""]
        rows = [[m] + [best[m].get(s, "–") for s in seeds] for m in ranked]
        lines += _md_table(["metric", *(f"seed {s}" for s in seeds)], rows)
    else:
        lines += ["No variant has two or more evaluated seeds (or no metric has a best).", ""]
    unranked = [m for m in metrics if metric_direction(m) is None]
    if unranked:
        lines += [f"Not ranked (best at the nominal level, not an extreme): "
                  f"{', '.join(unranked)}.", ""]

    lines += ["## Code", "", "The commit each evaluation ran at (`code/git_commit` of "
              "`eval/metrics.json`; the training commit is in the run's own `metrics.json`). "
              "\"unrecorded\": evaluated before ustar recorded it, or not from a git "
              "checkout.", ""]
    codes: dict[str, list[RunRecord]] = {}
    for r in res["runs"]:
        codes.setdefault(r.code, []).append(r)
    rows = [[f"`{c}`" if c != "unrecorded" else c, str(len(rs)),
             ", ".join(sorted({r.variant for r in rs}, key=_variant_key))]
            for c, rs in sorted(codes.items())]
    lines += _md_table(["commit", "runs", "variants"], rows)

    lines += ["## Skipped runs", ""]
    if res["skipped"]:
        rows = [[r.variant, str(r.seed), _rel(r.folder, base), str(r.skipped)]
                for r in res["skipped"]]
        lines += _md_table(["variant", "seed", "folder", "reason"], rows)
    else:
        lines += ["None.", ""]

    figs = [f"- {k}: {p.name}" if p is not None else f"- {k}: not drawn (nothing to show)"
            for k, p in res["files"].items() if k.startswith("fig")]
    lines += ["## Figures", "", *figs, ""]
    return "\n".join(lines)
