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
from ustar.data.own import write_split
from ustar.eval.ensemble import evaluate_ensemble
from ustar.eval.run import evaluate_run
from ustar.runs import DATA_FILE, RunError, check_own_data, check_scored_data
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
    fresh = write_tiny_dataset(tmp_path / "fresh", seed=7)  # a new draw: a transfer test
    evaluate_run(run_dir, settings, subsets=["test"], data_root=str(fresh))

    late = write_tiny_dataset(tmp_path / "late")  # the same episodes, one sample late
    _late(late)
    with pytest.raises(DatasetError, match="one sample out of step; regenerate it"):
        evaluate_run(run_dir, settings, subsets=["test"], data_root=str(late))

    write_tiny_dataset(root, seed=1)  # regenerated at the run's own path
    with pytest.raises(DatasetError, match=r"other train/val episodes than run .* own-data"):
        evaluate_run(run_dir, settings, subsets=["test"])
    # E1 has nothing to calibrate, so other data is still scored without its own folder
    evaluate_run(run_dir, settings, subsets=["test"], data_root=str(fresh))

    (run_dir / DATA_FILE).unlink()  # a run older than the record: scored, and labelled so
    metrics = evaluate_run(run_dir, settings, subsets=["test"])
    assert metrics["data/trained_input_timing"] == "unrecorded"


def test_a_calibration_is_not_fitted_on_a_regenerated_own_folder(tmp_path: Path,
                                                                  settings: dict) -> None:
    root = write_tiny_dataset(tmp_path / "data")
    run(_composer(root, tmp_path)("experiment=E5", "trainer.max_steps=2", "data.batch_size=8"))
    fresh = write_tiny_dataset(tmp_path / "fresh", seed=7)
    write_tiny_dataset(root, seed=1)
    with pytest.raises(DatasetError, match="so its calibration"):
        evaluate_run(tmp_path / "run", settings, subsets=["test"], data_root=str(fresh))
    assert not (tmp_path / "run" / "calibration.json").exists()


def test_the_ensemble_checks_every_member(tmp_path: Path, settings: dict) -> None:
    root = write_tiny_dataset(tmp_path / "data")
    for seed in (1, 2):
        run(_composer(root, tmp_path)("experiment=E1", f"seed={seed}",
                                      f"paths.output_dir={tmp_path / 'sweep' / str(seed)}"))
    late = write_tiny_dataset(tmp_path / "late")
    _late(late)
    with pytest.raises(DatasetError, match="one sample out of step"):
        evaluate_ensemble(tmp_path / "sweep", settings, ["test"], data_root=str(late))
    write_tiny_dataset(root, seed=1)
    with pytest.raises(DatasetError, match="other train/val episodes"):
        evaluate_ensemble(tmp_path / "sweep", settings, ["test"])
    assert not (tmp_path / "sweep" / "ensemble" / "calibration.json").exists()


def test_resuming_on_other_train_episodes_is_refused(tmp_path: Path) -> None:
    root = write_tiny_dataset(tmp_path / "data")
    compose = _composer(root, tmp_path)
    common = ("experiment=E2", "data.batch_size=8", "budget.limit_train_batches=3")
    run(compose(*common, f"paths.output_dir={tmp_path / 'cut'}", "trainer.max_steps=3"))
    cut = tmp_path / "cut/checkpoints/last.ckpt"
    config = (tmp_path / "cut/config.yaml").read_text()
    other = write_tiny_dataset(tmp_path / "other", seed=1)
    resumed = _composer(other, tmp_path)
    with pytest.raises(DatasetError, match="began on other train/val episodes"):
        run(resumed(*common, f"paths.output_dir={tmp_path / 'resumed'}", f"ckpt_path={cut}"))
    assert not (tmp_path / "resumed" / DATA_FILE).exists()  # refused before it wrote
    with pytest.raises(DatasetError, match="began on other train/val episodes"):  # in place
        run(resumed(*common, f"paths.output_dir={tmp_path / 'cut'}", f"ckpt_path={cut}"))
    assert (tmp_path / "cut/config.yaml").read_text() == config  # the run is left as it was


def test_a_split_carries_its_source_timing_and_refuses_a_late_source(tmp_path: Path) -> None:
    split = {"train": 0.5, "val": 0.25, "test": 0.25, "seed": 0}
    source = write_tiny_dataset(tmp_path / "data")
    folder = tmp_path / "split"
    manifest = write_split(source, ["train", "val", "test"], split, folder)
    assert input_timing_of(manifest) == INPUT_TIMING
    # a split written before splits recorded the timing is still the same split
    old = json.loads((folder / MANIFEST).read_text())
    del old["source"][INPUT_TIMING_KEY]
    (folder / MANIFEST).write_text(json.dumps(old))
    write_split(source, ["train", "val", "test"], split, folder)
    # the fingerprint names episodes, not where their files lie
    again = write_split(source, ["train", "val", "test"], split, tmp_path / "elsewhere")
    assert fit_fingerprint(again) == fit_fingerprint(manifest)
    _late(source)
    with pytest.raises(DatasetError, match="generated before 2026-12-22"):
        write_split(source, ["train", "val", "test"], split, tmp_path / "late_split")


def test_recorded_flights_are_not_compared_and_a_broken_record_is_named(tmp_path: Path
                                                                         ) -> None:
    assert input_timing_of({"kind": "px4"}) is None  # inputs as logged
    assert input_timing_of({}) == LATE_INPUT_TIMING  # generated before the record
    manifest = {"kind": "px4", "episodes": []}
    (tmp_path / DATA_FILE).write_text(json.dumps(
        {"root": "x", "input_timing": INPUT_TIMING, "fit_sha256": fit_fingerprint(manifest)}))
    assert check_scored_data(tmp_path, tmp_path, manifest) == INPUT_TIMING
    check_own_data(tmp_path, tmp_path / "absent", "its calibration")  # a folder that is gone
    (tmp_path / DATA_FILE).write_text("{")
    with pytest.raises(RunError, match="not valid JSON"):
        check_scored_data(tmp_path, tmp_path, manifest)
    (tmp_path / DATA_FILE).write_text(json.dumps({"root": "x"}))
    with pytest.raises(RunError, match="not a data record"):
        check_own_data(tmp_path, tmp_path, "its calibration")
