"""StageSchedule: staged training and rollout fine-tuning (SPEC §3, §3.1).

A stage is plain config::

    {name: short_rollout, epochs: 40, train: [mean], loss: {rollout: 1.0}, horizon: 8,
     lr_scale: 1.0, gate_fixed: false}

``train`` lists parameter groups (``physics encoder head gate variance``) or the aliases
``all`` and ``mean`` (everything but the variance head). ``horizon`` is the number of
recursive steps the training rollout runs (1 = one-step; 8, 50 and 250 for the rollout
stages of E2-E5, E6-E7 and E8), back-propagated through the whole rollout.

``sequence`` (schedule level, ``schedule.sequence``; 1 = off) makes every one-step stage
of a stateful model train on sequences: each window served holds the history and the next
``sequence`` samples, one GRU pass over them gives a one-step prediction after every one of
those samples (teacher-forced: the recorded states are fed), and a batch uses
``batch_size // sequence`` windows, so it still scores ``batch_size`` targets
(`DynamicsModule.training_step`). ``rollout_starts`` (``schedule.rollout_starts``; 1 =
off) does the same in the rollout stages: one teacher-forced GRU pass over a window's
history and its next ``rollout_starts - 1`` samples begins a rollout after each of those
samples, ``batch_size // rollout_starts`` windows per batch.

The active stage is a pure function of the epoch, so a resumed run re-applies its stage;
one optimizer is built once and frozen parameters keep ``grad=None``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Collection
from typing import Any

import lightning as L

from ustar.lit.dynamics import GROUPS, DynamicsModule

ALIASES = {"all": GROUPS, "mean": tuple(g for g in GROUPS if g != "variance")}
STAGE_KEYS = {"name", "epochs", "train", "loss", "horizon", "lr_scale", "gate_fixed"}

log = logging.getLogger(__name__)


def scaled_epochs(epochs: int, scale: float) -> int:
    """A stage's epochs under a budget scale; every stage keeps at least one epoch."""
    return max(1, round(epochs * scale))


class StageSchedule(L.Callback):
    """Runs `stages` in order; see the module docstring.

    Args:
        stages: the stage specs.
        epoch_scale: multiplies every stage's epochs (``budget=quick`` and ``smoke``).
        sequence: consecutive one-step targets per window in the one-step stages (1: one;
            see the module docstring).
        rollout_starts: consecutive rollout starts per window in the rollout stages (1:
            one).
    """

    def __init__(self, stages: list[dict[str, Any]], epoch_scale: float = 1.0,
                 sequence: int = 1, rollout_starts: int = 1) -> None:
        if not stages:
            raise ValueError("schedule.stages is empty: give at least one stage")
        if epoch_scale <= 0:
            raise ValueError(f"budget.epoch_scale={epoch_scale} must be > 0")
        for key, value in (("sequence", sequence), ("rollout_starts", rollout_starts)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"schedule.{key}={value}: not an integer >= 1 (1 turns "
                                 f"sequence training off; e.g. schedule.{key}=32)")
        for i, stage in enumerate(stages):
            unknown = set(stage) - STAGE_KEYS
            if unknown:
                raise ValueError(f"stage {i} ({stage.get('name')}): unknown keys "
                                 f"{sorted(unknown)}; allowed {sorted(STAGE_KEYS)}")
            if int(stage.get("epochs", 0)) < 1:
                raise ValueError(f"stage {i} ({stage.get('name')}): epochs="
                                 f"{stage.get('epochs')} must be >= 1")
            if int(stage.get("horizon", 1)) < 1:
                raise ValueError(f"stage {i}: horizon={stage.get('horizon')} must be >= 1")
            if (stage.get("loss") or {}).get("deriv") and int(stage.get("horizon", 1)) < 2:
                raise ValueError(f"stage {i} ({stage.get('name')}) uses the 'deriv' loss, "
                                 "which needs horizon >= 2")
            for group in stage.get("train", ["all"]):
                if group not in GROUPS and group not in ALIASES:
                    raise ValueError(f"stage {i} ({stage.get('name')}): unknown parameter "
                                     f"group {group!r}; use {list(GROUPS)} or "
                                     f"{list(ALIASES)}")
            if not stage.get("loss"):
                raise ValueError(f"stage {i} ({stage.get('name')}): no loss weights")
        self.stages = [dict(s) for s in stages]
        self.epoch_scale = float(epoch_scale)
        self.sequence = int(sequence)
        self.rollout_starts = int(rollout_starts)
        self.epochs = [scaled_epochs(int(s["epochs"]), self.epoch_scale) for s in stages]
        self.applied: list[int] = []
        self.announced: int | None = None  # the stage whose start this process logged

    def describe(self, index: int, present: Collection[str] = GROUPS) -> str:
        """One line on stage `index`: its epochs, what trains, its losses, horizon and lr.

        What trains is named of the `present` parameter groups.
        """
        stage = self.stages[index]
        first = sum(self.epochs[:index])
        trains = sorted({g for t in stage.get("train", ["all"]) for g in ALIASES.get(t, (t,))
                         if g in present})
        losses = ", ".join(f"{k} {float(v):g}" for k, v in stage["loss"].items())
        gate = ", gate fixed" if stage.get("gate_fixed") else ""
        seq = self.sequence_of(stage)
        sequence = ""
        if seq > 1:
            sequence = (f", sequences of {seq}" if int(stage.get("horizon", 1)) == 1
                        else f", {seq} starts per sequence")
        return (f"stage {index + 1}/{len(self.stages)} ({stage.get('name')}): epochs "
                f"{first}-{first + self.epochs[index] - 1}, trains {', '.join(trains)}; "
                f"loss {losses}; horizon {int(stage.get('horizon', 1))}{sequence}, lr x"
                f"{float(stage.get('lr_scale', 1.0)):g}{gate}")

    def sequence_of(self, stage: dict[str, Any]) -> int:
        """Consecutive starts per window in `stage`: `sequence` (one-step) or `rollout_starts`."""
        return self.sequence if int(stage.get("horizon", 1)) == 1 else self.rollout_starts

    @property
    def total_epochs(self) -> int:
        """Sum of the scaled epochs: the Trainer's max_epochs."""
        return sum(self.epochs)

    @property
    def max_horizon(self) -> int:
        """Longest rollout any stage trains."""
        return max(int(s.get("horizon", 1)) for s in self.stages)

    @property
    def max_targets(self) -> int:
        """Future samples a training window must serve: its last start's rollout included."""
        return max(int(s.get("horizon", 1)) + self.sequence_of(s) - 1 for s in self.stages)

    def stage_at(self, epoch: int) -> tuple[int, dict[str, Any]]:
        """(index, stage) active at `epoch` (0-based); past the end, the last stage."""
        end = 0
        for i, n in enumerate(self.epochs):
            end += n
            if epoch < end:
                return i, self.stages[i]
        return len(self.stages) - 1, self.stages[-1]

    def apply(self, pl_module: DynamicsModule, epoch: int) -> int:
        """Set trainable parameters, loss weights, horizon, lr and gate mode for `epoch`."""
        index, stage = self.stage_at(epoch)
        groups: set[str] = set()
        for g in stage.get("train", ["all"]):
            groups.update(ALIASES.get(g, (g,)))
        for name, params in pl_module.parameter_groups().items():
            for p in params:
                p.requires_grad_(name in groups)
                if name not in groups:
                    p.grad = None
        pl_module.loss_weights = {k: float(v) for k, v in stage["loss"].items()}
        pl_module.horizon = int(stage.get("horizon", 1))
        pl_module.sequence = self.sequence_of(stage)
        pl_module.stage_index = index
        pl_module.net.gate_fixed = bool(stage.get("gate_fixed", False))
        trainer = pl_module._trainer
        if trainer is not None and trainer.optimizers:
            scale = float(stage.get("lr_scale", 1.0))
            for group in trainer.optimizers[0].param_groups:
                group["lr"] = group["base_lr"] * scale
        return index

    def on_sanity_check_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        """Apply the stage of the (possibly resumed) start epoch before the sanity check.

        Runs after a checkpoint's training state is restored, so current_epoch is right.
        """
        assert isinstance(pl_module, DynamicsModule)
        self.apply(pl_module, trainer.current_epoch)

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        """Apply the epoch's stage and log it; start the epoch's clock."""
        self._epoch_start = time.perf_counter()
        assert isinstance(pl_module, DynamicsModule)
        index = self.apply(pl_module, trainer.current_epoch)
        if not self.applied or self.applied[-1] != index:
            self.applied.append(index)
        if self.announced != index:  # a stage starts (or a resumed run picks it up)
            self.announced = index
            present = [g for g, p in pl_module.parameter_groups().items() if p]
            log.info("%s", self.describe(index, present))
        pl_module.log("train/stage", float(index + 1), on_step=False, on_epoch=True)
        pl_module.log("train/horizon", float(pl_module.horizon), on_step=False, on_epoch=True)

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        """Log ``time/epoch_s``: the epoch's wall time, its validation pass included.

        (Lightning runs the epoch-end validation before this hook.) What
        ``benchmarks/full_protocol.py`` reads to time every stage of the real run.
        """
        pl_module.log("time/epoch_s", time.perf_counter() - self._epoch_start, on_step=False,
                      on_epoch=True)

    def state_dict(self) -> dict[str, Any]:
        """Stages run so far (a record, not needed to resume)."""
        return {"applied": list(self.applied), "epochs": list(self.epochs)}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Restore the record; refuses a checkpoint made with another stage layout."""
        if state_dict.get("epochs") and list(state_dict["epochs"]) != self.epochs:
            raise ValueError(f"checkpoint stage epochs {state_dict['epochs']} differ from "
                             f"the configured {self.epochs}: resume with the same schedule "
                             "and budget")
        self.applied = list(state_dict.get("applied", []))
