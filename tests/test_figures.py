"""Every SPEC §4.1 figure function writes a valid, non-blank PNG and returns its Figure.

With no empty panel and every numeric axis labelled with its unit.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.image import imread

from ustar.eval import figures as F
from ustar.types import STATE_NAMES

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
RNG = np.random.default_rng(0)
T = np.arange(0, 4.0, 0.02)
TRUTH = np.cumsum(RNG.normal(size=(T.size, 12)), axis=0) * 0.1
PRED = TRUTH + RNG.normal(scale=0.05, size=TRUTH.shape)
VARIANTS = ["E2", "E3", "E4", "E5"]
FIVE_NAMES = ["u", "w", "q", "theta", "pos_d"]  # conf/evaluation figures.states_shown
FIVE = [STATE_NAMES.index(n) for n in FIVE_NAMES]
UNIT = re.compile(r"\[[^\]]+\]")  # "u [m/s]", "t [s]", "[norm.]", "[-]"


def _cases():
    subsets = ["test", "ood_wind", "ood_param"]
    return {
        "states": lambda p: F.plot_states(p, T, TRUTH, PRED, PRED + 0.1, title="ID episode"),
        "states_truth_only": lambda p: F.plot_states(p, T, TRUTH[:, :4], names=list("uvwp")),
        "grouped_rmse": lambda p: F.plot_grouped_rmse(
            p, {s: {"velocity_mps": 0.1 * i + 0.1, "rates_radps": 0.01, "attitude_rad": 0.02,
                    "position_m": 3.0} for i, s in enumerate(subsets)}),
        "derivatives": lambda p: F.plot_derivatives(p, T, TRUTH, PRED),
        "maneuver": lambda p: F.plot_maneuver_segment(
            p, T, TRUTH[:, :5], PRED[:, :5], (80, 120), score=RNG.random(T.size)),
        "states_five": lambda p: F.plot_states(p, T, TRUTH[:, FIVE], PRED[:, FIVE],
                                               names=FIVE_NAMES),
        "trajectory": lambda p: F.plot_trajectory(
            p, T, TRUTH[:, 9:12] * 100, PRED[:, 9:12] * 100),
        "horizons": lambda p: F.plot_horizon_error(
            p, np.array([0.5, 1, 2, 5, 10, 20]),
            {s: np.geomspace(0.01, 1, 6) * (i + 1) for i, s in enumerate(subsets)},
            controls=["ood_param"]),
        "intervals": lambda p: F.plot_one_step_intervals(
            p, T, TRUTH[:, FIVE], PRED[:, FIVE], np.full((T.size, 5), 0.05), z=1.96,
            names=FIVE_NAMES),
        "reliability": lambda p: F.plot_reliability(
            p, np.linspace(0.05, 0.95, 19), {"ood_wind": np.linspace(0.2, 0.97, 19)}),
        "variants": lambda p: F.plot_variant_comparison(
            p, VARIANTS, {"one-step RMSE": np.array([0.0055, 0.0056, 0.0055, 0.0051]),
                          "rollout pos. RMSE [m]": np.array([25.7, 20.9, 21.0, 18.8])},
            runtime_ms=np.array([0.4, 0.5, 0.6, 0.7]),
            units={"one-step RMSE": "norm.", "rollout pos. RMSE [m]": "m"}),
        "gate": lambda p: F.plot_gate_heatmap(p, T, RNG.random((T.size, 6))),
        "seeds": lambda p: F.plot_seed_intervals(
            p, VARIANTS, {"one-step RMSE": (np.full(4, 0.0055), np.full(4, 0.0054),
                                            np.full(4, 0.0056))}, units={"one-step RMSE": "norm."}),
    }


@pytest.mark.parametrize("name", sorted(_cases()))
def test_figure_is_a_valid_nonblank_png(tmp_path: Path, name: str):
    path = tmp_path / "figs" / f"{name}.png"
    fig = _cases()[name](path)
    assert isinstance(fig, Figure)
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    image = imread(path)[..., :3]  # (H, W, 3) floats in [0, 1]
    assert image.shape[0] > 100 and image.shape[1] > 100
    ink = np.mean(np.any(image < 0.9, axis=-1))  # share of clearly non-white pixels
    assert ink > 0.01, f"{name}: image looks blank ({ink:.4f} ink)"
    assert image.std() > 0.05
    assert not list(path.parent.glob("*.tmp"))  # the atomic write left no temporary file


def test_bad_shapes_raise_before_writing(tmp_path: Path):
    path = tmp_path / "bad.png"
    with pytest.raises(ValueError, match=r"one-step must have shape \(T=200, 12\)"):
        F.plot_states(path, T, TRUTH, PRED[:-1])
    with pytest.raises(ValueError, match="3 values for 4 variants"):
        F.plot_variant_comparison(path, VARIANTS, {"rmse": np.ones(3)})
    assert not path.exists()


def _has_data(ax) -> bool:
    return bool(ax.lines or ax.patches or ax.collections or ax.images)


def _is_number(text: str) -> bool:
    if "$" in text:  # mathtext, e.g. a log axis's 10^-2
        return True
    try:
        float(text.replace("\u2212", "-"))
    except ValueError:
        return False
    return True


def _numeric(axis) -> bool:
    """A value axis (not category names as tick labels) whose tick labels are shown."""
    texts = [t.get_text() for t in axis.get_ticklabels() if t.get_visible() and t.get_text()]
    return bool(texts) and all(_is_number(t) for t in texts)


@pytest.mark.parametrize("name", sorted(_cases()))
def test_no_empty_panel_and_every_axis_has_a_unit(tmp_path: Path, name: str):
    fig = _cases()[name](tmp_path / f"{name}.png")  # saving drew it: tick labels exist
    for ax in fig.axes:
        assert ax.get_visible() and _has_data(ax), f"{name}: empty panel {ax.get_title()!r}"
        for axis, label in ((ax.xaxis, ax.get_xlabel()), (ax.yaxis, ax.get_ylabel())):
            if _numeric(axis):
                assert UNIT.search(label), f"{name}: axis label {label!r} has no [unit]"


@pytest.mark.parametrize(("n", "shape"), [(5, (5, 1)), (4, (2, 2)), (6, (2, 3)), (12, (4, 3)),
                                          (3, (1, 3)), (7, (7, 1))])
def test_grid_has_no_empty_cell(n: int, shape: tuple[int, int]):
    assert F._grid(n) == shape


@pytest.mark.parametrize("case", ["states_five", "intervals", "derivatives"])
def test_time_series_share_a_labelled_time_axis(tmp_path: Path, case: str):
    fig = _cases()[case](tmp_path / "f.png")
    geometry = fig.axes[0].get_subplotspec().get_gridspec().get_geometry()
    shown = [ax for ax in fig.axes if ax.get_visible()]
    assert geometry[0] * geometry[1] == len(shown)  # a full grid, no hidden spare cell
    bottom = [ax for ax in fig.axes if ax.get_subplotspec().is_last_row()]
    assert bottom and all(ax.get_xlabel() == "t [s]" for ax in bottom)


def test_derivative_units_are_per_second(tmp_path: Path):
    fig = _cases()["derivatives"](tmp_path / "f.png")
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert labels[0] == "du/dt [m/s²]" and labels[3] == "dp/dt [rad/s²]"
    assert labels[6] == "dphi/dt [rad/s]" and labels[9] == "dpos_n/dt [m/s]"


def test_interval_band_is_wider_than_the_line(tmp_path: Path):
    fig = _cases()["intervals"](tmp_path / "f.png")
    for ax in fig.axes:
        band = ax.collections[0].get_paths()[0].vertices[:, 1]
        low, high = ax.get_ylim()
        # the ±1.96 sigma band of the residual spans a good share of the axis (drawn
        # around the state instead, it was thinner than the line)
        assert (band.max() - band.min()) / (high - low) > 0.3
        assert "inside" in ax.get_title(loc="right")


def test_control_subset_is_dashed_on_top(tmp_path: Path):
    fig = _cases()["horizons"](tmp_path / "f.png")
    lines = {ln.get_label(): ln for ln in fig.axes[0].lines}
    control = lines["ood_param (control)"]
    assert control.get_linestyle() == "--"
    assert lines["test"].get_linestyle() == "-"
    assert control.get_zorder() > lines["test"].get_zorder()
    assert control.get_linewidth() < lines["test"].get_linewidth()  # the curve below shows


def test_trajectory_is_a_top_view_and_altitude_over_time(tmp_path: Path):
    fig = _cases()["trajectory"](tmp_path / "f.png")
    top, alt = fig.axes
    assert top.name == "rectilinear" and alt.name == "rectilinear"  # no 3-D box
    assert (top.get_xlabel(), top.get_ylabel()) == ("east [m]", "north [m]")
    assert top.get_aspect() == 1.0  # equal scales: distances read true
    assert alt.get_xlabel() == "t [s]" and "altitude" in alt.get_ylabel()
    truth = alt.lines[0].get_ydata()
    np.testing.assert_allclose(truth, -TRUTH[:, 11] * 100)  # altitude = -down


def test_variant_bars_are_linear_and_an_outlier_is_cut(tmp_path: Path):
    values = np.array([0.20, 0.25, 1.8, 0.22])
    fig = F.plot_variant_comparison(tmp_path / "f.png", VARIANTS, {"20 s RMSE": values},
                                    labels=[f"{v}\nlabel" for v in VARIANTS])
    ax = fig.axes[0]
    assert ax.get_yscale() == "linear" and ax.get_ylim()[0] == 0.0
    assert 0.25 < ax.get_ylim()[1] < 1.8  # the outlier no longer sets the scale ...
    assert any("1.8" in t.get_text() for t in ax.texts)  # ... and its value is printed
    assert [t.get_text() for t in ax.get_xticklabels()] == [f"{v}\nlabel" for v in VARIANTS]
    fig = F.plot_variant_comparison(tmp_path / "g.png", VARIANTS, {"20 s RMSE": values},
                                    outlier_ratio=None)
    assert fig.axes[0].get_ylim()[1] >= 1.8


def test_seed_intervals_cut_a_far_off_variant(tmp_path: Path) -> None:
    """Fig. 14: one variant 30x off (E6) leaves the others readable, its value printed."""
    mean = np.array([0.25, 0.26, 0.28, 7.5])
    fig = F.plot_seed_intervals(tmp_path / "f14.png", VARIANTS,
                                {"20 s RMSE": (mean, mean - 0.02, mean + 0.02)})
    ax = fig.axes[0]
    assert 0.30 < ax.get_ylim()[1] < 1.0  # the three close variants' intervals fill the panel
    assert any("7.5 \u2191" in t.get_text() for t in ax.texts)
    whole = F.plot_seed_intervals(tmp_path / "f14b.png", VARIANTS,
                                  {"20 s RMSE": (mean, mean - 0.02, mean + 0.02)},
                                  outlier_ratio=None)
    assert whole.axes[0].get_ylim()[1] > 7.5 and not whole.axes[0].texts
