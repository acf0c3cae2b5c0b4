"""DynamicsModule: the only LightningModule; it trains every variant E1-E8.

Variants differ only in the ``net`` spec and in the loss weights and rollout horizon that the
StageSchedule callback sets each epoch. Hyper-parameters are plain dicts (no pickled
objects), so checkpoints load with ``weights_only=True``.
"""

from __future__ import annotations

from typing import Any

import lightning as L
import torch
from torch import Tensor

from ustar.errors import UserError
from ustar.lit import losses
from ustar.metrics import regression_metrics, z_scored
from ustar.models.predictor import NextStatePredictor
from ustar.models.rollout import rollout, sequence_rollout
from ustar.types import DYNAMIC, STATE_NAMES, Window
from ustar.utils.build import build

#: Parameter groups by sub-module; a stage can train or re-scale each one.
GROUPS = ("physics", "encoder", "head", "gate", "variance")


class NonFiniteLossError(UserError):
    """The training loss became NaN or inf: training stops.

    Before the step is taken, or (``lean_step``) at the next read, before any checkpoint is
    written.
    """


class DynamicsModule(L.LightningModule):
    """Trains a `NextStatePredictor`.

    Args:
        net: the predictor spec (``_target_`` + kwargs), built here.
        optimizer: ``_target_`` + kwargs of a torch optimizer (lr is the base rate).
        loss: initial loss weights (StageSchedule rewrites them per stage).
        horizon: initial rollout horizon in training (StageSchedule rewrites it).
        prior_penalty: weight of `losses.prior_deviation`, added to every stage's loss
            (0: none; residual variants only).
    """

    def __init__(self, net: dict[str, Any], optimizer: dict[str, Any],
                 loss: dict[str, float] | None = None, horizon: int = 1,
                 prior_penalty: float = 0.0) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.net: NextStatePredictor = build(net)
        self.prior_penalty = float(prior_penalty)
        if self.prior_penalty and (self.net.physics is None or self.net.head is None):
            raise ValueError("model.prior_penalty pulls a learned residual toward the physics "
                             "prior: it needs both (model.net.physics and model.net.encoder)")
        self.loss_weights: dict[str, float] = dict(loss or {"mse": 1.0})
        self.horizon = int(horizon)
        self.sequence = 1  # one-step targets per window (StageSchedule: schedule.sequence)
        self.stage_index = 0
        # device-to-host reads every n training steps: 1 checks each loss (naming the batch
        # of a non-finite one) and shows it in the progress bar; train.py's lean_step sets
        # it to trainer.log_every_n_steps, which keeps the step itself free of reads
        # (`read_nonfinite`, `ustar.callbacks.progress.LeanProgressBar`)
        self.read_every = 1
        self._nonfinite: Tensor | None = None  # unread steps whose loss was not finite
        self._unread = (0, 0)  # the first and last of those steps
        self._failure: str | None = None  # once raised, every later read raises it again
        probabilistic = self.net.probabilistic
        self.val_metrics = regression_metrics("val/one_step_", probabilistic)
        self.test_metrics = regression_metrics("test/one_step_", probabilistic)

    # -- inference ----------------------------------------------------------------------
    def forward(self, states: Tensor, controls: Tensor, wind: Tensor) -> Any:
        """One-step prediction (physical units)."""
        return self.net(states, controls, wind)

    def predict_window(self, batch: Window) -> Any:
        """One-step prediction for a batch of windows."""
        H = batch.history
        return self.net(batch.states, batch.controls[:, :H], batch.wind[:, :H])

    # -- training -----------------------------------------------------------------------
    def training_step(self, batch: Window, batch_idx: int) -> Tensor:
        """The active loss terms on `batch` (`loss_terms`), logged; their total is returned."""
        terms = self.loss_terms(batch)
        if self.read_every == 1:  # stop before a NaN or inf reaches the weights
            if not bool(torch.isfinite(terms["total"])):
                self._stop_nonfinite(terms, batch)
        else:  # counted on the device, read every `read_every` steps
            bad = torch.isfinite(terms["total"].detach()).logical_not().to(torch.int64)
            if self._nonfinite is None:
                self._nonfinite, self._unread = bad, (self.global_step, self.global_step)
            else:
                self._nonfinite = self._nonfinite + bad
                self._unread = (self._unread[0], self.global_step)
            if (self.global_step + 1) % self.read_every == 0:
                self.read_nonfinite()
        self.log_dict({f"train/{k}": v.detach() for k, v in terms.items()},
                      batch_size=batch.size, prog_bar=False)
        # Lightning converts every progress-bar value to a number after each step
        # (its logger connector's on_batch_end); a lean step's bar reads the loss itself
        self.log("train/loss", terms["total"].detach(), batch_size=batch.size,
                 prog_bar=self.read_every == 1)
        return terms["total"]

    def loss_terms(self, batch: Window) -> dict[str, Tensor]:
        """Roll out `horizon` steps (1 = one-step) and combine the active loss terms.

        With ``sequence`` > 1 (sequence training: ``schedule.sequence`` in a one-step stage,
        ``schedule.rollout_starts`` in a rollout stage) the first ``batch.size // sequence``
        windows each begin ``sequence`` rollouts (teacher-forced one-step predictions at
        horizon 1) from one encoder pass (`sequence_rollout`), scored as that many windows.
        ``prior_penalty`` adds `losses.prior_deviation`.
        """
        keep = ("physics", "residual", "physics_raw") if self.prior_penalty else ()
        if self.sequence > 1:
            out, current, future = self._sequence_predictions(batch, keep)
        else:
            out = rollout(self.net, batch.states, batch.controls, batch.wind, self.horizon,
                          keep)
            current, future = batch.states[:, -1], batch.future
        norm = self.net.norm
        terms = losses.weighted(out["mean"], out.get("std"), current, future,
                                self.loss_weights, norm.delta_std, self.net.dt)
        if self.prior_penalty:
            terms["prior"] = losses.prior_deviation(
                out["physics"], out["residual"], out["physics_raw"],
                norm.delta_std[DYNAMIC] / self.net.dt)
            terms["total"] = terms["total"] + self.prior_penalty * terms["prior"]
        return terms

    def _sequence_predictions(self, batch: Window, keep: tuple[str, ...]
                              ) -> tuple[dict[str, Tensor], Tensor, Tensor]:
        """Sequence training's rollouts, shaped as a `rollout` of n * sequence windows.

        Window b's rollout i starts after its sample H - 1 + i (its history's last sample,
        then the recorded ones after it). Returns the rollout outputs (n * L, K, .), the
        current states (n * L, 12) and the targets (n * L, K, 12).
        """
        L, H, K = self.sequence, batch.history, self.horizon
        n = max(1, batch.size // L)
        record = torch.cat([batch.states[:n], batch.future[:n, :L - 1 + K]], dim=1)
        T = H + L - 1
        out = sequence_rollout(self.net, record[:, :T], batch.controls[:n, :T + K - 1],
                               batch.wind[:n, :T + K - 1], H - 1, K, keep)
        current = record[:, H - 1:T].reshape(-1, record.shape[-1])
        # targets of rollout i: samples H + i .. H + i + K - 1
        future = record[:, H:].unfold(1, K, 1).transpose(2, 3)  # (n, L, K, 12)
        return out, current, future.reshape(n * L, K, -1)

    def _stop_nonfinite(self, terms: dict[str, Tensor], batch: Window) -> None:
        """Raise `NonFiniteLossError` naming the loss terms and the batch's episodes."""
        bad = sorted(k for k, v in terms.items() if k != "total" and not bool(torch.isfinite(v)))
        episodes = ("unknown episodes" if batch.episode is None
                    else f"training episodes {sorted(set(batch.episode.tolist()))}")
        raise NonFiniteLossError(
            f"the training loss is {float(terms['total'].detach())} (terms {bad}) at epoch "
            f"{self.current_epoch}, step {self.global_step}, stage {self.stage_index + 1}; the "
            f"batch holds windows of {episodes}: check them (python -m ustar.data.verify "
            "root=<data.root>), or lower the learning rate if the run diverged")

    def read_nonfinite(self) -> None:
        """Raise `NonFiniteLossError` if a loss since the last read was not finite.

        The one device-to-host read of a lean step (``lean_step``, `read_every` > 1):
        every `read_every` steps, and before every validation, checkpoint and the end
        of training, so that no checkpoint holds weights a non-finite step has touched.
        Under DDP the count is summed over the ranks (every rank reads at the same steps),
        so all of them stop together, not only the one whose shard went non-finite. Once
        raised, the error stands: a later save (an exception handler's) raises it again.
        """
        if self._failure is not None:
            raise NonFiniteLossError(self._failure)
        if self._nonfinite is None:
            return
        count, ranks = self._nonfinite, ""
        if self._trainer is not None and self._trainer.world_size > 1:
            count = self._trainer.strategy.reduce(count, reduce_op="sum")
            ranks = f" (summed over the {self._trainer.world_size} DDP ranks)"
        bad, self._nonfinite = int(count), None
        if bad:
            first, last = self._unread
            self._failure = (
                f"the training loss was NaN or inf in {bad} of the steps {first}-{last}{ranks} "
                f"(read in stage {self.stage_index + 1}, epoch {self.current_epoch}; "
                f"lean_step reads the check every {self.read_every} steps): rerun with "
                "lean_step=false to stop at the first such step and name its batch's "
                "episodes, check the data (python -m ustar.data.verify root=<data.root>), "
                "or lower the learning rate if the run diverged")
            raise NonFiniteLossError(self._failure)

    def on_validation_epoch_start(self) -> None:
        """Read the lean step's non-finite check before validating."""
        self.read_nonfinite()

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        """Refuse to save weights a non-finite lean step has touched."""
        self.read_nonfinite()

    def on_train_end(self) -> None:
        """Read the lean step's non-finite check at the end of training."""
        self.read_nonfinite()

    # -- validation / test --------------------------------------------------------------
    def _one_step(self, batch: Window, metrics: Any, prefix: str) -> None:
        pred = self.predict_window(batch)
        norm = self.net.norm
        target = batch.future[:, 0]
        z_mean, z_std, z_target = z_scored(pred.mean, pred.std, target, norm.state_mean,
                                           norm.state_std)
        metrics.update(preds=z_mean, std=z_std, target=z_target)
        self.log(f"{prefix}/loss", losses.mse(pred.mean, target, norm.delta_std,
                                                batch.states[:, -1]),
                 batch_size=batch.size, prog_bar=prefix == "val")
        if "gate" in pred.extras:
            gate = pred.extras["gate"].mean(0)
            self.log_dict({f"{prefix}/gate_{STATE_NAMES[i]}": gate[i]
                           for i in range(gate.shape[-1])}, batch_size=batch.size)

    def validation_step(self, batch: Window, batch_idx: int) -> None:
        """One-step metrics on the validation windows."""
        self._one_step(batch, self.val_metrics, "val")

    def on_validation_epoch_end(self) -> None:
        """Log the epoch's metrics; ``val/one_step_rmse`` is what checkpoints monitor."""
        self.log_dict(self.val_metrics.compute(), prog_bar=False)
        self.val_metrics.reset()
        lam = self.net.physics_coefficient
        if lam is not None:
            self.log("train/lambda", lam.detach())

    def test_step(self, batch: Window, batch_idx: int) -> None:
        """One-step metrics on the test windows."""
        self._one_step(batch, self.test_metrics, "test")

    def on_test_epoch_end(self) -> None:
        """Log the test metrics."""
        self.log_dict(self.test_metrics.compute())
        self.test_metrics.reset()

    # -- optimisation -------------------------------------------------------------------
    def parameter_groups(self) -> dict[str, list[torch.nn.Parameter]]:
        """Parameters by group name (``log_lambda`` belongs to the gate group)."""
        groups: dict[str, list[torch.nn.Parameter]] = {g: [] for g in GROUPS}
        for name, param in self.net.named_parameters():
            top = name.split(".")[0]
            groups["gate" if top == "log_lambda" else top].append(param)
        return {g: p for g, p in groups.items() if p}

    def configure_optimizers(self) -> Any:
        """One optimizer over every parameter, one named group per sub-module.

        Frozen parameters keep ``grad=None`` and AdamW skips them, weight decay included, so
        stages switch what trains without rebuilding the optimizer (robust on resume).
        """
        spec = dict(self.hparams["optimizer"])
        base_lr = float(spec["lr"])
        groups = [{"params": p, "name": g, "base_lr": base_lr}
                  for g, p in self.parameter_groups().items()]
        if not groups:
            return None
        return build(spec, params=groups)
