"""The Python API (ustar.api, docs/api.md) on a tiny trained E5 run."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

import ustar
from tests.conftest import _composer
from ustar.api import InputError, Model
from ustar.channels import STATE_NAMES
from ustar.cli.train import run

DOCS = Path(__file__).resolve().parents[1] / "docs" / "api.md"


@pytest.fixture(scope="module")
def trained(tiny_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("api") / "run"
    run(_composer(tiny_root, out.parent)("experiment=E5", f"paths.output_dir={out}"))
    return out


@pytest.fixture(scope="module")
def model(trained: Path) -> Model:
    return ustar.load_run(trained)


@pytest.fixture(scope="module")
def episode(tiny_root: Path) -> pd.DataFrame:
    return ustar.load_dataset(tiny_root, ["test"])["test"][0]


def _windows(ep: pd.DataFrame, end: int, h: int) -> tuple[torch.Tensor, ...]:
    """The model's input window of the `h` samples ending at row `end - 1`."""
    rows = ep.iloc[end - h:end]
    pick = lambda names: torch.tensor(rows[list(names)].to_numpy()[None]).float()  # noqa: E731
    from ustar.channels import CONTROL_NAMES, WIND_NAMES

    return pick(STATE_NAMES), pick(CONTROL_NAMES), pick(WIND_NAMES)


def test_load_dataset_frames(episode: pd.DataFrame, tiny_root: Path) -> None:
    assert {"t", *STATE_NAMES, "wind_n", "obs_available"} <= set(episode.columns)
    assert episode.attrs["subset"] == "test" and isinstance(episode.attrs["id"], int)
    ids = [f.attrs["id"] for f in ustar.load_dataset(tiny_root, ["test"])["test"]]
    assert ids == sorted(ids)


def test_predict_row_t_is_the_step_from_the_window_ending_at_t_minus_1(
        model: Model, episode: pd.DataFrame) -> None:
    pred = model.predict(episode)
    h = model.history
    assert list(pred.index) == list(episode.index)
    assert pred.iloc[:h].isna().all().all() and pred.iloc[h:].notna().all().all()
    assert model.probabilistic and {"u_mean", "u_std", "pos_d_std"} <= set(pred.columns)
    for t in (h, h + 17, len(episode) - 1):
        step = model.step(*_windows(episode, t, h))
        np.testing.assert_allclose(pred.filter(like="_mean").iloc[t], step.mean[0].numpy(),
                                   rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(pred.filter(like="_std").iloc[t], step.std[0].numpy(),
                                   rtol=1e-6, atol=1e-6)


def test_simulate_feeds_back_its_own_states(model: Model, episode: pd.DataFrame) -> None:
    h, start, steps = model.history, 60, 5
    traj = model.simulate(episode, start=start, steps=steps)
    assert list(traj.index) == list(episode.index[start + 1:start + steps + 1])
    # the same recursion by hand with the one-step map: predicted states replace the record
    frame = episode.copy()
    for j in range(steps):
        step = model.step(*_windows(frame, start + 1 + j, h))
        frame.loc[frame.index[start + 1 + j], list(STATE_NAMES)] = step.mean[0].double().numpy()
        np.testing.assert_allclose(traj.iloc[j].to_numpy(), step.mean[0].numpy(),
                                   rtol=1e-6, atol=1e-6)


def test_dict_input_and_future_states_unread(model: Model, episode: pd.DataFrame) -> None:
    start, steps = 60, 10
    planned = episode.copy()
    planned.loc[planned.index[start + 1:], list(STATE_NAMES)] = np.nan  # unknown future
    arrays = {c: planned[c].to_numpy() for c in planned.columns}
    a = model.simulate(planned, start=start, steps=steps)
    b = model.simulate(arrays, start=start, steps=steps)
    pd.testing.assert_frame_equal(a, b.set_index(a.index))
    pd.testing.assert_frame_equal(a, model.simulate(episode, start=start, steps=steps))


@pytest.mark.parametrize(("change", "call", "fragment"), [
    (lambda e: e.drop(columns=["rudder"]), "predict", "no column(s) ['rudder']"),
    (lambda e: e.assign(wind_e=e["wind_e"].where(e.index != 70)), "simulate",
     "column 'wind_e' is not finite at row 70"),
    (lambda e: e.assign(q=e["q"].where(e.index != 30)), "predict",
     "column 'q' is not finite at row 30"),
    (lambda e: e.iloc[:40], "predict", "needs at least H + 1 = 51"),
    (lambda e: e, "simulate_early", "use start >= 49"),
    (lambda e: e, "simulate_long", "use 1 <= steps"),
    (lambda e: e.assign(u=e["u"].astype(str) + "x"), "predict", "column 'u' is not numeric"),
])
def test_bad_episodes_name_the_problem(model: Model, episode: pd.DataFrame, change, call,
                                       fragment: str) -> None:
    ep = change(episode)
    with pytest.raises(InputError) as err:
        if call == "predict":
            model.predict(ep)
        elif call == "simulate":
            model.simulate(ep, start=60, steps=20)
        elif call == "simulate_early":
            model.simulate(ep, start=10, steps=5)
        else:
            model.simulate(ep, start=60, steps=len(ep))
    assert fragment in str(err.value)
    assert isinstance(err.value, ValueError)


def test_docs_example_runs(trained: Path, tiny_root: Path, capsys) -> None:
    code = re.search(r"```python\n(.*?)```", DOCS.read_text(), re.S).group(1)
    code = code.replace("RUN_DIR", str(trained)).replace("DATA_ROOT", str(tiny_root))
    exec(compile(code, str(DOCS), "exec"), {})
    assert "north position error after 2 s" in capsys.readouterr().out


def test_import_ustar_stays_light() -> None:
    import subprocess
    import sys

    code = "import sys, ustar, ustar.frames; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_predict_applies_the_runs_calibration(trained: Path, episode: pd.DataFrame,
                                              tmp_path: Path) -> None:
    import shutil

    from ustar.eval.calibration import (
        Calibration,
        FittedOn,
        OneStepCalibration,
        RunIdentity,
        save_calibration,
    )

    run_dir = tmp_path / "run"
    shutil.copytree(trained, run_dir)
    raw = ustar.load_run(run_dir)
    assert raw.calibration is None
    scales = {s: 1.0 + 0.1 * i for i, s in enumerate(STATE_NAMES)}
    save_calibration(run_dir, Calibration(
        RunIdentity.of(raw.config, raw.checkpoint), FittedOn("val", [40], "x"),
        OneStepCalibration("scale", {s: {"scale": v} for s, v in scales.items()})))
    model = ustar.load_run(run_dir)
    cal, unc = model.predict(episode), model.predict(episode, calibrated=False)
    for s, v in scales.items():
        np.testing.assert_allclose(cal[f"{s}_std"].iloc[60:], v * unc[f"{s}_std"].iloc[60:])
    pd.testing.assert_frame_equal(cal.filter(like="_mean"), unc.filter(like="_mean"))


def test_simulate_samples_trajectories(model: Model, episode: pd.DataFrame) -> None:
    a = model.simulate(episode, start=60, steps=20, samples=8, seed=3)
    b = model.simulate(episode, start=60, steps=20, samples=8, seed=3)
    pd.testing.assert_frame_equal(a, b)  # same seed, same draws
    assert {"u_mean", "u_std", "u_q05", "u_q50", "u_q95", "pos_d_q25"} <= set(a.columns)
    assert (a["w_std"] > 0).all()
    np.testing.assert_allclose(a["u_q50"], a["u_mean"])  # Gaussian quantiles about the mean
    assert (a["u_q05"] < a["u_mean"]).all() and (a["u_mean"] < a["u_q95"]).all()
    # the particles' mean stays near the deterministic rollout over a short horizon
    det = model.simulate(episode, start=60, steps=20)
    assert float((a["u_mean"] - det["u_mean"]).abs().max()) < 1.0
    # without a rollout calibration the spread is the particles' own
    assert model.calibration is None
    pd.testing.assert_frame_equal(a, model.simulate(episode, start=60, steps=20, samples=8,
                                                    seed=3, calibrated=False))


def test_sampling_needs_a_variance_head(tiny_root: Path, episode: pd.DataFrame,
                                        tmp_path: Path) -> None:
    out = tmp_path / "e1"
    run(_composer(tiny_root, tmp_path)("experiment=E1", f"paths.output_dir={out}"))
    e1 = ustar.load_run(out)
    assert not e1.probabilistic
    with pytest.raises(InputError, match="ensemble"):
        e1.simulate(episode, start=60, steps=5, samples=4)
    assert list(e1.simulate(episode, start=60, steps=5).columns) == [
        f"{s}_mean" for s in STATE_NAMES]


def test_simulate_scales_the_spread_by_the_rollout_calibration(
        trained: Path, episode: pd.DataFrame, tmp_path: Path) -> None:
    import shutil

    from ustar.eval.calibration import Calibration, FittedOn, RunIdentity, save_calibration
    from ustar.eval.rollout_uncertainty import METHOD, ROLLOUT_CALIBRATION_VERSION

    run_dir = tmp_path / "run"
    shutil.copytree(trained, run_dir)
    raw = ustar.load_run(run_dir)
    horizons = [0.1, 0.4]  # scale 2 at 0.1 s, 4 at 0.4 s, linear between, constant outside
    rollout_fit = {"version": ROLLOUT_CALIBRATION_VERSION, "method": METHOD, "coverage": 0.95,
                   "states": list(STATE_NAMES), "horizons_s": horizons,
                   "scale": [[2.0] * len(STATE_NAMES), [4.0] * len(STATE_NAMES)]}
    save_calibration(run_dir, Calibration(RunIdentity.of(raw.config, raw.checkpoint),
                                          FittedOn("val", [40], "x"), rollout=rollout_fit))
    model = ustar.load_run(run_dir)
    kw = {"start": 60, "steps": 25, "samples": 8, "seed": 1}
    cal, unc = model.simulate(episode, **kw), model.simulate(episode, calibrated=False, **kw)
    t = np.arange(1, 26) * model.dt
    expected = np.interp(t, horizons, [2.0, 4.0])
    np.testing.assert_allclose(cal["w_std"] / unc["w_std"], expected, rtol=1e-9)
    pd.testing.assert_frame_equal(cal.filter(like="_mean"), unc.filter(like="_mean"))


def test_your_own_encoder_trains_and_loads_once_allowed(tiny_root: Path, tmp_path: Path) -> None:
    from ustar.errors import UserError
    from ustar.utils.build import ALLOWED_TARGETS

    target = "tests.custom_encoder.MeanEncoder"
    compose = _composer(tiny_root, tmp_path)
    spec = [f"model.net.encoder._target_={target}", "~model.net.encoder.hidden",
            "~model.net.encoder.layers", "+model.net.encoder.width=8"]
    before = list(ALLOWED_TARGETS)
    try:
        with pytest.raises(UserError, match=rf"allow_targets=\[{target}\]"):  # until allowed
            run(compose("experiment=E3", f"paths.output_dir={tmp_path / 'no'}", *spec))
        out = tmp_path / "yes"
        run(compose("experiment=E3", f"paths.output_dir={out}", f"allow_targets=[{target}]",
                    *spec))
        model = ustar.load_run(out)
        assert type(model.net.encoder).__name__ == "MeanEncoder"
    finally:
        ALLOWED_TARGETS[:] = before


def _crossing_south(ep: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The episode turned so that its heading crosses pi mid-way: (unwrapped, wrapped)."""
    turned = ep.copy()
    turned["psi"] = ep["psi"] + (np.pi - ep["psi"].iloc[len(ep) // 2])
    wrapped = turned.copy()
    wrapped["psi"] = np.angle(np.exp(1j * turned["psi"].to_numpy()))  # in (-pi, pi]
    assert np.abs(np.diff(wrapped["psi"])).max() > np.pi  # it does jump
    if turned["psi"].iloc[0] > np.pi:  # unwrapping starts from the first sample's branch
        turned["psi"] -= 2 * np.pi
    return turned, wrapped


def test_a_heading_in_minus_pi_pi_is_unwrapped(model: Model, episode: pd.DataFrame) -> None:
    turned, wrapped = _crossing_south(episode)
    a, b = model.predict(turned), model.predict(wrapped)
    pd.testing.assert_frame_equal(a, b, rtol=1e-6, atol=1e-5)
    start = len(episode) // 2 + 10  # the history holds the jump
    pd.testing.assert_frame_equal(model.simulate(turned, start, 60),
                                  model.simulate(wrapped, start, 60), rtol=1e-6, atol=1e-5)


def test_load_run_takes_the_checkpoints_folder_too(trained: Path, model: Model) -> None:
    again = ustar.load_run(trained / "checkpoints")
    assert again.checkpoint == model.checkpoint and again.calibration == model.calibration
    from ustar.eval.run import evaluation_dir

    assert evaluation_dir(trained / "checkpoints") == evaluation_dir(trained)  # eval.py
