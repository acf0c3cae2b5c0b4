"""History windows over episodes, as index arithmetic on one contiguous array (SPEC §2).

No window is ever materialised: the dataset holds each subset's episodes concatenated into
one (N, 19) float tensor [states | controls | wind] and a table of valid window ends. A
batch is a single gather ``base[start + arange(H + K)]``; single items are slices (views).
In a realistic input mode (`ustar.data.inputs`) the states and wind columns hold what the
network reads and 12 more columns the clean states, the targets: (N, 31).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from ustar.data.episodes import Episode
from ustar.data.inputs import InputModes, episode_inputs
from ustar.types import CONTROL_DIM, INPUT_DIM, STATE_DIM, Window


def stack_episodes(episodes: Sequence[Episode], inputs: InputModes | None = None,
                   seed: int = 0, dtype: torch.dtype = torch.float32) -> tuple[Tensor, Tensor]:
    """Concatenate episodes into one `dtype` tensor and their start offsets (E+1,).

    Columns: [states | controls | wind] (N, 19) with the default inputs; otherwise
    [input states | controls | input wind | clean states] (N, 31), `seed` the dataset's.
    """
    if inputs is None or inputs.default:
        arrays = [np.concatenate([e.states, e.controls, e.wind], axis=1) for e in episodes]
    else:
        arrays = [np.concatenate([s, e.controls, w, e.states], axis=1)
                  for e in episodes for s, w in [episode_inputs(e, inputs, seed)]]
    offsets = np.cumsum([0] + [len(a) for a in arrays])
    base = torch.from_numpy(np.concatenate(arrays)).to(dtype)
    return base, torch.from_numpy(offsets)


class WindowDataset(Dataset):
    """Every (history H, horizon K) window of a list of episodes; no window crosses episodes.

    Item ``i`` is the window whose current sample is ``k``: states, controls and wind at
    k-H+1..k (controls and wind continue to k+K-1 for rollouts) and targets k+1..k+K.

    Args:
        episodes: the episodes (one subset).
        history: H.
        horizon: K, the number of future targets served.
        stride: keep every `stride`-th window (1 = all).
        inputs: what the history holds (None: clean states, true wind); the targets are
            always the clean states.
        seed: the dataset's seed (its manifest's), for the estimated wind.
        dtype: of the stored windows (float32 for training; the evaluation's one-step
            scores use float64, `ustar.eval.evaluate.one_step_predictions`).
    """

    def __init__(self, episodes: Sequence[Episode], history: int, horizon: int,
                 stride: int = 1, inputs: InputModes | None = None, seed: int = 0,
                 dtype: torch.dtype = torch.float32) -> None:
        if not episodes:
            raise ValueError("WindowDataset needs at least one episode")
        shortest = min(e.length for e in episodes)
        if shortest < history + horizon:
            raise ValueError(f"episodes of {shortest} samples are too short for history "
                             f"{history} + horizon {horizon}; shorten data.horizon or use "
                             "longer episodes")
        self.history, self.horizon = history, horizon
        self.episode_ids = [e.id for e in episodes]
        self.base, offsets = stack_episodes(episodes, inputs, seed, dtype)
        # the clean target states: the first columns, or the last 12 in a realistic mode
        self._target = slice(INPUT_DIM, None) if self.base.shape[1] > INPUT_DIM else (
            slice(0, STATE_DIM))
        # window start s: rows s .. s+H+K-1 all lie inside one episode
        starts = [torch.arange(int(a), int(b) - history - horizon + 1, stride)
                  for a, b in itertools.pairwise(offsets.tolist())]
        self.starts = torch.cat(starts)
        self.episode_of = torch.cat([torch.full((len(s),), i) for i, s in enumerate(starts)])
        # each window's episode id, served with the batch (a non-finite loss names them)
        self.window_episode = torch.tensor(self.episode_ids, dtype=torch.int64)[self.episode_of]
        self._steps = torch.arange(history + horizon)

    def to(self, device: torch.device | str) -> WindowDataset:
        """Keep the arrays on `device` (in place; returns self): batches are gathered there.

        The whole subset is a few MB (`stack_episodes`), so on a GPU it is copied once and
        every batch is a gather on the device, with no per-batch host-to-device copy.
        """
        for name in ("base", "starts", "window_episode", "_steps"):
            setattr(self, name, getattr(self, name).to(device))
        return self

    def __len__(self) -> int:
        return len(self.starts)

    def __getitem__(self, index: int) -> Window:
        rows = self.base[int(self.starts[index]): int(self.starts[index]) + len(self._steps)]
        return self._split(rows.unsqueeze(0), self.window_episode[index: index + 1])

    def __getitems__(self, indices: list[int] | Tensor) -> Window:
        """Batched fetch (used by DataLoader): one gather for the whole batch.

        `indices` is a list, or a tensor on the arrays' device (`ShardedBatchSampler`).
        """
        index = torch.as_tensor(indices, device=self.base.device)
        rows = self.base[self.starts[index][:, None] + self._steps]
        return self._split(rows, self.window_episode[index])

    def _split(self, rows: Tensor, episode: Tensor) -> Window:  # rows (B, H+K, 19 or 31)
        H = self.history
        return Window(
            states=rows[:, :H, :STATE_DIM],
            controls=rows[:, :-1, STATE_DIM:STATE_DIM + CONTROL_DIM],
            wind=rows[:, :-1, STATE_DIM + CONTROL_DIM:INPUT_DIM],
            future=rows[:, H:, self._target],
            episode=episode,
        )


def identity_collate(batch: Window) -> Window:
    """`__getitems__` already returns a batch."""
    return batch
