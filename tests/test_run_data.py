"""A run records the data it trained on; evaluation and resuming refuse other data.

The case this guards: a dataset folder regenerated at the same path after a run trained on
it (as the 2026-12-22 input-timing fix asks), or scoring a run on data whose rows' inputs fly
another step. Both used to be scored silently.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.conftest import _composer, compose_train
from tests.synthetic import write_tiny_dataset
from ustar.cli.train import run
from ustar.data.episodes import (
    INPUT_TIMING,
    INPUT_TIMING_KEY,
    LATE_INPUT_TIMING,
    MANIFEST,
    DatasetError,
    fit_fingerprint,
    input_timing_of,
    read_manifest,
)
from ustar.eval.run import evaluate_run
from ustar.runs import DATA_FILE, RunError, check_trained_data
from ustar.utils.build import to_plain


@pytest.fixture(scope="module")
def settings() -> dict:
    plain = to_plain(compose_train("paths.output_dir=/unused").evaluation)
    plain["figures"]["enabled"] = False
    plain["cost"] = {**plain["cost"], "repeats": 2, "warmup": 1}
    return plain


def _late(manifest_dir: Path) -> None:
    """Make a folder's manifest the old generator's (no input timing recorded)."""
    path = manifest_dir / MANIFEST
    manifest = json.loads(path.read_text())
    del manifest[INPUT_TIMING_KEY]
    path.write_text(json.dumps(manifest))


def test_a_run_records_its_data_and_evaluation_refuses_other_data(tmp_path: Path,
                                                                   settings: dict) -> None:
    root = write_tiny_dataset(tmp_path / "data")
    run(_composer(root, tmp_path)("experiment=E1"))
    run_dir = tmp_path / "run"
    record = json.loads((run_dir / DATA_FILE).read_text())
    assert record["input_timing"] == INPUT_TIMING
    assert record["fit_sha256"] == fit_fingerprint(read_manifest(root))

    metrics = evaluate_run(run_dir, settings, subsets=["test"])
    assert metrics["data/trained_input_timing"] == INPUT_TIMING

    late = write_tiny_dataset(tmp_path / "late")  # the same episodes, one sample late
    _late(late)
    with pytest.raises(DatasetError, match="one sample out of step"):
        evaluate_run(run_dir, settings, subsets=["test"], data_root=str(late))

    write_tiny_dataset(root, seed=1)  # regenerated at the run's own path
    with pytest.raises(DatasetError, match="other train/val episodes than run"):
        evaluate_run(run_dir, settings, subsets=["test"])
    # scored elsewhere, the run is still calibrated on its own (changed) val: refused too
    with pytest.raises(DatasetError, match="other train/val episodes than run"):
        evaluate_run(run_dir, settings, subsets=["test"], data_root=str(late))

    (run_dir / DATA_FILE).unlink()  # a run older than the record: scored, and labelled so
    metrics = evaluate_run(run_dir, settings, subsets=["test"])
    assert metrics["data/trained_input_timing"] == "unrecorded"


def test_resuming_on_other_train_episodes_is_refused(tmp_path: Path) -> None:
    root = write_tiny_dataset(tmp_path / "data")
    compose = _composer(root, tmp_path)
    common = ("experiment=E2", "data.batch_size=8", "budget.limit_train_batches=3")
    run(compose(*common, f"paths.output_dir={tmp_path / 'cut'}", "trainer.max_steps=3"))
    cut = tmp_path / "cut/checkpoints/last.ckpt"
    write_tiny_dataset(root, seed=1)
    with pytest.raises(DatasetError, match="began on other train/val episodes"):
        run(compose(*common, f"paths.output_dir={tmp_path / 'resumed'}", f"ckpt_path={cut}"))
    assert not (tmp_path / "resumed" / DATA_FILE).exists()  # refused before it wrote


def test_recorded_flights_are_not_compared_and_a_broken_record_is_named(tmp_path: Path
                                                                         ) -> None:
    assert input_timing_of({"kind": "px4"}) is None  # inputs as logged
    assert input_timing_of({}) == LATE_INPUT_TIMING  # generated before the record
    manifest = {"kind": "px4", "episodes": []}
    (tmp_path / DATA_FILE).write_text(json.dumps(
        {"root": "x", "input_timing": INPUT_TIMING, "fit_sha256": fit_fingerprint(manifest)}))
    assert check_trained_data(tmp_path, tmp_path / "absent",
                              (tmp_path, manifest)) == INPUT_TIMING
    (tmp_path / DATA_FILE).write_text("{")
    with pytest.raises(RunError, match="not valid JSON"):
        check_trained_data(tmp_path, tmp_path / "absent")
