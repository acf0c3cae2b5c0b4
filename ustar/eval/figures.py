"""Figures of SPEC §4.1, each written as one PNG from plain numpy arrays.

Every function takes the output path first, draws with matplotlib's object API (no
pyplot: no global state, no GUI backend, safe in worker processes), saves the PNG
atomically (temporary file in the same folder, then rename) and returns the `Figure`,
so the caller can also log it to TensorBoard (``SummaryWriter.add_figure``). Figure
numbers refer to SPEC §4.1.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ustar.types import STATE_NAMES, UNITS

__all__ = [
    "plot_derivatives",
    "plot_gate_heatmap",
    "plot_grouped_rmse",
    "plot_horizon_error",
    "plot_maneuver_segment",
    "plot_one_step_intervals",
    "plot_reliability",
    "plot_seed_intervals",
    "plot_states",
    "plot_trajectory_3d",
    "plot_variant_comparison",
    "save_figure",
]

PathLike = str | os.PathLike[str]
TRUTH, ONE_STEP, ROLLOUT, REF = "black", "tab:blue", "tab:red", "tab:green"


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


def _grid(n: int) -> tuple[int, int]:
    cols = 3 if n > 4 else n
    return -(-n // cols), cols


def _label(name: str) -> str:
    unit = UNITS.get(name)
    return f"{name} [{unit}]" if unit else name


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
    rows, cols = _grid(len(names))
    fig = Figure(figsize=(4.0 * cols, 2.2 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False, sharex=True).ravel()
    for i, name in enumerate(names):
        ax = axes[i]
        for label, a, color, style in data:
            ax.plot(t, a[:, i], style, color=color, lw=1.0, label=label)
        ax.set_ylabel(_label(name), fontsize=8)
    for ax in axes[len(names):]:
        ax.set_visible(False)
    for ax in axes[max(0, len(names) - cols):len(names)]:
        ax.set_xlabel("t [s]")
    axes[0].legend(fontsize=7)
    if title:
        fig.suptitle(title)
    save_figure(fig, path)
    return fig


def plot_grouped_rmse(path: PathLike, rmse: Mapping[str, Mapping[str, float]],
                      title: str = "Grouped RMSE per subset") -> Figure:
    """Fig. 5: one bar panel per state group (each in its unit), bars per subset.

    Args:
        rmse: ``{subset: {group: value}}``, e.g. ``{"test": {"velocity_mps": 0.1, ...}}``.
    """
    if not rmse:
        raise ValueError("plot_grouped_rmse needs at least one subset")
    subsets = list(rmse)
    groups = list(next(iter(rmse.values())))
    fig = Figure(figsize=(3.2 * len(groups), 3.2), layout="constrained")
    axes = fig.subplots(1, len(groups), squeeze=False).ravel()
    colors = [f"C{i}" for i in range(len(subsets))]
    for ax, group in zip(axes, groups):
        values = [float(rmse[s].get(group, np.nan)) for s in subsets]
        ax.bar(range(len(subsets)), values, color=colors)
        ax.set_xticks(range(len(subsets)), subsets, rotation=30, ha="right", fontsize=8)
        ax.set_title(group, fontsize=9)
    axes[0].set_ylabel("RMSE")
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
    rows, cols = _grid(len(names))
    fig = Figure(figsize=(4.0 * cols, 2.2 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False, sharex=True).ravel()
    for i, name in enumerate(names):
        axes[i].plot(t, a[:, i], color=TRUTH, lw=1.0, label="clean")
        axes[i].plot(t, b[:, i], "--", color=ROLLOUT, lw=1.0, label="predicted")
        axes[i].set_ylabel(f"d{name}/dt", fontsize=8)
    for ax in axes[len(names):]:
        ax.set_visible(False)
    axes[0].legend(fontsize=7)
    fig.suptitle(title or "Derivative comparison")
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
        axes[-1].set_ylabel("maneuver score", fontsize=8)
        axes[-1].set_ylim(0, 1)
    for ax in axes:
        ax.axvspan(t[start], t[stop - 1], color="orange", alpha=0.2)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title or f"High-maneuver segment {t[start]:.2f}-{t[stop - 1]:.2f} s")
    save_figure(fig, path)
    return fig


def plot_trajectory_3d(path: PathLike, truth_ned: np.ndarray, rollout_ned: np.ndarray,
                       reference_ned: np.ndarray | None = None, title: str = "") -> Figure:
    """Fig. 8: 3-D trajectory (east, north, altitude = -down), truth vs rollout.

    Shapes: (T, 3) NED positions in metres; `reference_ned` e.g. the JSBSim local one.
    """
    lines = [("truth", truth_ned, TRUTH, "-"), ("rollout", rollout_ned, ROLLOUT, "--"),
             ("JSBSim reference", reference_ned, REF, ":")]
    fig = Figure(figsize=(6.5, 5.5), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    for label, x, color, style in lines:
        if x is None:
            continue
        a = _arr(x, label, 2)
        if a.shape[1] != 3:
            raise ValueError(f"{label} positions must have shape (T, 3), got {a.shape}")
        ax.plot(a[:, 1], a[:, 0], -a[:, 2], style, color=color, lw=1.2, label=label)
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_zlabel("altitude [m]")
    ax.legend(fontsize=8)
    fig.suptitle(title or "Trajectory")
    save_figure(fig, path)
    return fig


def plot_horizon_error(path: PathLike, horizons_s: np.ndarray,
                       errors: Mapping[str, np.ndarray], ylabel: str = "RMSE (normalised)",
                       log: bool = True, title: str = "Horizon-wise error") -> Figure:
    """Fig. 9: error against rollout horizon, one line per subset.

    Shapes: horizons_s (K,); each errors[subset] (K,).
    """
    h = _arr(horizons_s, "horizons_s", 1)
    fig = Figure(figsize=(6.5, 4.0), layout="constrained")
    ax = fig.add_subplot()
    for subset, e in errors.items():
        a = _arr(e, f"errors[{subset!r}]", 1)
        if a.shape != h.shape:
            raise ValueError(f"errors[{subset!r}] has {a.size} values for {h.size} horizons")
        ax.plot(h, a, marker="o" if h.size <= 30 else None, ms=3, label=subset)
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
    """Fig. 10: one-step means with their ``mean ± z·std`` intervals against the truth."""
    t = _arr(t, "t", 1)
    arrays = {"truth": _arr(truth, "truth", 2), "mean": _arr(mean, "mean", 2),
              "std": _arr(std, "std", 2)}
    for k, a in arrays.items():
        _check_series(t, k, a, len(names))
    m, s = arrays["mean"], arrays["std"]
    rows, cols = _grid(len(names))
    fig = Figure(figsize=(4.0 * cols, 2.2 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False, sharex=True).ravel()
    for i, name in enumerate(names):
        axes[i].fill_between(t, m[:, i] - z * s[:, i], m[:, i] + z * s[:, i],
                             color=ONE_STEP, alpha=0.25, lw=0, label=f"±{z:.2f}σ")
        axes[i].plot(t, m[:, i], color=ONE_STEP, lw=1.0, label="mean")
        axes[i].plot(t, arrays["truth"][:, i], color=TRUTH, lw=0.8, label="truth")
        axes[i].set_ylabel(_label(name), fontsize=8)
    for ax in axes[len(names):]:
        ax.set_visible(False)
    axes[0].legend(fontsize=7)
    fig.suptitle(title or "One-step means with intervals")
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
    ax.set_xlabel("nominal coverage")
    ax.set_ylabel("observed coverage")
    ax.legend(fontsize=8)
    ax.set_title(title)
    save_figure(fig, path)
    return fig


def plot_variant_comparison(path: PathLike, variants: Sequence[str],
                            metrics: Mapping[str, np.ndarray],
                            runtime_ms: np.ndarray | None = None,
                            title: str = "Variant comparison") -> Figure:
    """Fig. 12: one log-scale bar panel per metric, plus a linear runtime panel.

    Shapes: each metrics[name] and runtime_ms (V,) with V = len(variants).
    """
    panels = dict(metrics)
    if runtime_ms is not None:
        panels["runtime [ms]"] = runtime_ms
    if not panels:
        raise ValueError("plot_variant_comparison needs at least one metric")
    width = max(3.4, 0.5 * len(variants))  # room for one value label per bar
    fig = Figure(figsize=(width * len(panels), 3.4), layout="constrained")
    axes = fig.subplots(1, len(panels), squeeze=False).ravel()
    for ax, (name, values) in zip(axes, panels.items()):
        a = _arr(values, name, 1)
        if a.size != len(variants):
            raise ValueError(f"metric {name!r} has {a.size} values for {len(variants)} variants")
        ax.bar(range(len(variants)), a, color=[f"C{i}" for i in range(len(variants))])
        positive = a[np.isfinite(a) & (a > 0)]
        if name == "runtime [ms]" or positive.size == 0:
            ax.set_ylim(bottom=0)  # runtime on a linear axis from zero
        else:
            # log scale so that E1's ~20x error shares an axis with the learned variants;
            # bars start a whole decade below the smallest value, never at an arbitrary floor
            ax.set_yscale("log")
            ax.set_ylim(bottom=10.0 ** np.floor(np.log10(positive.min())))
        for i, v in enumerate(a):
            ax.annotate(f"{v:.3g}", (i, v), ha="center", va="bottom", fontsize=7)
        ax.set_xticks(range(len(variants)), list(variants), fontsize=8)
        ax.set_title(name, fontsize=9, pad=12)
    fig.suptitle(title)
    save_figure(fig, path)
    return fig


def plot_gate_heatmap(path: PathLike, t: np.ndarray, gate: np.ndarray,
                      names: Sequence[str] = STATE_NAMES[:6], title: str = "") -> Figure:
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
    ax.set_xlabel("t [s]")
    fig.colorbar(image, ax=ax, label="gate g")
    ax.set_title(title or "Gate values")
    save_figure(fig, path)
    return fig


def plot_seed_intervals(path: PathLike, variants: Sequence[str],
                        panels: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
                        title: str = "Five-seed means with 95 % t intervals") -> Figure:
    """Fig. 14: per metric, the seed mean of each variant with its t interval as error bar.

    Args:
        variants: V variant names.
        panels: ``{metric: (mean, ci_low, ci_high)}``, each (V,).
    """
    if not panels:
        raise ValueError("plot_seed_intervals needs at least one metric")
    fig = Figure(figsize=(3.6 * len(panels), 3.4), layout="constrained")
    axes = fig.subplots(1, len(panels), squeeze=False).ravel()
    x = np.arange(len(variants))
    for ax, (name, (mean, low, high)) in zip(axes, panels.items()):
        m, lo, hi = (_arr(v, name, 1) for v in (mean, low, high))
        if not m.size == lo.size == hi.size == len(variants):
            raise ValueError(f"metric {name!r} needs {len(variants)} means and bounds")
        ax.errorbar(x, m, yerr=np.vstack([m - lo, hi - m]), fmt="o", capsize=4)
        ax.set_xticks(x, list(variants), fontsize=8)
        ax.set_title(name, fontsize=9)
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(title)
    save_figure(fig, path)
    return fig
