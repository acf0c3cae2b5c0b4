"""Shared fixtures: a tiny generated dataset and a compose() helper over the real configs."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

CONF = str(Path(__file__).resolve().parents[1] / "conf")

#: A tiny dataset: 4 s episodes, a few per subset (the real generator, seconds to make).
TINY_DATASET = [
    "episode_s=4",
    "subsets.train.count=3",
    "subsets.val.count=1",
    "subsets.test.count=2",
    "subsets.ood_wind.count=1",
    "subsets.ood_param.count=1",
    "subsets.ood_noise.count=1",
    "subsets.ood_delay.count=1",
]


@pytest.fixture(scope="session")
def tiny_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny JSBSim dataset generated once per test session."""
    from ustar.data.generate import compose_dataset_config, generate_dataset

    root = tmp_path_factory.mktemp("data") / "tiny"
    generate_dataset(compose_dataset_config(TINY_DATASET), root, workers=1, progress=False)
    return root


def compose_train(*overrides: str) -> DictConfig:
    """Compose conf/train.yaml with overrides (no HydraConfig: set paths.output_dir)."""
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose("train", overrides=list(overrides))


@pytest.fixture
def cfg(tiny_root: Path, tmp_path: Path) -> Callable[..., DictConfig]:
    """compose(*overrides): the training config on the tiny dataset, smoke budget."""
    def compose_(*overrides: str) -> DictConfig:
        return compose_train(
            f"data.root={tiny_root}",
            *[f"data.generator.{o}" for o in TINY_DATASET],
            "budget=smoke",
            "trainer.accelerator=cpu",
            "trainer.enable_progress_bar=false",
            "eval=false",
            "evaluation.cost.repeats=2",
            "evaluation.cost.warmup=1",
            f"paths.output_dir={tmp_path / 'run'}",
            *overrides,
        )
    return compose_
