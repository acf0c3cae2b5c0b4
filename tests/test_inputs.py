"""Realistic inputs (#14): observed states, estimated and withheld wind, their evaluation."""

from __future__ import annotations

import copy
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.conftest import compose_train
from ustar.cli.train import run
from ustar.data.datamodule import FlightDataModule
from ustar.data.episodes import DatasetError, Episode, load_dataset
from ustar.data.inputs import (
    OBSERVED_COLUMNS,
    InputModes,
    WindEstimate,
    episode_inputs,
    estimated_wind,
    evaluation_inputs,
    input_modes,
    network_channels,
    observed_states,
)
from ustar.data.normalization import fit_statistics
from ustar.data.windows import WindowDataset
from ustar.errors import ConfigError
from ustar.eval.evaluate import evaluate_subset
from ustar.eval.run import evaluate_run, evaluation_dir
from ustar.types import STATE_DIM, STATE_NAMES
from ustar.utils.build import build, to_plain

H = 50
OBSERVED = InputModes("observed", "true")


@pytest.fixture(scope="module")
def episodes(tiny_root: Path) -> dict[str, list[Episode]]:
    return load_dataset(tiny_root).by_subset


@pytest.fixture(scope="module")
def settings() -> dict:
    return to_plain(compose_train("paths.output_dir=/unused").evaluation)


def with_obs(ep: Episode, offset: np.ndarray | float = 0.0, noise: float = 0.0,
             dropped: tuple[int, ...] = ()) -> Episode:
    """A copy of `ep` whose obs_* columns are state + offset (+ seeded noise).

    With obs_available 0 at `dropped`.
    """
    out = copy.deepcopy(ep)
    obs = ep.states + offset + noise * np.random.default_rng(ep.id).standard_normal(
        ep.states.shape) * ep.states.std(0)
    out.extra.update({f"obs_{s}": obs[:, i] for i, s in enumerate(STATE_NAMES)})
    available = np.ones(ep.length)
    available[list(dropped)] = 0.0
    out.extra["obs_available"] = available
    return out


def test_observed_mode_reads_obs_columns_in_inputs_not_targets(episodes) -> None:
    ep = with_obs(episodes["test"][0], offset=np.arange(1.0, STATE_DIM + 1))
    clean = WindowDataset([ep], H, 4)
    seen = WindowDataset([ep], H, 4, inputs=OBSERVED)
    a, b = clean[10], seen[10]
    torch.testing.assert_close(b.states - a.states,
                               torch.arange(1.0, STATE_DIM + 1).expand_as(a.states))
    assert torch.equal(a.future, b.future)  # targets: the clean states
    assert torch.equal(a.controls, b.controls) and torch.equal(a.wind, b.wind)
    assert torch.equal(a.future[0, 0], torch.from_numpy(ep.states[10 + H]).float())


def test_hold_last_value_at_dropouts_and_the_held_flag(episodes) -> None:
    ep = with_obs(episodes["test"][0], noise=0.01, dropped=(0, 5, 6, 7, 30))
    obs = np.stack([ep.extra[f"obs_{s}"] for s in STATE_NAMES], axis=1)
    held = observed_states(ep)
    np.testing.assert_array_equal(held[[5, 6, 7]], np.repeat(obs[4:5], 3, 0))
    np.testing.assert_array_equal(held[30], obs[29])
    np.testing.assert_array_equal(held[0], obs[0])  # nothing earlier: the stored value
    keep = [k for k in range(ep.length) if k not in (5, 6, 7, 30)]
    np.testing.assert_array_equal(held[keep], obs[keep])
    states = torch.from_numpy(held[None, :H]).float()
    z = network_channels(torch.zeros(1, H, 19), states, {"states": "observed", "wind": "true"})
    assert z.shape == (1, H, 20)
    flag = z[0, :, -1]
    assert flag[[5, 6, 7, 30]].tolist() == [1.0] * 4
    assert float(flag.sum()) == 4.0  # exactly the held samples (the first has no predecessor)


def test_a_leading_gap_without_values_holds_the_first_available_sample(episodes) -> None:
    ep = with_obs(episodes["test"][0], noise=0.01, dropped=(0, 1, 2))
    for s in STATE_NAMES:
        ep.extra[f"obs_{s}"][:3] = np.nan  # a real log's gap: no values (the loader allows it)
    obs = np.stack([ep.extra[f"obs_{s}"] for s in STATE_NAMES], axis=1)
    held = observed_states(ep)
    assert np.isfinite(held).all()
    np.testing.assert_array_equal(held[:4], np.repeat(obs[3:4], 4, 0))
    ep.extra["obs_available"][:] = 0.0  # and nothing available at all: refused, named
    with pytest.raises(DatasetError, match=f"episode {ep.id}: no sample has obs_available"):
        observed_states(ep)


def test_wind_estimate_lag_and_noise_statistics_match_parameters(episodes) -> None:
    ep = copy.deepcopy(episodes["test"][0])
    dt = float(ep.t[1] - ep.t[0])
    step = ep.length // 4
    ep.wind = np.zeros((ep.length, 3))
    ep.wind[step:] = [4.0, -2.0, 1.0]  # a step in the true wind
    tau = 0.5
    lag = estimated_wind(ep, WindEstimate(tau, 0.0, 0.0, True), seed=3)
    t = np.arange(ep.length - step) * dt
    np.testing.assert_allclose(lag[step:, 0], 4.0 * (1.0 - np.exp(-(t + dt) / tau)),
                               rtol=0, atol=4.0 * dt / tau * 0.05 + 1e-9)
    np.testing.assert_allclose(lag[:step], 0.0)
    noisy = estimated_wind(ep, WindEstimate(tau, 0.0, 0.3, True), seed=3) - lag
    assert abs(noisy.std() - 0.3) < 0.03 and abs(noisy.mean()) < 0.03
    biases = np.stack([estimated_wind(e, WindEstimate(tau, 0.5, 0.0, False), seed=3)[0] -
                       lag[0] for e in (replace(ep, id=i) for i in range(400))])
    assert abs(biases[:, :2].std() - 0.5) < 0.06  # one constant bias per episode and axis
    assert np.all(biases[:, 2] == 0.0)  # vertical=false: no vertical estimate


def test_estimated_wind_is_byte_deterministic(episodes) -> None:
    ep = episodes["test"][0]
    est = WindEstimate(5.0, 0.5, 0.3, False)
    a, b = estimated_wind(ep, est, 42), estimated_wind(ep, est, 42)
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() != estimated_wind(ep, est, 43).tobytes()  # another dataset seed
    assert a.tobytes() != estimated_wind(replace(ep, id=ep.id + 1), est, 42).tobytes()
    modes = InputModes("clean", "estimated", est)
    x = WindowDataset([ep], H, 1, inputs=modes, seed=42).base
    assert x.numpy().tobytes() == WindowDataset([ep], H, 1, inputs=modes, seed=42).base.numpy(
    ).tobytes()


def test_withheld_wind_removes_the_channels_and_the_prior_sees_still_air(cfg, episodes
                                                                         ) -> None:
    ep = episodes["ood_wind"][0]
    assert np.abs(ep.wind).max() > 0
    _, wind = episode_inputs(ep, InputModes("clean", "withheld"), 0)
    assert not wind.any()
    batch = WindowDataset([ep], H, 1, inputs=InputModes("clean", "withheld")
                          ).__getitems__([3, 9])
    assert not batch.wind.any()
    module = build(cfg("experiment=E5", "data.inputs.wind=withheld").model)
    net = module.net
    assert net.inputs == {"states": "clean", "wind": "withheld"}
    assert net.encoder.gru.input_size == 16  # 12 states + 4 controls, no wind
    pred = net(batch.states, batch.controls[:, :H], batch.wind[:, :H])
    from ustar.physics import rk4_step

    still = rk4_step(net.physics, batch.states[:, -1], batch.controls[:, H - 1],
                     torch.zeros(2, 3), net.dt)
    torch.testing.assert_close(pred.extras["physics_raw"],
                               (still[:, :6] - batch.states[:, -1, :6]) / net.dt)
    # a caller that passes the real wind (Model.step, an export) gets the same prediction
    real = WindowDataset([ep], H, 1).__getitems__([3, 9]).wind[:, :H]
    assert real.abs().max() > 0
    windy = net(batch.states, batch.controls[:, :H], real)
    torch.testing.assert_close(windy.mean, pred.mean, rtol=0, atol=0)


def test_ood_noise_equals_test_under_clean_inputs_and_differs_under_observed(
        cfg, episodes, settings) -> None:
    test = episodes["test"][:2]
    noisy = [with_obs(e, noise=0.05) for e in test]  # the same flights, noisier obs_*
    net = build(cfg("experiment=E2").model).net
    net.norm.set(fit_statistics(episodes["train"], H))
    quick = {**settings, "multi_start": {**settings.get("multi_start", {}), "enabled": False}}
    a = evaluate_subset(net, "s", test, H, quick).metrics
    b = evaluate_subset(net, "s", noisy, H, quick).metrics
    assert a == b  # clean inputs never read obs_*: the control stays identical
    c = evaluate_subset(net, "s", noisy, H, quick, inputs=OBSERVED).metrics
    assert c["s/one_step_rmse"] != a["s/one_step_rmse"]
    assert c["s/rollout_rmse@2s"] != a["s/rollout_rmse@2s"]


def test_multi_start_rollouts_begin_from_the_input_mode_and_score_the_clean_truth(
        cfg, episodes, settings) -> None:
    from ustar.eval.multistart import deterministic_rollouts, subset_starts
    from ustar.models.rollout import rollout

    test = [with_obs(e, noise=0.05, dropped=(3, 60, 61)) for e in episodes["test"][:2]]
    net = build(cfg("experiment=E2").model).net
    net.norm.set(fit_statistics(episodes["train"], H))
    quick = {**settings, "multi_start": {**settings["multi_start"], "enabled": True,
                                         "start_every_s": 0.5, "horizon_s": 0.6}}
    starts = subset_starts(test, H, net.dt, quick)
    assert len(starts) > 4
    modes = InputModes("observed", "estimated", WindEstimate(5.0, 0.5, 0.3, False))
    pred, truth = deterministic_rollouts(net, test, starts, H, quick["divergence"], 3,
                                         torch.device("cpu"), modes, seed=42)
    for j in (0, len(starts) - 1):  # each start by hand: its own observed history and wind
        s = starts[j]
        states, wind = episode_inputs(test[s.episode], modes, 42)
        t = lambda x: torch.from_numpy(x[None]).float()  # noqa: E731
        a, b = s.index - H, s.index + s.steps - 1
        want = rollout(net, t(states[a:s.index]), t(test[s.episode].controls[a:b]),
                       t(wind[a:b]), s.steps)["mean"][0].detach().double().numpy()
        np.testing.assert_allclose(pred[j, :s.steps], want, rtol=1e-5, atol=1e-5)
        np.testing.assert_array_equal(truth[j, :s.steps],
                                      test[s.episode].states[s.index:s.index + s.steps])
    clean, _ = deterministic_rollouts(net, test, starts, H, quick["divergence"], 3,
                                      torch.device("cpu"))
    assert not np.allclose(clean, pred)  # the observed warm starts and wind moved them
    default, _ = deterministic_rollouts(net, test, starts, H, quick["divergence"], 3,
                                        torch.device("cpu"), InputModes(), seed=42)
    np.testing.assert_array_equal(default, clean)
    # evaluate_subset scores them as the subset's ms_ keys in that mode
    m = evaluate_subset(net, "s", test, H, quick, inputs=OBSERVED, seed=42).metrics
    c = evaluate_subset(net, "s", test, H, quick, seed=42).metrics
    assert np.isfinite(m["s/ms_rollout_rmse@0.5s"])
    assert m["s/ms_rollout_rmse@0.5s"] != c["s/ms_rollout_rmse@0.5s"]


def test_unknown_mode_is_a_config_error(tiny_root: Path, cfg) -> None:
    from ustar.cli.train import validate

    with pytest.raises(ConfigError, match=r"data.inputs.wind='gusty'"):
        validate(cfg("data.inputs.wind=gusty"))  # train.py refuses it before any work
    with pytest.raises(ConfigError, match=r"data.inputs.states='noisy'.*clean\|observed"):
        input_modes({"states": "noisy"})
    with pytest.raises(ConfigError, match=r"data.inputs.wind='gusty'"):
        FlightDataModule(str(tiny_root), inputs={"wind": "gusty"})
    with pytest.raises(ConfigError, match="wind_estimate"):
        input_modes({"wind": "estimated"})
    with pytest.raises(ConfigError, match=r"evaluation.inputs.states='x'"):
        evaluation_inputs(None, {"states": "x"})


def test_a_dataset_without_obs_columns_is_refused_for_observed_inputs(episodes) -> None:
    ep = copy.deepcopy(episodes["test"][0])
    ep.extra = {k: v for k, v in ep.extra.items() if not k.startswith("obs_")}
    with pytest.raises(DatasetError) as err:
        WindowDataset([ep], H, 1, inputs=OBSERVED)
    assert all(c in str(err.value) for c in OBSERVED_COLUMNS)
    WindowDataset([ep], H, 1)  # clean inputs need no obs_* columns


def test_cross_mode_is_labelled_and_written_apart(cfg, tmp_path: Path, settings) -> None:
    run_dir = tmp_path / "obs"
    run(cfg("experiment=E2", "data.inputs.states=observed", f"paths.output_dir={run_dir}"))
    quick = {**settings, "subsets": ["test", "ood_noise"],
             "figures": {**settings["figures"], "enabled": False}}
    own = evaluate_run(run_dir, quick)  # default: the run's own (observed) inputs
    assert own["inputs/states"] == "observed" and not own["inputs/cross_mode"]
    assert own["inputs/role/ood_noise"] == "robustness"
    assert (run_dir / "eval" / "metrics.json").is_file()
    asked = {**quick, "inputs": {"states": "clean", "wind": None}}
    out = evaluation_dir(run_dir, inputs=asked["inputs"])
    assert out == run_dir / "eval" / "inputs=clean+true"
    cross = evaluate_run(run_dir, asked)
    assert cross["inputs/cross_mode"] and cross["inputs/trained"] == "states=observed,wind=true"
    assert cross["inputs/role/ood_noise"] == "control"
    assert json.loads((out / "metrics.json").read_text())["inputs/cross_mode"] is True
    report = (out / "report.md").read_text()
    assert "cross-mode result" in report and "stored-noise diagnostic control" in report
    assert "robustness: observed inputs" in (run_dir / "eval" / "report.md").read_text()
    # the Python API of an observed run reads the obs_* columns (and says so when missing)
    from ustar.api import InputError, load_run

    model = load_run(run_dir)
    ep = load_dataset(cfg().data.root, ["test"]).episodes("test")[0]
    frame = {**{c: ep.column(c) for c in (*STATE_NAMES, "elevator", "aileron", "rudder",
                                          "throttle", "wind_n", "wind_e", "wind_d")}}
    with pytest.raises(InputError, match="obs_available"):
        model.predict(frame)
    noisy = with_obs(ep, offset=0.5)
    frame.update({c: noisy.extra[c] for c in OBSERVED_COLUMNS})
    got = model.predict(frame)["u_mean"].to_numpy()[H:]
    clean = {**frame, **{f"obs_{s}": ep.column(s) for s in STATE_NAMES}}
    assert not np.allclose(got, model.predict(clean)["u_mean"].to_numpy()[H:])
    sim = model.simulate(frame, start=H, steps=5)
    assert sim.shape == (5, STATE_DIM)


def test_logged_dataset_uses_its_own_estimates() -> None:
    ev = evaluation_inputs({"states": "observed", "wind": "estimated",
                            "wind_estimate": {"tau_s": 5.0, "bias_sd_mps": 0.5,
                                              "noise_sd_mps": 0.3, "vertical": False}},
                           None, kind="px4")
    assert (ev.modes.states, ev.modes.wind) == ("observed", "estimated")
    assert ev.applied.wind == "true"  # the log's wind is the estimate: no model on top
    assert not ev.cross_mode
    clean = evaluation_inputs(None, None, kind="px4")
    assert clean.cross_mode  # a clean-trained model on a log: labelled, never silent
    assert clean.metrics()["inputs/data"] == "logged (states=observed,wind=estimated)"


def test_an_observed_runs_calibration_is_fitted_on_observed_val_inputs(
        cfg, tmp_path: Path, settings) -> None:
    """An observed-input run's calibration is fitted on observed val inputs.

    That is how the model is used; the file and metrics say so, and an older fit on clean
    inputs is refitted.
    """
    from tests.test_data_hardening import rewrite_episode
    from ustar.eval.calibration import calibration_path, fit_levels, fit_one_step, val_errors
    from ustar.runs import load_run

    def noisy_obs(ep: Episode) -> None:  # the tiny dataset's val obs_* equal the clean states
        rng = np.random.default_rng(0)
        for s in STATE_NAMES:
            col = ep.extra[f"obs_{s}"]
            col += 0.3 * (col.std() + 1e-3) * rng.standard_normal(col.shape)

    root = rewrite_episode(Path(cfg().data.root), tmp_path / "data", noisy_obs,
                           "val/episode_0003.parquet")
    run_dir = tmp_path / "e5obs"
    run(cfg("experiment=E5", "budget.epoch_scale=0.05", "data.inputs.states=observed",
            "eval=false", f"data.root={root}", f"paths.output_dir={run_dir}"))
    quick = {**settings, "subsets": ["test"], "horizons_s": [0.5, 1],
             "figures": {**settings["figures"], "enabled": False},
             "multi_start": {**settings["multi_start"], "start_every_s": 0.5, "horizon_s": 1.0},
             "rollout_uncertainty": {**settings["rollout_uncertainty"], "particles": 4,
                                     "batch_starts": 64},
             "cost": {**settings["cost"], "repeats": 1, "warmup": 0}}
    got = evaluate_run(run_dir, quick)
    assert got["calibration/fitted_inputs"] == "states=observed,wind=true"
    saved = json.loads(calibration_path(run_dir).read_text())
    assert saved["fitted_on"]["inputs"] == "states=observed,wind=true"
    # its sampled rollouts too: fitted on observed val rollouts, scored on observed test ones
    assert saved["rollout"]["fitted_on"]["inputs"] == "states=observed,wind=true"
    assert math.isfinite(got["test/rollout_picp95@1s/velocity"])
    assert math.isfinite(got["test/ms_rollout_rmse@1s"])
    # the stored scales are the fit on observed val windows, not on clean ones
    run_cfg, module, _ = load_run(run_dir)
    net = module.net.eval()
    val = load_dataset(run_cfg.data.root, ["val"]).episodes("val")
    seed = int(load_dataset(run_cfg.data.root, ["val"]).manifest.get("seed") or 0)
    levels = fit_levels(quick["uncertainty"])
    fits = {name: fit_one_step(*val_errors(net, val, int(run_cfg.data.history), 4096, modes,
                                           seed), "scale", levels, 1e-6)
            for name, modes in (("observed", OBSERVED), ("clean", None))}
    scales = [saved["one_step"]["states"][s]["scale"] for s in STATE_NAMES]
    np.testing.assert_allclose(scales, [fits["observed"].states[s]["scale"] for s in STATE_NAMES])
    assert not np.allclose(scales, [fits["clean"].states[s]["scale"] for s in STATE_NAMES])
    # a file fitted on clean inputs (before the fix) is stale for this run: refitted
    saved["fitted_on"].pop("inputs")
    saved["one_step"]["states"]["u"]["scale"] = 123.0
    calibration_path(run_dir).write_text(json.dumps(saved))
    again = evaluate_run(run_dir, quick)
    assert again["calibration/factor/u"] != 123.0
    assert again["calibration/fitted_inputs"] == "states=observed,wind=true"
    # a rollout fit sampled on clean val inputs (no inputs key) is refitted alone
    saved = json.loads(calibration_path(run_dir).read_text())
    saved["rollout"]["fitted_on"].pop("inputs")
    calibration_path(run_dir).write_text(json.dumps(saved))
    third = evaluate_run(run_dir, quick)
    refit = json.loads(calibration_path(run_dir).read_text())
    assert refit["rollout"]["fitted_on"]["inputs"] == "states=observed,wind=true"
    assert refit["one_step"] == saved["one_step"]  # the one-step part is kept
    assert third["test/rollout_picp95@1s/velocity"] == \
        again["test/rollout_picp95@1s/velocity"]
