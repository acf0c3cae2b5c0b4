"""Training throughput: window vs stateful encoder, Lightning vs plain, full-protocol estimates.

The full-protocol estimates come from measured per-stage epoch times.

1. Time per optimiser step of E5 (window GRU encoder) and E5s (stateful GRU encoder,
   model/encoder=gru_stateful) at rollout horizons 1, 3, 8, 50 and 250 (batch 256; the
   longest horizons take fewer steps), the two timed in turn so load on a shared machine
   hits both alike, and their ratio.
2. A full-protocol (budget=full) estimate for E2, E5 and E5s: for every stage of the
   variant's schedule, the time per training step measured with that stage applied
   (StageSchedule.apply: trainable groups, losses, horizon, gate mode) times the full
   dataset's training batches per epoch, plus the one-step validation pass over the full
   val windows that ends every epoch, times the stage's epochs, summed over the stages.
   The plain loop times the steps; section 3 measures what Lightning adds.
3. For E2 and E5, one-step and 8-step rollout training, N optimiser steps through
   ``L.Trainer.fit`` (the real DynamicsModule, StageSchedule-free: loss weights and horizon
   set directly) and through a hand-written loop calling the same ``rollout`` + loss
   functions with the same AdamW and gradient clipping: samples per second, the
   Lightning/plain time ratio of the training loop (target <= 1.15) and, beside it, the
   ratio including Trainer set-up and teardown (fixed costs that a short benchmark
   inflates), seconds per full-protocol epoch and peak memory (RSS); and the same Lightning
   loop with the lean step (``lean_step``: no device-to-host read per step), the GPU default.

``--device cuda`` runs every timing on the GPU (modules and batches moved there once, the
clock read after ``torch.cuda.synchronize``); the default is the CPU.

Its full-protocol estimates time plain-loop steps, on tiny data by default. Under equal
conditions (``--root`` the default dataset, the same threads and load) they came within
about 15 % of one real epoch of every stage (docs/training.md); ``benchmarks/full_protocol.py``
times those real epochs, the Lightning loop and its callbacks included, and takes longer.

    python benchmarks/train.py                 # tiny generated data (seconds to make)
    python benchmarks/train.py --root DIR      # an existing dataset folder
    python benchmarks/train.py --json          # also one machine-readable JSON line
    python benchmarks/train.py --device cuda   # on a GPU (benchmarks/gpu.sh runs both)
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import resource
import tempfile
from pathlib import Path
from typing import Any

import bench_timing  # benchmarks/ is the script's folder: on the path
import lightning as L
import torch
from hydra import compose, initialize_config_dir
from torch.utils.data import DataLoader, Dataset

from ustar.callbacks.stage_schedule import StageSchedule
from ustar.data.datamodule import FlightDataModule
from ustar.data.windows import identity_collate
from ustar.lit.dynamics import DynamicsModule
from ustar.types import Window
from ustar.utils.build import build

CONF = str(Path(__file__).resolve().parents[1] / "conf")


DEVICE = torch.device("cpu")  # where every timing runs (--device)


def synced() -> float:
    """The clock, once `DEVICE` has finished what was queued."""
    return bench_timing.synced(DEVICE)


def compose_experiment(experiment: str, *overrides: str):
    """The budget=full training config of `experiment` (with extra Hydra `overrides`)."""
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose("train", overrides=[f"experiment={experiment}", "budget=full",
                                           "paths.output_dir=/tmp", *overrides])


def tiny_dataset(name: str) -> str:
    """A tiny generated dataset (4 training episodes of 10 s; seconds to make): its folder."""
    from ustar.data.generate import compose_dataset_config, generate_dataset

    root = str(Path(tempfile.mkdtemp()) / name)
    generate_dataset(compose_dataset_config(["episode_s=10", "subsets.train.count=4",
                                             "subsets.val.count=1"]), root, workers=None,
                     progress=False)
    return root


def training_batches(dm: FlightDataModule, n: int) -> list:
    """The first `n` training batches of `dm`, its epochs repeated when it has fewer."""
    batches: list = []
    while len(batches) < n:  # cycle small datasets
        batches.extend(dm.train_dataloader())
    return [b.to(DEVICE) for b in batches[:n]]


def make_module(experiment: str, dm: FlightDataModule, horizon: int) -> DynamicsModule:
    """A fresh `experiment` module normalised on `dm`, with training horizon `horizon`.

    Its loss is the one-step mse at horizon 1, else the rollout loss.
    """
    cfg = compose_experiment(experiment)
    module: DynamicsModule = build(cfg.model)
    assert dm.stats is not None
    module.net.norm.set(dm.stats)
    module.horizon = horizon
    module.loss_weights = {"mse": 1.0} if horizon == 1 else {"rollout": 1.0}
    return module.to(DEVICE)


@functools.cache
def trainer_preset() -> Any:
    """conf/trainer/default.yaml as train.py composes it: gradient clipping, log interval."""
    return compose_experiment("E2").trainer


def plain_loop(module: DynamicsModule, batches: list) -> float:
    """The same optimisation step without Lightning (`DynamicsModule.loss_terms`); seconds."""
    clip = float(trainer_preset().gradient_clip_val)
    opt = module.configure_optimizers()
    start = synced()
    for batch in loader_of(batches):
        loss = module.loss_terms(batch)["total"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(module.parameters(), clip)
        opt.step()
    return synced() - start


class BatchList(Dataset):
    """Prebuilt batches as a dataset: both loops iterate the same DataLoader."""

    def __init__(self, batches: list) -> None:
        self.batches = batches

    def __len__(self) -> int:
        return len(self.batches)

    def __getitem__(self, i: int) -> Window:
        return self.batches[i]


def loader_of(batches: list) -> DataLoader:
    """A DataLoader that yields the prepared `batches` as they are."""
    return DataLoader(BatchList(batches), batch_size=None, collate_fn=identity_collate)


class EpochTimer(L.Callback):
    """Times the training epoch itself (the per-step loop), not Trainer set-up and teardown."""

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        """Start the clock."""
        self.start = synced()

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        """Stop the clock: `seconds` of the epoch."""
        self.seconds = synced() - self.start


def lightning_loop(module: DynamicsModule, batches: list, read_every: int = 1
                   ) -> tuple[float, float]:
    """Returns (seconds of the training epoch, seconds of the whole fit call).

    `read_every` > 1: the lean step (``lean_step=true``), reading back every that many steps
    (train.py uses the trainer preset's ``log_every_n_steps``).
    """
    timer = EpochTimer()
    clip = float(trainer_preset().gradient_clip_val)
    module.read_every = read_every
    gpu = DEVICE.type == "cuda"
    trainer = L.Trainer(max_epochs=1, accelerator="gpu" if gpu else "cpu",
                        devices=[DEVICE.index or 0] if gpu else 1, logger=False,
                        enable_checkpointing=False, enable_progress_bar=False,
                        enable_model_summary=False, gradient_clip_val=clip,
                        limit_val_batches=0, num_sanity_val_steps=0, callbacks=[timer])
    start = synced()
    trainer.fit(module, train_dataloaders=loader_of(batches))
    return timer.seconds, synced() - start


def horizon_table(dm: FlightDataModule, batches: list, horizons: list[int], steps: int,
                  long_steps: int) -> dict[int, dict[str, float]]:
    """Seconds per optimiser step of E5 and E5s at each horizon.

    Rollout loss; one-step mse at horizon 1. Horizons >= 50 take `long_steps` steps and no
    warm-up step (the shorter horizons have warmed allocator and threads).
    """
    out: dict[int, dict[str, float]] = {}
    for horizon in horizons:
        n = steps if horizon < 50 else long_steps
        warm = 1 if horizon < 50 or DEVICE.type == "cuda" else 0  # a GPU: each new shape
        out[horizon] = {}
        for experiment in ("E5", "E5s"):
            torch.manual_seed(0)
            module = make_module(experiment, dm, horizon)
            if warm:
                plain_loop(module, batches[:warm])
            out[horizon][experiment] = plain_loop(module, batches[warm:warm + n]) / n
        r = out[horizon]
        print(f"  horizon {horizon:4d}: E5 {1e3 * r['E5']:9.1f} ms/step, E5s "
              f"{1e3 * r['E5s']:9.1f} ms/step, E5s/E5 {r['E5s'] / r['E5']:.3f}", flush=True)
    return out


def validation_seconds(module: DynamicsModule, dm: FlightDataModule, batches: int) -> float:
    """Seconds per one-step validation batch (the forward the validation pass runs)."""
    loader = [b.to(DEVICE) for _, b in zip(range(batches), dm.val_dataloader())]
    module.eval()
    with torch.no_grad():
        module.predict_window(loader[0])
        start = synced()
        for i in range(batches):
            module.predict_window(loader[i % len(loader)])
    module.train()
    return (synced() - start) / batches


def full_estimate(experiment: str, dm: FlightDataModule, batches: list, steps: int,
                  batch_size: int, full: dict, sequence: int = 1,
                  rollout_starts: int = 1) -> float:
    """Seconds of a budget=full training run of `experiment`, estimated from measured step times.

    Per stage: measured seconds per training step x full training batches per epoch + the
    validation pass, x epochs. `sequence`, `rollout_starts` > 1: with
    ``schedule.sequence=sequence`` and ``schedule.rollout_starts=rollout_starts``.
    """
    cfg = compose_experiment(experiment, f"schedule.sequence={sequence}",
                             f"schedule.rollout_starts={rollout_starts}")
    stages = [dict(s) for s in cfg.schedule.stages]
    schedule = StageSchedule(stages, float(cfg.budget.epoch_scale), sequence=sequence,
                             rollout_starts=rollout_starts)
    samples = round(full["episode_s"] / full["dt"]) + 1
    H = int(cfg.data.history)
    # training windows are cut for the schedule's longest horizon (train.py's datamodule)
    train_windows = full["subsets"]["train"]["count"] * (samples - H - schedule.max_targets + 1)
    train_batches = math.ceil(train_windows / batch_size)
    val_batches = math.ceil(full["subsets"]["val"]["count"] * (samples - H) / batch_size)
    total = 0.0
    for i, stage in enumerate(stages):
        torch.manual_seed(0)
        module = make_module(experiment, dm, 1)
        schedule.apply(module, sum(schedule.epochs[:i]))
        plain_loop(module, batches[:1])
        step_s = plain_loop(module, batches[1:1 + steps]) / steps
        val_s = validation_seconds(module, dm, 5)
        epoch_s = train_batches * step_s + val_batches * val_s
        total += schedule.epochs[i] * epoch_s
        name = experiment + (f"+seq{sequence}" if sequence > 1 else "") + (
            f"+starts{rollout_starts}" if rollout_starts > 1 else "")
        print(f"  {name:4s} stage {i + 1} {stage['name']:20s} {schedule.epochs[i]:4d} "
              f"epochs x ({train_batches} steps x {1e3 * step_s:7.1f} ms + {val_batches} val "
              f"batches x {1e3 * val_s:5.1f} ms) = {schedule.epochs[i] * epoch_s / 60:6.1f} "
              "min", flush=True)
    print(f"  {name:4s} full protocol: {total / 3600:.2f} h ({total:.0f} s)", flush=True)
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--root", help="dataset folder (default: generate a tiny one)")
    parser.add_argument("--steps", type=int, default=30, help="optimiser steps per timing")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--horizons", default="1,3,8,50,250",
                        help="rollout horizons of the E5 / E5s per-step table")
    parser.add_argument("--horizon-steps", type=int, default=5,
                        help="timed steps per horizon below 50 (and per stage estimate)")
    parser.add_argument("--long-steps", type=int, default=2,
                        help="timed steps at horizons >= 50")
    parser.add_argument("--estimate", default="E2,E5,E5s",
                        help="variants of the full-protocol estimate ('' for none)")
    parser.add_argument("--sequence", type=int, default=1,
                        help="also estimate E5s with schedule.sequence=N (sequence training)")
    parser.add_argument("--rollout-starts", type=int, default=1,
                        help="with --sequence: that estimate also with "
                             "schedule.rollout_starts=N (E5sr: --sequence 32 --rollout-starts 16)")
    parser.add_argument("--skip-lightning", action="store_true",
                        help="leave out the Lightning against plain table")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON line with the headline numbers at the end")
    parser.add_argument("--device", default="cpu", help="cpu, or cuda (a CUDA GPU)")
    args = parser.parse_args()
    global DEVICE
    DEVICE = bench_timing.device_or_exit(args.device, "benchmarks/train.py")
    horizons = [int(h) for h in args.horizons.split(",") if h]
    torch.set_num_threads(torch.get_num_threads())
    root = args.root or tiny_dataset("bench")
    dm = FlightDataModule(root, horizon=max([8 + args.rollout_starts - 1, *horizons,
                                             args.sequence]),
                          batch_size=args.batch_size)
    dm.setup()
    batches = training_batches(dm, max(args.steps + 2, args.horizon_steps + 2,
                                       args.long_steps + 1))
    from ustar.data.generate import compose_dataset_config

    full = compose_dataset_config()  # the default dataset: what one full-protocol epoch sees
    samples = round(full["episode_s"] / full["dt"]) + 1
    where = (torch.cuda.get_device_name(DEVICE) if DEVICE.type == "cuda"
             else f"cpu, torch threads {torch.get_num_threads()}")
    print(f"dataset {root}: {len(dm.windows('train', 8))} training windows; {args.steps} "
          f"steps of batch {args.batch_size}; device {where}")
    result: dict[str, float | str] = {"device": where}
    print(f"time per optimiser step, batch {args.batch_size}, plain loop:")
    table = horizon_table(dm, batches, horizons, args.horizon_steps, args.long_steps)
    for h, r in table.items():
        result[f"e5_step{h}_ms"] = round(1e3 * r["E5"], 2)
        result[f"e5s_step{h}_ms"] = round(1e3 * r["E5s"], 2)
        result[f"rollout{h}_stateful_over_window"] = round(r["E5s"] / r["E5"], 4)
    estimates = [e for e in args.estimate.split(",") if e]
    if estimates:
        print("full-protocol estimate (budget=full, the default dataset), plain loop:")
    for experiment in estimates:
        result[f"{experiment.lower()}_full_estimate_s"] = round(full_estimate(
            experiment, dm, batches, args.horizon_steps, args.batch_size, full), 1)
    if args.sequence > 1:
        starts = f"_starts{args.rollout_starts}" if args.rollout_starts > 1 else ""
        result[f"e5s_seq{args.sequence}{starts}_full_estimate_s"] = round(full_estimate(
            "E5s", dm, batches, args.horizon_steps, args.batch_size, full, args.sequence,
            args.rollout_starts), 1)
    if args.skip_lightning:
        report_memory(result, args.json)
        return
    print(f"{'variant':8s} {'horizon':>7s} {'plain samp/s':>13s} {'lightning samp/s':>17s} "
          f"{'ratio':>6s} {'with set-up':>12s} {'s/epoch (full)':>15s} {'lean ratio':>11s}")
    read_every = int(trainer_preset().log_every_n_steps)  # the lean step's read interval
    for experiment in ("E2", "E5"):
        for horizon in (1, 8):
            torch.manual_seed(0)
            # warm-up both paths once (allocator, threads), then time them back to back
            plain_loop(make_module(experiment, dm, horizon), batches[:2])
            t_plain = plain_loop(make_module(experiment, dm, horizon), batches[2:])
            t_light, t_fit = lightning_loop(make_module(experiment, dm, horizon), batches[2:])
            t_lean, _ = lightning_loop(make_module(experiment, dm, horizon), batches[2:],
                                       read_every)
            n = args.steps * args.batch_size
            full_windows = full["subsets"]["train"]["count"] * (samples - dm.history - horizon + 1)
            epoch_s = t_light / args.steps * (full_windows / args.batch_size)
            print(f"{experiment:8s} {horizon:7d} {n / t_plain:13.0f} {n / t_light:17.0f} "
                  f"{t_light / t_plain:6.3f} {t_fit / t_plain:12.3f} {epoch_s:15.1f} "
                  f"{t_lean / t_plain:11.3f}")
            result[f"{experiment.lower()}_h{horizon}_lightning_over_plain"] = round(
                t_light / t_plain, 4)
            result[f"{experiment.lower()}_h{horizon}_lean_over_plain"] = round(
                t_lean / t_plain, 4)
    report_memory(result, args.json)


def report_memory(result: dict[str, float | str], as_json: bool) -> None:
    """Print peak memory and, with ``--json``, the result line."""
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak memory (RSS): {peak_mb:.0f} MB")
    result["peak_rss_mb"] = round(peak_mb)
    if DEVICE.type == "cuda":
        gpu_mb = torch.cuda.max_memory_allocated(DEVICE) / 2**20
        print(f"peak GPU memory (allocated): {gpu_mb:.0f} MB")
        result["peak_gpu_mb"] = round(gpu_mb)
    if as_json:
        print(json.dumps(result, sort_keys=True))


if __name__ == "__main__":
    main()
