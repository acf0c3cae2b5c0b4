"""The training run behind ``python train.py``: validate, build, fit, test, write results.

Kept apart from the Hydra entry point so tests call `run(cfg)` on a composed config.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import math
import os
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.loggers import TensorBoardLogger
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import InterpolationResolutionError
from torch.multiprocessing import ProcessRaisedException

from ustar import runs
from ustar.callbacks.csv_logger import ResumableCSVLogger
from ustar.callbacks.progress import LeanProgressBar
from ustar.callbacks.stage_schedule import StageSchedule
from ustar.cli.app import (
    command,
    hydra_output_dir,
    quote_path_arguments,
    run_app,
    user_errors,
)
from ustar.data.datamodule import FlightDataModule, on_device_problem
from ustar.data.episodes import (
    DatasetError,
    atomic_write_json,
    atomic_write_text,
    is_from_manifest,
    resolve_generator,
)
from ustar.data.own import check_source, split_folder
from ustar.errors import ConfigError, user_error_in
from ustar.eval.run import evaluate_run  # up front: a checkout changed mid-run fails at start
from ustar.lit.dynamics import DynamicsModule
from ustar.models.predictor import resolve_history_frame
from ustar.nn.encoders import ENCODER_TARGETS, ENCODERS, check_reencode, check_stateful
from ustar.provenance import code_provenance
from ustar.utils.build import allow_target, build, is_allowed, to_plain

log = logging.getLogger(__name__)


def checkpoint_file(path: str | Path, what: str) -> Path:
    """`ustar.runs.checkpoint_file`, its error as a `ConfigError` (a key of this config)."""
    try:
        return runs.checkpoint_file(path, what)
    except runs.RunError as err:
        raise ConfigError(str(err)) from None


def init_checkpoint(path: str | Path, required: str | None, seed: int) -> Path:
    """The checkpoint to start from: a file, a run folder, or a sweep folder.

    A sweep folder (with `required`) must hold the `required` variant's run of the same `seed`.

    The last form lets a five-seed sweep start each seed from its own parent run:
    ``python train.py -m experiment=E8 seed=42,142 init_from=<the E7 multirun folder>``.
    """
    p = Path(path)
    if required is None or not p.is_dir() or runs.is_run_folder(p):
        found = checkpoint_file(p, "init_from")
        variant = runs.checkpoint_variant(found)
        if required is not None and variant is not None and variant != required:
            raise ConfigError(f"init_from={path} is a run of {variant}; this experiment "
                              f"starts from a trained {required} run (python train.py "
                              f"experiment={required}): pass its run folder or checkpoint")
        if p.is_dir() and not runs.is_finished(p):
            raise ConfigError(f"init_from={path}: its training did not finish (no "
                              f"{runs.METRICS_FILE}); finish it with ckpt_path={path}, or "
                              "pass a finished run")
        return found
    try:
        found = [r for r in runs.find_runs(p, unique=False) if r.variant == required]
    except runs.RunError as err:
        raise ConfigError(f"init_from={path}: {err}") from None
    trained = [r for r in found if runs.is_finished(r.folder)]
    match = [r for r in trained if r.seed == seed]
    if len(match) != 1:
        seeds = sorted(r.seed for r in trained)
        what = "no" if not match else f"{len(match)}"
        folders = "" if len(match) < 2 else f" ({', '.join(str(r.folder) for r in match)})"
        raise ConfigError(
            f"init_from={path}: {what} finished {required} run(s) with seed {seed} below "
            f"the folder{folders} (finished {required} seeds there: {seeds or 'none'}); "
            f"train `python train.py experiment={required} seed={seed}` into it, or pass "
            "one run folder or checkpoint")
    return checkpoint_file(match[0].folder, "init_from")


def check_init_fidelity(init: Path, cfg: DictConfig) -> None:
    """The run to start from has this run's prior fidelity (its prior's buffers are loaded).

    The scaled coefficients and inertia live in the prior's buffers, so a checkpoint of
    another fidelity would silently replace this run's prior with its own.
    """
    from ustar.physics.rigid_body import fidelity_scales

    def level(physics: Any) -> tuple[str, dict[str, float]]:
        spec = physics.get("fidelity") if isinstance(physics, dict) else None
        return str((spec or {}).get("name", "exact")), fidelity_scales(spec)

    stored = runs.read_checkpoint(init).get("hyper_parameters", {}).get("net") or {}
    theirs, ours = level(stored.get("physics")), level(to_plain(cfg.model.net.get("physics")))
    if theirs[1] != ours[1]:
        raise ConfigError(f"init_from={cfg.init_from} was trained with fidelity={theirs[0]} "
                          f"{theirs[1]}, this run asks for fidelity={ours[0]} {ours[1]}: pass "
                          f"fidelity={theirs[0]}, or start from a run trained with "
                          f"fidelity={ours[0]}")


def make_schedule(cfg: DictConfig) -> StageSchedule | None:
    """The stage schedule, or None for untrained variants (E1)."""
    stages = to_plain(cfg.schedule.stages)
    if not cfg.train:
        return None
    if not stages:
        raise ConfigError("train=true but schedule.stages is empty: choose a schedule "
                          "(schedule=two_stage) or set train=false")
    try:
        return StageSchedule(stages, epoch_scale=float(cfg.budget.epoch_scale),
                             sequence=cfg.schedule.get("sequence", 1),
                             rollout_starts=cfg.schedule.get("rollout_starts", 1))
    except ValueError as err:
        raise ConfigError(str(err)) from err


def check_stages_against_model(schedule: StageSchedule, net: DictConfig) -> None:
    """Every stage must train something that exists and use losses the model supports."""
    has = {"encoder": net.get("encoder") is not None, "head": net.get("encoder") is not None,
           "gate": net.get("gate") is not None, "variance": net.get("uncertainty") is not None,
           "physics": net.get("physics") is not None and bool(net.physics.get("trainable"))}
    for i, stage in enumerate(schedule.stages):
        name = f"stage {i + 1} ({stage.get('name')})"
        missing = [g for g in stage.get("train", ["all"]) if g in has and not has[g]]
        if missing:
            raise ConfigError(f"{name} trains {missing}, which this model does not have; "
                              "remove them from schedule.stages or add the block to the model")
        if stage["loss"].get("nll") and not has["variance"]:
            raise ConfigError(f"{name} uses the 'nll' loss, which needs a variance head "
                              "(model/uncertainty=gaussian)")


def check_sequence(schedule: StageSchedule, cfg: DictConfig) -> None:
    """Sequence training (``schedule.sequence`` or ``schedule.rollout_starts`` > 1) must be exact.

    A stateful encoder in the increment frame, whose hidden state after a sequence's k-th
    sample is what a stateful rollout from that sample carries; clean input states, because
    the recorded future states are fed as inputs; batches of at least one sequence; and, for
    rollouts begun along a sequence, a one-layer GRU (the sequence pass yields the hidden
    state after every sample only for the top layer).
    """
    for key, n in (("sequence", schedule.sequence), ("rollout_starts", schedule.rollout_starts)):
        if n > 1:
            _check_sequence_key(key, n, cfg)
    encoder = cfg.model.net.get("encoder") or {}
    every = encoder.get("reencode_every")
    if schedule.rollout_starts > 1 and every is not None and every < schedule.max_horizon:
        raise ConfigError(f"schedule.rollout_starts={schedule.rollout_starts} advances each "
                          "rollout's hidden state throughout, but model.net.encoder."
                          f"reencode_every={every} re-encodes within the {schedule.max_horizon}"
                          f"-step rollouts: use reencode_every >= {schedule.max_horizon}, null, "
                          "or schedule.rollout_starts=1")
    layers = int(encoder.get("layers", 1))
    if schedule.rollout_starts > 1 and layers != 1:
        raise ConfigError(f"schedule.rollout_starts={schedule.rollout_starts} begins rollouts "
                          "from the hidden state after every sample of one GRU pass, which "
                          f"only a one-layer GRU exposes, but model.net.encoder.layers={layers}: "
                          "use model.net.encoder.layers=1, or schedule.rollout_starts=1")


def _check_sequence_key(name: str, n: int, cfg: DictConfig) -> None:
    """`check_sequence` for one key, ``schedule.<name>=<n>``."""
    encoder = cfg.model.net.get("encoder")
    stateful = encoder is not None and bool(encoder.get("stateful"))
    key, off = f"schedule.{name}={n}", f"schedule.{name}=1"
    if not stateful:
        raise ConfigError(f"{key} trains a stateful encoder on sequences, and "
                          f"{cfg.name}'s encoder is not stateful: use experiment=E5s (or "
                          f"model/encoder=gru_stateful), or {off}")
    frame = resolve_history_frame(cfg.model.net.get("history_frame"), stateful)
    if frame != "increment":
        raise ConfigError(f"{key} needs model.net.history_frame=increment "
                          f"(each sample against its predecessor); {frame} expresses a "
                          "sequence's samples in a frame that is not the one a one-step "
                          "prediction at each of them uses")
    states = (cfg.data.get("inputs") or {}).get("states", "clean")
    if states != "clean":
        raise ConfigError(f"{key} feeds the recorded future states as inputs, "
                          f"which are the clean states, but data.inputs.states={states}: use "
                          f"data.inputs.states=clean, or {off}")
    if int(cfg.data.batch_size) < n:
        raise ConfigError(f"{key} is longer than data.batch_size="
                          f"{cfg.data.batch_size} (a batch holds batch_size // {n} "
                          f"windows): use data.batch_size>={n}")


@dataclass(frozen=True)
class Plan:
    """What `validate` resolved from a config, so `run` resolves nothing twice.

    Attributes:
        schedule: the stage schedule, or None for untrained variants (E1).
        horizon: the training targets a window serves: the longest rollout or sequence (1
            without a schedule).
        init: the checkpoint to start from (``init_from``), or None.
        resume: the checkpoint to resume (``ckpt_path``), or None.
        resume_step: that checkpoint's ``global_step`` (None without one).
    """

    schedule: StageSchedule | None
    horizon: int
    init: Path | None
    resume: Path | None
    resume_step: int | None


#: Integer keys and their smallest allowed value, checked before the run folder is used.
#: Seeds are numpy's 32-bit seeds (Lightning's seed_everything refuses larger ones).
INTEGER_KEYS = {"seed": 0, "data.batch_size": 1, "data.train_stride": 1,
                "data.eval_stride": 1, "data.num_workers": 0}
SEED_MAX = 2**32 - 1


def peak_rss_mb() -> float:
    """The peak resident memory so far of this process or its largest child (DDP ranks) [MB]."""
    import resource

    kb = max(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
             resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)  # KiB on Linux
    return round(kb / 1024.0, 1)


def is_int_at_least(value: Any, low: int) -> bool:
    """Whether `value` is an integer (not a bool) >= `low`."""
    return isinstance(value, int) and not isinstance(value, bool) and value >= low


def check_integers(cfg: DictConfig) -> None:
    """Every key of `INTEGER_KEYS` holds an integer in range (seeds up to `SEED_MAX`)."""
    for key, low in INTEGER_KEYS.items():
        value = OmegaConf.select(cfg, key)
        high = SEED_MAX if key == "seed" else None
        if not is_int_at_least(value, low) or (high is not None and value > high):
            allowed = f"{low}..{high}" if high is not None else f">= {low}"
            raise ConfigError(f"{key}={value}: not an integer {allowed}; "
                              f"pass e.g. {key}={max(low, 1)}")


def check_resume_matches(state: dict[str, Any], resume: Path, cfg: DictConfig) -> None:
    """The checkpoint `resume` (its contents: `state`) holds this config's network."""
    stored = runs.legacy_net(state.get("hyper_parameters", {}).get("net"))
    wanted = to_plain(cfg.model.net)
    stored = stored if isinstance(stored, dict) else {}
    # a key the checkpoint predates (absent there) matches its null default here
    keys = sorted(k for k in {*stored, *wanted} if stored.get(k) != wanted.get(k))
    if not keys:
        return
    theirs = runs.checkpoint_variant(resume)
    fix = (f"resume it with experiment={theirs}" if theirs
           else "resume it with the config it was trained with")
    raise ConfigError(f"ckpt_path={cfg.ckpt_path} is a checkpoint of "
                      f"{theirs or 'another network'}, but this run is {cfg.name} (model.net "
                      f"differs in {keys}); {fix}, or train {cfg.name} without ckpt_path")


def check_resume_data(resume: Path, cfg: DictConfig, trained_on: dict[str, Any]) -> None:
    """Refuse to resume `resume` on other train/val episodes than it began on.

    Checked where its run recorded them (`ustar.runs.DATA_FILE`).
    """
    began = runs.read_data_record(runs.run_folder(resume.parent))
    if began is None:
        log.warning("%s's run records no %s (older than the record): resuming without "
                    "checking that it began on these train/val episodes", resume, runs.DATA_FILE)
        return
    if began["fit_sha256"] == trained_on["fit_sha256"]:
        return
    raise DatasetError(f"ckpt_path={cfg.ckpt_path} began on other train/val episodes "
                       f"({began.get('root')}) than {cfg.data.root} holds now: resume it on "
                       "the data it began on, or train without ckpt_path")


def check_dataset_config(cfg: DictConfig) -> None:
    """Refuse a dataset made with another data.generator config; resolve ``from_manifest``.

    Refused before any work. ``data.generator=from_manifest`` is replaced by the config the
    folder records, so that the checks below and the run's config.yaml see the config of the
    data trained on.

    Own flights (``data=px4``, ``data=own``: a ``data.split`` config) have no generator:
    ``data.root`` becomes the folder of the split of that folder, which the run records
    (``data.source`` keeps the folder split; `ustar.data.own`).
    """
    if "split" in cfg.data:
        if cfg.data.get("split") is not None and cfg.data.get("source") is None:
            split = to_plain(cfg.data.split)
            if "make" in cfg.data:  # its hint names the source folder, not the split's
                cfg.data.make = cfg.data.get("make")
            cfg.data.source = str(Path(str(cfg.data.root)).expanduser().resolve())
            cfg.data.root = str(split_folder(cfg.data.source, split, cfg.data.get("split_root")))
        source = cfg.data.source if cfg.data.get("source") is not None else cfg.data.root
        check_source(source, list(cfg.data.subsets), to_plain(cfg.data.get("split")),
                     cfg.data.get("make"))
        return
    generator = to_plain(cfg.data.generator)
    try:
        root = str(cfg.data.root)
    except InterpolationResolutionError:  # the default root is named after generator.seed
        if not is_from_manifest(generator):
            raise
        raise ConfigError("data.generator=from_manifest takes an existing dataset folder: "
                          "name it with data.root=DIR") from None
    resolved = resolve_generator(root, generator)
    if is_from_manifest(generator):
        cfg.data.generator = resolved


def validate(cfg: DictConfig) -> Plan:
    """Check everything that would otherwise fail late; raises ConfigError with the fix."""
    check_integers(cfg)
    every = cfg.trainer.get("check_val_every_n_epoch")
    if every is None:  # Lightning then validates every val_check_interval steps only
        steps = cfg.trainer.get("val_check_interval")
        if not is_int_at_least(steps, 1):
            raise ConfigError("trainer.check_val_every_n_epoch=null validates every "
                              "trainer.val_check_interval training steps, which must then be "
                              f"an integer >= 1 (it is {steps}); pass "
                              "+trainer.val_check_interval=N, or "
                              "trainer.check_val_every_n_epoch=1")
    elif not is_int_at_least(every, 1):
        raise ConfigError(f"trainer.check_val_every_n_epoch={every}: not an integer >= 1; "
                          "pass e.g. trainer.check_val_every_n_epoch=1")
    for target in cfg.get("allow_targets") or []:  # the user's own classes, trusted by name
        allow_target(str(target))
    check_loggers(cfg)
    if not str(cfg.optimized_metric).startswith("val/"):  # test data are for reporting only
        raise ConfigError(f"optimized_metric={cfg.optimized_metric}: a sweep may only optimise "
                          "a validation score; choose a val/ key of metrics.json "
                          "(val/one_step_rmse)")
    check_dataset_config(cfg)
    from ustar.data.inputs import input_modes  # an unknown data.inputs mode, before any work

    input_modes(to_plain(cfg.data.get("inputs")))
    net = cfg.model.net
    if net.get("physics") is None and net.get("encoder") is None:  # conf/train.yaml alone
        raise ConfigError("no variant chosen: the model has neither a physics prior nor an "
                          "encoder; pass experiment=E1 ... E9 (conf/experiment/, e.g. "
                          "experiment=E5)")
    encoder = cfg.model.net.get("encoder")
    target = None if encoder is None else str(encoder.get("_target_"))
    users_own = target is not None and not target.startswith("ustar.") and is_allowed(target)
    if target is not None and target not in ENCODER_TARGETS and not users_own:
        raise ConfigError(f"model.net.encoder._target_={target!r} is not a known encoder; "
                          f"choose model/encoder=<{'|'.join(ENCODERS)}> (ustar.nn.encoders."
                          "ENCODERS lists them), or allow your own class with "
                          f"allow_targets=[{target}] (docs/api.md)")
    physics = cfg.model.net.get("physics")
    if physics is not None and physics.get("_target_") is None and "fidelity" in physics:
        raise ConfigError(f"fidelity={physics.fidelity.get('name')} degrades a physics prior, "
                          f"and {cfg.name} has none (model.net.physics is null): use it with "
                          "an experiment that has one (model/physics=c172x_linear), or drop "
                          "fidelity=")
    if physics is not None and physics.get("fidelity") is not None:
        from ustar.physics.rigid_body import fidelity_scales

        try:
            fidelity_scales(to_plain(physics.fidelity))
        except ValueError as err:
            raise ConfigError(str(err)) from None
    penalty = cfg.model.get("prior_penalty") or 0.0
    if isinstance(penalty, bool) or not isinstance(penalty, int | float) or penalty < 0:
        raise ConfigError(f"model.prior_penalty={penalty}: not a number >= 0; pass e.g. "
                          "model.prior_penalty=0.1 (0 turns it off)")
    if penalty and (physics is None or physics.get("_target_") is None or encoder is None):
        raise ConfigError(f"model.prior_penalty={penalty} pulls a learned residual toward the "
                          f"physics prior, and {cfg.name} has no residual (it needs "
                          "model.net.physics and model.net.encoder: E3, E4, E5, E7, E9): use "
                          "such an experiment, or drop model.prior_penalty")
    lean = cfg.get("lean_step", "auto")
    if not (isinstance(lean, bool) or lean == "auto"):
        raise ConfigError(f"lean_step={lean}: use true, false or auto (auto: true on a GPU)")
    every = cfg.trainer.get("log_every_n_steps")
    if is_lean(cfg) and not is_int_at_least(every, 1):
        raise ConfigError(f"trainer.log_every_n_steps={every}: a lean step (lean_step) reads "
                          "its non-finite check and shows its loss every that many steps; use "
                          "an integer >= 1, or lean_step=false")
    compile_physics = cfg.get("compile", False)
    if not isinstance(compile_physics, bool):
        raise ConfigError(f"compile={compile_physics}: not true or false")
    if compile_physics and not str((physics or {}).get("_target_")).endswith(".C172Prior"):
        raise ConfigError(f"compile=true compiles the c172x physics prior's derivative, and "
                          f"{cfg.name} has no such prior (model.net.physics): drop compile, "
                          "or use a variant with the prior (E1, E3-E5, E7-E9)")
    not_stateful = None if encoder is None else (
        check_stateful(to_plain(encoder))
        or check_reencode(encoder.get("stateful"), to_plain(encoder.get("reencode_every"))))
    if not_stateful:
        raise ConfigError(not_stateful)
    try:
        resolve_history_frame(cfg.model.net.get("history_frame"),
                              encoder is not None and bool(encoder.get("stateful")))
    except ValueError as err:
        raise ConfigError(str(err)) from None
    devices = cfg.trainer.get("devices")
    if "ddp" in str(cfg.trainer.get("strategy")) and isinstance(devices, int) and devices > 1 \
            and int(cfg.data.batch_size) % devices:
        raise ConfigError(f"data.batch_size={cfg.data.batch_size} does not divide by "
                          f"trainer.devices={devices}: DDP gives each rank an equal share of "
                          f"every batch; use data.batch_size="
                          f"{int(cfg.data.batch_size) // devices * devices or devices}")
    problem = on_device_problem(cfg.data.get("on_device", "auto"), int(cfg.data.num_workers))
    if problem:
        raise ConfigError(problem)
    if str(cfg.trainer.get("accelerator")) in ("gpu", "cuda") and not torch.cuda.is_available():
        raise ConfigError(f"trainer.accelerator={cfg.trainer.accelerator} (trainer=gpu) needs a "
                          "CUDA GPU, and torch sees none on this machine "
                          "(torch.cuda.is_available() is False): use trainer=cpu, or install "
                          "a CUDA build of torch")
    if cfg.trainer.get("max_epochs") is not None:
        raise ConfigError(f"trainer.max_epochs={cfg.trainer.max_epochs}: the stage schedule "
                          "sets the epochs (the sum of schedule.stages.*.epochs, scaled by "
                          "budget.epoch_scale); remove it and change those instead")
    init_from = cfg.get("init_from")
    needs = cfg.get("init_required")
    if needs and init_from is None:
        raise ConfigError(f"{cfg.name} starts from a trained {needs} run: train it first "
                          f"(python train.py experiment={needs}) and pass init_from=<its run "
                          "folder or checkpoint>")
    init = None if init_from is None else init_checkpoint(init_from, needs, int(cfg.seed))
    if init is not None:
        check_init_fidelity(init, cfg)
    schedule = make_schedule(cfg)
    if schedule is not None:
        check_stages_against_model(schedule, cfg.model.net)
        check_sequence(schedule, cfg)
    gen = cfg.data.get("generator")  # own flights: checked on the episodes when loaded
    horizon = schedule.max_targets if schedule is not None else 1
    samples = None if gen is None else round(float(gen.episode_s) / float(gen.dt)) + 1
    if samples is not None and int(cfg.data.history) + horizon > samples:
        raise ConfigError(f"history {cfg.data.history} + rollout horizon {horizon} needs "
                          f"{int(cfg.data.history) + horizon} samples, but an episode of "
                          f"{gen.episode_s} s has {samples}; shorten the horizon or raise "
                          "data.generator.episode_s")
    resume = None if cfg.ckpt_path is None else checkpoint_file(cfg.ckpt_path, "ckpt_path")
    resume_step = None
    if resume is not None:
        state = runs.read_checkpoint(resume)
        check_resume_matches(state, resume, cfg)
        resume_step = int(state["global_step"])
    return Plan(schedule, horizon, init, resume, resume_step)


@contextlib.contextmanager
def rank_threads(threads: int, world: int) -> Iterator[None]:
    """DDP's spawned ranks share this job's `threads` (they read ``OMP_NUM_THREADS``)."""
    if world <= 1:
        yield
        return
    before = os.environ.get("OMP_NUM_THREADS")
    os.environ["OMP_NUM_THREADS"] = str(max(1, threads // world))
    try:
        yield
    finally:  # later jobs of a multirun see the variable as it was
        if before is None:
            os.environ.pop("OMP_NUM_THREADS", None)
        else:
            os.environ["OMP_NUM_THREADS"] = before


def load_weights(module: DynamicsModule, path: Path, parent: str | None = None) -> None:
    """Copy a checkpoint's network weights (and its normalisation) into `module`.

    `parent` names the variant it must come from (``init_required``), for the message.
    """
    ckpt = runs.read_checkpoint(path, "give init_from= another run or checkpoint")
    hint = f"init_from={path}: its network does not match this experiment's"
    must = "" if parent is None else f"; start from a {parent} run"
    try:
        missing, unexpected = module.load_state_dict(ckpt["state_dict"], strict=False)
    except RuntimeError as err:  # shape mismatches
        raise ConfigError(f"{hint} ({str(err).splitlines()[1].strip()}){must}") from None
    if unexpected or [m for m in missing if m.startswith("net.")]:
        raise ConfigError(f"{hint} (missing {missing[:5]}, unexpected {unexpected[:5]}){must}")


def make_datamodule(cfg: DictConfig, horizon: int) -> FlightDataModule:
    """The data module of `cfg` serving `horizon` training targets."""
    spec = to_plain(cfg.data)
    if "split" not in spec:  # generated data: its time step is the generator's, checked there
        spec.pop("dt")
    spec.update(horizon=horizon, seed=int(cfg.seed))
    return build(spec)


def physical_cores() -> int:
    """Physical CPU cores this process may use.

    Hyper-threads are counted once; from Linux /proc/cpuinfo, else the logical count.
    """
    logical = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
        os.cpu_count() or 1)
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return logical
    cores = {(block.split("physical id")[1].split("\n")[0], block.split("core id")[1]
              .split("\n")[0]) for block in text.split("\n\n")
             if "physical id" in block and "core id" in block}
    return max(1, min(logical, len(cores) or logical))


def thread_count(requested: Any) -> int:
    """The torch threads of a job.

    ``torch_threads=N`` if given; else OMP_NUM_THREADS if set; else 1 under a launcher that
    runs jobs side by side on this machine (``hydra/launcher=joblib``: one thread per job,
    never oversubscribed); else the physical cores (a SLURM job sees its allocation).
    """
    if requested:
        return int(requested)
    env = os.environ.get("OMP_NUM_THREADS", "")
    if env.isdigit() and int(env) > 0:
        return int(env)
    try:
        from hydra.core.hydra_config import HydraConfig

        launcher = str(HydraConfig.get().launcher.get("_target_", ""))
    except ValueError:  # no Hydra app (tests, the Python API)
        launcher = ""
    return 1 if "joblib" in launcher.lower() else physical_cores()


def is_lean(cfg: DictConfig) -> bool:
    """Whether the training step reads nothing back from the device (``lean_step``).

    Auto: on a GPU (``trainer.accelerator`` gpu or cuda, or auto with CUDA available), where
    each read stalls the launch queue; on the CPU a read costs nothing and the per-step
    check names the batch that went non-finite.
    """
    value = cfg.get("lean_step", "auto")
    if value != "auto":
        return bool(value)
    accelerator = str(cfg.trainer.get("accelerator", "auto"))
    return accelerator in ("gpu", "cuda") or (accelerator == "auto"
                                               and torch.cuda.is_available())


def run(cfg: DictConfig) -> dict[str, Any]:
    """Train (unless ``train=false``), test, and write ``metrics.json`` in the run folder."""
    plan = validate(cfg)
    # stored absolute, so the run folder works from any directory (eval.py, ustar.load_run)
    cfg.data.root = str(Path(str(cfg.data.root)).expanduser().resolve())
    schedule = plan.schedule
    out = Path(cfg.paths.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    threads = thread_count(cfg.get("torch_threads"))
    torch.set_num_threads(threads)
    L.seed_everything(int(cfg.seed), workers=True)
    datamodule = make_datamodule(cfg, plan.horizon)
    module: DynamicsModule = build(cfg.model)
    if cfg.get("compile"):  # validated: the net has the c172x prior
        module.net.physics.compiled = True
    datamodule.prepare_data()
    datamodule.setup("fit")
    assert datamodule.stats is not None and datamodule.dataset is not None
    trained_on = runs.data_record(cfg.data.root, datamodule.dataset.manifest)
    if plan.resume is not None:
        check_resume_data(plan.resume, cfg, trained_on)
    # written once the data is checked: a refused resume leaves the folder as it was
    atomic_write_text(out / runs.CONFIG_FILE, OmegaConf.to_yaml(cfg, resolve=True))
    atomic_write_json(out / runs.DATA_FILE, trained_on)  # eval.py checks its data against it
    module.net.norm.set(datamodule.stats)
    if plan.init is not None:
        log.info("starting from the weights of %s", plan.init)
        load_weights(module, plan.init, cfg.get("init_required"))
        module.net.norm.set(datamodule.stats)  # fitted on this run's own train episodes

    callbacks: list[Any] = [build(c) for c in to_plain(cfg.callbacks).values()]
    if schedule is not None:
        callbacks.insert(0, schedule)
    trainer_spec = to_plain(cfg.trainer)
    if is_lean(cfg):  # reads every log interval, not every step (docs/training.md)
        every = int(trainer_spec["log_every_n_steps"])  # validated
        module.read_every = every
        if trainer_spec.get("enable_progress_bar", True):
            callbacks.append(LeanProgressBar(refresh_rate=every))
    trainer_spec["max_epochs"] = schedule.total_epochs if schedule is not None else 0
    loggers = make_loggers(cfg)
    if plan.resume_step is not None:  # logger=csv continues the file from the checkpoint
        keep_csv_rows(loggers, plan.resume_step)
    trainer: L.Trainer = build(trainer_spec, callbacks=callbacks, logger=loggers or False)

    timing: dict[str, float] = {}
    if schedule is not None:
        start = time.perf_counter()
        with rank_threads(threads, trainer.world_size):
            try:
                trainer.fit(module, datamodule=datamodule, ckpt_path=plan.resume,
                            weights_only=True)
            except ProcessRaisedException as err:  # a DDP rank's error, as its trace's text
                user = user_error_in(str(err))
                if user is None:
                    raise
                raise user from None
        timing["train_s"] = time.perf_counter() - start
        # the model after its whole schedule is what is tested and evaluated (a one-step
        # "best" epoch would discard rollout and uncertainty stages); best.ckpt stays for users
    else:  # untrained variants still get a loadable checkpoint for eval.py
        trainer.strategy.connect(module)
        trainer.save_checkpoint(out / runs.LAST_CHECKPOINT, weights_only=True)
    metrics: dict[str, Any] = {}
    steps = trainer.global_step  # the training steps taken, where the headline is logged
    if trainer.world_size > 1:  # DDP trained in spawned processes: score their final model
        final = runs.read_checkpoint(out / runs.LAST_CHECKPOINT)  # here, in this one process
        steps = int(final["global_step"])
        module = build(cfg.model)  # a fresh module: the spawn left this one's state behind
        module.load_state_dict(final["state_dict"])
        if schedule is not None:  # the last stage's settings, as one process ends with them
            schedule.apply(module, schedule.total_epochs - 1)
        devices = trainer_spec.get("devices")
        first = [devices[0]] if isinstance(devices, list | tuple) else 1  # a device it chose
        trainer = build({**trainer_spec, "devices": first, "strategy": "auto"}, logger=False)
        keep_csv_rows(loggers, math.inf)  # rank 0 wrote this run's rows: keep them all
    # one-step scores of the final model on the whole val split (logged under val/, as during
    # training) and on the test split (test/: reported, never selected on)
    trainer.limit_val_batches = trainer.limit_test_batches
    result = trainer.validate(module, dataloaders=datamodule.val_dataloader(), verbose=False)[0]
    metrics.update({k: float(v) for k, v in result.items() if k.startswith("val/")})
    result = trainer.test(module, dataloaders=datamodule.test_dataloader(), verbose=False)[0]
    metrics.update({k: float(v) for k, v in result.items()})
    metrics.update({f"time/{k}": v for k, v in timing.items()})
    metrics["resources/peak_rss_mb"] = peak_rss_mb()
    metrics["run/name"] = str(cfg.name)
    metrics["run/seed"] = int(cfg.seed)
    if plan.init is not None:
        metrics["run/init_from"] = str(plan.init)
    metrics.update(code_provenance())
    atomic_write_json(out / runs.METRICS_FILE, metrics)
    log.info("metrics written to %s", out / runs.METRICS_FILE)
    if cfg.eval:  # the full evaluation protocol (SPEC §4) into RUN_DIR/eval/
        evaluated = evaluate_run(out, to_plain(cfg.evaluation),
                                 progress=bool(cfg.trainer.get("enable_progress_bar", True)))
        metrics.update(evaluated)  # the protocol's values (every window) win
        atomic_write_json(out / runs.METRICS_FILE, metrics)
    log_results(loggers, cfg, metrics, steps)
    return metrics


#: Loggers that need a package of their own: its name, which is also the ustar extra.
LOGGER_PACKAGES = {"lightning.pytorch.loggers.WandbLogger": "wandb",
                   "lightning.pytorch.loggers.MLFlowLogger": "mlflow"}


def check_loggers(cfg: DictConfig) -> None:
    """Every configured logger's package is installed (before any work starts)."""
    for name, spec in (to_plain(cfg.get("logger")) or {}).items():
        package = LOGGER_PACKAGES.get(str(spec.get("_target_")))
        if package and importlib.util.find_spec(package) is None:
            raise ConfigError(f"logger {name} needs the package {package}, which is not "
                              f"installed: pip install 'ustar[{package}]', or choose "
                              "logger=tensorboard or logger=csv")


def make_loggers(cfg: DictConfig) -> list[Any]:
    """The loggers of the ``logger`` group (conf/logger/; ``logger=null``: none)."""
    return [build(spec) for spec in (to_plain(cfg.get("logger")) or {}).values()]


def keep_csv_rows(loggers: list[Any], before_step: float) -> None:
    """A ``logger=csv`` writer made from now on keeps its file's rows before `before_step`."""
    for logger in loggers:
        if isinstance(logger, ResumableCSVLogger):
            logger.keep_before_step = before_step


def log_results(loggers: list[Any], cfg: DictConfig, metrics: dict[str, Any],
                step: int) -> None:
    """Record the run's hyperparameters with its headline results in every logger; log a summary.

    The hyperparameters (``hparams_keys``) and headline results (``hparams_metrics``) go to
    every logger, so runs compare side by side (TensorBoard's HPARAMS view), the results at
    `step`, the training steps taken (a run resumed from before them drops them from its CSV
    log with the other rows after its checkpoint); a summary of those results is logged.
    """
    params = {key: to_plain(OmegaConf.select(cfg, key)) for key in cfg.hparams_keys}
    headline = {k: float(metrics[k]) for k in cfg.hparams_metrics
                if isinstance(metrics.get(k), (int, float)) and math.isfinite(metrics[k])}
    for logger in loggers:
        if isinstance(logger, TensorBoardLogger):  # hparams and metrics form one HPARAMS entry
            logger.log_hyperparams(params, metrics=headline)
        else:
            logger.log_hyperparams(params)
            logger.log_metrics(headline, step=step)
        logger.save()
    log.info("%s seed %s finished: %s", cfg.name, cfg.seed,
             ", ".join(f"{k} {v:.4g}" for k, v in headline.items()) or "no headline metrics")


#: Arguments that name files or folders, quoted before Hydra parses them (job folders hold
#: ``=`` and ``,``; `ustar.cli.app.quote_path_arguments`).
PATH_ARGUMENTS = ("ckpt_path", "init_from", "data.root")


def train(cfg: DictConfig) -> float:
    """The Hydra task: `run`, reported by `user_errors`.

    Returns ``optimized_metric`` (a validation score, never a test one) for sweepers such as
    Optuna.

    A config error leaves no run folder behind (Hydra's own files are removed with it).
    """
    out = hydra_output_dir()
    again = " ".join(a for a in sys.argv[1:] if not a.startswith("ckpt_path="))
    with user_errors(f"`{command()} {again} ckpt_path={out}` resumes from the last "
                     "finished epoch", discard=out):
        metrics = run(cfg)
    return float(metrics.get(str(cfg.optimized_metric), float("nan")))


def main() -> Any:
    """``python train.py`` and ``ustar-train`` (conf/train.yaml)."""
    sys.argv = quote_path_arguments(sys.argv, PATH_ARGUMENTS)
    return run_app(train, "train")
