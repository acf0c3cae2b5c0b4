"""``python -m ustar.export run=RUN_DIR format=onnx|torchscript out=FILE`` (conf/export.yaml)."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from ustar.channels import CONTROL_DIM, STATE_DIM, WIND_DIM
from ustar.cli.app import run_app, user_errors
from ustar.export import ExportError, check_format, export_run, read_metadata
from ustar.runs import run_folder


def export(cfg: DictConfig) -> Path:
    """Check the arguments before loading anything, then export; returns the file."""
    if cfg.get("run") is None:
        raise ExportError("give run=RUN_DIR, a folder written by `python train.py`")
    suffix = check_format(str(cfg.format))
    out = (run_folder(cfg.run) / "export" / f"onestep{suffix}" if cfg.get("out") is None
           else Path(cfg.out))
    return export_run(cfg.run, str(cfg.format), out, tolerance=cfg.tolerance)


def summary(path: Path, fmt: str) -> str:
    """One line on what an exported file holds: variant, inputs, outputs."""
    meta = read_metadata(path, fmt)
    h = meta["history"]
    return (f"{meta['variant']} (seed {meta['seed']}), dt {meta['dt_s']:g} s: inputs states "
            f"(B, {h}, {STATE_DIM}), controls (B, {h}, {CONTROL_DIM}), wind (B, {h}, "
            f"{WIND_DIM}); outputs {', '.join(meta['outputs'])} (B, {STATE_DIM})")


def export_app(cfg: DictConfig) -> None:
    """Hydra entry point: export, then print the file and what it holds."""
    with user_errors("rerun the same command (the file is written atomically)"):
        out = export(cfg)
        print(f"exported: {out.resolve()}")
        print(f"  {summary(out, str(cfg.format))}")


def main() -> None:
    """``python -m ustar.export`` and ``ustar-export`` (conf/export.yaml)."""
    run_app(export_app, "export")
