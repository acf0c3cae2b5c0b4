"""Training throughput: Lightning against a plain PyTorch loop over the same network and batches.

For E2 and E5, one-step and 8-step rollout training, it times N optimiser steps through
``L.Trainer.fit`` (the real DynamicsModule, StageSchedule-free: loss weights and horizon set
directly) and through a hand-written loop calling the same ``rollout`` + loss functions with
the same AdamW and gradient clipping. It prints samples per second, the Lightning/plain time
ratio of the training loop (target <= 1.15) and, beside it, the ratio including Trainer
set-up and teardown (fixed costs that a short benchmark inflates), seconds per
full-protocol epoch and peak memory (RSS).

    python benchmarks/train.py                 # tiny generated data (seconds to make)
    python benchmarks/train.py --root DIR      # an existing dataset folder
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

import lightning as L
import torch
from hydra import compose, initialize_config_dir
from torch.utils.data import DataLoader, Dataset

from ustar.data.datamodule import FlightDataModule
from ustar.data.windows import identity_collate
from ustar.lit import losses
from ustar.lit.dynamics import DynamicsModule
from ustar.models.rollout import rollout
from ustar.types import Window
from ustar.utils.build import build

CONF = str(Path(__file__).resolve().parents[1] / "conf")


def make_module(experiment: str, dm: FlightDataModule, horizon: int) -> DynamicsModule:
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose("train", overrides=[f"experiment={experiment}", "paths.output_dir=/tmp"])
    module: DynamicsModule = build(cfg.model)
    assert dm.stats is not None
    module.net.norm.set(dm.stats)
    module.horizon = horizon
    module.loss_weights = {"mse": 1.0} if horizon == 1 else {"rollout": 1.0}
    return module


def plain_loop(module: DynamicsModule, batches: list, clip: float) -> float:
    """The same optimisation step without Lightning; returns seconds."""
    opt = module.configure_optimizers()
    norm = module.net.norm
    start = time.perf_counter()
    for batch in loader_of(batches):
        out = rollout(module.net, batch.states, batch.controls, batch.wind, module.horizon)
        loss = losses.weighted(out["mean"], out.get("std"), batch.states[:, -1], batch.future,
                               module.loss_weights, norm.delta_std,
                               module.net.dt)["total"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(module.parameters(), clip)
        opt.step()
    return time.perf_counter() - start


class BatchList(Dataset):
    """Prebuilt batches as a dataset: both loops iterate the same DataLoader."""

    def __init__(self, batches: list) -> None:
        self.batches = batches

    def __len__(self) -> int:
        return len(self.batches)

    def __getitem__(self, i: int) -> Window:
        return self.batches[i]


def loader_of(batches: list) -> DataLoader:
    return DataLoader(BatchList(batches), batch_size=None, collate_fn=identity_collate)


class EpochTimer(L.Callback):
    """Times the training epoch itself (the per-step loop), not Trainer set-up and teardown."""

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self.start = time.perf_counter()

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self.seconds = time.perf_counter() - self.start


def lightning_loop(module: DynamicsModule, batches: list, clip: float) -> tuple[float, float]:
    """Returns (seconds of the training epoch, seconds of the whole fit call)."""
    timer = EpochTimer()
    trainer = L.Trainer(max_epochs=1, accelerator="cpu", devices=1, logger=False,
                        enable_checkpointing=False, enable_progress_bar=False,
                        enable_model_summary=False, gradient_clip_val=clip,
                        limit_val_batches=0, num_sanity_val_steps=0, callbacks=[timer])
    start = time.perf_counter()
    trainer.fit(module, train_dataloaders=loader_of(batches))
    return timer.seconds, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--root", help="dataset folder (default: generate a tiny one)")
    parser.add_argument("--steps", type=int, default=30, help="optimiser steps per timing")
    parser.add_argument("--batch-size", type=int, default=256)
    args = parser.parse_args()
    torch.set_num_threads(torch.get_num_threads())
    root = args.root
    if root is None:
        from ustar.data.generate import compose_dataset_config, generate_dataset

        root = str(Path(tempfile.mkdtemp()) / "bench")
        generate_dataset(compose_dataset_config(["episode_s=10", "subsets.train.count=4",
                                                 "subsets.val.count=1"]), root, workers=None,
                         progress=False)
    dm = FlightDataModule(root, horizon=8, batch_size=args.batch_size)
    dm.setup()
    batches: list = []
    while len(batches) < args.steps + 2:  # cycle small datasets
        batches.extend(dm.train_dataloader())
    batches = batches[: args.steps + 2]
    from ustar.data.generate import compose_dataset_config

    full = compose_dataset_config()  # the default dataset: what one full-protocol epoch sees
    samples = round(full["episode_s"] / full["dt"]) + 1
    print(f"dataset {root}: {len(dm.windows('train', 8))} training windows; {args.steps} "
          f"steps of batch "
          f"{args.batch_size}; torch threads {torch.get_num_threads()}")
    print(f"{'variant':8s} {'horizon':>7s} {'plain samp/s':>13s} {'lightning samp/s':>17s} "
          f"{'ratio':>6s} {'with set-up':>12s} {'s/epoch (full)':>15s}")
    for experiment in ("E2", "E5"):
        for horizon in (1, 8):
            torch.manual_seed(0)
            # warm-up both paths once (allocator, threads), then time them back to back
            plain_loop(make_module(experiment, dm, horizon), batches[:2], 1.0)
            t_plain = plain_loop(make_module(experiment, dm, horizon), batches[2:], 1.0)
            t_light, t_fit = lightning_loop(make_module(experiment, dm, horizon), batches[2:],
                                            1.0)
            n = args.steps * args.batch_size
            full_windows = full.subsets.train.count * (samples - dm.history - horizon + 1)
            epoch_s = t_light / args.steps * (full_windows / args.batch_size)
            print(f"{experiment:8s} {horizon:7d} {n / t_plain:13.0f} {n / t_light:17.0f} "
                  f"{t_light / t_plain:6.3f} {t_fit / t_plain:12.3f} {epoch_s:15.1f}")
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak memory (RSS): {peak_mb:.0f} MB")


if __name__ == "__main__":
    main()
