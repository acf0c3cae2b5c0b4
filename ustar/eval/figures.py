"""Figures of SPEC §4.1, each written as one PNG from plain numpy arrays.

Every function takes the output path first, draws with matplotlib's object API (no
pyplot: no global state, no GUI backend, safe in worker processes), saves the PNG
atomically (temporary file in the same folder, then rename) and returns the `Figure`,
so the caller can also log it to TensorBoard (``SummaryWriter.add_figure``). Figure
numbers refer to SPEC §4.1.

Conventions: panels fill their grid (no empty cell: 5 states are 5 rows, not a 2x3 grid
with a hole); every numeric axis is labelled with its unit in brackets, ``t [s]``
included, ``[-]`` for a dimensionless quantity and ``[norm.]`` for the normalised units of
SPEC §4 (errors divided by the training state std).
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ustar.channels import DYNAMIC, STATE_GROUPS, STATE_NAMES, UNITS, group_unit, rate_unit

__all__ = [
    "plot_derivatives",
    "plot_gate_heatmap",
    "plot_grouped_rmse",
    "plot_horizon_error",
    "plot_maneuver_segment",
    "plot_one_step_intervals",
    "plot_reliability",
    "plot_reliability_groups",
    "plot_rollout_coverage",
    "plot_rollout_fan",
    "plot_seed_intervals",
    "plot_states",
    "plot_trajectory",
    "plot_variant_comparison",
    "save_figure",
]

PathLike = str | os.PathLike[str]
TRUTH, ONE_STEP, ROLLOUT = "black", "tab:blue", "tab:red"


#: Figures 12 and 14 stop a panel's scale at this multiple of its median value, so that one
#: variant far off (E1, E6) does not flatten the ones that compete; its value is printed.
OUTLIER_RATIO = 3.0

def save_figure(fig: Figure, path: PathLike, dpi: int = 120) -> Path:
    """Save `fig` as PNG atomically: a reader never sees a half-written file."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    # open(..., "xb") on a unique name, not mkstemp: the file keeps the umask's permissions
    # (mkstemp would leave it 0600)
    tmp = target.parent / f".{target.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"
    try:
        with open(tmp, "xb") as fh:
            fig.savefig(fh, format="png", dpi=dpi)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return target


def _arr(x: object, name: str, ndim: int) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != ndim:
        raise ValueError(f"figure input {name} must be {ndim}-D, got shape {a.shape}")
    return a


def _check_series(t: np.ndarray, name: str, a: np.ndarray, channels: int) -> None:
    if a.shape != (t.size, channels):
        raise ValueError(f"figure input {name} must have shape (T={t.size}, {channels}), "
                         f"got {a.shape}")


def _grid(n: int, max_cols: int = 3) -> tuple[int, int]:
    """Rows and columns for `n` panels with no empty cell: the widest exact fit.

    12 -> 4x3, 6 -> 2x3, 4 -> 2x2, 5 -> 5x1 (a prime count gets one column).
    """
    cols = max(c for c in range(1, min(max_cols, n) + 1) if n % c == 0)
    return n // cols, cols


def _label(name: str) -> str:
    unit = UNITS.get(name)
    return f"{name} [{unit}]" if unit else name


def _series_axes(n: int, title: str) -> tuple[Figure, np.ndarray]:
    """A figure of `n` time-series panels on a full grid sharing the time axis (t [s])."""
    rows, cols = _grid(n)
    width = 4.4 * cols if cols > 1 else 8.0
    fig = Figure(figsize=(width, 1.6 * rows + 0.9), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False, sharex=True)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    for ax in axes.ravel():
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=8)
    if title:
        fig.suptitle(title)
    return fig, axes.ravel()


def _legend(fig: Figure, axes: np.ndarray) -> None:
    """One legend for all panels, below them (it never covers a curve or the title)."""
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=len(labels), fontsize=8,
               frameon=False)


def plot_states(path: PathLike, t: np.ndarray, truth: np.ndarray,
                one_step: np.ndarray | None = None, rollout: np.ndarray | None = None,
                names: Sequence[str] = STATE_NAMES, title: str = "") -> Figure:
    """Figs. 3/4: states over time, truth against one-step and rollout predictions.

    Shapes: t (T,), truth/one_step/rollout (T, S) with S = len(names).
    """
    t = _arr(t, "t", 1)
    series = [("truth", truth, TRUTH, "-"), ("one-step", one_step, ONE_STEP, "--"),
              ("rollout", rollout, ROLLOUT, ":")]
    data = []
    for label, x, color, style in series:
        if x is None:
            continue
        a = _arr(x, label, 2)
        _check_series(t, label, a, len(names))
        data.append((label, a, color, style))
    fig, axes = _series_axes(len(names), title)
    for ax, (i, name) in zip(axes, enumerate(names)):
        for label, a, color, style in data:
            ax.plot(t, a[:, i], style, color=color, lw=1.0, label=label)
        ax.set_ylabel(_label(name), fontsize=8)
    _legend(fig, axes)
    save_figure(fig, path)
    return fig


def plot_grouped_rmse(path: PathLike, rmse: Mapping[str, Mapping[str, float]],
                      controls: Sequence[str] = (),
                      title: str = "Grouped one-step RMSE per subset") -> Figure:
    """Fig. 5: one bar panel per state group (each in its unit), bars per subset.

    Args:
        path: the PNG written.
        rmse: ``{subset: {group: value}}``, e.g. ``{"test": {"velocity_mps": 0.1, ...}}``;
            a group of `ustar.types.STATE_GROUPS` gets its unit on the y axis.
        controls: subsets drawn hatched and labelled "(control)" (the diagnostic controls).
        title: the figure title.
    """
    if not rmse:
        raise ValueError("plot_grouped_rmse needs at least one subset")
    subsets = list(rmse)
    groups = list(next(iter(rmse.values())))
    rows, cols = _grid(len(groups), max_cols=4)
    fig = Figure(figsize=(3.2 * cols, 3.0 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    ticks = [f"{s}\n(control)" if s in controls else s for s in subsets]
    for ax, group in zip(axes, groups):
        values = [float(rmse[s].get(group, np.nan)) for s in subsets]
        bars = ax.bar(range(len(subsets)), values, color=[f"C{i}" for i in range(len(subsets))])
        for bar, s in zip(bars, subsets):
            if s in controls:
                bar.set_hatch("//")
                bar.set_alpha(0.6)
        ax.set_xticks(range(len(subsets)), ticks, rotation=30, ha="right", fontsize=8)
        unit = group_unit(group)
        ax.set_title(group.split("_")[0] if group in STATE_GROUPS else group, fontsize=9)
        ax.set_ylabel(f"RMSE [{unit}]" if unit else "RMSE", fontsize=8)
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3))
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(title)
    save_figure(fig, path)
    return fig


def plot_derivatives(path: PathLike, t: np.ndarray, truth: np.ndarray, pred: np.ndarray,
                     names: Sequence[str] = STATE_NAMES, title: str = "") -> Figure:
    """Fig. 6: finite-difference derivatives of the clean and the predicted sequence."""
    t = _arr(t, "t", 1)
    a, b = _arr(truth, "truth", 2), _arr(pred, "pred", 2)
    _check_series(t, "truth", a, len(names))
    _check_series(t, "pred", b, len(names))
    fig, axes = _series_axes(len(names), title or "Derivative comparison")
    for ax, (i, name) in zip(axes, enumerate(names)):
        ax.plot(t, a[:, i], color=TRUTH, lw=1.0, label="clean")
        ax.plot(t, b[:, i], "--", color=ROLLOUT, lw=1.0, label="predicted (one-step)")
        unit = UNITS.get(name)
        ax.set_ylabel(f"d{name}/dt [{rate_unit(unit)}]" if unit else f"d{name}/dt", fontsize=8)
    _legend(fig, axes)
    save_figure(fig, path)
    return fig


def plot_maneuver_segment(path: PathLike, t: np.ndarray, truth: np.ndarray,
                          rollout: np.ndarray, segment: tuple[int, int],
                          names: Sequence[str] = ("v", "w", "p", "q", "r"),
                          score: np.ndarray | None = None, pad_s: float = 1.0,
                          title: str = "") -> Figure:
    """Fig. 7: fast states around one high-maneuver segment (shaded), truth vs rollout.

    Shapes: t (T,), truth/rollout (T, len(names)), score (T,) or None; `segment` is the
    half-open sample range from `ustar.eval.maneuver.segments`.
    """
    t = _arr(t, "t", 1)
    a, b = _arr(truth, "truth", 2), _arr(rollout, "rollout", 2)
    _check_series(t, "truth", a, len(names))
    _check_series(t, "rollout", b, len(names))
    start, stop = segment
    if not 0 <= start < stop <= t.size:
        raise ValueError(f"segment {segment} is outside the {t.size} samples")
    view = (t >= t[start] - pad_s) & (t <= t[stop - 1] + pad_s)
    n_panels = len(names) + (score is not None)
    fig = Figure(figsize=(7.0, 1.6 * n_panels), layout="constrained")
    axes = fig.subplots(n_panels, 1, squeeze=False, sharex=True).ravel()
    for i, name in enumerate(names):
        axes[i].plot(t[view], a[view, i], color=TRUTH, lw=1.0, label="truth")
        axes[i].plot(t[view], b[view, i], "--", color=ROLLOUT, lw=1.0, label="rollout")
        axes[i].set_ylabel(_label(name), fontsize=8)
    if score is not None:
        s = _arr(score, "score", 1)
        axes[-1].plot(t[view], s[view], color="tab:purple", lw=1.0)
        axes[-1].set_ylabel("maneuver score [-]", fontsize=8)
        axes[-1].set_ylim(0, 1)
    for ax in axes:
        ax.axvspan(t[start], t[stop - 1], color="orange", alpha=0.2)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title or f"High-maneuver segment {t[start]:.2f}-{t[stop - 1]:.2f} s")
    save_figure(fig, path)
    return fig


def plot_trajectory(path: PathLike, t: np.ndarray, truth_ned: np.ndarray,
                    rollout_ned: np.ndarray, title: str = "") -> Figure:
    """Fig. 8: the trajectory as a top view and the altitude over time, truth vs rollout.

    The top view plots east, north with equal scales; the altitude is -down.

    Two panels, not one 3-D plot: an episode climbs or sinks tens of metres while it
    flies kilometres, so a 3-D box flattens the altitude to nothing.

    Shapes: t (T,); (T, 3) NED positions in metres.
    """
    t = _arr(t, "t", 1)
    lines = [("truth", truth_ned, TRUTH, "-"), ("rollout", rollout_ned, ROLLOUT, "--")]
    fig = Figure(figsize=(11.0, 4.6), layout="constrained")
    top, alt = fig.subplots(1, 2, width_ratios=(1.0, 1.3))
    first = None
    for label, x, color, style in lines:
        a = _arr(x, label, 2)
        if a.shape != (t.size, 3):
            raise ValueError(f"{label} positions must have shape (T={t.size}, 3), "
                             f"got {a.shape}")
        top.plot(a[:, 1], a[:, 0], style, color=color, lw=1.2, label=label)
        alt.plot(t, -a[:, 2], style, color=color, lw=1.2, label=label)
        first = a[0] if first is None else first
    assert first is not None
    top.plot(first[1], first[0], "o", color=TRUTH, ms=5, label="start")
    top.set_aspect("equal", adjustable="datalim")
    top.set_xlabel("east [m]")
    top.set_ylabel("north [m]")
    top.set_title("top view", fontsize=9)
    alt.set_xlabel("t [s]")
    alt.set_ylabel("altitude = -pos_d [m]")
    alt.set_title("altitude", fontsize=9)
    for ax in (top, alt):
        ax.grid(True, alpha=0.3)
    top.legend(fontsize=8)
    fig.suptitle(title or "Trajectory")
    save_figure(fig, path)
    return fig


def plot_horizon_error(path: PathLike, horizons_s: np.ndarray,
                       errors: Mapping[str, np.ndarray], ylabel: str = "RMSE [norm.]",
                       log: bool = True, controls: Sequence[str] = (),
                       title: str = "Horizon-wise error") -> Figure:
    """Fig. 9: error against rollout horizon, one line per subset.

    The `controls` (diagnostic control subsets, e.g. ``ood_noise``, whose curve may equal
    ``test``'s) are drawn dashed on top, so the curve under them stays visible.

    Shapes: horizons_s (K,); each errors[subset] (K,).
    """
    h = _arr(horizons_s, "horizons_s", 1)
    fig = Figure(figsize=(6.5, 4.0), layout="constrained")
    ax = fig.add_subplot()
    for i, (subset, e) in enumerate(errors.items()):
        a = _arr(e, f"errors[{subset!r}]", 1)
        if a.shape != h.shape:
            raise ValueError(f"errors[{subset!r}] has {a.size} values for {h.size} horizons")
        control = subset in controls
        ax.plot(h, a, "--" if control else "-", color=f"C{i}",
                lw=1.2 if control else 1.8, marker="o" if h.size <= 30 else None, ms=3,
                zorder=3 if control else 2, label=f"{subset} (control)" if control else subset)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("horizon [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    save_figure(fig, path)
    return fig


def plot_one_step_intervals(path: PathLike, t: np.ndarray, truth: np.ndarray, mean: np.ndarray,
                            std: np.ndarray, z: float, names: Sequence[str] = STATE_NAMES,
                            title: str = "") -> Figure:
    """Fig. 10: one-step residuals (truth - mean) inside their ``±z·std`` band.

    The residual, not the state: the interval is far narrower than a state's range, so
    drawn around the mean it would be thinner than the line. Each panel's title gives
    the share of samples inside the band (compare with the nominal coverage).
    """
    t = _arr(t, "t", 1)
    arrays = {"truth": _arr(truth, "truth", 2), "mean": _arr(mean, "mean", 2),
              "std": _arr(std, "std", 2)}
    for k, a in arrays.items():
        _check_series(t, k, a, len(names))
    resid = arrays["truth"] - arrays["mean"]
    half = z * arrays["std"]
    fig, axes = _series_axes(len(names), title or "One-step residuals with intervals")
    for ax, (i, name) in zip(axes, enumerate(names)):
        ax.fill_between(t, -half[:, i], half[:, i], color=ONE_STEP, alpha=0.3, lw=0,
                        label=f"±{z:.2f}σ interval")
        ax.plot(t, resid[:, i], color=TRUTH, lw=0.7, label="truth - mean")
        ax.axhline(0.0, color=ONE_STEP, lw=0.6)
        inside = np.abs(resid[:, i]) <= half[:, i]
        ax.set_title(f"inside: {100 * inside.mean():.1f} %", fontsize=8, loc="right")
        unit = UNITS.get(name)
        ax.set_ylabel(f"{name} residual [{unit}]" if unit else f"{name} residual", fontsize=8)
    _legend(fig, axes)
    save_figure(fig, path)
    return fig


def plot_reliability(path: PathLike, nominal: np.ndarray,
                     observed: Mapping[str, np.ndarray] | np.ndarray,
                     title: str = "Reliability diagram") -> Figure:
    """Fig. 11: observed against nominal coverage, with the ideal diagonal.

    Shapes: nominal (L,); observed (L,) or ``{label: (L,)}`` for several curves.
    """
    c = _arr(nominal, "nominal", 1)
    curves = observed if isinstance(observed, Mapping) else {"observed": observed}
    fig = Figure(figsize=(4.5, 4.5), layout="constrained")
    ax = fig.add_subplot()
    ax.plot([0, 1], [0, 1], color="grey", lw=1.0, ls="--", label="ideal")
    for label, o in curves.items():
        a = _arr(o, f"observed[{label!r}]", 1)
        if a.shape != c.shape:
            raise ValueError(f"observed[{label!r}] has {a.size} values for {c.size} levels")
        ax.plot(c, a, marker="o", ms=3, label=label)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    ax.set_aspect("equal")
    ax.set_xlabel("nominal coverage [-]")
    ax.set_ylabel("observed coverage [-]")
    ax.legend(fontsize=8)
    ax.set_title(title)
    save_figure(fig, path)
    return fig


def plot_reliability_groups(path: PathLike, nominal: np.ndarray,
                            curves: Mapping[str, Mapping[str, np.ndarray]],
                            title: str = "Reliability per group") -> Figure:
    """Reliability diagrams per state group (one panel each), raw and calibrated intervals.

    Args:
        path: the PNG written.
        nominal: (L,) nominal levels.
        curves: ``{intervals: {group: observed (L,)}}``, e.g. ``{"raw": ...,
            "calibrated": ...}``; every entry names the same groups. Each panel's title
            gives the observed coverage at the highest nominal level per curve.
        title: the figure title.
    """
    c = _arr(nominal, "nominal", 1)
    if not curves:
        raise ValueError("plot_reliability_groups needs at least one set of curves")
    groups = list(next(iter(curves.values())))
    if not groups or any(list(g) != groups for g in curves.values()):
        raise ValueError(f"every set of curves must name the same groups, got "
                         f"{ {k: list(v) for k, v in curves.items()} }")
    fig = Figure(figsize=(3.0 * len(groups), 4.0), layout="constrained")
    axes = fig.subplots(1, len(groups), squeeze=False, sharey=True).ravel()
    for ax, g in zip(axes, groups):
        ax.plot([0, 1], [0, 1], color="grey", lw=1.0, ls="--", label="ideal")
        top = []
        for (kind, by_group), style in zip(curves.items(), ("o-", "s--", "^:")):
            a = _arr(by_group[g], f"curves[{kind!r}][{g!r}]", 1)
            if a.shape != c.shape:
                raise ValueError(f"curves[{kind!r}][{g!r}] has {a.size} values for "
                                 f"{c.size} levels")
            ax.plot(c, a, style, ms=3, lw=1.0, label=kind)
            top.append(f"{kind} {a[-1]:.3f}")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1.02)
        ax.set_box_aspect(1)  # square panels that the layout engine can place
        ax.set_xlabel("nominal coverage [-]")
        ax.set_title(f"{g}\n@{c[-1]:g}: " + ", ".join(top), fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("observed coverage [-]")
    _legend(fig, axes)
    fig.suptitle(title)
    save_figure(fig, path)
    return fig


def plot_variant_comparison(path: PathLike, variants: Sequence[str],
                            metrics: Mapping[str, np.ndarray],
                            runtime_ms: np.ndarray | None = None,
                            labels: Sequence[str] | None = None,
                            units: Mapping[str, str] | None = None,
                            outlier_ratio: float | None = OUTLIER_RATIO,
                            title: str = "Variant comparison") -> Figure:
    r"""Fig. 12: one bar panel per metric, plus a runtime panel; linear axes from zero.

    Bars start at zero so that their lengths compare. A bar above `outlier_ratio` times
    the panel's median is cut at the top of the axis (marked by a zigzag, its value
    printed), so that one outlier (E1, E6) does not flatten the bars that compete;
    None draws every bar in full.

    Args:
        path: the PNG written.
        variants: V variant names (bar order).
        metrics: ``{panel title: (V,) values}``.
        runtime_ms: (V,) runtimes in ms, drawn as the last panel, or None.
        labels: V tick labels (e.g. ``"E5\nphysics+GRU"``); default: `variants`.
        units: ``{panel title: unit}`` for the y labels.
        outlier_ratio: bars above this multiple of their panel's median are cut (see above);
            None: none.
        title: the figure title.
    """
    panels = dict(metrics)
    units = dict(units or {})
    if runtime_ms is not None:
        panels["runtime [ms]"] = runtime_ms
        units.setdefault("runtime [ms]", "ms")
    if not panels:
        raise ValueError("plot_variant_comparison needs at least one metric")
    ticks = list(labels) if labels is not None else list(variants)
    if len(ticks) != len(variants):
        raise ValueError(f"{len(ticks)} labels for {len(variants)} variants")
    rows, cols = _grid(len(panels))
    width = max(4.5, 0.85 * len(variants))  # room for a two-line label under each bar
    fig = Figure(figsize=(width * cols, 3.6 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax, (name, values) in zip(axes, panels.items()):
        a = _arr(values, name, 1)
        if a.size != len(variants):
            raise ValueError(f"metric {name!r} has {a.size} values for {len(variants)} variants")
        ax.bar(range(len(variants)), a, color=[f"C{i}" for i in range(len(variants))])
        finite = a[np.isfinite(a)]
        top = float(finite.max()) if finite.size else 1.0
        if outlier_ratio is not None and finite.size > 2:
            top = min(top, outlier_ratio * float(np.median(finite)))
        top = top * 1.18 if top > 0 else 1.0  # headroom for the value labels and a star
        ax.set_ylim(0.0, top)
        for i, v in enumerate(a):
            if not np.isfinite(v):
                ax.annotate("n/a", (i, 0), ha="center", va="bottom", fontsize=7)
            elif v > top:  # cut: zigzag at the top edge, value inside the bar
                zig_x = i + np.array([-0.4, -0.2, 0.0, 0.2, 0.4])
                zig_y = top * (0.93 + 0.02 * np.array([0, 1, 0, 1, 0]))
                ax.plot(zig_x, zig_y, color="white", lw=2.5, solid_capstyle="butt")
                ax.annotate(f"{v:.3g} \u2191", (i, top * 0.88), ha="center", va="top",
                            fontsize=7, bbox={"boxstyle": "round,pad=0.2", "fc": "white",
                                              "ec": "none"})
            else:
                ax.annotate(f"{v:.3g}", (i, v), ha="center", va="bottom", fontsize=7)
        ax.set_xticks(range(len(variants)), ticks, fontsize=7)
        ax.set_title(name, fontsize=9)
        unit = units.get(name)
        ax.set_ylabel(f"[{unit}]" if unit else "", fontsize=8)
        ax.grid(True, axis="y", alpha=0.3)
        ax.set_axisbelow(True)
    fig.suptitle(title)
    save_figure(fig, path)
    return fig


def plot_gate_heatmap(path: PathLike, t: np.ndarray, gate: np.ndarray,
                      names: Sequence[str] = STATE_NAMES[DYNAMIC], title: str = "") -> Figure:
    """Fig. 13: gate values over time as a heat map (rows = gated states, colour in [0, 1]).

    Shapes: t (T,), gate (T, G) with G = len(names).
    """
    t = _arr(t, "t", 1)
    g = _arr(gate, "gate", 2)
    _check_series(t, "gate", g, len(names))
    fig = Figure(figsize=(8.0, 0.5 * len(names) + 1.6), layout="constrained")
    ax = fig.add_subplot()
    image = ax.imshow(g.T, aspect="auto", origin="lower", cmap="viridis", vmin=0.0, vmax=1.0,
                      extent=(float(t[0]), float(t[-1]), -0.5, len(names) - 0.5),
                      interpolation="nearest")
    ax.set_yticks(range(len(names)), list(names))
    ax.set_ylabel("gated state")
    ax.set_xlabel("t [s]")
    fig.colorbar(image, ax=ax, label="gate g [-]")
    ax.set_title(title or "Gate values")
    save_figure(fig, path)
    return fig


def plot_seed_intervals(path: PathLike, variants: Sequence[str],
                        panels: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
                        units: Mapping[str, str] | None = None,
                        title: str = "Seed means with t intervals",
                        outlier_ratio: float | None = OUTLIER_RATIO) -> Figure:
    """Fig. 14: per metric, the seed mean of each variant with its t interval as error bar.

    As in `plot_variant_comparison`, a panel's scale stops at `outlier_ratio` times the
    median of its means, so that one variant far off (E6) does not squeeze the others; a
    mean above it is drawn at the top edge with its value and an arrow.

    Args:
        path: the PNG written.
        variants: V variant names.
        panels: ``{metric: (mean, ci_low, ci_high)}``, each (V,).
        units: ``{metric: unit}`` for the y labels.
        title: the figure title.
        outlier_ratio: means above this multiple of their panel's median are cut (None:
            every interval in full).
    """
    if not panels:
        raise ValueError("plot_seed_intervals needs at least one metric")
    units = units or {}
    fig = Figure(figsize=(3.8 * len(panels), 3.4), layout="constrained")
    axes = fig.subplots(1, len(panels), squeeze=False).ravel()
    x = np.arange(len(variants))
    for ax, (name, (mean, low, high)) in zip(axes, panels.items()):
        m, lo, hi = (_arr(v, name, 1) for v in (mean, low, high))
        if not m.size == lo.size == hi.size == len(variants):
            raise ValueError(f"metric {name!r} needs {len(variants)} means and bounds")
        ax.errorbar(x, m, yerr=np.vstack([m - lo, hi - m]), fmt="o", capsize=4)
        finite = m[np.isfinite(m)]
        cap = outlier_ratio * float(np.median(finite)) if (
            outlier_ratio is not None and finite.size > 2 and np.median(finite) > 0) else None
        if cap is not None and np.nanmax(hi) > cap:
            top = max(cap, float(np.nanmax(np.where(m <= cap, hi, np.nan), initial=0.0)))
            ax.set_ylim(top=top * 1.1)
            for i in np.flatnonzero(m > top * 1.1):  # off the scale: its value at the edge
                ax.annotate(f"{m[i]:.3g} \u2191", (x[i], top * 1.05), ha="center", va="top",
                            fontsize=7, bbox={"boxstyle": "round,pad=0.2", "fc": "white",
                                              "ec": "none"})
        ax.set_xticks(x, list(variants), fontsize=8)
        ax.set_title(name, fontsize=9)
        unit = units.get(name)
        ax.set_ylabel(f"mean [{unit}]" if unit else "mean", fontsize=8)
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(title)
    save_figure(fig, path)
    return fig


def plot_rollout_fan(path: PathLike, t: np.ndarray, truth: np.ndarray, center: np.ndarray,
                     std: np.ndarray, labels: Sequence[str], levels: Sequence[float],
                     horizontal: tuple[np.ndarray, np.ndarray] | None = None,
                     title: str = "") -> Figure:
    """Fig. 15: a rollout's fan chart, the truth inside the central bands of its predictive law.

    The bands are ``center ± z_p std`` for each level p of `levels`.

    Args:
        path: the PNG written.
        t: (n,) time since the rollout's start [s].
        truth: (n, S) the true states, one panel per column.
        center: (n, S) the predictive distribution's center.
        std: (n, S) its std.
        labels: S y labels with unit, one per column.
        levels: the central levels p of the bands, each in (0, 1).
        horizontal: optionally (error (n,), sigma (n,)): a last panel with the horizontal
            distance of the truth from the center [m] and the radius that holds p of a
            circular 2-D Gaussian of per-axis std sigma, ``sigma sqrt(-2 ln(1 - p))``.
        title: the figure title.
    """
    t = _arr(t, "t", 1)
    arrays = {"truth": _arr(truth, "truth", 2), "center": _arr(center, "center", 2),
              "std": _arr(std, "std", 2)}
    for k, a in arrays.items():
        _check_series(t, k, a, len(labels))
    levels = sorted(float(p) for p in levels)
    if not levels or not all(0 < p < 1 for p in levels):
        raise ValueError(f"fan chart levels must lie in (0, 1), got {levels}")
    from statistics import NormalDist

    zs = [NormalDist().inv_cdf(0.5 + p / 2) for p in levels]
    shades = np.linspace(0.45, 0.2, len(levels))
    fig, axes = _series_axes(len(labels) + (horizontal is not None), title or "Rollout fan")
    for ax, (i, label) in zip(axes, enumerate(labels)):
        for p, z, a in reversed(list(zip(levels, zs, shades))):
            half = z * arrays["std"][:, i]
            ax.fill_between(t, arrays["center"][:, i] - half, arrays["center"][:, i] + half,
                            color=ROLLOUT, alpha=float(a), lw=0, label=f"{100 * p:g} % band")
        ax.plot(t, arrays["center"][:, i], color=ROLLOUT, lw=0.8, label="rollout mean")
        ax.plot(t, arrays["truth"][:, i], color=TRUTH, lw=1.0, label="truth")
        ax.set_ylabel(label, fontsize=8)
    if horizontal is not None:
        err, sigma = (_arr(x, name, 1) for x, name in zip(horizontal, ("error", "sigma")))
        if err.shape != t.shape or sigma.shape != t.shape:
            raise ValueError(f"horizontal error and sigma need {t.size} values each")
        ax = axes[len(labels)]
        for p, a in reversed(list(zip(levels, shades))):
            ax.fill_between(t, 0.0, sigma * np.sqrt(-2.0 * np.log(1.0 - p)), color=ROLLOUT,
                            alpha=float(a), lw=0)
        ax.plot(t, err, color=TRUTH, lw=1.0)
        ax.set_ylabel("horizontal error [m]", fontsize=8)
    _legend(fig, axes)
    save_figure(fig, path)
    return fig


def plot_rollout_coverage(path: PathLike, horizons_s: np.ndarray,
                          coverage: Mapping[str, Mapping[str, Mapping[str, np.ndarray]]],
                          nominal: float, controls: Sequence[str] = (),
                          title: str = "Rollout interval coverage against horizon") -> Figure:
    """Fig. 16: rollout PICP against horizon, one panel per group, one colour per subset.

    Calibrated solid, raw dashed, the nominal level grey. Diagnostic control subsets
    (`controls`) are labelled so.

    Args:
        path: the PNG written.
        horizons_s: (K,) horizons [s].
        coverage: ``{subset: {group: {"raw": (K,), "calibrated": (K,)}}}`` (calibrated
            optional); every subset names the same groups.
        nominal: the nominal coverage level, drawn grey.
        controls: the diagnostic control subsets, labelled "(control)".
        title: the figure title.
    """
    h = _arr(horizons_s, "horizons_s", 1)
    if not coverage:
        raise ValueError("plot_rollout_coverage needs at least one subset")
    groups = list(next(iter(coverage.values())))
    fig, axes = _series_axes(len(groups), title)
    for ax, g in zip(axes, groups):
        ax.axhline(nominal, color="grey", lw=1.0, ls="--", label=f"nominal {nominal:g}")
        for k, (subset, by_group) in enumerate(coverage.items()):
            name = f"{subset} (control)" if subset in controls else subset
            for kind, style in (("calibrated", "-"), ("raw", "--")):
                if kind not in by_group[g]:
                    continue
                a = _arr(by_group[g][kind], f"coverage[{subset!r}][{g!r}][{kind!r}]", 1)
                if a.shape != h.shape:
                    raise ValueError(f"coverage[{subset!r}][{g!r}][{kind!r}] has {a.size} "
                                     f"values for {h.size} horizons")
                ax.plot(h, a, style, color=f"C{k}", marker="o", ms=3, lw=1.2,
                        label=f"{name}, {kind}")
        ax.set_ylim(0, 1.02)
        ax.set_xscale("log")
        ax.set_xticks(h, [f"{x:g}" for x in h])
        ax.minorticks_off()
        ax.set_ylabel(f"{g} PICP [-]", fontsize=8)
    for ax in axes[-1:]:
        ax.set_xlabel("horizon [s]")
    _legend(fig, axes)
    save_figure(fig, path)
    return fig
