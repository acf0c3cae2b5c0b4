"""Training on your own flights (issue #12 §5).

PX4 conversions and `from_frames` datasets, split by episode into train/val/test, trained end
to end and evaluated.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from hydra import compose, initialize_config_dir

import ustar
from tests.conftest import CONF, compose_train
from tests.px4_fixture import FIXTURE
from ustar.cli.px4 import arguments
from ustar.cli.train import check_dataset_config, run
from ustar.data import from_frames
from ustar.data.episodes import MANIFEST, DatasetError, load_dataset
from ustar.data.own import SplitDataModule, split_episodes, split_folder
from ustar.data.px4.convert import convert_dataset
from ustar.data.px4.fixtures import episode_topics, synthetic_episode, write_fixture

#: Flights of the converted fixture folder: five logs of different length (s), one episode each.
FLIGHTS_S = (9.0, 8.0, 10.0, 8.5, 9.5)


@pytest.fixture(scope="module")
def px4_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Five PX4 fixture logs converted by `ustar.data.px4` (as tests/test_px4_eval.py does)."""
    tmp = tmp_path_factory.mktemp("own")
    with initialize_config_dir(version_base="1.3", config_dir=CONF):
        px4 = compose("px4", overrides=[f"input={tmp / 'logs'}", f"root={tmp / 'px4'}",
                                        "min_segment_s=5"])
    (tmp / "logs").mkdir()
    for i, seconds in enumerate(FLIGHTS_S):
        ep = synthetic_episode({**FIXTURE["synthetic"], "bank_rad": 0.2 + 0.05 * i},
                               seconds, px4.rate_hz, episode_id=i)
        write_fixture(tmp / "logs" / f"flight{i}.ulg", episode_topics(ep, FIXTURE, px4.mapping))
    manifest = convert_dataset(**arguments(px4))
    assert len(manifest["episodes"]) == len(FLIGHTS_S)
    return tmp / "px4"


def own_cfg(root: Path, out: Path, *overrides: str, data: str = "px4"):
    """The training config on own flights, smoke budget, as train.py resolves it first."""
    cfg = compose_train(f"data={data}", f"data.root={root}", "budget=smoke",
                        "trainer.accelerator=cpu", "trainer.enable_progress_bar=false",
                        "torch_threads=1", "evaluation.cost.repeats=2",
                        "evaluation.cost.warmup=1", "evaluation.figures.enabled=false",
                        "evaluation.rollout_uncertainty.particles=4",
                        f"paths.output_dir={out}", *overrides)
    check_dataset_config(cfg)
    return cfg


# -- the split ----------------------------------------------------------------------------
def test_split_is_deterministic_and_by_episode() -> None:
    split = {"train": 0.7, "val": 0.15, "test": 0.15, "seed": 0}
    ids = list(range(20))
    roles = split_episodes(ids, split)
    assert roles == split_episodes(list(reversed(ids)), split)  # the ids, not their order
    counts = {r: sum(v == r for v in roles.values()) for r in ("train", "val", "test")}
    assert counts == {"train": 14, "val": 3, "test": 3}
    other = split_episodes(ids, {**split, "seed": 1})
    assert other != roles and sorted(other.values()) == sorted(roles.values())
    assert sum(v == "val" for v in split_episodes(range(3), split).values()) == 1
    with pytest.raises(DatasetError, match="too few"):
        split_episodes([0, 1], split)
    with pytest.raises(DatasetError, match="summing to 1"):
        split_episodes(ids, {**split, "train": 0.9})


def test_split_folder_is_written_once_and_kept(px4_root: Path, tmp_path: Path) -> None:
    split = {"train": 0.6, "val": 0.2, "test": 0.2, "seed": 3}
    dm = SplitDataModule(str(px4_root), subsets=["px4"], split=split, dt=0.02, history=50)
    dm.prepare_data()
    folder = split_folder(px4_root, split)
    assert dm.root == folder and folder.parent == px4_root.resolve() / "splits"
    first = (folder / MANIFEST).read_bytes()
    dm.setup()
    roles = {s: [e.id for e in dm.episodes(s)] for s in ("train", "val", "test")}
    assert sorted(i for ids in roles.values() for i in ids) == list(range(len(FLIGHTS_S)))
    assert [len(v) for v in roles.values()] == [3, 1, 1]
    # the same folder again: the same bytes, the same episodes; the statistics of train only
    again = SplitDataModule(str(px4_root), subsets=["px4"], split=split, dt=0.02, history=50)
    again.setup()
    assert (folder / MANIFEST).read_bytes() == first
    assert {s: [e.id for e in again.episodes(s)] for s in roles} == roles
    from ustar.data.normalization import fit_statistics

    expected = fit_statistics(dm.episodes("train"), 50)
    np.testing.assert_array_equal(again.stats.state_std, expected.state_std)
    # a changed split config never overwrites the folder that runs name
    manifest = json.loads(first)
    manifest["split"]["seed"] = 4
    (folder / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match="holds another split"):
        SplitDataModule(str(px4_root), subsets=["px4"], split=split, dt=0.02).prepare_data()
    (folder / MANIFEST).write_bytes(first)
    # re-converting over a folder with splits (that runs name) is refused
    from ustar.data.px4.convert import ConversionError

    with initialize_config_dir(version_base="1.3", config_dir=CONF):
        px4 = compose("px4", overrides=[f"input={px4_root.parent / 'logs'}",
                                        f"root={px4_root}", "overwrite=true"])
    with pytest.raises(ConversionError, match="files the conversion did not write"):
        convert_dataset(**arguments(px4))
    assert (folder / MANIFEST).read_bytes() == first
    with pytest.raises(DatasetError, match=r"sampled every 0\.02 s, but data\.dt=0\.01"):
        SplitDataModule(str(px4_root), subsets=["px4"], split=split, dt=0.01).setup()


# -- from_frames --------------------------------------------------------------------------
def test_from_frames_round_trip(px4_root: Path, tmp_path: Path) -> None:
    frames = ustar.load_dataset(px4_root)["px4"]
    manifest = from_frames(frames, root=tmp_path / "mine", subsets="flights")
    assert manifest["subsets"] == ["flights"] and len(manifest["episodes"]) == len(frames)
    back = ustar.load_dataset(tmp_path / "mine")["flights"]  # checksums verified
    for a, b in zip(frames, back):
        pd.testing.assert_frame_equal(a, b)
        assert b.attrs["params"] == a.attrs["params"]
    # subsets per frame, from the frames' own attrs
    split = from_frames([*frames[:2], frames[2]], root=tmp_path / "roles",
                        subsets=["train", "val", "test"])
    assert split["subsets"] == ["train", "val", "test"]
    assert list(ustar.load_dataset(tmp_path / "roles")) == ["train", "val", "test"]


def test_from_frames_unwraps_a_heading_in_minus_pi_pi(px4_root: Path, tmp_path: Path) -> None:
    frame = ustar.load_dataset(px4_root)["px4"][0]
    turned = frame.copy()
    turned["psi"] = frame["psi"] + (np.pi - frame["psi"].iloc[len(frame) // 2])
    wrapped = turned.copy()
    wrapped["psi"] = np.angle(np.exp(1j * turned["psi"].to_numpy()))
    assert np.abs(np.diff(wrapped["psi"])).max() > np.pi
    # its observation, noisy across +-pi at the first sample: put beside the true heading
    noise = 0.01 * np.random.default_rng(0).standard_normal(len(frame))
    wrapped["obs_psi"] = np.angle(np.exp(1j * (turned["psi"].to_numpy() + noise)))
    wrapped.loc[wrapped.index[0], "obs_psi"] = -np.pi + 0.005
    wrapped["obs_available"] = 1.0
    from_frames([wrapped], root=tmp_path / "mine", subsets="flights")
    back = ustar.load_dataset(tmp_path / "mine")["flights"][0]
    assert np.abs(np.diff(back["psi"])).max() < 0.5  # continuous again
    shift = back["psi"].iloc[0] - turned["psi"].iloc[0]  # a whole turn at most
    np.testing.assert_allclose(back["psi"] - shift, turned["psi"], atol=1e-12)
    assert round(shift / (2 * np.pi)) * 2 * np.pi == pytest.approx(shift, abs=1e-12)
    assert np.abs(back["obs_psi"] - back["psi"]).max() < 0.5  # not a turn apart


def test_from_frames_refuses_frames_of_another_schema(px4_root: Path, tmp_path: Path) -> None:
    frame = ustar.load_dataset(px4_root)["px4"][0]
    for bad, fragment in ((frame.rename(columns={"pos_n": "x_north"}),
                           r"frame 0: missing columns \['pos_n'\]; columns \['x_north'\] "
                           "are not in the schema"),
                          (frame.assign(q=np.where(frame.index == 7, np.nan, frame.q)),
                           r"frame 0: column 'q' is nan at t=")):
        with pytest.raises(DatasetError, match=fragment) as err:
            from_frames([bad], root=tmp_path / "bad")
        assert "\n" not in str(err.value)
        assert not (tmp_path / "bad").exists()  # nothing written
    from_frames([frame], root=tmp_path / "ok")
    with pytest.raises(DatasetError, match="not an empty folder"):
        from_frames([frame], root=tmp_path / "ok")


def test_train_refuses_a_dataset_of_another_schema(px4_root: Path, tmp_path: Path) -> None:
    """A folder whose episodes lack the schema's columns: one line, before training."""
    import shutil

    import pyarrow.parquet as pq

    from ustar.data.episodes import sha256_file

    other = tmp_path / "other"
    shutil.copytree(px4_root, other, ignore=shutil.ignore_patterns("splits"))
    manifest = json.loads((other / MANIFEST).read_text())
    for entry in manifest["episodes"]:
        path = other / entry["file"]
        table = pq.read_table(path)
        pq.write_table(table.rename_columns(
            ["airspeed" if c == "u" else c for c in table.column_names]), path)
        entry["sha256"] = sha256_file(path)
    (other / MANIFEST).write_text(json.dumps(manifest))
    cfg = own_cfg(other, tmp_path / "run", "experiment=E2", "eval=false")
    with pytest.raises(DatasetError, match=r"missing columns \['u'\]") as err:
        run(cfg)
    assert "\n" not in str(err.value).split(". To repair")[0]
    assert not (tmp_path / "run" / "checkpoints").exists()


def test_missing_or_too_small_folders_are_refused_before_any_work(px4_root: Path,
                                                                   tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match=r"holds no dataset \(no manifest.json\); make it "
                       f"first: python -m ustar.data.px4 input=LOGS root={tmp_path / 'none'}$"):
        own_cfg(tmp_path / "none", tmp_path / "run", "experiment=E2")
    with pytest.raises(DatasetError, match="5 episode"):
        own_cfg(px4_root, tmp_path / "run", "experiment=E2", "data.split.train=0.05",
                "data.split.val=0.55", "data.split.test=0.4")
    assert not (tmp_path / "run").exists()


# -- training end to end ------------------------------------------------------------------
@pytest.mark.parametrize("experiment", [pytest.param("E2", marks=pytest.mark.slow), "E5"])
def test_train_on_converted_flights(px4_root: Path, tmp_path: Path, experiment: str) -> None:
    out = tmp_path / "run"
    cfg = own_cfg(px4_root, out, f"experiment={experiment}")
    metrics = run(cfg)
    folder = split_folder(px4_root, dict(cfg.data.split))
    recorded = (out / "config.yaml").read_text()
    assert f"root: {folder}" in recorded and f"source: {px4_root.resolve()}" in recorded
    assert f"input=LOGS root={px4_root}\n" in recorded  # the hint names the source
    assert np.isfinite(metrics["val/one_step_rmse"]) and np.isfinite(metrics["test/one_step_rmse"])
    # the evaluation at the end ran on the split's test episodes, calibrated on its val ones
    saved = json.loads((out / "eval" / "metrics.json").read_text())
    assert saved["data/own_dataset"] is True and "test/one_step_rmse" in saved
    assert not any(k.startswith("ood_") for k in saved)
    # the normalisation is the split's train episodes'
    train = load_dataset(folder, ["train"]).episodes("train")
    from ustar.data.normalization import fit_statistics

    std = torch.load(out / "checkpoints" / "last.ckpt",
                     weights_only=True)["state_dict"]["net.norm.state_std"]
    torch.testing.assert_close(std, torch.as_tensor(fit_statistics(train, 50).state_std,
                                                    dtype=std.dtype))
    if experiment == "E5":
        assert "calibration/method" in saved  # fitted on the split's val episodes
    else:  # the frozen model on the whole converted folder, as eval.py data=px4 does
        from ustar.cli.eval import main_eval

        with initialize_config_dir(version_base="1.3", config_dir=CONF):
            ev = compose("eval", overrides=[f"run={out}", "data=px4", f"data.root={px4_root}",
                                            "evaluation.cost.repeats=2",
                                            "evaluation.figures.enabled=false",
                                            "evaluation.rollout_uncertainty.particles=4",
                                            "paths.output_dir=unused"])
        result = main_eval(ev)
        assert result["data/own_dataset"] is False and result["px4/one_step_rmse"] > 0
        assert (out / "eval_px4" / "metrics.json").is_file()


def test_fine_tune_from_a_run_on_from_frames_data(px4_root: Path, tmp_path: Path) -> None:
    """data=own on a from_frames folder, starting from another run's weights."""
    # frames as a user's own code makes them: no attrs, so the default subset ("flights")
    frames = [pd.DataFrame({c: f[c].to_numpy() for c in f.columns})
              for f in ustar.load_dataset(px4_root)["px4"]]
    from_frames(frames, root=tmp_path / "mine")
    parent = tmp_path / "parent"
    run(own_cfg(px4_root, parent, "experiment=E2", "eval=false"))
    cfg = own_cfg(tmp_path / "mine", tmp_path / "child", "experiment=E2", "eval=false",
                  f"init_from={parent}", data="own")
    metrics = run(cfg)
    assert metrics["run/init_from"].endswith("last.ckpt")
    assert (tmp_path / "mine" / "splits").is_dir()
