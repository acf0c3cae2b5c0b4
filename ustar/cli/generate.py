"""``python -m ustar.data.generate [root=DIR] [seed=S] [workers=N] [...]``: the JSBSim dataset."""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

from ustar.data.episodes import DatasetError
from ustar.data.generate import CONF_DIR, generate_dataset, summary, to_spec
from ustar.data.generation import GenerationError


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="generate")
def main(cfg: DictConfig) -> None:
    """Hydra entry point: generate, then print the folder and one line per subset."""
    try:
        root = generate_dataset(to_spec(cfg), cfg.root, workers=cfg.workers,
                                progress=cfg.progress)
    except (ValueError, DatasetError, GenerationError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    print(f"dataset: {Path(root).resolve()}")
    for line in summary(root):
        print(f"  {line}")
