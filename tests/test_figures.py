"""Every SPEC §4.1 figure function writes a valid, non-blank PNG and returns its Figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.image import imread

from ustar.eval import figures as F

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
RNG = np.random.default_rng(0)
T = np.arange(0, 4.0, 0.02)
TRUTH = np.cumsum(RNG.normal(size=(T.size, 12)), axis=0) * 0.1
PRED = TRUTH + RNG.normal(scale=0.05, size=TRUTH.shape)
VARIANTS = ["E2", "E3", "E4", "E5"]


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
        "trajectory": lambda p: F.plot_trajectory_3d(
            p, TRUTH[:, 9:12] * 100, PRED[:, 9:12] * 100, TRUTH[:, 9:12] * 100 + 1),
        "horizons": lambda p: F.plot_horizon_error(
            p, np.array([0.5, 1, 2, 5, 10, 20]),
            {s: np.geomspace(0.01, 1, 6) * (i + 1) for i, s in enumerate(subsets)}),
        "intervals": lambda p: F.plot_one_step_intervals(
            p, T, TRUTH, PRED, np.full_like(PRED, 0.05), z=1.96),
        "reliability": lambda p: F.plot_reliability(
            p, np.linspace(0.05, 0.95, 19), {"ood_wind": np.linspace(0.2, 0.97, 19)}),
        "variants": lambda p: F.plot_variant_comparison(
            p, VARIANTS, {"one-step RMSE": np.array([0.0055, 0.0056, 0.0055, 0.0051]),
                          "rollout pos. RMSE [m]": np.array([25.7, 20.9, 21.0, 18.8])},
            runtime_ms=np.array([0.4, 0.5, 0.6, 0.7])),
        "gate": lambda p: F.plot_gate_heatmap(p, T, RNG.random((T.size, 6))),
        "seeds": lambda p: F.plot_seed_intervals(
            p, VARIANTS, {"one-step RMSE": (np.full(4, 0.0055), np.full(4, 0.0054),
                                            np.full(4, 0.0056))}),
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
