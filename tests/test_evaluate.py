"""The evaluation protocol end to end: oracle and blow-up models, a trained run, eval.py."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import Tensor, nn

from tests.conftest import compose_train
from ustar.cli.train import run
from ustar.data.episodes import load_dataset
from ustar.data.normalization import fit_statistics
from ustar.eval.evaluate import evaluate_subset, rollout_episodes
from ustar.models.predictor import Normalizer
from ustar.types import Prediction
from ustar.utils.build import to_plain

ROOT = Path(__file__).resolve().parents[1]
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def settings() -> dict:
    return to_plain(compose_train("paths.output_dir=/unused").evaluation)


@pytest.fixture(scope="module")
def episodes(tiny_root: Path) -> dict:
    return load_dataset(tiny_root).by_subset


class Oracle(nn.Module):
    """Returns the recorded next state of whatever state it is shown (looked up exactly)."""

    probabilistic = False
    physics_coefficient = None

    def __init__(self, eps: list, dt: float, blow_up_mps: float = 0.0) -> None:
        super().__init__()
        self.dt = dt
        self.norm = Normalizer()
        self.norm.set(fit_statistics(eps, 50))
        self.weight = nn.Parameter(torch.zeros(1))
        self.blow_up = blow_up_mps
        self.next = {}
        for e in eps:  # keyed by the float32 row: the same key in float64 evaluation too
            x = torch.from_numpy(e.states)
            for k in range(len(x) - 1):
                self.next[x[k].float().numpy().tobytes()] = x[k + 1]

    def forward(self, states: Tensor, controls: Tensor, wind: Tensor) -> Prediction:
        current = states[:, -1]
        mean = torch.stack([self.next[row.float().numpy().tobytes()].to(states.dtype)
                            if self.blow_up == 0 else row for row in current])
        if self.blow_up:
            mean = mean.clone()
            mean[:, 0] += self.blow_up
        return Prediction(mean=mean)


def test_oracle_gives_zero_error(episodes, settings) -> None:
    eps = episodes["test"]
    result = evaluate_subset(Oracle(eps, 0.02), "test", eps, 50, settings)
    m = result.metrics
    assert m["test/one_step_rmse"] == 0.0
    assert m["test/rmse_position_m"] == 0.0
    assert m["test/deriv_rmse_velocity"] == 0.0
    assert m["test/diverged_episodes"] == 0.0
    # the rollout runs in float32: exact up to rounding
    assert m["test/rollout_pos_rmse_m"] < 1e-3
    assert m["test/rollout_rmse@2s"] < 1e-5
    # JSBSim's own position and the kinematic reference agree to millimetres
    assert m["test/position_reference_gap_m"] < 0.01
    assert abs(m["test/rollout_pos_rmse_m_jsb"] - m["test/position_reference_gap_m"]) < 1e-3
    assert len(result.horizons) == 201 - 50


class IncrementOracle(Oracle):
    """Adds the exact recorded increment to the state it is shown, as a predictor does."""

    def __init__(self, eps: list, dt: float) -> None:
        super().__init__(eps, dt)
        for e in eps:
            x = torch.from_numpy(e.states)
            for k in range(len(x) - 1):
                self.next[x[k].float().numpy().tobytes()] = x[k + 1] - x[k]

    def forward(self, states: Tensor, controls: Tensor, wind: Tensor) -> Prediction:
        current = states[:, -1]
        return Prediction(mean=current + torch.stack(
            [self.next[row.float().numpy().tobytes()] for row in current]).to(states.dtype))


def test_one_step_scores_are_not_float32_rounding(episodes) -> None:
    """A perfect increment scores zero in position and heading, which float32 cannot hold.

    In float32, x + increment at a 2 km position rounds by up to 6e-5 m: the size of a
    physics-based model's whole one-step position error (review of the evaluation).
    """
    from ustar.eval.evaluate import one_step_predictions

    eps = episodes["test"]
    out = one_step_predictions(IncrementOracle(eps, 0.02), eps, 50, 4096)
    err = out["mean"] - out["target"]
    assert np.abs(err).max() < 1e-9
    assert out["mean"].dtype == np.float64


def test_blow_up_is_marked_diverged_at_the_right_step(episodes, settings) -> None:
    eps = episodes["test"]
    # u grows 20 m/s per step from ~51 m/s: the 5th prediction passes the 150 m/s bound
    net = Oracle(eps, 0.02, blow_up_mps=20.0)
    rolls = rollout_episodes(net, eps, 50)
    first = [int(np.argmax(np.abs(r[:, 0]) > 150)) for r in rolls]
    result = evaluate_subset(net, "test", eps, 50, settings)
    assert result.metrics["test/diverged_episodes"] == len(eps)
    for ep_result, k in zip(result.episodes, first):
        u0 = float(np.float32(ep_result.episode.states[49, 0]))
        assert k == 49 + int(np.floor((150.0 - u0) / 20.0)) + 1
        assert ep_result.diverged_at == k
        assert ep_result.row["diverged_at_s"] == pytest.approx(ep_result.episode.t[k])
        assert np.isnan(ep_result.rollout[k:]).all() and np.isfinite(ep_result.rollout[:k]).all()


@pytest.mark.jsbsim  # the end-to-end run on real simulator data
def test_trained_run_is_evaluated_with_every_output(jsbsim_cfg, tmp_path: Path) -> None:
    c = jsbsim_cfg("experiment=E5", "eval=true", f"paths.output_dir={tmp_path / 'run'}")
    metrics = run(c)
    out = tmp_path / "run" / "eval"
    saved = json.loads((out / "metrics.json").read_text())
    for s in ("test", "ood_wind", "ood_param", "ood_delay", "ood_noise"):
        for key in ("one_step_rmse", "rmse_velocity_mps", "rmse_rates_radps",
                    "rmse_attitude_rad", "rmse_position_m", "rmse_q", "deriv_rmse_velocity",
                    "rollout_pos_rmse_m", "rollout_pos_rmse_m_jsb", "rollout_rmse@0.5s",
                    "rollout_err@2s", "diverged_episodes", "maneuver_segments",
                    "nll", "picp90", "picp95", "mpiw95", "calibration_error",
                    "gate_mean_w", "gate_sd_w", "gate_min_w", "residual_fraction_q",
                    "gate_wind_change_u", "gate_spearman_wind_w"):
            assert f"{s}/{key}" in saved, f"{s}/{key}"
        assert 0.0 <= saved[f"{s}/picp95"] <= 1.0
    assert saved["gate/lambda_init"] == 1.0
    assert saved["cost/one_step_ms_b256"] > 0 and saved["cost/params"] > 0
    assert metrics["test/picp95"] == saved["test/picp95"]  # merged into the run's metrics
    for name in ("per_episode.csv", "horizons.csv", "segments.csv", "calibration.csv"):
        assert (out / name).read_text().count("\n") > 1
    pngs = sorted((out / "figures").glob("*.png"))
    assert {p.name[:5] for p in pngs} >= {"fig03", "fig04", "fig05", "fig06", "fig08", "fig09",
                                         "fig10", "fig11", "fig13"}
    assert all(p.read_bytes()[:8] == PNG for p in pngs)
    report = (out / "report.md").read_text()
    assert "ood_noise (stored-noise diagnostic control)" in report
    assert "fig05_grouped_rmse.png" in report
    assert "| subset | one-step RMSE [norm.] | velocity RMSE [m/s] |" in report
    assert "reference gap [m]" in report and "(JSBSim ref.)" not in report
    assert list((tmp_path / "run" / "tensorboard").glob("events.out.tfevents.*"))


def test_report_columns_have_units_and_one_number_format() -> None:
    from omegaconf import OmegaConf

    from ustar.eval.report import format_column, report_markdown

    # four significant digits, trailing zeros kept, one notation per column
    assert format_column([0.0223, 0.0034, None], 4) == ["0.02230", "0.003400", "–"]
    assert format_column([3.7424e-07, 2.2e-04], 4) == ["3.742e-07", "2.200e-04"]
    assert format_column([126.59, 9.99996, float("nan")], 4) == ["126.6", "10.00", "–"]
    metrics = {"test/one_step_rmse": 0.013571, "ood_wind/one_step_rmse": 0.0168,
               "test/rmse_attitude_rad": 3.7424e-07, "ood_wind/rmse_attitude_rad": 0.0002,
               "test/rollout_pos_rmse_m": 26.957, "test/rollout_pos_rmse_m_jsb": 26.9581,
               "test/position_reference_gap_m": 6.65e-05, "test/diverged_episodes": 0.0,
               "test/rollout_rmse@0.5s": 0.0259293, "ood_wind/rollout_rmse@0.5s": 0.1}
    md = report_markdown(Path("run"), OmegaConf.create({"name": "E5", "seed": 42}), metrics,
                         ["test", "ood_wind"], ["ood_wind"], [])
    table = md.split("## One-step and rollout")[1].split("##")[0]
    header = next(line for line in table.splitlines() if line.startswith("| subset"))
    assert all("[" in h for h in header.strip("| ").split(" | ")[1:])  # a unit per column
    assert "| test | 0.01357 | – | – | 3.742e-07 | – | 26.96 | 6.650e-05 | – | 0 |" in table
    assert "| ood_wind (stored-noise diagnostic control) | 0.01680 | – | – | 2.000e-04 |" \
        in table
    # the JSBSim-reference RMSE is explained beside the table, with its value
    assert "26.96 m on test (`rollout_pos_rmse_m_jsb`" in table
    assert "| subset | h = 0.5 s [norm.] |" in md and "| test | 0.02593 |" in md


def test_eval_cli_subset_and_aggregate(cfg, tmp_path: Path) -> None:
    for seed in (1, 2):
        run(cfg("experiment=E2", "eval=true", f"seed={seed}",
                "evaluation.figures.enabled=false",  # each run's own: tested elsewhere
                f"paths.output_dir={tmp_path / 'multi' / f'seed{seed}'}"))
    run_dir = tmp_path / "multi" / "seed1"
    subprocess.run([sys.executable, str(ROOT / "eval.py"), f"run={run_dir}", "subset=ood_wind",
                    "evaluation.cost.repeats=2", "evaluation.figures.enabled=false",
                    f"paths.log_dir={tmp_path / 'logs'}"],
                   check=True, cwd=ROOT, capture_output=True, timeout=300)
    partial = json.loads((run_dir / "eval/subset=ood_wind/metrics.json").read_text())
    assert "ood_wind/one_step_rmse" in partial and "test/one_step_rmse" not in partial
    subprocess.run([sys.executable, str(ROOT / "eval.py"), f"aggregate={tmp_path / 'multi'}",
                    f"paths.log_dir={tmp_path / 'logs'}"], check=True, cwd=ROOT,
                   capture_output=True, timeout=300)
    summary = (tmp_path / "multi" / "summary.csv").read_text()
    assert "E2,test/one_step_rmse,2" in summary


@pytest.mark.parametrize(("seconds", "expected"), [(10.0, None), (20.0, 0.1), (30.0, 0.1)])
def test_the_20_s_rollout_score_of_an_episode_needs_20_s(seconds: float, expected) -> None:
    """A real-flight segment shorter than 20 s has no rollout_rmse@20s (was its whole RMSE)."""
    from types import SimpleNamespace

    from ustar.eval.evaluate import RolloutErrors, _episode_result

    H, dt = 50, 0.02
    T = H + round(seconds / dt)
    z = np.full((T - H, 12), 0.1)
    z[round(20 / dt):] = 9.0  # beyond 20 s: must not count
    ep = SimpleNamespace(length=T, states=np.zeros((T, 12)), t=np.arange(T) * dt, id=0)
    r = RolloutErrors(np.zeros((T, 12)), None, z, np.zeros((T - H, 3)), None, None)
    split = {"err": [np.zeros((T - H, 12))], "mean": [np.zeros((T - H, 12))]}
    row = _episode_result("test", ep, r, np.zeros(T), [], split, 0, H, np.ones(12), dt).row
    if expected is None:
        assert np.isnan(row["rollout_rmse@20s"])
    else:
        assert row["rollout_rmse@20s"] == pytest.approx(expected)
