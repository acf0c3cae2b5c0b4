"""The run folder: its file names, and how to find, read and load runs.

A *run folder* is what ``python train.py`` writes (``outputs/runs/<name>/<time>/``, or a
multirun job folder)::

    config.yaml              the resolved training config
    data.json                what it trained on: the folder, its input timing, a
                             fingerprint of its train and val episodes (`data_record`)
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
import logging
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
DATA_FILE = "data.json"
CHECKPOINT_DIR = "checkpoints"
LAST_CHECKPOINT = Path(CHECKPOINT_DIR) / "last.ckpt"
BEST_CHECKPOINT = Path(CHECKPOINT_DIR) / "best.ckpt"
#: The checkpoints of a run folder in the order they stand for the run: the final model
#: (the one the whole stage schedule produced), else the best one-step epoch.
RUN_CHECKPOINTS = (LAST_CHECKPOINT, BEST_CHECKPOINT)
#: The checkpoints a user may choose by name (eval.py ``checkpoint=last|best``).
NAMED_CHECKPOINTS = {"last": LAST_CHECKPOINT, "best": BEST_CHECKPOINT}
TENSORBOARD_DIR = "tensorboard"
EVAL_DIR = "eval"
EVAL_METRICS = Path(EVAL_DIR) / METRICS_FILE

PathLike = str | os.PathLike[str]

log = logging.getLogger(__name__)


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


def read_checkpoint(path: PathLike, hint: str = "") -> dict[str, Any]:
    """A checkpoint's contents, read with ``weights_only=True`` (no pickled code runs).

    Args:
        path: the ``.ckpt`` file.
        hint: what to do instead, appended to the error (e.g. another checkpoint to use).

    Raises:
        RunError: naming the file, if it is missing, truncated, not a checkpoint, or holds
            more than tensors and plain data.
    """
    import pickle

    import torch

    fix = hint or "retrain the run, or give another checkpoint"
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise RunError(f"checkpoint {path}: no such file; {fix}") from None
    except (OSError, RuntimeError, EOFError, ValueError, pickle.UnpicklingError) as err:
        # a truncated file, random bytes, or a pickle that needs code to load
        first = (str(err).strip().splitlines() or [""])[0][:200]
        raise RunError(f"checkpoint {path} cannot be read (truncated or not a checkpoint: "
                       f"{type(err).__name__}: {first}); {fix}") from None
    if not isinstance(ckpt, dict) or not isinstance(ckpt.get("state_dict"), dict):
        raise RunError(f"checkpoint {path} holds no state_dict; it is not a checkpoint "
                       f"written by train.py; {fix}")
    return ckpt


def checkpoint_variant(path: PathLike) -> str | None:
    """The variant (``name``) of the run folder a checkpoint sits in, None if unknown."""
    folder = Path(path).parent
    config = (folder.parent if folder.name == CHECKPOINT_DIR else folder) / CONFIG_FILE
    if not config.is_file():
        return None
    try:
        return _read_config(config)[0]
    except RunError:
        return None


def is_run_folder(path: PathLike) -> bool:
    """Whether `path` holds a checkpoint of a run (trained or untrained)."""
    return any((Path(path) / n).is_file() for n in RUN_CHECKPOINTS)


def is_finished(path: PathLike) -> bool:
    """Whether training finished.

    ``metrics.json`` is written after fit, so ``last.ckpt`` alone may be a crashed or
    still-running run's.
    """
    p = Path(path)
    return (p / LAST_CHECKPOINT).is_file() and (p / METRICS_FILE).is_file()


def data_record(root: PathLike, manifest: dict[str, Any]) -> dict[str, Any]:
    """What a run trains on, for `DATA_FILE`.

    The folder, its rows' input timing and the fingerprint of its train and val episodes
    (`ustar.data.episodes.fit_fingerprint`).
    """
    from ustar.data.episodes import fit_fingerprint, input_timing_of

    return {"root": str(root), "input_timing": input_timing_of(manifest),
            "fit_sha256": fit_fingerprint(manifest)}


def read_data_record(run_dir: PathLike) -> dict[str, Any] | None:
    """A run's `DATA_FILE`, or None for a run trained before runs wrote one."""
    path = Path(run_dir) / DATA_FILE
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise RunError(f"{path}: not valid JSON ({err}); restore it from the run's "
                       "backup or retrain the run") from None
    if not isinstance(record, dict) or not {"input_timing", "fit_sha256"} <= set(record):
        raise RunError(f"{path}: not a data record (keys input_timing, fit_sha256); "
                       "restore it from the run's backup or retrain the run")
    return record


def check_scored_data(run_dir: PathLike, root: PathLike, manifest: dict[str, Any]) -> str:
    """Refuse to score a run on rows whose inputs fly another step than its training data's.

    `root` and `manifest`: the folder scored. Returns the timing the run trained with
    (``"as logged"`` for recorded flights), or ``"unrecorded"`` for a run older than
    `DATA_FILE` (nothing checked; a warning says so).

    Raises:
        DatasetError: the timings differ (both known), with the command that fixes it.
    """
    from ustar.data.episodes import (
        LATE_INPUT_TIMING,
        DatasetError,
        input_timing_of,
        regenerate_hint,
    )

    record = read_data_record(run_dir)
    if record is None:
        log.warning(
            "%s records no %s (trained before runs recorded their data): its data's input "
            "timing and checksums cannot be checked", run_dir, DATA_FILE)
        return "unrecorded"
    timing, trained = input_timing_of(manifest), record["input_timing"]
    if timing is not None and trained is not None and timing != trained:
        fix = (f"regenerate it ({regenerate_hint(root, manifest)})" if timing == LATE_INPUT_TIMING
               else f"score it on data generated with its timing, or retrain it on {root}")
        raise DatasetError(
            f"run {run_dir} trained on rows whose inputs fly {trained!r}, {root} holds rows "
            f"whose inputs fly {timing!r}: every step would be scored one sample out of "
            f"step; {fix}")
    return str(trained or "as logged")


def check_own_data(run_dir: PathLike, own_root: PathLike, use: str) -> None:
    """Refuse to use a run's own dataset folder if it now holds other train/val episodes.

    Called where the folder is read (`use` says for what: its val episodes calibrate the
    run, its test episodes are scored as the run's own). Nothing to check for a run older
    than `DATA_FILE` or a folder that is gone.

    Raises:
        DatasetError: regenerated or changed since the run trained there.
    """
    from ustar.data.episodes import MANIFEST, DatasetError, fit_fingerprint, read_manifest

    record = read_data_record(run_dir)
    if record is None or not (Path(own_root) / MANIFEST).is_file():
        return
    if fit_fingerprint(read_manifest(own_root)) != record["fit_sha256"]:
        raise DatasetError(
            f"{own_root} has other train/val episodes than run {run_dir} trained on "
            f"(regenerated or changed since), so {use} would come from data it never saw; "
            "restore the folder it trained on, or retrain the run")


def run_folder(path: PathLike) -> Path:
    """The run folder `path` names: itself, or the run of a ``checkpoints/`` folder given."""
    path = Path(path)
    if path.name == CHECKPOINT_DIR and (path.parent / CONFIG_FILE).is_file():
        return path.parent
    return path


def load_run(run_dir: PathLike, checkpoint: str = "last"
             ) -> tuple[DictConfig, DynamicsModule, Path]:
    """A run's resolved config and one of its models, loaded with ``weights_only=True``.

    The final model (``last.ckpt``) is the one the whole stage schedule produced (SPEC
    §3.1); the best one-step epoch (``checkpoint="best"``) may predate the rollout and
    uncertainty stages. The network is built from the checkpoint's stored spec, whose
    ``_target_`` entries must be allowed (`ustar.utils.build.ALLOWED_TARGETS`).

    Raises:
        RunError: if the folder does not exist, has no ``config.yaml``, or the chosen
            checkpoint is missing or unreadable (the message names the file).
        TargetError: the checkpoint names a ``_target_`` that is not allowed.
    """
    from omegaconf import DictConfig, OmegaConf

    from ustar.lit.dynamics import DynamicsModule

    run_dir = run_folder(run_dir)
    where = "run= must be a folder written by `python train.py` (outputs/runs/<name>/<time>/)"
    if not run_dir.is_dir():
        raise RunError(f"run={run_dir}: no such folder; {where}")
    config = run_dir / CONFIG_FILE
    if not config.is_file():
        raise RunError(f"run={run_dir}: the folder has no {CONFIG_FILE}; {where}")
    if checkpoint not in NAMED_CHECKPOINTS:
        raise RunError(f"checkpoint={checkpoint!r}: choose one of {list(NAMED_CHECKPOINTS)}")
    ckpt = run_dir / NAMED_CHECKPOINTS[checkpoint]
    others = [n for n, f in NAMED_CHECKPOINTS.items() if n != checkpoint
              and (run_dir / f).is_file()]
    hint = (f"evaluate {run_dir / NAMED_CHECKPOINTS[others[0]]} instead with "
            f"checkpoint={others[0]}, or retrain the run" if others
            else "give a run folder of a finished training run")
    if not ckpt.is_file():
        raise RunError(f"run={run_dir}: the folder has no {ckpt.relative_to(run_dir)}; {hint}")
    stored = read_checkpoint(ckpt, hint)
    hparams = stored.get("hyper_parameters")
    if not isinstance(hparams, dict):
        raise RunError(f"checkpoint {ckpt} holds no hyper_parameters (the network spec); "
                       f"{hint}")
    hparams = {**hparams, "net": legacy_net(hparams.get("net"))}
    _require_predictor_spec(hparams["net"], ckpt, hint)
    try:
        module = DynamicsModule(**hparams)
        module.load_state_dict(stored["state_dict"])
    except (TypeError, RuntimeError) as err:  # unknown arguments, weights of another shape
        first = (str(err).strip().splitlines() or [""])[0][:200]
        raise RunError(f"checkpoint {ckpt}: its weights do not fit its network spec "
                       f"({first}); {hint}") from None
    module.eval()
    cfg = OmegaConf.load(config)
    assert isinstance(cfg, DictConfig)
    return cfg, module, ckpt


def _require_predictor_spec(net: Any, ckpt: Path, hint: str) -> None:
    """Refuse a checkpoint whose network spec builds anything but a `NextStatePredictor`.

    Its targets are checked against the allow-list before anything is imported.
    """
    from hydra.utils import get_class

    from ustar.models.predictor import NextStatePredictor
    from ustar.utils.build import check_targets

    target = net.get("_target_") if isinstance(net, dict) else None
    if isinstance(target, str):
        check_targets(net)
        if issubclass(get_class(target), NextStatePredictor):
            return
    raise RunError(f"checkpoint {ckpt}: its network spec (hyper_parameters.net) does not "
                   f"name a NextStatePredictor (_target_={target!r}); {hint}")


def legacy_net(net: Any) -> Any:
    """A checkpoint's network spec as it was trained, for specs that predate a key.

    Stateful encoders trained before ``history_frame`` existed used the start-sample frame;
    without this their checkpoints would load in today's default (increment) frame.
    """
    if not isinstance(net, dict):
        return net
    encoder = net.get("encoder")
    if isinstance(encoder, dict) and encoder.get("stateful") and "history_frame" not in net:
        return {**net, "history_frame": "start"}
    return net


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
    """Sort key of a variant name: its digit runs compare as numbers."""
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
        RunError: if `root` is not a directory; for an unreadable or incomplete
            ``config.yaml``, an unreadable ``eval/metrics.json``, or two evaluated runs
            with the same (variant, seed).
    """
    base = Path(root)
    if not base.is_dir():
        raise RunError(f"aggregate={base} is not a folder; pass the folder holding "
                       "evaluated runs, e.g. aggregate=outputs/multirun/<date>")
    records = []
    seen_dirs: set[str] = set()
    # links are followed (a folder of links to runs is a common way to pool them), but
    # not one back to an ancestor (a loop), and each real folder is read once
    for here, dirs, files in os.walk(base, followlinks=True):
        real = os.path.realpath(here)
        if real in seen_dirs:
            dirs[:] = []
            continue
        seen_dirs.add(real)
        dirs[:] = sorted(d for d in dirs if not d.startswith(".") and not Path(real)
                         .is_relative_to(os.path.realpath(os.path.join(here, d))))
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
