"""Data hardening (issue #10).

Non-finite values, the dataset/config comparison, from_manifest, damaged manifests, repair
hints of moved folders, orphan temporary files and file modes.

Every test runs on a copy of the synthetic tiny dataset (no simulator); each fails on the
code before issue #10.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from tests.conftest import TINY_DATASET, compose_train
from ustar.data.datamodule import FlightDataModule
from ustar.data.episodes import (
    MANIFEST,
    DatasetError,
    Episode,
    atomic_write_json,
    atomic_write_text,
    load_dataset,
    read_episode,
    read_manifest,
    regenerate_hint,
    resolve_generator,
    write_episode,
)
from ustar.data.verify import verify_dataset
from ustar.data.windows import WindowDataset
from ustar.errors import UserError
from ustar.types import Window

ROOT = Path(__file__).resolve().parents[1]
#: The episode the damage goes into, and the row: t = 62 * 0.02 s.
TARGET = "train/episode_0001.parquet"
ROW = 62


def rewrite_episode(tiny_root: Path, dest: Path, change: Callable[[Episode], None],
                    file: str = TARGET) -> Path:
    """A copy of the tiny dataset whose episode `file` is changed by `change(episode)`.

    The file is re-checksummed, so that only the contents can tell (as in the issue's report).
    """
    shutil.copytree(tiny_root, dest)
    manifest = json.loads((dest / MANIFEST).read_text())
    entry = next(e for e in manifest["episodes"] if e["file"] == file)
    episode = read_episode(dest / file, entry["id"], entry["subset"])
    episode.t = episode.t.copy()  # Arrow's arrays are read-only
    episode.extra = {k: v.copy() for k, v in episode.extra.items()}
    change(episode)
    entry["sha256"] = write_episode(dest / file, episode)
    atomic_write_json(dest / MANIFEST, manifest)
    return dest


def set_value(column: str, value: float, row: int = ROW) -> Callable[[Episode], None]:
    """A change that writes `value` into one column at one row."""
    def change(ep: Episode) -> None:
        ep.column(column)[row] = value  # a view into the state/control/wind arrays
    return change


# -- non-finite values ---------------------------------------------------------------------
@pytest.mark.parametrize(("column", "value"), [("q", np.nan), ("wind_n", np.inf),
                                               ("throttle", -np.inf), ("t", np.nan)])
def test_a_non_finite_value_is_refused_at_load_naming_file_column_and_time(
        tiny_root: Path, tmp_path: Path, column: str, value: float) -> None:
    root = rewrite_episode(tiny_root, tmp_path / "bad", set_value(column, value))
    assert verify_dataset(tmp_path / "bad", checksums=True)  # listed by verify too
    with pytest.raises(DatasetError) as err:
        load_dataset(root)
    message = str(err.value)
    time = "t=nan s" if column == "t" else f"t={ROW * 0.02:g} s"
    assert f"{TARGET}: column {column!r} is {value}" in message and time in message, message
    assert "To repair: delete the file" in message and "\n" not in message
    # the data module (training) and a subset load (evaluation) stop on it as well
    dm = FlightDataModule(str(root), history=50)
    with pytest.raises(DatasetError, match=f"column {column!r}"):
        dm.setup()
    load_dataset(root, ["test"])  # other subsets stay loadable


def test_observation_gaps_are_allowed_only_where_obs_available_is_zero(
        tiny_root: Path, tmp_path: Path) -> None:
    def gap(ep: Episode) -> None:
        ep.extra["obs_u"][ROW:ROW + 5] = np.nan
        ep.extra["obs_available"][ROW:ROW + 5] = 0.0

    fine = rewrite_episode(tiny_root, tmp_path / "gap", gap)
    assert verify_dataset(fine) == []
    assert np.isnan(load_dataset(fine).episodes("train")[1].extra["obs_u"][ROW])

    bad = rewrite_episode(tiny_root, tmp_path / "hole", set_value("obs_u", np.nan))
    ep = bad / TARGET
    with pytest.raises(DatasetError, match=r"column 'obs_u' is nan at t=1\.24 s.*obs_available"):
        read_episode(ep, 1, "train")
    (problem,) = verify_dataset(bad)
    assert problem.startswith(f"{TARGET}: column 'obs_u' is nan at t=1.24 s")


def test_verify_cli_names_file_column_and_time(tiny_root: Path, tmp_path: Path) -> None:
    root = rewrite_episode(tiny_root, tmp_path / "bad", set_value("q", np.nan))
    done = subprocess.run([sys.executable, "-m", "ustar.data.verify", f"root={root}"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert done.returncode == 1, done.stderr  # a dataset problem, like a modified file
    assert f"{TARGET}: column 'q' is nan at t=1.24 s" in done.stdout, done.stdout


def test_batches_carry_their_windows_episode_ids(tiny_root: Path) -> None:
    episodes = load_dataset(tiny_root).episodes("train")
    ds = WindowDataset(episodes, history=50, horizon=4, stride=1)
    last = len(ds) - 1
    batch = ds.__getitems__([0, last])
    assert batch.episode.tolist() == [episodes[0].id, episodes[-1].id]
    np.testing.assert_array_equal(batch.states[1, -1].numpy(),
                                  episodes[-1].states[-5].astype(np.float32))
    single = Window.collate([ds[0], ds[last]])
    assert single.episode.tolist() == [episodes[0].id, episodes[-1].id]
    assert single.to("cpu").episode.dtype == torch.int64


def test_training_stops_at_a_non_finite_loss_naming_the_batch_episodes(cfg) -> None:
    from ustar.cli.train import make_datamodule
    from ustar.lit.dynamics import NonFiniteLossError
    from ustar.utils.build import build

    c = cfg("experiment=E2")
    dm = make_datamodule(c, horizon=1)
    dm.prepare_data()
    dm.setup()
    module = build(c.model)
    module.net.norm.set(dm.stats)
    batch = next(iter(dm.train_dataloader()))
    assert torch.isfinite(module.training_step(batch, 0))
    with torch.no_grad():
        next(module.net.encoder.parameters()).fill_(float("nan"))
    ids = re.escape(str(sorted(set(batch.episode.tolist()))))
    with pytest.raises(NonFiniteLossError, match=rf"is nan .*training episodes {ids}"):
        module.training_step(batch, 0)
    assert issubclass(NonFiniteLossError, UserError)


# -- a folder made with another config -------------------------------------------------------
def test_a_complete_folder_made_with_another_config_is_refused_with_the_diff(
        tiny_root: Path) -> None:
    own = read_manifest(tiny_root)["config"]
    FlightDataModule(str(tiny_root), generator=own).prepare_data()  # the same: accepted
    other = {**own, "seed": 142, "subsets": {**own["subsets"], "train": {"first_id": 0,
                                                                         "count": 5}}}
    dm = FlightDataModule(str(tiny_root), generator=other)
    with pytest.raises(DatasetError, match=r"different dataset config \(folder -> requested: "
                       r"seed: 0 -> 142; subsets\.train\.count: 3 -> 5\).*from_manifest"):
        dm.prepare_data()
    # train.py refuses it before the run folder is used
    from ustar.cli.train import validate

    c = compose_train(f"data.root={tiny_root}", *[f"data.generator.{o}" for o in TINY_DATASET],
                      "budget=smoke", "paths.output_dir=unused")
    with pytest.raises(DatasetError, match="different dataset config"):
        validate(c)


def test_from_manifest_trains_on_the_folder_and_records_its_config(
        tiny_root: Path, tmp_path: Path) -> None:
    from ustar.cli.train import run

    c = compose_train(f"data.root={tiny_root}", "data.generator=from_manifest", "budget=smoke",
                      "experiment=E1", "eval=false", "torch_threads=1",
                      "trainer.enable_progress_bar=false", f"paths.output_dir={tmp_path}")
    run(c)
    recorded = yaml.safe_load((tmp_path / "config.yaml").read_text())["data"]
    assert recorded["generator"] == read_manifest(tiny_root)["config"]
    assert recorded["root"] == str(tiny_root) and recorded["dt"] == 0.02
    # the config group's option is the same marker
    group = compose_train(f"data.root={tiny_root}", "generator@data.generator=from_manifest")
    assert resolve_generator(tiny_root, dict(group.data.generator)) == recorded["generator"]


def test_from_manifest_needs_an_existing_folder_named_explicitly(tmp_path: Path) -> None:
    from ustar.cli.train import ConfigError, check_dataset_config

    with pytest.raises(ConfigError, match=r"name it with data\.root=DIR"):
        check_dataset_config(compose_train("data.generator=from_manifest"))
    with pytest.raises(DatasetError, match=f"{tmp_path} holds no manifest.json"):
        check_dataset_config(compose_train("data.generator=from_manifest",
                                           f"data.root={tmp_path}"))
    with pytest.raises(DatasetError, match=r"drop the other data\.generator keys \['seed'\]"):
        resolve_generator(tmp_path, {"from_manifest": True, "seed": 1})


# -- damaged manifests, moved folders, interrupted runs, file modes --------------------------
def default_manifest_copy(tiny_root: Path, dest: Path) -> dict:
    """A copy of the tiny dataset whose manifest records the default generator config.

    So that ``python -m ustar.data.generate root=dest`` compares equal and reads on.
    """
    from ustar.data.generate import compose_dataset_config

    shutil.copytree(tiny_root, dest)
    manifest = json.loads((dest / MANIFEST).read_text())
    manifest["config"] = compose_dataset_config()
    return manifest


def test_a_manifest_entry_without_sha256_names_the_episode_and_key(
        tiny_root: Path, tmp_path: Path) -> None:
    from ustar.data.generate import compose_dataset_config, generate_dataset

    manifest = default_manifest_copy(tiny_root, tmp_path / "nosha")
    del manifest["episodes"][2]["sha256"]
    (tmp_path / "nosha" / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match=r"episode 2 has no 'sha256' key; restore it"):
        generate_dataset(compose_dataset_config(), tmp_path / "nosha", progress=False)
    with pytest.raises(DatasetError, match="episode 2 has no 'sha256'"):
        load_dataset(tmp_path / "nosha")


def test_the_repair_hint_of_a_moved_folder_names_the_folder_being_read(
        tiny_root: Path, tmp_path: Path) -> None:
    moved = tmp_path / "moved here"
    manifest = default_manifest_copy(tiny_root, moved)
    manifest["regenerate"] = "python -m ustar.data.generate root=/made/elsewhere seed=0"
    (moved / MANIFEST).write_text(json.dumps(manifest))
    (moved / TARGET).unlink()
    with pytest.raises(DatasetError) as err:
        load_dataset(moved)
    assert f"python -m ustar.data.generate root='{moved.resolve()}' seed=0" in str(err.value)
    assert "/made/elsewhere" not in str(err.value)
    quoted = {"regenerate": "python -m ustar.data.px4 input=a.ulg root='/old dir' x=1"}
    assert regenerate_hint(tmp_path, quoted) == (
        f"python -m ustar.data.px4 input=a.ulg root={tmp_path.resolve()} x=1")


def dead_pid() -> int:
    """The id of a process that has just ended."""
    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    return int(done.stdout)


def test_a_new_run_removes_what_interrupted_writes_left(tiny_root: Path, tmp_path: Path) -> None:
    from ustar.data.generate import compose_dataset_config, generate_dataset

    root = tmp_path / "data"
    spec = compose_dataset_config(TINY_DATASET)
    manifest = default_manifest_copy(tiny_root, root)
    manifest["config"] = spec  # complete: nothing to simulate
    (root / MANIFEST).write_text(json.dumps(manifest))
    orphans = [root / f"train/.episode_0001.parquet.{dead_pid()}.0a1b2c3d.tmp",
               root / "val/.episode_0003.parquet.k2j3_x9a.tmp",  # older naming, no pid
               root / f".{MANIFEST}.{dead_pid()}.9f8e7d6c.tmp"]
    live = root / f"test/.episode_0004.parquet.{os.getpid()}.12345678.tmp"
    for p in [*orphans, live]:
        p.write_bytes(b"half")
    before = {p: p.read_bytes() for p in root.rglob("*.parquet")}
    generate_dataset(spec, root, workers=1, progress=False)
    assert not any(p.exists() for p in orphans) and live.exists()
    assert {p: p.read_bytes() for p in root.rglob("*.parquet")} == before


def test_atomic_writes_get_the_umask_mode(tmp_path: Path, tiny_root: Path) -> None:
    old = os.umask(0o027)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
        write_episode(tmp_path / "e.parquet", load_dataset(tiny_root).episodes("val")[0])
    finally:
        os.umask(old)
    for name in ("a.txt", "e.parquet"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o640, name
    assert not list(tmp_path.glob(".*.tmp"))


def test_the_library_takes_plain_dicts() -> None:
    from omegaconf import OmegaConf

    from ustar.data.generate import compose_dataset_config, generate_dataset

    spec = compose_dataset_config(TINY_DATASET)
    assert type(spec) is dict and all(n in spec for n in ("seed", "dt", "subsets"))
    with pytest.raises(TypeError, match="plain dict"):
        generate_dataset(OmegaConf.create(spec), "unused", progress=False)
    assert issubclass(DatasetError, UserError)
