"""Rendering of the seed aggregation: ``summary.md`` and Figures 12 and 14.

`ustar.eval.aggregate` computes the statistics; this module only draws and writes them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ustar.channels import STATE_GROUPS, STATE_NAMES, UNITS, group_unit, rate_unit
from ustar.eval.figures import plot_seed_intervals, plot_variant_comparison, save_figure
from ustar.eval.stats import SeedSummary, clear_minimum
from ustar.runs import RunRecord, variant_key

FIG12_NAME = "fig12_variant_comparison.png"
FIG14_NAME = "fig14_seed_intervals.png"
# the three columns of the paper's Table 10 and the three panels of Figure 14
TABLE10_METRICS: tuple[str, ...] = (
    "test/one_step_rmse",
    "test/rollout_pos_rmse_m",
    "test/rollout_rmse@20s",
)
NAN = math.nan


def metric_direction(metric: str) -> str | None:
    """"min" if lower is better, None if the metric has no best (PICP targets its nominal).

    Every metric of SPEC §4 that the aggregation ranks is an error or a cost, so lower is
    better; coverage (``picp*``) is best at its nominal level, not at an extreme.
    """
    return None if metric.rsplit("/", 1)[-1].startswith("picp") else "min"


def metric_unit(metric: str) -> str:
    """The unit of a metric key, read from its name (SPEC §4's keys spell their unit).

    ``..._m`` / ``..._m_jsb``: m; ``cost/..._ms_...``: ms; ``..._mps``: m/s; ``..._radps``:
    rad/s; ``..._rad``: rad; ``rmse_<state>``: the state's unit; ``deriv_rmse_<group>``: the
    group's unit per second; coverage, calibration error, gate values and counts: "-"
    (dimensionless); ``nll``: nat; every other error (``one_step_rmse``,
    ``rollout_rmse@20s``, ``mpiw95``, ...) is in the normalised units of SPEC §4: "norm.".
    """
    name = metric.rsplit("/", 1)[-1]
    if metric.startswith("cost/"):
        return "ms" if "_ms" in name else "-"
    if metric.startswith("gate/") or name.startswith((
            "picp", "calibration", "diverged", "gate_", "residual_fraction", "rollout_episodes",
            "maneuver_segments", "maneuver_samples")):
        return "-"
    for suffix, unit in (("_m", "m"), ("_m_jsb", "m"), ("_mps", "m/s"), ("_radps", "rad/s"),
                         ("_rad", "rad"), ("_seconds", "s")):
        if name.endswith(suffix):
            return unit
    state = next((x for x in STATE_NAMES if name.endswith(f"rmse_{x}")), None)
    if state is not None:
        return UNITS[state]
    if name.startswith("deriv_rmse_"):
        last = name.rsplit("_", 1)[-1]
        group = next((g for g in STATE_GROUPS if g.startswith(f"{last}_")), None)
        if group is not None:
            return rate_unit(group_unit(group))
    return "nat" if name == "nll" else "norm."


def variant_label(record: RunRecord) -> str:
    """A short tick label, e.g. "E5\nphys+GRU\n+gate+σ", from the run's config as
    `find_runs` read it (``model.net``: physics prior, encoder, gate, uncertainty head;
    ``init_from``: fine-tuned from another run). Only the variant name if the config
    says nothing about the network.
    """
    net = record.net
    core = ["phys"] if net.get("physics") else []
    encoder = net.get("encoder")
    if isinstance(encoder, Mapping):
        # "ustar.nn.encoders.GRUEncoder" -> "GRU"; specs saved before _target_: name "gru"
        target = str(encoder.get("_target_", "")).rsplit(".", 1)[-1].removesuffix("Encoder")
        if target or encoder.get("name"):
            core.append((target or str(encoder["name"])).upper())
    extras = [tag for key, tag in (("gate", "gate"), ("uncertainty", "σ")) if net.get(key)]
    if not core:
        return record.variant
    lines = [record.variant, "physics only" if core == ["phys"] else "+".join(core)]
    if extras:
        lines.append("+" + "+".join(extras))
    if record.init_from:
        lines.append("fine-tuned")
    return "\n".join(lines)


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


def figure12(path: Path, variants: Sequence[str], by_key: Mapping[tuple[str, int], RunRecord],
              metrics: Sequence[str], seed: int, reference: str, hatched: Sequence[str],
              star_margin: float, outlier_ratio: float, dpi: int) -> Path | None:
    """Fig. 12: the representative seed's error metrics and runtime, linear bars from zero.

    As in the paper: the reference (E5) bars are outlined in black, the `hatched` variants
    are hatched, and a star marks a panel's minimum that is at least `star_margin` below
    the second-lowest bar (a clear winner at that seed). Unlike the paper's log scale,
    bar lengths compare (an outlier bar is cut, see `plot_variant_comparison`); each
    variant's tick label says what it is (`variant_label`).
    """
    shown = [v for v in variants if (v, seed) in by_key]
    errors = [m for m in metrics if metric_direction(m) == "min" and not m.startswith("cost/")]
    runtime_key = next((m for m in metrics if m.startswith("cost/")), None)

    def column(m: str) -> np.ndarray:
        return np.array([by_key[(v, seed)].metrics.get(m, NAN) for v in shown])

    columns = {m: column(m) for m in errors}
    panels = {m: c for m, c in columns.items() if np.isfinite(c).any()}
    runtime = column(runtime_key) if runtime_key is not None else None
    if runtime is not None and not np.isfinite(runtime).any():
        runtime = None
    if not shown or (not panels and runtime is None):
        return None
    units = {m: metric_unit(m) for m in panels}
    fig = plot_variant_comparison(path, shown, panels, runtime_ms=runtime,
                                  labels=[variant_label(by_key[(v, seed)]) for v in shown],
                                  units=units, outlier_ratio=outlier_ratio,
                                  title=f"Variant comparison, seed {seed}")
    if runtime is not None and runtime_key is not None:
        fig.axes[-1].set_title(runtime_key, fontsize=9)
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


def figure14(path: Path, repeated: Sequence[str], summary: Mapping[str, Mapping[str, SeedSummary]],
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
                              units={m: metric_unit(m) for m in panels},
                              title=f"Seed means with {confidence:.0%} t intervals")
    # as in the paper: the first panel on a local scale to resolve small one-step
    # differences, the others (errors of metres and long horizons) from zero
    for ax in fig.axes[1:]:
        ax.set_ylim(bottom=0.0)
    return save_figure(fig, path, dpi=dpi)


def summary_markdown(base: Path, res: Mapping[str, Any], metrics: Sequence[str], reference: str,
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
             ", ".join(sorted({r.variant for r in rs}, key=variant_key))]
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
