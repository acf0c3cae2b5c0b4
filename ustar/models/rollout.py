"""Recursive rollout: the predicted mean is appended to the history (SPEC §4, §3 training).

Controls and wind follow the record; only states are fed back. Without autograd (evaluation)
the history lives in one preallocated buffer and each step's window is a view of it, shifted
by one sample: nothing is copied. With autograd (rollout training) the window is rebuilt by
concatenation, because writing predictions into a buffer that earlier steps read would break
back-propagation through the rollout.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from ustar.types import Prediction

Predictor = Callable[[Tensor, Tensor, Tensor], Prediction]


def rollout(net: Predictor, states: Tensor, controls: Tensor, wind: Tensor, steps: int,
            keep: tuple[str, ...] = ()) -> dict[str, Tensor]:
    """Roll a one-step predictor forward `steps` times from a clean history.

    Args:
        net: maps (states (B,H,12), controls (B,H,4), wind (B,H,3)) to a Prediction.
        states: the warm-start history (B, H, 12).
        controls, wind: the record from the first history sample on, (B, >= H+steps-1, .).
        steps: number of predicted samples.
        keep: names of extras to stack (e.g. ``("gate",)``); ``std`` is kept when present.

    Returns:
        ``mean`` (B, steps, 12), ``std`` (B, steps, 12) if the net is probabilistic, and
        each kept extra (B, steps, .).
    """
    B, H, S = states.shape
    if controls.shape[1] < H + steps - 1 or wind.shape[1] < H + steps - 1:
        raise ValueError(f"a {steps}-step rollout from a history of {H} needs "
                         f"{H + steps - 1} control and wind samples, got {controls.shape[1]}")
    means: list[Tensor] = []
    stds: list[Tensor] = []
    extras: dict[str, list[Tensor]] = {k: [] for k in keep}
    buffer = None
    if not torch.is_grad_enabled():
        buffer = states.new_empty(B, H + steps, S)
        buffer[:, :H] = states
    window = states
    for j in range(steps):
        if buffer is not None:
            window = buffer[:, j:j + H]
        pred = net(window, controls[:, j:j + H], wind[:, j:j + H])
        means.append(pred.mean)
        if pred.std is not None:
            stds.append(pred.std)
        for k in keep:
            extras[k].append(pred.extras[k])
        if buffer is not None:
            buffer[:, H + j] = pred.mean
        else:
            window = torch.cat([window[:, 1:], pred.mean[:, None]], dim=1)
    out = {"mean": torch.stack(means, 1)}
    if stds:
        out["std"] = torch.stack(stds, 1)
    out.update({k: torch.stack(v, 1) for k, v in extras.items()})
    return out
