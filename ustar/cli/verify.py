"""``python -m ustar.data.verify root=DIR``: check a dataset folder against its manifest."""

from __future__ import annotations

import sys

from omegaconf import DictConfig

from ustar.cli.app import run_app, user_errors
from ustar.data.episodes import read_manifest, regenerate_hint
from ustar.data.verify import verify_dataset


def verify_app(cfg: DictConfig) -> None:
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


def main() -> None:
    """``python -m ustar.data.verify`` and ``ustar-verify`` (conf/verify.yaml)."""
    run_app(verify_app, "verify")
