"""``logger=csv``: Lightning's CSV logger, continued rather than deleted when a run resumes.

Lightning's `CSVLogger` deletes an existing ``metrics.csv`` (and rewrites ``hparams.yaml``)
whenever its writer starts. Two of our runs start a second writer on the same folder: a run
resumed into its own folder (``hydra.run.dir=... ckpt_path=...``), whose epochs before the
cut are in the file, and a DDP run, whose training rows the spawned rank 0 wrote before the
launching process logs the headline results. Both would lose every training row.

`ResumableCSVLogger.keep_before_step` says what a new writer keeps (train.py sets it):
None, a new run, starts a new file as Lightning does; N keeps the rows logged before step N
(the resumed checkpoint's ``global_step``: Lightning logs a step's row at the number of steps
before it, and an epoch's end at its last step) and drops the rest: the steps after the
checkpoint that the resumed run repeats, and a finished run's final scores and headline row
(logged at its last step, `ustar.cli.train.log_results`). New rows are appended; a new key
rewrites the file with the wider header, the rows kept.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any

import yaml
from lightning.pytorch.loggers import CSVLogger
from lightning.pytorch.loggers.csv_logs import ExperimentWriter
from lightning.pytorch.loggers.logger import rank_zero_experiment


class _ResumableWriter(ExperimentWriter):
    def __init__(self, log_dir: str, keep_before_step: float | None) -> None:
        self._keep_before_step = keep_before_step
        super().__init__(log_dir=log_dir)  # calls _check_log_dir_exists
        hparams = Path(log_dir) / self.NAME_HPARAMS_FILE
        if keep_before_step is not None and hparams.is_file():
            try:  # plain data only; a file yaml cannot read safely is rewritten
                self.hparams = yaml.safe_load(hparams.read_text()) or {}
            except yaml.YAMLError:
                self.hparams = {}

    def _check_log_dir_exists(self) -> None:
        keep = self._keep_before_step
        if keep is None:  # a new run: Lightning's (warns, removes an existing metrics.csv)
            super()._check_log_dir_exists()
            return
        path = Path(self.metrics_file_path)
        if not path.is_file():
            return
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            header = list(reader.fieldnames or [])
            rows = [r for r in reader if int(r["step"]) < keep]
        partial = path.with_name(path.name + ".partial")
        with partial.open("w", newline="") as f:  # atomic: a crash here leaves the old file
            writer = csv.DictWriter(f, fieldnames=header)
            writer.writeheader()
            writer.writerows(rows)
        os.replace(partial, path)
        self.metrics_keys = header


class ResumableCSVLogger(CSVLogger):
    """`CSVLogger` that continues a resumed run's ``metrics.csv`` (module docstring)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.keep_before_step: float | None = None

    @property
    @rank_zero_experiment
    def experiment(self) -> ExperimentWriter:
        """The writer, made on first use (rank 0 only), keeping rows as `keep_before_step` says."""
        if self._experiment is None:
            self._fs.makedirs(self.root_dir, exist_ok=True)
            self._experiment = _ResumableWriter(self.log_dir, self.keep_before_step)
        return self._experiment
