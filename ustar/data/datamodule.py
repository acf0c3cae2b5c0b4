"""FlightDataModule: history windows of the generated episodes, split by episode (SPEC §2).

``prepare_data`` generates the dataset when it is missing (as torchvision datasets download
theirs), so a first ``python train.py`` on a fresh checkout just works; a folder made with
another generator config is refused, never used silently. ``setup`` loads and
verifies it, fits the normalisation on the training episodes only, and builds window
datasets for train, val, test and every other subset. The statistics are returned from
``state_dict()`` so they travel with the checkpoint, with the state of the training
shuffle so that a run resumed from an epoch-end checkpoint continues the batch order of an
uninterrupted one.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from itertools import islice
from pathlib import Path
from typing import Any

import lightning as L
import torch
from torch import Tensor
from torch.utils.data import BatchSampler, DataLoader, RandomSampler, Sampler, SequentialSampler

from ustar.data.episodes import (
    MANIFEST,
    Dataset,
    DatasetError,
    Episode,
    check_dataset,
    resolve_generator,
)
from ustar.data.inputs import InputModes, input_modes, require_observed
from ustar.data.normalization import Statistics, fit_statistics
from ustar.data.windows import WindowDataset, identity_collate

EVAL_SUBSETS = ("test", "ood_wind", "ood_param", "ood_delay", "ood_noise")
SHUFFLE_KEY = "train_shuffle_state"  # in the checkpoint's datamodule state


class ShardedBatchSampler(Sampler[list[int] | Tensor]):
    """Batches for DDP ranks (``trainer=ddp``) and for the training device (``data.on_device``).

    Every rank draws the same shuffled global batches as one process would (the same
    `RandomSampler` on the same seeded stream) and keeps its contiguous slice of each. The
    slices are equal (``train.py`` requires ``data.batch_size`` to divide by the ranks), so
    DDP's gradient average is the single-process gradient of the same batch. Of an epoch's
    last, partial batch each rank keeps an equal slice too: its ``len % world`` last windows
    (at most ``world - 1`` per epoch) are left out, and a last batch shorter than ``world``
    is left out whole.

    With `device`, each epoch's order is copied to `device` once and the batches are slices
    of it: no per-batch host-to-device copy. The generator is drawn from exactly as the
    host path draws from it, epoch by epoch and also when an epoch is cut short
    (``limit_train_batches``), so both paths train on the same batches. Without `generator`
    the order is sequential (evaluation loaders).
    """

    def __init__(self, n: int, batch_size: int, generator: torch.Generator | None = None,
                 rank: int = 0, world: int = 1, device: torch.device | None = None) -> None:
        self.order: Sampler[int] = (SequentialSampler(range(n)) if generator is None
                                    else RandomSampler(range(n), generator=generator))
        self.n, self.batch_size, self.rank, self.world = n, batch_size, rank, world
        self.device = device

    def _device_batches(self) -> Iterator[Tensor]:
        """`BatchSampler`'s batches as slices of one device copy of the order.

        `RandomSampler` draws the whole permutation when its first index is asked for and
        one more (empty) permutation when it is asked past its last; `BatchSampler` asks
        past the last before a partial last batch, or after a full one when the next batch
        is asked for. Asking at the same moments makes the same draws.
        """
        indices = iter(self.order)
        order = torch.tensor(list(islice(indices, self.n)), dtype=torch.int64).to(self.device)
        for start in range(0, self.n, self.batch_size):
            if self.n - start < self.batch_size:
                next(indices, None)
            yield order[start:start + self.batch_size]
        if self.n % self.batch_size == 0:
            next(indices, None)

    def __iter__(self) -> Iterator[list[int] | Tensor]:
        batches: Iterator[list[int] | Tensor] = (
            iter(BatchSampler(self.order, self.batch_size, drop_last=False))
            if self.device is None else self._device_batches())
        for batch in batches:
            size = len(batch) // self.world
            if size:
                yield batch[self.rank * size:(self.rank + 1) * size]

    def __len__(self) -> int:
        full, rest = divmod(self.n, self.batch_size)
        return full + (rest >= self.world)


def on_device_problem(on_device: Any, num_workers: int) -> str | None:
    """Why ``data.on_device`` / ``data.num_workers`` cannot be used together, or None."""
    if not (isinstance(on_device, bool) or on_device == "auto"):
        return f"data.on_device={on_device}: use true, false or auto"
    if on_device is True and num_workers > 0:
        return (f"data.on_device=true gathers batches on the training device, which "
                f"DataLoader workers cannot reach, but data.num_workers={num_workers}: use "
                "data.num_workers=0, or data.on_device=auto")
    return None


class FlightDataModule(L.LightningDataModule):
    """Windows of one dataset folder.

    Args:
        root: dataset folder (generated there if missing).
        generator: the dataset definition (``conf/generator/c172x.yaml``) used to generate it;
            an existing folder must record the same one. ``"from_manifest"``
            (``data.generator=from_manifest``) takes the folder's own; None compares nothing
            and generates nothing.
        history: H, samples of history per window.
        horizon: K, future targets per training window (the longest rollout trained).
        batch_size: windows per batch.
        num_workers: DataLoader worker processes (0 under joblib sweeps).
        train_stride: keep every n-th training window (budget configs thin epochs this way).
        eval_stride: keep every n-th window of val/test/OOD one-step loaders.
        seed: seeds the training shuffle.
        train_subset, val_subset, test_subset: subset names of the split.
        generate_workers: processes for generation (None: all cores).
        verify: check every file's SHA-256 against the manifest on load.
        inputs: what the history windows hold (``data.inputs``: states clean|observed, wind
            true|estimated|withheld, wind_estimate; `ustar.data.inputs`); None: clean
            states and the true wind. The targets are always the clean states; the
            normalisation is fitted on the clean training episodes in every mode.
        on_device: keep every loader's windows on the training device and gather batches
            there (`WindowDataset.to`, `ShardedBatchSampler`): true, false, or "auto" (on
            when the Trainer's device is not the CPU and there are no loader workers).
    """

    def __init__(self, root: str, generator: dict[str, Any] | None = None, history: int = 50,
                 horizon: int = 1, batch_size: int = 256, num_workers: int = 0,
                 train_stride: int = 1, eval_stride: int = 1, seed: int = 0,
                 train_subset: str = "train", val_subset: str = "val",
                 test_subset: str = "test", generate_workers: int | None = None,
                 verify: bool = True, inputs: dict[str, Any] | None = None,
                 on_device: bool | str = "auto") -> None:
        super().__init__()
        problem = on_device_problem(on_device, num_workers)
        if problem:
            raise ValueError(problem)
        self.on_device = on_device
        if history < 1 or horizon < 1:
            raise ValueError(f"data.history={history} and data.horizon={horizon} must be >= 1")
        self.inputs: InputModes = input_modes(inputs)  # refused before any data work
        self.root = Path(root)
        self.generator = generator
        self.history, self.horizon = history, horizon
        self.batch_size, self.num_workers = batch_size, num_workers
        self.train_stride, self.eval_stride = train_stride, eval_stride
        self.seed = seed
        self.split = {"train": train_subset, "val": val_subset, "test": test_subset}
        self.generate_workers, self.verify = generate_workers, verify
        self.dataset: Dataset | None = None
        self.stats: Statistics | None = None
        # the training loader's shuffle stream; its state travels with the checkpoint so a
        # resumed run sees the same batches as one that was never interrupted
        self._shuffle: torch.Generator | None = None
        self._resume_shuffle: torch.Tensor | None = None

    # -- data on disk ---------------------------------------------------------------------
    def prepare_data(self) -> None:
        """Refuse a folder made with another generator config, then generate what is missing.

        The dataset is generated (only what is missing) unless it is complete.
        """
        generator = resolve_generator(self.root, self.generator)
        if (self.root / MANIFEST).is_file() and not check_dataset(self.root, checksums=False):
            return
        if generator is None:
            raise DatasetError(f"dataset {self.root} is missing or incomplete and no "
                               "data.generator config is given to generate it")
        from ustar.data.generate import generate_dataset  # JSBSim only when generating

        generate_dataset(generator, self.root, workers=self.generate_workers)

    def setup(self, stage: str | None = None) -> None:
        """Load (verified), fit normalisation on train, build the window datasets."""
        if self.dataset is not None:
            return
        from ustar.data.episodes import load_dataset

        self.dataset = load_dataset(self.root, verify=self.verify)
        if self.inputs.states == "observed":
            for subset, episodes in self.dataset.by_subset.items():
                require_observed(episodes, f"{self.root}/{subset}")
        train = self.episodes("train")
        if self.stats is None:  # a checkpoint's statistics win over refitting
            self.stats = fit_statistics(train, self.history)
        self.check_horizon(self.horizon)

    def check_horizon(self, steps: int) -> None:
        """Raise unless every episode is long enough for history + `steps`."""
        assert self.dataset is not None
        shortest = min(e.length for eps in self.dataset.by_subset.values() for e in eps)
        if self.history + steps > shortest:
            raise ValueError(f"history {self.history} + horizon {steps} exceeds the shortest "
                             f"episode ({shortest} samples): shorten the rollout horizon or "
                             "generate longer episodes (data.generator.episode_s)")

    def episodes(self, name: str) -> list[Episode]:
        """Episodes of a split role (train/val/test) or of any subset by name."""
        assert self.dataset is not None, "call setup() first"
        return self.dataset.episodes(self.split.get(name, name))

    # -- loaders --------------------------------------------------------------------------
    def windows(self, name: str, horizon: int = 1, stride: int = 1) -> WindowDataset:
        """Windows of a split role or subset, holding the `inputs` of this module."""
        assert self.dataset is not None
        return WindowDataset(self.episodes(name), self.history, horizon, stride,
                             self.inputs, int(self.dataset.manifest.get("seed") or 0))

    def data_device(self) -> torch.device:
        """Where batches are gathered: the Trainer's device with `on_device`, else the CPU."""
        trainer = getattr(self, "trainer", None)
        if (trainer is None or self.on_device is False
                or (self.on_device == "auto" and self.num_workers > 0)):
            return torch.device("cpu")
        return trainer.strategy.root_device

    def _loader(self, data: WindowDataset, shuffle: torch.Generator | None = None
                ) -> DataLoader:
        """Batches of `data`, shuffled by the `shuffle` stream when one is given.

        Each epoch's iterator draws the workers' base seed and the permutation from that
        stream. The shuffled loader therefore never keeps persistent workers: they would
        draw the seed once per run, and a resumed run would draw it once more. Under DDP the
        training loader serves this rank's share of each batch; with `data_device` off the
        CPU, the windows stay on that device and batches are gathered there.
        """
        trainer = getattr(self, "trainer", None)
        world = 1 if trainer is None or shuffle is None else int(trainer.world_size)
        rank = 0 if world == 1 else int(trainer.global_rank)  # type: ignore[union-attr]
        device = self.data_device()
        on_device = None if device.type == "cpu" else device
        batches = ShardedBatchSampler(len(data), self.batch_size, shuffle, rank, world,
                                      on_device)
        return DataLoader(data if on_device is None else data.to(on_device),
                          batch_sampler=batches, generator=shuffle,
                          collate_fn=identity_collate,  # type: ignore[arg-type]
                          num_workers=self.num_workers,
                          persistent_workers=self.num_workers > 0 and shuffle is None)

    def train_dataloader(self) -> DataLoader:
        """Shuffled training windows with `horizon` targets (under DDP: this rank's share)."""
        self._shuffle = torch.Generator().manual_seed(self.seed)
        if self._resume_shuffle is not None:  # continue where the checkpointed run stopped
            self._shuffle.set_state(self._resume_shuffle)
            self._resume_shuffle = None
        return self._loader(self.windows("train", self.horizon, self.train_stride),
                            self._shuffle)

    def val_dataloader(self) -> DataLoader:
        """One-step validation windows."""
        return self._loader(self.windows("val", 1, self.eval_stride))

    def test_dataloader(self) -> DataLoader:
        """One-step test windows."""
        return self._loader(self.windows("test", 1, self.eval_stride))

    def subset_dataloader(self, subset: str, horizon: int = 1) -> DataLoader:
        """One-step windows of any subset (OOD evaluation)."""
        return self._loader(self.windows(subset, horizon, self.eval_stride))

    # -- checkpoint -------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """The fitted statistics and the shuffle stream's state (plain tensors)."""
        state: dict[str, Any] = {} if self.stats is None else dict(self.stats.__dict__)
        if self._shuffle is not None:
            state[SHUFFLE_KEY] = self._shuffle.get_state()
        return state

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Reuse a checkpoint's statistics instead of refitting, and continue its shuffle stream.

        The stream continues in the next `train_dataloader` (checkpoints without one start it
        afresh).
        """
        state = dict(state_dict)
        self._resume_shuffle = state.pop(SHUFFLE_KEY, None)
        if state:
            self.stats = Statistics(**state)

    @property
    def subsets(self) -> Sequence[str]:
        """All subsets of the loaded dataset."""
        assert self.dataset is not None
        return self.dataset.subsets
