"""The ecosystem's conventions (issue #12 §4).

Loggers, val/ tags, the sweep objective, stage log lines, path arguments that Hydra cannot
parse, run folders that work from anywhere.
"""

from __future__ import annotations

import csv
import json
import logging
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from ustar.cli import train as train_app
from ustar.cli.app import quote_path_arguments
from ustar.cli.train import check_loggers, run, validate
from ustar.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
JOB = "budget=smoke,experiment=E1,seed=7"  # a multirun job folder's name: '=' and ','
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def test_path_arguments_are_quoted_only_where_hydra_would_misread_them(tmp_path: Path) -> None:
    job = tmp_path / JOB
    job.mkdir()
    plain = tmp_path / "plain"
    plain.mkdir()
    argv = ["eval.py", f"run={job}", f"aggregate={plain}", "ensemble=a,b", "subset=test",
            f"run='{job}'", f"ckpt_path={tmp_path}/gone=1"]
    assert quote_path_arguments(argv, ("run", "aggregate", "ensemble", "ckpt_path")) == [
        "eval.py", f"run='{job}'", f"aggregate={plain}", "ensemble=a,b", "subset=test",
        f"run='{job}'", f"ckpt_path='{tmp_path}/gone=1'"]


def test_missing_logger_package_names_its_extra(cfg, monkeypatch) -> None:
    real = train_app.importlib.util.find_spec
    monkeypatch.setattr(train_app.importlib.util, "find_spec",
                        lambda name, *a: None if name in ("wandb", "mlflow") else real(name, *a))
    for name in ("wandb", "mlflow"):
        with pytest.raises(ConfigError, match=rf"pip install 'ustar\[{name}\]'"):
            check_loggers(cfg(f"logger={name}"))
    check_loggers(cfg("logger=csv"))  # no package of its own


@pytest.mark.skipif(any(__import__("importlib").util.find_spec(p) for p in ("wandb",)),
                    reason="wandb is installed")
def test_missing_logger_extra_is_one_line_exit_2(tiny_root: Path, tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, str(ROOT / "train.py"), "experiment=E1", "logger=wandb",
         f"data.root={tiny_root}", "data.generator=from_manifest", f"paths.log_dir={tmp_path}"],
        capture_output=True, text=True, timeout=120, env=ENV)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "error: logger wandb needs the package wandb, which is not installed: pip install "
        "'ustar[wandb]', or choose logger=tensorboard or logger=csv"]
    assert not list(tmp_path.rglob("config.yaml"))  # refused before any work


def test_the_objective_is_a_validation_score(cfg, monkeypatch) -> None:
    with pytest.raises(ConfigError, match="only optimise a validation score"):
        validate(cfg("experiment=E2", "optimized_metric=test/one_step_rmse"))
    c = cfg("experiment=E2", "optimized_metric=val/one_step_nll")
    monkeypatch.setattr(train_app, "hydra_output_dir", lambda: Path(c.paths.output_dir))
    monkeypatch.setattr(train_app, "run", lambda _: {"val/one_step_rmse": 0.5,
                                                     "val/one_step_nll": -1.5,
                                                     "test/one_step_rmse": 0.1})
    assert train_app.train(c) == -1.5


def test_training_logs_val_under_val_stages_and_a_summary(cfg, caplog) -> None:
    """One E2 smoke run with TensorBoard and CSV loggers.

    val/ and test/ scalars each logged by their own pass, the hyperparameters with the headline
    metrics (HPARAMS), a log line per stage naming what trains, and a closing summary.
    """
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.plugins.hparams.plugin_data_pb2 import HParamsPluginData

    c = cfg("experiment=E2", "logger=[tensorboard,csv]")
    with caplog.at_level(logging.INFO):
        metrics = run(c)
    out = Path(c.paths.output_dir)
    rows = list(csv.DictReader((out / "csv" / "metrics.csv").open()))
    # the final val pass logs val/, the test pass test/ (and the headline repeats it):
    # every test/ value is the test score, none comes from the val windows
    tests = [float(r["test/one_step_rmse"]) for r in rows if r["test/one_step_rmse"]]
    assert tests and tests == pytest.approx([metrics["test/one_step_rmse"]] * len(tests))
    assert metrics["val/one_step_rmse"] != pytest.approx(metrics["test/one_step_rmse"])
    vals = [float(r["val/one_step_rmse"]) for r in rows if r["val/one_step_rmse"]]
    assert vals[-1] == pytest.approx(metrics["val/one_step_rmse"], rel=1e-6)
    hparams = yaml.safe_load((out / "csv" / "hparams.yaml").read_text())
    assert hparams["name"] == "E2" and hparams["model.optimizer"]["lr"] > 0

    events = EventAccumulator(str(out / "tensorboard"))
    events.Reload()
    assert "val/one_step_rmse" in events.Tags()["scalars"]
    content = events.PluginTagToContent("hparams")
    experiment = HParamsPluginData.FromString(content["_hparams_/experiment"]).experiment
    assert {m.name.tag for m in experiment.metric_infos} == {"val/one_step_rmse",
                                                              "test/one_step_rmse"}
    start = HParamsPluginData.FromString(content["_hparams_/session_start_info"])
    assert start.session_start_info.hparams["name"].string_value == "E2"
    assert any(k.startswith("model.net") for k in start.session_start_info.hparams)

    messages = [r.getMessage() for r in caplog.records]
    assert any(m.startswith("stage 1/2 (one_step): epochs 0-0, trains encoder, head")
               for m in messages)
    assert any(m.startswith("stage 2/2 (rollout)") for m in messages)
    summary = [m for m in messages if m.startswith("E2 seed 42 finished: ")]
    assert summary and "val/one_step_rmse" in summary[0] and "test/one_step_rmse" in summary[0]


@pytest.fixture(scope="module")
def job_run(tiny_root: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(run folder, dataset): E1 trained with a relative data.root into a multirun-like folder.

    The folder is named like a multirun job (its '=' and ',' quoted for Hydra's hydra.run.dir).
    """
    base = tmp_path_factory.mktemp("job")
    here = base / "here"
    here.mkdir()
    shutil.copytree(tiny_root, here / "tiny")
    job = base / "multirun" / JOB
    subprocess.run([sys.executable, str(ROOT / "train.py"), "experiment=E1", "seed=7",
                    "data.root=tiny", "data.generator=from_manifest", "eval=false",
                    "budget=smoke", "torch_threads=1", "trainer.enable_progress_bar=false",
                    f"hydra.run.dir='{job}'"],
                   cwd=here, check=True, capture_output=True, timeout=300, env=ENV)
    return job, here / "tiny"


def eval_from_elsewhere(job: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """``eval.py run=<job folder>`` unquoted, from a directory that is not the training's."""
    elsewhere = job.parents[1] / "elsewhere"
    elsewhere.mkdir(exist_ok=True)
    return subprocess.run([sys.executable, str(ROOT / "eval.py"), f"run={job}", "subset=test",
                           f"paths.log_dir={elsewhere / 'logs'}", *args], cwd=elsewhere,
                          capture_output=True, text=True, timeout=300, env=ENV)


def test_run_folder_stores_an_absolute_root_and_names_a_missing_dataset(job_run) -> None:
    """config.yaml holds the absolute root; the job folder's name reaches eval.py as one path.

    A dataset moved away gets one line naming where it was expected.
    """
    job, data = job_run
    stored = yaml.safe_load((job / "config.yaml").read_text())["data"]["root"]
    assert stored == str(data.resolve())
    moved = data.with_name("moved")
    data.rename(moved)
    try:
        gone = eval_from_elsewhere(job)
    finally:
        moved.rename(data)
    assert gone.returncode == 2
    lines = gone.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and str(data) in lines[0], \
        gone.stderr[-2000:]


@pytest.mark.slow
def test_a_job_folder_evaluates_unquoted_from_another_directory(job_run) -> None:
    job, _ = job_run
    proc = eval_from_elsewhere(job, "evaluation.cost.repeats=2", "evaluation.cost.warmup=1")
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads((job / "eval" / "subset=test" / "metrics.json").read_text())
    assert result["data/own_dataset"] is True and result["test/one_step_rmse"] > 0
