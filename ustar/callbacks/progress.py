"""A training progress bar that reads the loss from the device only when it refreshes."""

from __future__ import annotations

from typing import Any

import lightning as L
from lightning.pytorch.callbacks import TQDMProgressBar


class LeanProgressBar(TQDMProgressBar):
    """Lightning's bar, refreshed every `refresh_rate` steps, showing ``train/loss`` then.

    Lightning reads every ``prog_bar=True`` value back to the host after each step; a lean
    step (``lean_step``) logs its loss without it, and this bar reads the logged tensor at
    its own refreshes only.
    """

    def get_metrics(self, trainer: L.Trainer, pl_module: L.LightningModule
                    ) -> dict[str, Any]:
        """The bar's values, with the last logged training loss (one read)."""
        metrics = super().get_metrics(trainer, pl_module)
        loss = trainer.callback_metrics.get("train/loss")
        if loss is not None:
            metrics["train/loss"] = f"{float(loss):.3g}"
        return metrics
