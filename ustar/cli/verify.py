"""``python -m ustar.data.verify root=DIR``: check a dataset folder against its manifest."""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from ustar.cli.app import user_errors
from ustar.data.episodes import read_manifest, regenerate_hint
from ustar.data.generate import CONF_DIR
from ustar.data.verify import verify_dataset


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="verify")
def main(cfg: DictConfig) -> None:
    """Print every problem and exit 1, or print OK and exit 0 (an unreadable folder: 2)."""
    with user_errors("rerun the same command (verification writes nothing)"):
        problems = verify_dataset(cfg.root, checksums=cfg.checksums)
        manifest = read_manifest(cfg.root)
    if problems:
        print(f"dataset {cfg.root}: {len(problems)} problem(s)")
        for p in problems:
            print(f"  {p}")
        print(f"To repair: {regenerate_hint(cfg.root, manifest)}")
        sys.exit(1)
    print(f"dataset {cfg.root}: OK, {len(manifest['episodes'])} episodes match the manifest")
