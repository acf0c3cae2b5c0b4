"""``logger=csv``: Lightning's CSV logger, appending to a folder's metrics.csv, never deleting it.

Lightning's `CSVLogger` deletes an existing ``metrics.csv`` when its writer starts. Two of
our runs start a second writer on the same folder: a DDP run, whose training curves are
written by the spawned rank 0 before this process logs the headline results, and a run
resumed into its own folder (``hydra.run.dir=... ckpt_path=...``), whose epochs before the
cut are in the file. Both would lose every training row. This writer reads the existing
header instead and appends (a new key rewrites the file with the wider header, rows kept).
"""

from __future__ import annotations

import csv

from lightning.pytorch.loggers import CSVLogger
from lightning.pytorch.loggers.csv_logs import ExperimentWriter
from lightning.pytorch.loggers.logger import rank_zero_experiment


class _AppendingWriter(ExperimentWriter):
    def _check_log_dir_exists(self) -> None:  # Lightning's removes metrics.csv here
        if self._fs.isfile(self.metrics_file_path):
            with self._fs.open(self.metrics_file_path, "r", newline="") as f:
                self.metrics_keys = list(csv.DictReader(f).fieldnames or [])


class AppendingCSVLogger(CSVLogger):
    """`CSVLogger` whose ``metrics.csv`` keeps the rows already in it (module docstring)."""

    @property
    @rank_zero_experiment
    def experiment(self) -> ExperimentWriter:
        """The writer, made on first use (rank 0 only), appending to an existing file."""
        if self._experiment is None:
            self._fs.makedirs(self.root_dir, exist_ok=True)
            self._experiment = _AppendingWriter(log_dir=self.log_dir)
        return self._experiment
