"""Uncertainty through the rollout (issue 13, item 3).

Trajectory sampling, interval scores, the val calibration, the seed ensemble and their
refusals.
"""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import Tensor

from ustar.channels import STATE_DIM, UNCERTAINTY_GROUPS
from ustar.data.episodes import Episode
from ustar.eval.ensemble import EnsembleError, ensemble_members, evaluate_ensemble
from ustar.eval.multistart import rollout_starts
from ustar.eval.rollout_uncertainty import (
    Moments,
    fit_rollout_calibration,
    interval_metrics,
    sampled_moments,
    scale_table,
    subset_generator,
)
from ustar.models.rollout import NoVarianceHeadError, rollout, sample_rollout
from ustar.types import Prediction

LIMITS = {"max_abs_velocity_mps": 150.0, "max_abs_rate_radps": 10.0,
          "max_abs_phi_theta_rad": 3.1416, "max_position_error_m": 5000.0}
CPU = torch.device("cpu")


class ToyAR:
    """x' = a x + b tanh(mean of the window) + sigma eps: an AR(1) "net" with a known law.

    A known predictive law, any history length (Predictor signature).
    """

    def __init__(self, a: float = 0.9, sigma: float = 0.1, b: float = 0.05) -> None:
        self.a, self.sigma, self.b = a, sigma, b

    def __call__(self, states: Tensor, controls: Tensor, wind: Tensor) -> Prediction:
        mean = self.a * states[:, -1] + self.b * torch.tanh(states.mean(dim=1)) \
            + 0.01 * controls[:, -1, :1]
        return Prediction(mean=mean, std=torch.full_like(mean, self.sigma))


def toy_episodes(n: int, length: int, net: ToyAR, seed: int) -> list[Episode]:
    """Episodes drawn from the toy's own law (truth = one more draw of the process)."""
    rng = np.random.default_rng(seed)
    eps = []
    for i in range(n):
        x = np.zeros((length, STATE_DIM))
        x[:6] = rng.normal(0, 0.2, size=(6, STATE_DIM))
        controls = rng.normal(0, 1, size=(length, 4))
        for k in range(6, length):
            window = torch.from_numpy(x[k - 6:k][None]).float()
            c = torch.from_numpy(controls[k - 6:k][None]).float()
            mean = net(window, c, torch.zeros(1, 6, 3)).mean[0].double().numpy()
            x[k] = mean + net.sigma * rng.normal(size=STATE_DIM)
        eps.append(Episode(i, "toy", np.arange(length) * 0.1, x, controls,
                           np.zeros((length, 3))))
    return eps


def test_zero_variance_sampling_equals_the_deterministic_rollout_exactly() -> None:
    net = ToyAR(sigma=0.0)
    g = torch.Generator().manual_seed(0)
    states = torch.randn(3, 6, STATE_DIM, generator=g)
    controls = torch.randn(3, 6 + 40, 4, generator=g)
    wind = torch.zeros(3, 6 + 40, 3)
    det = rollout(net, states, controls, wind, 40)["mean"]
    samples = sample_rollout(net, states, controls, wind, 40, particles=5, generator=g)
    assert samples.shape == (3, 5, 40, STATE_DIM)
    for k in range(5):
        assert torch.equal(samples[:, k], det)
    # and with a variance, particles differ, reproducibly from the seed
    noisy = ToyAR(sigma=0.1)
    a = sample_rollout(noisy, states, controls, wind, 40, 5, torch.Generator().manual_seed(3))
    b = sample_rollout(noisy, states, controls, wind, 40, 5, torch.Generator().manual_seed(3))
    assert torch.equal(a, b) and not torch.equal(a[:, 0], a[:, 1])


def test_sampling_reads_the_input_mode_like_the_deterministic_rollouts() -> None:
    from ustar.channels import STATE_NAMES
    from ustar.data.inputs import InputModes, WindEstimate
    from ustar.eval.multistart import deterministic_rollouts

    net = ToyAR(sigma=0.0)
    eps = toy_episodes(4, 6 + 20, net, seed=2)
    rng = np.random.default_rng(5)
    for e in eps:  # noisy obs_* columns with a dropout, a wind to estimate
        e.wind = rng.normal(0, 2.0, size=(e.length, 3))
        obs = e.states + rng.normal(0, 0.3, size=e.states.shape)
        e.extra = {**{f"obs_{n}": obs[:, i] for i, n in enumerate(STATE_NAMES)},
                   "obs_available": np.r_[np.ones(3), 0.0, np.ones(e.length - 4)]}
    starts = rollout_starts(eps, 6, every=7, steps=12)
    modes = InputModes("observed", "estimated", WindEstimate(1.0, 0.5, 0.3, False))
    m = sampled_moments(net, eps, starts, 6, 3, subset_generator(0, "toy", CPU), LIMITS, 2,
                        CPU, modes, seed=9)
    det, truth = deterministic_rollouts(net, eps, starts, 6, LIMITS, 5, CPU, modes, seed=9)
    np.testing.assert_array_equal(m.center, det)  # zero variance: every particle the mean
    np.testing.assert_array_equal(m.truth, truth)  # scored on the clean states
    clean = sampled_moments(net, eps, starts, 6, 3, subset_generator(0, "toy", CPU), LIMITS,
                            2, CPU)
    assert not np.allclose(clean.center, m.center)


def test_sampling_a_model_without_variance_head_points_to_the_ensemble() -> None:
    def deterministic(states: Tensor, controls: Tensor, wind: Tensor) -> Prediction:
        return Prediction(mean=states[:, -1])

    x = torch.zeros(2, 6, STATE_DIM)
    with pytest.raises(NoVarianceHeadError, match="ensemble=SWEEP_DIR"):
        sample_rollout(deterministic, x, torch.zeros(2, 10, 4), torch.zeros(2, 10, 3), 4, 3,
                       torch.Generator())


def test_sampled_intervals_of_a_known_stochastic_system_cover_at_the_nominal_rate() -> None:
    net = ToyAR(b=0.0)  # a pure AR(1) (plus the recorded controls): its spread is known
    eps = toy_episodes(120, 6 + 20, net, seed=1)
    starts = rollout_starts(eps, 6, every=100, steps=20)  # one start per episode
    assert len(starts) == 120
    m = sampled_moments(net, eps, starts, 6, 200, subset_generator(0, "toy", CPU), LIMITS,
                        batch_starts=64, device=CPU)
    out = interval_metrics("toy/", m, 0.1, [0.5, 1.0, 2.0], 0.95, np.ones(STATE_DIM))
    for h in ("0.5s", "1s", "2s"):
        for g in UNCERTAINTY_GROUPS:
            assert 0.91 <= out[f"toy/rollout_picp95@{h}/{g}"] <= 0.99, (h, g)
        assert out[f"toy/rollout_starts@{h}"] == 120
    # the 2 s spread is the AR(1) process's: sigma sqrt(sum a^2k), about 0.29, not 0.1 sqrt(20)
    width = out["toy/rollout_mpiw95@2s/velocity"]
    expected = 2 * 1.96 * 0.1 * math.sqrt(sum(0.9 ** (2 * k) for k in range(20)))
    assert width == pytest.approx(expected, rel=0.1)


def test_a_start_with_one_particle_left_is_not_scored() -> None:
    from ustar.eval.multistart import Start

    rng = np.random.default_rng(0)
    B, n, P = 40, 25, 32
    x = rng.normal(size=(B, P, n, STATE_DIM))
    x[0, 1:, 10:] = np.nan  # start 0: 31 of its 32 particles diverged from step 11 on
    with np.errstate(invalid="ignore"), pytest.warns(RuntimeWarning):
        center, std = np.nanmean(x, axis=1), np.nanstd(x, axis=1, ddof=1)  # as sampled_moments
    m = Moments([Start(i, 50, n) for i in range(B)], center, std, np.zeros((B, n, STATE_DIM)),
                np.zeros((B, n)))
    out = interval_metrics("t/", m, 0.02, [0.5], 0.95, np.ones(STATE_DIM))
    assert out["t/rollout_starts@0.5s"] == B - 1  # no sample std from one particle
    for g in UNCERTAINTY_GROUPS:
        assert math.isfinite(out[f"t/rollout_mpiw95@0.5s/{g}"])
        assert math.isfinite(out[f"t/rollout_is95@0.5s/{g}"])


def test_an_ensemble_start_with_one_member_left_has_no_interval() -> None:
    from ustar.eval.ensemble import _mixture

    det = np.random.default_rng(1).normal(size=(5, 3, 4, STATE_DIM))  # (M, B, n, 12)
    det[1:, 0, 2:] = np.nan  # start 0: four of five members diverged from step 3 on
    center, epi, _ = _mixture(det, None)
    assert np.isnan(epi[0, 2:]).all() and np.isfinite(epi[0, :2]).all()
    assert np.isfinite(epi[1:]).all() and np.isfinite(center).all()


def test_calibration_fitted_on_val_restores_coverage_of_a_too_narrow_model() -> None:
    truth_net, model = ToyAR(sigma=0.1), ToyAR(sigma=0.03)  # the model's sigma is 3x too small
    val = toy_episodes(100, 6 + 20, truth_net, seed=2)
    test = toy_episodes(100, 6 + 20, truth_net, seed=3)
    moments = {}
    for name, eps in (("val", val), ("test", test)):
        starts = rollout_starts(eps, 6, every=100, steps=20)
        moments[name] = sampled_moments(model, eps, starts, 6, 64,
                                        subset_generator(0, name, CPU), LIMITS, 64, CPU)
    horizons = [0.5, 2.0]
    fit = fit_rollout_calibration(moments["val"], 0.1, horizons, 0.95, {"subset": "val"})
    assert fit["starts"] == [100, 100]
    table = scale_table(json.loads(json.dumps(fit)), horizons, 0.95)  # survives JSON
    assert table.shape == (2, STATE_DIM) and np.all(table > 2.0)
    raw = interval_metrics("test/", moments["test"], 0.1, horizons, 0.95, np.ones(STATE_DIM))
    cal = interval_metrics("test/", moments["test"], 0.1, horizons, 0.95, np.ones(STATE_DIM),
                           scale=table, tag="_cal")
    for h in ("0.5s", "2s"):
        assert raw[f"test/rollout_picp95@{h}/dynamic"] < 0.7
        assert 0.92 <= cal[f"test/rollout_picp95_cal@{h}/dynamic"] <= 0.98
        assert cal[f"test/rollout_mpiw95_cal@{h}/dynamic"] > raw[f"test/rollout_mpiw95@{h}/dynamic"]
    with pytest.raises(ValueError, match="does not fit this evaluation"):
        scale_table(fit, [0.5, 1.0], 0.95)
    # 5 val starts x 3 states are too few for a 95 % split-conformal rank: no scale, NaN
    few = replace(moments["val"], starts=moments["val"].starts[:5],
                  **{k: getattr(moments["val"], k)[:5]
                     for k in ("center", "std", "truth", "diverged")})
    thin = scale_table(fit_rollout_calibration(few, 0.1, horizons, 0.95, {}), horizons, 0.95)
    assert np.isnan(thin).all()
    none = interval_metrics("test/", moments["test"], 0.1, horizons, 0.95, np.ones(STATE_DIM),
                            scale=thin, tag="_cal")
    assert math.isnan(none["test/rollout_picp95_cal@2s/velocity"])


# --------------------------------------------------------------------------- on runs
def _eval_settings(settings: dict) -> dict:
    """Short horizons (tiny episodes are 4 s), many starts, few particles: fast."""
    s = json.loads(json.dumps(settings))
    s["horizons_s"] = [0.5, 1]
    s["figures"]["enabled"] = True
    s["rollout_uncertainty"].update(particles=4, ensemble_particles=2, batch_starts=64)
    s["multi_start"].update(start_every_s=0.2, horizon_s=1.0)
    s["cost"].update(repeats=1, warmup=0)
    return s


@pytest.fixture(scope="module")
def runs(tiny_root: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Two E5 smoke runs (seeds 1, 2) and one E2 run, trained once for this module."""
    from tests.conftest import _composer
    from ustar.cli.train import run

    base = tmp_path_factory.mktemp("runs")
    out = {}
    for name, variant, seed in (("e5_a", "E5", 1), ("e5_b", "E5", 2), ("e2", "E2", 1)):
        compose = _composer(tiny_root, base)
        run(compose(f"experiment={variant}", f"seed={seed}", "torch_threads=1",
                    f"paths.output_dir={base / 'sweep' / name}"))
        out[name] = base / "sweep" / name
    return out


@pytest.fixture(scope="module")
def settings() -> dict:
    from tests.conftest import compose_train
    from ustar.utils.build import to_plain

    return _eval_settings(to_plain(compose_train("paths.output_dir=/unused").evaluation))


def test_run_evaluation_writes_rollout_keys_calibration_and_figures(runs, settings,
                                                                     tmp_path: Path,
                                                                     capsys) -> None:
    from ustar.eval.run import evaluate_run

    run_dir = tmp_path / "e5"
    shutil.copytree(runs["e5_a"], run_dir)
    m = evaluate_run(run_dir, settings, ["test", "ood_wind"], out_dir=tmp_path / "out",
                     progress=True)
    # the progress bar: the calibration, each subset's one-step, rollouts and multi-start,
    # the sampled rollouts' val fit and each subset's, the figures and report
    bar = capsys.readouterr().err
    assert "evaluating E5" in bar and "11/11" in bar and "12/11" not in bar
    for phase in ("calibration", "test one-step", "test rollouts", "test multi-start",
                  "ood_wind multi-start", "val sampled rollouts", "ood_wind sampled rollouts",
                  "figures and report"):
        assert f"{phase} done" in bar, phase
    assert bar.index("ood_wind multi-start done") < bar.index("val sampled rollouts done")
    for s in ("test", "ood_wind"):
        for h in ("0.5s", "1s"):
            for g in UNCERTAINTY_GROUPS:
                for key in ("picp95", "mpiw95", "is95", "picp95_cal", "mpiw95_cal", "is95_cal"):
                    v = m[f"{s}/rollout_{key}@{h}/{g}"]
                    assert v is not None and math.isfinite(v), (s, key, h, g)
            assert m[f"{s}/rollout_starts@{h}"] > 1
    cal = json.loads((run_dir / "calibration.json").read_text())
    assert cal["rollout"]["fitted_on"]["subset"] == "val"
    assert cal["rollout"]["horizons_s"] == [0.5, 1.0] and cal["one_step"] is not None
    for name in ("fig15_rollout_fan_id.png", "fig15_rollout_fan_ood_wind.png",
                 "fig16_rollout_coverage.png"):
        assert (tmp_path / "out" / "figures" / name).read_bytes()[:4] == b"\x89PNG"
    report = (tmp_path / "out" / "report.md").read_text()
    assert "## Rollout uncertainty (Table 8, rollout half)" in report
    assert "### PICP95 velocity [-]" in report and "### MPIW95 position [m]" in report
    # the stored fit is applied again: same seed, same metrics
    again = evaluate_run(run_dir, settings, ["test"], out_dir=tmp_path / "again",
                         progress=True)
    keys = [k for k in again if k.startswith("test/rollout_picp95")]
    assert keys and all(again[k] == m[k] for k in keys)
    # a stored rollout fit: one phase less to run, the same 2 + 3 + 2 to count
    bar = capsys.readouterr().err
    assert "7/7" in bar and "8/7" not in bar and "stored rollout fit" in bar
    assert "val sampled rollouts done" not in bar


def test_sampling_true_for_a_run_without_variance_head_is_refused(runs, settings) -> None:
    from ustar.eval.run import evaluate_run

    s = json.loads(json.dumps(settings))
    s["rollout_uncertainty"]["sampling"] = True
    with pytest.raises(NoVarianceHeadError, match="ensemble=SWEEP_DIR"):
        evaluate_run(runs["e2"], s, ["test"], out_dir=runs["e2"] / "unused")


def test_ensemble_of_a_fake_sweep(runs, settings, tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    for name in ("e5_a", "e5_b"):
        shutil.copytree(runs[name], sweep / name)
    assert ensemble_members(sweep) == [sweep / "e5_a", sweep / "e5_b"]
    m = evaluate_ensemble(sweep, settings, ["test"])
    assert m["ensemble/members"] == 2 and m["ensemble/with_gaussian_head"] == 2
    for g in UNCERTAINTY_GROUPS:
        for key in ("picp95", "picp95_cal", "picp95_epistemic", "picp95_aleatoric",
                    "mpiw95_epistemic"):
            assert math.isfinite(m[f"test/rollout_{key}@1s/{g}"]), (key, g)
        # the total spread holds both parts: wider than either alone
        assert m[f"test/rollout_mpiw95@1s/{g}"] >= m[f"test/rollout_mpiw95_epistemic@1s/{g}"]
    out = sweep / "ensemble" / "subset=test"
    assert (out / "metrics.json").is_file() and (out / "figures" / "fig16_rollout_coverage.png"
                                                 ).is_file()
    assert "# Seed ensemble of E5" in (out / "report.md").read_text()
    cal = json.loads((sweep / "ensemble" / "calibration.json").read_text())
    assert [x["seed"] for x in cal["ensemble"]["members"]] == [1, 2]
    # a stored fit of other members is refused
    cal["ensemble"]["members"][0]["checkpoint_sha256"] = "0" * 64
    (sweep / "ensemble" / "calibration.json").write_text(json.dumps(cal))
    with pytest.raises(EnsembleError, match="fitted for other members"):
        evaluate_ensemble(sweep, settings, ["test"])


def test_ensemble_of_deterministic_runs_has_the_epistemic_part_only(runs, settings,
                                                                    tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    shutil.copytree(runs["e2"], sweep / "a")
    other = sweep / "b"
    shutil.copytree(runs["e2"], other)
    cfg = (other / "config.yaml").read_text().replace("\nseed: 1\n", "\nseed: 7\n")
    (other / "config.yaml").write_text(cfg)
    m = evaluate_ensemble(sweep, settings, ["test"])
    assert m["ensemble/with_gaussian_head"] == 0
    assert "test/rollout_picp95@1s/velocity" in m
    assert not any("aleatoric" in k for k in m)


def test_ensemble_refuses_mixed_variants_and_too_few_runs(runs, tmp_path: Path) -> None:
    mixed = tmp_path / "mixed"
    shutil.copytree(runs["e5_a"], mixed / "a")
    with pytest.raises(EnsembleError, match=r"at least 2 trained runs .* found 1: E5 seed 1"):
        ensemble_members(mixed)
    shutil.copytree(runs["e2"], mixed / "b")
    with pytest.raises(EnsembleError, match=r"mixes variants E2, E5.*E2 seed 1.*E5 seed 1"):
        ensemble_members(mixed)
    with pytest.raises(EnsembleError, match="no such folder"):
        ensemble_members(tmp_path / "missing")
