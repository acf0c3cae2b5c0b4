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
from ustar.eval.figures import (
    OUTLIER_RATIO,
    plot_seed_intervals,
    plot_variant_comparison,
    save_figure,
)
from ustar.eval.stats import BootstrapSummary, SeedSummary, clear_minimum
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
#: the subset of the horizon, survival and position tables of summary.md
TABLE_SUBSET = "test"
#: metric names (after ``<subset>/``) of those tables; ``@<h>s`` keys by prefix
_TABLE_PREFIXES = ("rollout_rmse@", "rollout_err@", "rollout_episodes@", "ms_rollout_rmse@",
                   "ms_rollout_err@", "ms_rollout_starts@")
POSITION_KEYS: tuple[tuple[str, str], ...] = (
    ("rollout_pos_rmse_m", "per-axis RMS [m]"),
    ("rollout_pos_euclid_rms_m", "Euclidean RMS [m]"),
    ("rollout_pos_euclid_max_m", "Euclidean max per trajectory, mean [m]"),
)
_TABLE_NAMES = {"diverged_episodes", "ms_diverged_starts", "ms_starts",
                *(k for k, _ in POSITION_KEYS), *(f"ms_{k}" for k, _ in POSITION_KEYS)}
POSITION_NOTE = ("Position columns: `rollout_pos_rmse_m` is the per-axis RMS over n, e, d; "
                 "`rollout_pos_euclid_rms_m` the RMS of the Euclidean distance (sqrt(3) x "
                 "the per-axis RMS for equal axes); `..._euclid_max_m` each trajectory's "
                 "largest distance, averaged. `ms_` keys: multi-start rollouts.")


def is_table_key(key: str) -> bool:
    """Whether `key` feeds summary.md's horizon, survival or position tables."""
    subset, _, name = key.partition("/")
    return subset == TABLE_SUBSET and (name in _TABLE_NAMES or name.startswith(_TABLE_PREFIXES))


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
    r"""A short tick label, e.g. "E5\nphys+GRU\n+gate+σ", from the run's config.

    The config as `find_runs` read it (``model.net``: physics prior, encoder, gate, uncertainty
    head; ``init_from``: fine-tuned from another run). Only the variant name if the config says
    nothing about the network.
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


def _fmt_summary(s: SeedSummary | None, n_runs: int, fixed: bool = False) -> str:
    if s is None or s.n == 0:
        return f"– (n=0/{n_runs})"
    if fixed:
        return f"{_fmt(s.mean)} (deterministic, n=1)"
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
              metrics: Sequence[str], confidence: float, dpi: int,
              fixed: Sequence[str] = (), outlier_ratio: float | None = OUTLIER_RATIO
              ) -> Path | None:
    """Fig. 14: seed means with t intervals of the repeated variants, Table 10's metrics.

    Deterministic variants (`fixed`, e.g. the untrained prior E1) have no interval; each is
    drawn as a dashed line at its one value, so that no panel hides the prior.
    `outlier_ratio` cuts a panel's scale as in Figure 12 (`plot_seed_intervals`).
    """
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
                              title=f"Seed means with {confidence:.0%} t intervals",
                              outlier_ratio=outlier_ratio)
    # as in the paper: the first panel on a local scale to resolve small one-step
    # differences, the others (errors of metres and long horizons) from zero
    for ax in fig.axes[1:]:
        ax.set_ylim(bottom=0.0)
    for ax, m in zip(fig.axes, panels):
        drawn = False
        for i, v in enumerate(fixed):
            value = summary[m].get(v)
            if value is not None and math.isfinite(value.mean):
                ax.axhline(value.mean, ls="--", lw=1.2, color=f"C{i + 1}",
                           label=f"{v} (deterministic)")
                if value.mean > ax.get_ylim()[1]:  # a cut scale still shows the prior
                    ax.set_ylim(top=value.mean * 1.1)
                drawn = True
        if drawn:
            ax.legend(fontsize=8, loc="best")
    return save_figure(fig, path, dpi=dpi)


def _fmt_boot(b: BootstrapSummary | None, digits: int = 4) -> str:
    if b is None or not math.isfinite(b.estimate):
        return "–"
    return f"{_fmt(b.estimate, digits)} [{_fmt(b.ci_low, digits)}, {_fmt(b.ci_high, digits)}]"


def _fmt_diff(d: SeedSummary | None, b: BootstrapSummary | None) -> str:
    """A paired difference: seed mean [paired t] (pairs); episodes [paired bootstrap]."""
    if d is None or d.n == 0:
        cell = "– (no shared seed)"
    elif d.n == 1:
        cell = f"{_fmt(d.mean, 3)} (1 pair)"
    else:
        cell = f"{_fmt(d.mean, 3)} [{_fmt(d.ci_low, 3)}, {_fmt(d.ci_high, 3)}] ({d.n} pairs)"
    if b is not None and math.isfinite(b.ci_low):
        cell += f"; episodes [{_fmt(b.ci_low, 3)}, {_fmt(b.ci_high, 3)}]"
    return cell


def _horizons(keys: Sequence[str], prefix: str) -> list[str]:
    """The horizon labels ("0.5s", ...) of `keys` starting with `prefix`, by length."""
    hs = {k[len(prefix):] for k in keys if k.startswith(prefix)}
    return sorted(hs, key=lambda h: float(h.removesuffix("s")))


def _extra_table(res: Mapping[str, Any], names: Sequence[tuple[str, str]],
                 n_runs: Mapping[str, int]) -> list[str]:
    """Seed means of summary.md's extra keys (``<TABLE_SUBSET>/<name>``), one row per variant.

    Columns (name, header).
    """
    extra, fixed = res["extra"], set(res["fixed"])
    names = [(k, h) for k, h in names if f"{TABLE_SUBSET}/{k}" in extra]
    if not names:
        return []
    rows = [[v] + [_fmt_summary(extra[f"{TABLE_SUBSET}/{k}"][v], n_runs[v], v in fixed)
                   for k, _ in names] for v in res["variants"]]
    return _md_table(["variant", *(h for _, h in names)], rows)


def summary_markdown(base: Path, res: Mapping[str, Any], metrics: Sequence[str], reference: str,
              confidence: float, n_runs: Mapping[str, int],
              by_key: Mapping[tuple[str, int], RunRecord], baseline: str = "E1") -> str:
    """The text of ``summary.md`` for the aggregation `res` of the runs below `base`.

    Tables 9 and 10, the horizon, survival and position tables, paired differences against
    `reference` and `baseline`, the best variant per seed, the code commits and the skipped runs.
    """
    variants, seeds = res["variants"], res["seeds"]
    summary, differences, best = res["summary"], res["differences"], res["best"]
    rep = res["representative_seed"]
    level = f"{confidence:.0%}".replace("%", " %")
    lines = [f"# Seed aggregation of {base}", "",
             f"{len(res['runs'])} evaluated run(s) of {len(variants)} variant(s), seeds "
             f"{', '.join(map(str, seeds))}; {len(res['skipped'])} skipped. Intervals: "
             f"two-sided {level} Student t on n - 1 degrees of freedom; SD with n - 1.", ""]

    fixed = set(res["fixed"])
    extra = res["extra"]
    lines += [f"## Table 9: representative seed {rep}", ""]
    rows = [[v] + [_fmt(by_key[(v, rep)].metrics.get(m, NAN)) for m in metrics]
            for v in variants if (v, rep) in by_key]
    lines += _md_table(["variant", *metrics], rows)
    if fixed:
        lines += [f"Deterministic variant(s) {', '.join(sorted(fixed, key=variant_key))}: "
                  f"one run, the same model at every seed (shown at seed {rep}).", ""]
    keys = [k for k in extra]
    hs = _horizons(keys, f"{TABLE_SUBSET}/rollout_episodes@")
    ms_hs = _horizons(keys, f"{TABLE_SUBSET}/ms_rollout_starts@")
    survival = [("diverged_episodes", "diverged [episodes]"),
                *((f"rollout_episodes@{h}", f"episodes scored @ {h}") for h in hs),
                ("ms_starts", "multi-start starts"), ("ms_diverged_starts", "starts diverged"),
                *((f"ms_rollout_starts@{h}", f"starts scored @ {h}") for h in ms_hs)]
    shown = [(k, h) for k, h in survival
             if any(math.isfinite(by_key[(v, rep)].metrics.get(f"{TABLE_SUBSET}/{k}", NAN))
                    for v in variants if (v, rep) in by_key)]
    if shown:
        lines += [f"### Table 9, survival: {TABLE_SUBSET} episodes and multi-start starts "
                  f"not diverged, seed {rep}", "",
                  "Horizon metrics pool the trajectories still scored at h (SPEC §4 "
                  "divergence limits); a diverged one leaves them from its divergence on.", ""]
        rows = [[v] + [_fmt(by_key[(v, rep)].metrics.get(f"{TABLE_SUBSET}/{k}", NAN))
                       for k, _ in shown] for v in variants if (v, rep) in by_key]
        lines += _md_table(["variant", *(h for _, h in shown)], rows)

    lines += [f"## Table 10: mean ± SD [{level} t interval] over seeds", ""]
    t10 = [m for m in TABLE10_METRICS if m in metrics] or list(metrics)
    rows = [[v] + [_fmt_summary(summary[m][v], n_runs[v], v in fixed) for m in t10]
            for v in variants]
    lines += _md_table(["variant", *t10], rows)
    others = [m for m in metrics if m not in t10]
    if others:
        lines += ["### Other metrics", ""]
        rows = [[v] + [_fmt_summary(summary[m][v], n_runs[v], v in fixed) for m in others]
                for v in variants]
        lines += _md_table(["variant", *others], rows)
    lines += [POSITION_NOTE, ""]
    singles = [v for v in variants if n_runs[v] == 1 and v not in fixed]
    if singles:
        lines += [f"Single-seed variant(s) {', '.join(singles)}: mean only (n=1), no SD or "
                  "interval; left out of Figure 14.", ""]

    boot = res["bootstrap"]
    booted = [m for m in metrics if boot.get(m)]
    lines += [f"## Table 10, test-episode intervals: {level} episode bootstrap", ""]
    if booted:
        n_ep = sorted({b.episodes for m in booted for b in boot[m].values()})
        lines += [f"Statistic [percentile interval] over {res['resamples']} resamples of the "
                  f"{'/'.join(map(str, n_ep))} test episodes, training seeds held fixed (a "
                  "variant's value is its seed mean): this interval covers which test "
                  "episodes were drawn; the t intervals above cover the training seeds.", ""]
        rows = [[v] + [_fmt_boot(boot[m].get(v)) for m in booted] for v in variants]
        lines += _md_table(["variant", *booted], rows)
    else:
        lines += ["No run has eval/per_episode.csv columns for these metrics.", ""]

    for title, prefix in (("whole-episode rollout (SPEC §4)", "rollout"),
                          ("multi-start rollouts", "ms_rollout")):
        rmse_h = _horizons(keys, f"{TABLE_SUBSET}/{prefix}_rmse@")
        err_h = _horizons(keys, f"{TABLE_SUBSET}/{prefix}_err@")
        if rmse_h:
            lines += [f"## RMSE over [0, h], {title}: {TABLE_SUBSET}, mean over seeds "
                      "[norm.]", ""]
            lines += _extra_table(res, [(f"{prefix}_rmse@{h}", f"h = {h}") for h in rmse_h],
                                  n_runs)
        if err_h:
            lines += [f"## Error at h (`{prefix}_err@h`), {title}: {TABLE_SUBSET}, mean over "
                      "seeds [norm.]", "", "The all-state RMSE of the states exactly h "
                      "after the start, not averaged over [0, h].", ""]
            lines += _extra_table(res, [(f"{prefix}_err@{h}", f"h = {h}") for h in err_h],
                                  n_runs)
    pos = [(k, f"{h}") for k, h in POSITION_KEYS] + \
        [(f"ms_{k}", f"multi-start {h}") for k, h in POSITION_KEYS]
    table = _extra_table(res, pos, n_runs)
    if table:
        lines += [f"## Rollout position error: {TABLE_SUBSET}, mean over seeds", "",
                  POSITION_NOTE, "", *table]

    for against, diffs, bdiffs in (
            (reference, differences, res["bootstrap_differences"]),
            (baseline, res["baseline_differences"], res["bootstrap_baseline_differences"])):
        lines += [f"## Paired differences against {against} (variant - {against})", ""]
        if against not in variants:
            lines += [f"{'Reference' if against == reference else 'Baseline'} variant "
                      f"{against} has no evaluated run: no paired differences.", ""]
            continue
        lines += [f"Seed mean of the differences [paired {level} t interval over seeds] "
                  "(pairs); episodes: the paired episode-bootstrap interval of the "
                  "difference on the same test episodes. A deterministic variant pairs "
                  "with every seed of the other.", ""]
        rows = [[v] + [_fmt_diff(diffs[m].get(v), bdiffs.get(m, {}).get(v)) for m in metrics]
                for v in variants if v != against]
        lines += _md_table(["variant", *metrics], rows)

    lines += ["## Best variant per seed", ""]
    ranked = [m for m in metrics if m in best]
    if ranked:
        lines += ["Lowest value among every variant with a value at that seed (a "
                  "deterministic variant's one value at every seed); a missing or diverged "
                  "value never wins.", ""]
        rows = [[m] + [best[m].get(s, "–") for s in seeds] for m in ranked]
        lines += _md_table(["metric", *(f"seed {s}" for s in seeds)], rows)
    else:
        lines += ["No metric has a best.", ""]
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
