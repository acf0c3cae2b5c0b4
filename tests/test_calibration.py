"""One-step calibration (ustar/eval/calibration.py) and honest per-group coverage (issue 13)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.conftest import compose_train
from ustar.channels import STATE_NAMES, UNCERTAINTY_GROUPS
from ustar.eval import calibration as calib
from ustar.eval.calibration import (
    Calibration,
    CalibrationError,
    FittedOn,
    RunIdentity,
    fit_levels,
    fit_one_step,
    load_calibration,
    save_calibration,
)
from ustar.eval.evaluate import one_step_metrics
from ustar.metrics.functional import nominal_levels, picp
from ustar.utils.build import to_plain

ROOT = Path(__file__).resolve().parents[1]
PNG = b"\x89PNG\r\n\x1a\n"
#: A known per-state miscalibration: the true error std is SCALE * the predicted sigma.
SCALE = np.linspace(0.5, 2.5, len(STATE_NAMES))


@pytest.fixture(scope="module")
def unc() -> dict:
    return to_plain(compose_train("paths.output_dir=/unused").evaluation.uncertainty)


def gaussian_errors(n: int, episodes: int, seed: int) -> tuple[np.ndarray, ...]:
    """Errors (n, 12) with std SCALE * sigma, sigma (n, 12) varying, and episode ids."""
    rng = np.random.default_rng(seed)
    std = rng.uniform(0.1, 2.0, (n, len(STATE_NAMES)))
    err = rng.normal(size=std.shape) * std * SCALE
    return err, std, np.repeat(np.arange(40, 40 + episodes), n // episodes)


def test_fit_recovers_a_known_scale_and_conformal_quantiles(unc) -> None:
    err, std, ep = gaussian_errors(40_000, 8, seed=0)
    levels = fit_levels(unc)
    scale = fit_one_step(err, std, ep, "scale", levels, 1e-6)
    np.testing.assert_allclose(scale.factor(0.95), SCALE, rtol=0.02)
    assert np.array_equal(scale.factor(0.5), scale.factor(0.95))  # one scale, every level
    conf = fit_one_step(err, std, ep, "conformal", levels, 1e-6)
    for c in (0.5, 0.9, 0.95):  # q_c / z_c is the scale for Gaussian errors
        np.testing.assert_allclose(conf.factor(c), SCALE, rtol=0.03)
    # on fresh draws, the calibrated intervals cover at their nominal rate; the raw ones not
    err2, std2, _ = gaussian_errors(40_000, 8, seed=1)
    zero, target = torch.zeros(err2.shape), torch.from_numpy(err2)
    for one in (scale, conf):
        for c in (0.9, 0.95):
            cal_std = torch.from_numpy(one.std(std2, c))
            assert abs(float(picp(zero, cal_std, target, c)) - c) < 0.005
    assert float(picp(zero, torch.from_numpy(std2), target, 0.95)) < 0.85
    with pytest.raises(CalibrationError, match=r"no quantile for level 0\.33"):
        conf.factor(0.33)


def test_fit_weighs_each_episode_once() -> None:
    # episode 40: 10 windows with |e|/sigma = 1; episode 41: 990 windows with |e|/sigma = 3
    ratio = np.concatenate([np.ones(10), np.full(990, 3.0)])
    err = np.repeat(ratio[:, None], len(STATE_NAMES), axis=1)
    ep = np.concatenate([np.full(10, 40), np.full(990, 41)])
    one = fit_one_step(err, np.ones_like(err), ep, "scale", [0.95], 1e-6)
    # by episode: sqrt((1 + 9) / 2); by window it would be sqrt((10 + 990 * 9) / 1000) = 2.99
    np.testing.assert_allclose(one.factor(0.95), np.sqrt(5.0))
    conf = fit_one_step(err, np.ones_like(err), ep, "conformal", [0.4, 0.6], 1e-6)
    assert conf.states["u"] == {"0.4": 1.0, "0.6": 3.0}  # episode 40 holds half the weight
    zeros = fit_one_step(np.zeros_like(err), np.ones_like(err), ep, "scale", [0.95], 1e-3)
    assert zeros.states["u"]["scale"] == 1e-3  # an exact prediction keeps a positive interval


def _calibration(tmp_path: Path, **run: str) -> tuple[Calibration, RunIdentity]:
    err, std, ep = gaussian_errors(800, 8, seed=2)
    identity = RunIdentity("E5", "last.ckpt", "a" * 64)
    one = fit_one_step(err, std, ep, "conformal", [0.9, 0.95], 1e-6)
    cal = Calibration(RunIdentity(**{**identity.__dict__, **run}),
                      FittedOn("val", list(range(40, 48)), str(tmp_path)), one,
                      rollout={"owner": "rollout fit"})
    return cal, identity


def test_calibration_file_round_trips_and_foreign_files_are_refused(tmp_path: Path) -> None:
    cal, identity = _calibration(tmp_path)
    path = save_calibration(tmp_path, cal)
    assert path == tmp_path / "calibration.json"
    assert load_calibration(tmp_path, identity) == cal
    assert load_calibration(tmp_path / "none", identity) is None  # no file: None
    for run, differs in (({"name": "E3"}, "name 'E3'"), ({"checkpoint": "best.ckpt"},
                         "checkpoint 'best.ckpt'"),
                         ({"checkpoint_sha256": "b" * 64}, "checkpoint_sha256")):
        save_calibration(tmp_path, _calibration(tmp_path, **run)[0])
        with pytest.raises(CalibrationError, match=f"another run: {differs}"):
            load_calibration(tmp_path, identity)
    good = cal.to_json()
    for broken, what in (({**good, "version": 2}, "format version 2"),
                         ({**good, "one_step": {**good["one_step"], "method": "magic"}},
                          "'scale' or 'conformal'"),
                         ({**good, "one_step": {**good["one_step"], "states": {"u": {}}}},
                          "exactly the states"),
                         ({**good, "one_step": {**good["one_step"], "states": {
                             **good["one_step"]["states"], "w": {"0.9": -1.0, "0.95": 2.0}}}},
                          "not a positive number")):
        path.write_text(json.dumps(broken))
        with pytest.raises(CalibrationError, match=what):
            load_calibration(tmp_path, identity)
    path.write_text("{not json")
    with pytest.raises(CalibrationError, match="cannot read it"):
        load_calibration(tmp_path, identity)


def test_one_step_metrics_report_raw_and_calibrated_per_group(unc) -> None:
    err, std, ep = gaussian_errors(8_000, 8, seed=3)
    target = np.random.default_rng(4).normal(size=err.shape)
    pred = {"mean": target + err, "std": std, "target": target}
    mean0, std0 = np.zeros(len(STATE_NAMES)), np.full(len(STATE_NAMES), 2.0)
    raw, curve, groups_raw = one_step_metrics(pred, mean0, std0, unc, "test/")
    cal = fit_one_step(err, std, ep, "scale", fit_levels(unc), 1e-6)
    m, curve_cal, groups = one_step_metrics(pred, mean0, std0, unc, "test/", cal)
    assert {k: m[k] for k in raw} == raw  # the raw keys do not change with a calibration
    assert np.array_equal(curve[1], curve_cal[1])
    for key in ("picp95_cal", "picp90_cal", "mpiw95_cal", "calibration_error_cal", "nll_cal"):
        assert f"test/{key}" in m and f"test/{key}" not in raw
    for g in UNCERTAINTY_GROUPS:
        for key in ("picp95", "picp95_cal", "calibration_error", "calibration_error_cal",
                    "nll", "nll_cal", "mpiw95", "mpiw95_cal"):
            assert f"test/{key}/{g}" in m, f"test/{key}/{g}"
        assert abs(m[f"test/picp95_cal/{g}"] - 0.95) < 0.02  # calibrated on the same errors
        assert m[f"test/calibration_error_cal/{g}"] < 0.02
    # velocity is under-dispersed (SCALE < 1: too wide), position over (too narrow)
    assert m["test/picp95/velocity"] > 0.97 and m["test/picp95/position"] < 0.85
    assert groups_raw is not None and "calibrated" not in groups_raw
    assert set(groups["raw"]) == set(groups["calibrated"]) == set(UNCERTAINTY_GROUPS)
    levels = nominal_levels(**unc["calibration_levels"])
    assert groups["calibrated"]["dynamic"].shape == (len(levels),)
    # NLL per group is in physical units: scaling the data by 10 shifts it by log(10)
    pred10 = {k: 10 * v for k, v in pred.items()}
    m10 = one_step_metrics(pred10, mean0, 10 * std0, unc, "test/", cal)[0]
    assert m10["test/nll/rates"] == pytest.approx(m["test/nll/rates"] + np.log(10))
    assert m10["test/picp95_cal/rates"] == m["test/picp95_cal/rates"]


def test_each_episode_has_raw_and_calibrated_coverage_per_group(unc) -> None:
    """per_episode.csv's coverage columns (the aggregate's episode bootstrap of picp95_cal).

    Over equal-length episodes their mean is the subset's pooled value, raw and calibrated.
    """
    from types import SimpleNamespace

    from ustar.eval.evaluate import coverage_rows

    err, std, ep = gaussian_errors(8_000, 8, seed=5)
    cal = fit_one_step(err, std, ep, "scale", fit_levels(unc), 1e-6)
    target = np.zeros_like(err)
    pooled = one_step_metrics({"mean": err, "std": std, "target": target},
                              np.zeros(len(STATE_NAMES)), np.ones(len(STATE_NAMES)), unc,
                              "test/", cal)[0]
    results = [SimpleNamespace(row={}) for _ in range(8)]
    split = {"err": np.split(err, 8), "std": np.split(std, 8)}
    coverage_rows(results, split, np.full(len(STATE_NAMES), 3.0), unc, cal)
    for key in ("picp95", "picp90", "picp95_cal", "picp90_cal",
                *(f"picp95{c}/{g}" for c in ("", "_cal") for g in UNCERTAINTY_GROUPS)):
        per_episode = [r.row[key] for r in results]
        assert np.mean(per_episode) == pytest.approx(pooled[f"test/{key}"], abs=1e-12), key
    # the calibration moves the under-covered position group up, the over-covered velocity down
    assert results[0].row["picp95_cal/position"] > results[0].row["picp95/position"]
    assert results[0].row["picp95_cal/velocity"] < results[0].row["picp95/velocity"]
    raw_only = [SimpleNamespace(row={}) for _ in range(8)]
    coverage_rows(raw_only, split, np.ones(len(STATE_NAMES)), unc)
    assert not any("_cal" in k for k in raw_only[0].row)


def _eval(run_dir: Path, *overrides: str) -> dict:
    """``python eval.py run=RUN_DIR ...`` in process (its `main_eval`), lean settings."""
    from hydra import compose, initialize_config_dir

    from tests.conftest import CONF
    from ustar.cli.eval import main_eval

    with initialize_config_dir(version_base="1.3", config_dir=CONF):
        ev = compose("eval", overrides=[f"run={run_dir}", "evaluation.cost.repeats=2",
                                        "evaluation.figures.enabled=false",
                                        "paths.output_dir=unused", *overrides])
    return main_eval(ev)


def test_run_is_calibrated_on_val_only_and_eval_applies_or_refits(cfg, tiny_root: Path,
                                                                  tmp_path: Path,
                                                                  monkeypatch) -> None:
    from ustar.cli.train import run
    from ustar.data.episodes import read_manifest

    fitted: list[tuple[str, int]] = []
    real = calib.val_errors

    def spy(net, episodes, history, batch_size, *inputs):  # which windows the fit reads
        fitted.extend((e.subset, e.id) for e in episodes)
        return real(net, episodes, history, batch_size, *inputs)

    monkeypatch.setattr(calib, "val_errors", spy)
    run_dir = tmp_path / "run"
    run(cfg("experiment=E5", "eval=true", f"paths.output_dir={run_dir}"))
    ids = {s: {e["id"] for e in read_manifest(tiny_root)["episodes"] if e["subset"] == s}
           for s in ("val", "test")}
    assert fitted and {s for s, _ in fitted} == {"val"} and {i for _, i in fitted} == ids["val"]
    assert not ids["val"] & ids["test"]  # split by episode: no val window in test
    saved = json.loads((run_dir / "calibration.json").read_text())
    assert saved["fitted_on"]["episodes"] == sorted(ids["val"])
    assert saved["fitted_on"]["subset"] == "val" and saved["one_step"]["method"] == "scale"
    metrics = json.loads((run_dir / "eval/metrics.json").read_text())
    for s in ("test", "ood_wind"):
        for key in ("picp95_cal", "picp90_cal", "mpiw95_cal", "calibration_error_cal",
                    "picp95_cal/dynamic", "picp95/dynamic", "calibration_error_cal/rates",
                    "nll/position", "nll_cal/velocity"):
            assert f"{s}/{key}" in metrics, f"{s}/{key}"
    figs = run_dir / "eval/figures"
    for s in ("test", "ood_wind", "ood_noise"):
        assert (figs / f"fig11_reliability_groups_{s}.png").read_bytes()[:8] == PNG
    report = (run_dir / "eval/report.md").read_text()
    assert "## One-step uncertainty, calibrated (Table 8, calibrated half)" in report
    assert "fig11_reliability_groups_test.png" in report
    assert f"Dataset: `{tiny_root}` (manifest seed" in report
    header = (run_dir / "eval/per_episode.csv").read_text().splitlines()[0].split(",")
    assert {"picp95", "picp95_cal", "picp95/dynamic", "picp95_cal/dynamic"} <= set(header)
    rows = (run_dir / "eval/reliability_groups.csv").read_text().splitlines()
    assert rows[0] == "subset,group,intervals,nominal,observed" and ",dynamic,calibrated," \
        in "\n".join(rows)

    # an older run without a calibration gets one from eval.py; it then applies it
    shutil.copytree(run_dir, tmp_path / "old", ignore=shutil.ignore_patterns("calibration.json"))
    again = _eval(tmp_path / "old", "subset=test")
    assert json.loads((tmp_path / "old/calibration.json").read_text()) == saved
    assert again["test/picp95_cal"] == metrics["test/picp95_cal"]
    # a one-step part fitted before the float64 scores (no one_step_dtype) is refitted
    assert saved["fitted_on"]["one_step_dtype"] == "float64"
    before = json.loads(json.dumps(saved))
    del before["fitted_on"]["one_step_dtype"]
    before["one_step"]["states"] = {n: {k: 7.0 for k in f}
                                    for n, f in before["one_step"]["states"].items()}
    (tmp_path / "old/calibration.json").write_text(json.dumps(before))
    _eval(tmp_path / "old", "subset=test")
    assert json.loads((tmp_path / "old/calibration.json").read_text()) == saved

    # a calibration of another checkpoint is refused, naming what differs
    other = json.loads((run_dir / "calibration.json").read_text())
    other["run"]["checkpoint_sha256"] = "0" * 64
    (tmp_path / "old/calibration.json").write_text(json.dumps(other))
    with pytest.raises(CalibrationError, match="belongs to another run: checkpoint_sha256"):
        _eval(tmp_path / "old", "subset=test")
    # ... unless refit; a method change needs refit too
    (tmp_path / "old/calibration.json").write_text(json.dumps(saved))
    with pytest.raises(CalibrationError, match=r"holds a 'scale' calibration.*refit=true"):
        _eval(tmp_path / "old", "evaluation.calibration.method=conformal", "subset=test")
    _eval(tmp_path / "old", "evaluation.calibration.method=conformal",
          "evaluation.calibration.refit=true", "subset=test")
    refit = json.loads((tmp_path / "old/calibration.json").read_text())
    assert refit["one_step"]["method"] == "conformal" and refit["rollout"] == saved["rollout"]

    # another dataset of the same schema: its own folder, named in the report; the
    # calibration stays the run's own (fitted on its val episodes, not on the new data)
    other_root = tmp_path / "fresh_data"
    shutil.copytree(tiny_root, other_root)
    fresh = _eval(tmp_path / "old", "data=jsbsim_c172", f"data.root={other_root}",
                  "evaluation.calibration.method=conformal", "subset=test")
    out = tmp_path / "old" / "eval_fresh_data" / "subset=test"
    report = (out / "report.md").read_text()
    assert f"Dataset: `{other_root}`" in report and "not the run's own dataset" in report
    assert fresh["data/own_dataset"] is False and fresh["test/picp95_cal"] is not None
    assert json.loads((tmp_path / "old/calibration.json").read_text()) == refit
