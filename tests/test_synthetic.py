"""The synthetic tiny dataset is a real dataset folder, consistent with the test config."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from tests.synthetic import DELAY_STEPS, TINY_COUNTS, write_tiny_dataset
from ustar.data.datamodule import FlightDataModule
from ustar.data.episodes import MANIFEST, load_dataset
from ustar.data.verify import verify_dataset
from ustar.physics.kinematics import kinematic_step


def test_loaders_accept_it_and_prepare_data_generates_nothing(tiny_root: Path, cfg) -> None:
    assert verify_dataset(tiny_root) == []  # every column, SHA-256 and row count
    gen = cfg().data.generator
    samples = round(float(gen.episode_s) / float(gen.dt)) + 1
    dm = FlightDataModule(str(tiny_root), generator=None, history=50)
    dm.prepare_data()  # complete: no generator needed, none called
    dm.setup()
    assert {s: len(dm.episodes(s)) for s in dm.subsets} == TINY_COUNTS
    assert {e.length for s in dm.subsets for e in dm.episodes(s)} == {samples}


def test_same_arguments_same_bytes_and_no_two_episodes_alike(tiny_root: Path,
                                                             tmp_path: Path) -> None:
    again = write_tiny_dataset(tmp_path / "again")
    assert (again / MANIFEST).read_bytes().replace(str(again).encode(), b"") == (
        tiny_root / MANIFEST).read_bytes().replace(str(tiny_root).encode(), b"")
    episodes = [e for eps in load_dataset(tiny_root).by_subset.values() for e in eps]
    finals = {tuple(np.round(e.states[-1], 6)) for e in episodes}
    assert len(finals) == len(episodes)


def test_ood_subsets_shift_their_property(tiny_root: Path) -> None:
    ds = load_dataset(tiny_root)
    (delay,), (noise,) = ds.episodes("ood_delay"), ds.episodes("ood_noise")
    applied = np.stack([delay.extra[f"{c}_applied"] for c in ("elevator", "rudder")], 1)
    np.testing.assert_array_equal(applied[DELAY_STEPS:], delay.controls[:-DELAY_STEPS, [0, 2]])
    assert not np.allclose(noise.extra["obs_u"], noise.states[:, 0])
    (test,) = ds.episodes("test")[:1]
    np.testing.assert_array_equal(test.extra["obs_u"], test.states[:, 0])
    speed = {s: np.hypot(*ds.episodes(s)[0].wind[:, :2].T).mean() for s in ("test", "ood_wind")}
    assert speed["ood_wind"] > 2 * speed["test"]


def test_attitude_and_position_follow_the_rates_and_velocity(tiny_root: Path) -> None:
    """Kinematically consistent: ustar's kinematic step reproduces every next sample."""
    for ep in load_dataset(tiny_root).episodes("train"):
        x = torch.from_numpy(ep.states)
        step = kinematic_step(x[:-1], x[1:, :6], float(ep.t[1] - ep.t[0]))
        err = (step - x[1:]).abs().amax(0)
        assert float(err[6:9].max()) < 1e-5 and float(err[9:].max()) < 1e-5, err
