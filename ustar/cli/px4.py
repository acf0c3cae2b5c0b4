"""``python -m ustar.data.px4 input=DIR_OR_FILES root=OUT``: PX4 logs -> ustar dataset."""

from __future__ import annotations

import sys
from typing import Any

from omegaconf import DictConfig

from ustar.cli.app import run_app, user_errors
from ustar.data.px4.convert import ConversionError, convert_dataset
from ustar.utils.build import to_plain


def arguments(cfg: DictConfig) -> dict[str, Any]:
    """`convert_dataset`'s arguments from the composed ``px4`` config (plain values)."""
    settings = to_plain(cfg)
    inputs, root, overwrite = (settings.pop(k) for k in ("input", "root", "overwrite"))
    return {"inputs": inputs, "root": root, "settings": settings, "overwrite": bool(overwrite)}


def px4_app(cfg: DictConfig) -> None:
    """Convert and print one line per log; exit 2 for bad arguments or when no log gave an episode.

    When no log gave an episode, `root` is left as it was.
    """
    command = "python -m ustar.data.px4 " + " ".join(
        [a for a in sys.argv[1:] if not a.startswith("overwrite=")] + ["overwrite=true"])
    with user_errors(f"{cfg.root} is as it was (a conversion is swapped in only when "
                     "finished); rerun the same command"):
        manifest = convert_dataset(**arguments(cfg), command=command)
    for src in manifest["sources"]:
        kept = sum(1 for s in src["segments"] if s.get("kept"))
        why = f": {src['reason']}" if src["reason"] else ""
        print(f"{src['file']}: {src['status']}, {kept} segment(s){why}")
    with user_errors("nothing to resume"):
        if not manifest["episodes"]:
            raise ConversionError(f"no log gave an episode (reasons above); nothing written, "
                                  f"{cfg.root} is as it was")
    print(f"{len(manifest['episodes'])} episodes written to {cfg.root}")


def main() -> None:
    """``python -m ustar.data.px4`` and ``ustar-px4`` (conf/px4.yaml)."""
    run_app(px4_app, "px4")
