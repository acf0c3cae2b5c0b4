"""``python -m ustar.data.px4 input=DIR_OR_FILES root=OUT``: PX4 logs -> ustar dataset."""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from ustar.data.generate import CONF_DIR
from ustar.data.px4.convert import ConversionError, convert_dataset


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="px4")
def main(cfg: DictConfig) -> None:
    """Convert, print one line per log, and exit non-zero only for bad arguments."""
    command = "python -m ustar.data.px4 " + " ".join(
        [a for a in sys.argv[1:] if not a.startswith("overwrite=")] + ["overwrite=true"])
    try:
        manifest = convert_dataset(cfg, command=command)
    except ConversionError as err:
        sys.exit(f"error: {err}")
    for src in manifest["sources"]:
        kept = sum(1 for s in src["segments"] if s.get("kept"))
        why = f": {src['reason']}" if src["reason"] else ""
        print(f"{src['file']}: {src['status']}, {kept} segment(s){why}")
    print(f"{len(manifest['episodes'])} episodes written to {cfg.root}")
