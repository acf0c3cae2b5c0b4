"""``python -m ustar.data.generate [root=DIR] [seed=S] [workers=N] [...]``: the JSBSim dataset."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from ustar.cli.app import run_app, user_errors
from ustar.data.generate import generate_dataset, summary, to_spec
from ustar.data.generation import GenerationError


def generate_app(cfg: DictConfig) -> None:
    """Hydra entry point: generate, then print the folder and one line per subset."""
    # the generator's ValueErrors name a config key and its allowed range
    with user_errors("rerun the same command: finished episodes are kept",
                     also=(ValueError, GenerationError)):
        root = generate_dataset(to_spec(cfg), cfg.root, workers=cfg.workers,
                                progress=cfg.progress)
    print(f"dataset: {Path(root).resolve()}")
    for line in summary(root):
        print(f"  {line}")


def main() -> None:
    """``python -m ustar.data.generate`` and ``ustar-generate`` (conf/generate.yaml)."""
    run_app(generate_app, "generate")
