"""The run folder: its file names, and how to find, read and load runs.

A *run folder* is what ``python train.py`` writes (``outputs/runs/<name>/<time>/``, or a
multirun job folder)::

    config.yaml              the resolved training config
    metrics.json             training and test metrics (written when training finishes)
    checkpoints/last.ckpt    the model after the whole schedule (what is evaluated)
    checkpoints/best.ckpt    the best one-step validation epoch
    tensorboard/             the TensorBoard log
    eval/                    ``python eval.py``: metrics.json, report.md, CSVs, figures/

Training, evaluation, aggregation and the Python API name these files through this module
only. Searching: a run folder is a directory holding ``config.yaml``; the search does not
descend into a run folder (its own ``eval/`` or ``checkpoints/`` are not further runs) nor
into hidden directories (Hydra's ``.hydra/config.yaml`` is a copy of the same config).
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from ustar.errors import UserError

if TYPE_CHECKING:
    from omegaconf import DictConfig

    from ustar.lit.dynamics import DynamicsModule

CONFIG_FILE = "config.yaml"
METRICS_FILE = "metrics.json"
CHECKPOINT_DIR = "checkpoints"
LAST_CHECKPOINT = Path(CHECKPOINT_DIR) / "last.ckpt"
BEST_CHECKPOINT = Path(CHECKPOINT_DIR) / "best.ckpt"
#: The checkpoints of a run folder in the order they stand for the run: the final model
#: (the one the whole stage schedule produced), else the best one-step epoch.
RUN_CHECKPOINTS = (LAST_CHECKPOINT, BEST_CHECKPOINT)
TENSORBOARD_DIR = "tensorboard"
EVAL_DIR = "eval"
EVAL_METRICS = Path(EVAL_DIR) / METRICS_FILE

PathLike = str | os.PathLike[str]


class RunError(UserError):
    """A run folder or checkpoint that cannot be used (missing, incomplete, unreadable)."""


def checkpoint_file(path: PathLike, what: str) -> Path:
    """A checkpoint file, or a run folder's final checkpoint (`RUN_CHECKPOINTS` order).

    Args:
        path: a ``.ckpt`` file or a run folder.
        what: the config key that named it, for the error message (``ckpt_path``).

    Raises:
        RunError: if there is no such file, or the folder holds no checkpoint.
    """
    p = Path(path)
    if p.is_dir():
        for name in RUN_CHECKPOINTS:
            if (p / name).is_file():
                return p / name
        raise RunError(f"{what}={path}: the folder has no {LAST_CHECKPOINT.as_posix()}; give "
                       "a run folder of a finished training run or a .ckpt file")
    if not p.is_file():
        raise RunError(f"{what}={path}: no such checkpoint file or run folder")
    return p


def is_run_folder(path: PathLike) -> bool:
    """Whether `path` holds a checkpoint of a run (trained or untrained)."""
    return any((Path(path) / n).is_file() for n in RUN_CHECKPOINTS)


def is_finished(path: PathLike) -> bool:
    """Whether training finished: ``metrics.json`` is written after fit, so ``last.ckpt``
    alone may be a crashed or still-running run's."""
    p = Path(path)
    return (p / LAST_CHECKPOINT).is_file() and (p / METRICS_FILE).is_file()


def load_run(run_dir: PathLike) -> tuple[DictConfig, DynamicsModule, Path]:
    """A run's resolved config and its final model, loaded with ``weights_only=True``.

    The final model (``last.ckpt``) is the one the whole stage schedule produced (SPEC
    §3.1); the best one-step epoch may predate the rollout and uncertainty stages.

    Raises:
        RunError: if the folder has no ``config.yaml`` or no checkpoint.
    """
    from omegaconf import DictConfig, OmegaConf

    from ustar.lit.dynamics import DynamicsModule

    run_dir = Path(run_dir)
    config = run_dir / CONFIG_FILE
    if not config.is_file():
        raise RunError(f"{run_dir}: no {CONFIG_FILE}; run= must be a folder written by "
                       "`python train.py` (outputs/runs/<name>/<time>/)")
    ckpt = checkpoint_file(run_dir, "run")
    cfg = OmegaConf.load(config)
    assert isinstance(cfg, DictConfig)
    module = DynamicsModule.load_from_checkpoint(ckpt, map_location="cpu", weights_only=True)
    module.eval()
    return cfg, module, ckpt


@dataclass(frozen=True)
class RunRecord:
    """One run folder.

    Attributes:
        variant: the config's ``name`` (e.g. "E5").
        seed: the config's ``seed``.
        folder: the run folder (holding ``config.yaml``).
        metrics: the numeric entries of ``eval/metrics.json``; ``null`` reads as NaN.
            Empty for a skipped run.
        skipped: why the run is not aggregated (no evaluation), or None.
        non_numeric: keys of ``eval/metrics.json`` whose value is not a number.
        code: the commit the evaluation ran at (``code/git_commit``, "+dirty" when the
            checkout had uncommitted changes), or "unrecorded".
        net: the config's ``model.net`` (the network's blocks), empty if it has none.
        init_from: the config's ``init_from`` (the run it was fine-tuned from), or None.
    """

    variant: str
    seed: int
    folder: Path
    metrics: dict[str, float] = field(default_factory=dict)
    skipped: str | None = None
    non_numeric: tuple[str, ...] = ()
    code: str = "unrecorded"
    net: Mapping[str, Any] = field(default_factory=dict)
    init_from: str | None = None

    @property
    def evaluated(self) -> bool:
        """True if the run has an evaluation to aggregate."""
        return self.skipped is None


def variant_key(name: str) -> tuple[Any, ...]:
    # natural order: E2 < E10
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", name))


def _read_config(path: Path) -> tuple[str, int, dict[str, Any]]:
    """A run config's variant name, seed, and the ``model.net``/``init_from`` it records."""
    try:
        cfg = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise RunError(f"cannot read run config {path}: {err}") from err
    if not isinstance(cfg, Mapping):
        raise RunError(f"run config {path} is not a mapping (got {type(cfg).__name__}); "
                       "expected the resolved training config with `name` and `seed`")
    name, seed = cfg.get("name"), cfg.get("seed")
    if not isinstance(name, str) or not name:
        raise RunError(f"run config {path}: key `name` (the variant, e.g. E5) must be a "
                       f"non-empty string, got {name!r}; write the resolved training "
                       "config (train.py does) or remove the folder")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise RunError(f"run config {path}: key `seed` must be an integer, got "
                       f"{seed!r}; write the resolved training config (train.py does)")
    model = cfg.get("model")
    net = model.get("net") if isinstance(model, Mapping) else None
    init_from = cfg.get("init_from")
    return name, seed, {"net": dict(net) if isinstance(net, Mapping) else {},
                        "init_from": None if init_from is None else str(init_from)}


def _code_label(raw: Mapping[str, Any]) -> str:
    """The provenance of an evaluation (see `ustar.provenance`) as one short label."""
    commit = raw.get("code/git_commit")
    if not isinstance(commit, str) or not commit:
        return "unrecorded"
    return commit[:12] + ("+dirty" if raw.get("code/git_dirty") else "")


def _read_metrics(path: Path) -> tuple[dict[str, float], tuple[str, ...], str]:
    try:
        raw = json.loads(path.read_text())  # json accepts NaN/Infinity literals too
    except (OSError, json.JSONDecodeError) as err:
        raise RunError(f"cannot read evaluation metrics {path}: {err}; rerun "
                       "`python eval.py` on that run") from err
    if not isinstance(raw, Mapping):
        raise RunError(f"evaluation metrics {path} must be a flat JSON object of "
                       f"numbers, got {type(raw).__name__}")
    metrics: dict[str, float] = {}
    other = []
    for key, value in raw.items():
        if value is None:
            metrics[key] = math.nan
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            metrics[key] = float(value)
        else:
            other.append(key)
    return metrics, tuple(sorted(other)), _code_label(raw)


def find_runs(root: PathLike, unique: bool = True) -> list[RunRecord]:
    """Every run folder below `root`, evaluated or not.

    Args:
        root: a multirun (or any) folder; run folders may sit at any depth.
        unique: refuse two evaluated runs with the same (variant, seed) (aggregation
            needs one value per pair; a caller that picks runs itself passes False).

    Returns:
        Records sorted by (variant, seed, folder); unevaluated ones carry `skipped`.

    Raises:
        FileNotFoundError: if `root` is not a directory.
        RunError: for an unreadable or incomplete ``config.yaml``, an unreadable
            ``eval/metrics.json``, or two evaluated runs with the same (variant, seed).
    """
    base = Path(root)
    if not base.is_dir():
        raise FileNotFoundError(f"aggregate root {base} is not a directory; pass the multirun "
                                "folder, e.g. aggregate=outputs/multirun/<date>")
    records = []
    for here, dirs, files in os.walk(base):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        if CONFIG_FILE not in files:
            continue
        dirs[:] = []  # a run folder's subfolders are its own outputs, not further runs
        folder = Path(here)
        variant, seed, recorded = _read_config(folder / CONFIG_FILE)
        metrics_path = folder / EVAL_METRICS
        if metrics_path.is_file():
            metrics, other, code = _read_metrics(metrics_path)
            records.append(RunRecord(variant, seed, folder, metrics, None, other, code,
                                     **recorded))
        else:
            records.append(RunRecord(variant, seed, folder, **recorded,
                                     skipped=f"no {EVAL_METRICS.as_posix()} (not evaluated)"))
    records.sort(key=lambda r: (variant_key(r.variant), r.seed, str(r.folder)))
    if not unique:
        return records
    seen: dict[tuple[str, int], RunRecord] = {}
    for rec in records:
        if not rec.evaluated:
            continue
        key = (rec.variant, rec.seed)
        if key in seen:
            raise RunError(
                f"two evaluated runs of variant {rec.variant!r} with seed {rec.seed}: "
                f"{seen[key].folder} and {rec.folder}; remove or move one of them out of {base}"
            )
        seen[key] = rec
    # an unevaluated twin of an evaluated run (e.g. a crashed first attempt) stays listed
    return [replace(r, skipped=f"{r.skipped}; evaluated twin: {seen[(r.variant, r.seed)].folder}")
            if not r.evaluated and (r.variant, r.seed) in seen else r for r in records]
