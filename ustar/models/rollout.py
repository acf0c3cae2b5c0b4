"""Recursive rollout: the predicted mean is appended to the history (SPEC §4, §3 training).

Controls and wind follow the record; only states are fed back. Without autograd (evaluation)
the history lives in one preallocated buffer and each step's window is a view of it, shifted
by one sample: nothing is copied. With autograd (rollout training) the window is rebuilt by
concatenation, because writing predictions into a buffer that earlier steps read would break
back-propagation through the rollout.

A stateful net (``net.stateful``, ``model/encoder=gru_stateful``) is driven through its
incremental interface instead: ``net.begin`` encodes the history once and ``net.advance``
takes one encoder step per sample fed back, each sample expressed against its predecessor
(``model.net.history_frame``), so a K-step rollout costs O(H + K) encoder steps, not O(H K).
Callers see no difference. With ``net.reencode_every = R`` (``model.net.encoder.reencode_every``)
every R-th step begins afresh on the rollout's trailing window of H samples (recorded and fed
back alike) instead of advancing, so the hidden state never runs more than H + R - 1 steps
from zero: O(H K / R + K) encoder steps; R = 1 is the window path's rollout in the same frame.

Trajectory sampling (`sample_rollout`, PETS-style propagation) is the same loop with a
generator: each of N particles per start draws its next state from the Gaussian head,
``x + std * eps``, and feeds that draw back, so the particles spread as the errors of the
model's own predictive distribution compound. The particles are rows of one batch
(B * N), advanced together in one forward per step; there is no loop over particles.

Rollouts along a sequence (`sequence_rollout`, ``schedule.rollout_starts``) are the
stateful rollouts of rollout training, begun after each of L consecutive recorded samples
from one teacher-forced encoder pass over them, instead of one encoder pass per start.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor

from ustar.errors import UserError
from ustar.types import Prediction

Predictor = Callable[[Tensor, Tensor, Tensor], Prediction]


class NoVarianceHeadError(UserError):
    """Trajectory sampling asked of a model that predicts no std."""


def rollout(net: Predictor, states: Tensor, controls: Tensor, wind: Tensor, steps: int,
            keep: tuple[str, ...] = (), generator: torch.Generator | None = None
            ) -> dict[str, Tensor]:
    """Roll a one-step predictor forward `steps` times from a clean history.

    Args:
        net: maps (states (B,H,12), controls (B,H,4), wind (B,H,3)) to a Prediction.
        states: the warm-start history (B, H, 12).
        controls: (B, >= H+steps-1, 4) the record from the first history sample on.
        wind: (B, >= H+steps-1, 3) the record from the first history sample on.
        steps: number of predicted samples.
        keep: names of extras to stack (e.g. ``("gate",)``); ``std`` is kept when present.
        generator: None feeds the mean back (the deterministic rollout). Given, each row
            feeds back a draw ``mean + std * eps`` (eps standard normal from `generator`);
            the net must predict a std.

    Returns:
        ``mean`` (B, steps, 12), ``std`` (B, steps, 12) if the net is probabilistic, each
        kept extra (B, steps, .), and with a generator ``sample`` (B, steps, 12): the states
        fed back (``mean`` and ``std`` are then those predicted from the sampled history).

    Raises:
        NoVarianceHeadError: a generator is given and the net predicts no std.
    """
    B, H, S = states.shape
    if controls.shape[1] < H + steps - 1 or wind.shape[1] < H + steps - 1:
        raise ValueError(f"a {steps}-step rollout from a history of {H} needs "
                         f"{H + steps - 1} control and wind samples, got {controls.shape[1]}")
    preds: list[Prediction] = []
    fed: list[Tensor] = []
    stateful = bool(getattr(net, "stateful", False))
    reencode = getattr(net, "reencode_every", None)  # None unless stateful
    windowed = not stateful or reencode is not None  # the trailing window is kept
    buffer = None
    if not torch.is_grad_enabled() and windowed:
        buffer = states.new_empty(B, H + steps, S)
        buffer[:, :H] = states
    window, stream, nxt = states, None, states[:, -1]
    for j in range(steps):
        if buffer is not None:
            window = buffer[:, j:j + H]
        if stateful and (j == 0 or (reencode is not None and j % reencode == 0)):
            # encode the history once (and afresh every `reencode` steps) ...
            pred, stream = net.begin(window, controls[:, j:j + H],  # type: ignore[attr-defined]
                                     wind[:, j:j + H])
        elif stateful:  # ... then one encoder step per sample fed back
            pred, stream = net.advance(stream, nxt, controls[:, H - 1 + j],  # type: ignore[attr-defined]
                                       wind[:, H - 1 + j])
        else:
            pred = net(window, controls[:, j:j + H], wind[:, j:j + H])
        preds.append(pred)
        nxt = pred.mean
        if generator is not None:
            if pred.std is None:
                raise NoVarianceHeadError(
                    "trajectory sampling needs a model with a Gaussian head (E5); this one "
                    "predicts no std: use the seed ensemble for its rollout uncertainty "
                    "(python eval.py ensemble=SWEEP_DIR), or leave "
                    "evaluation.rollout_uncertainty.sampling at auto")
            eps = torch.randn(nxt.shape, generator=generator, dtype=nxt.dtype,
                              device=nxt.device)
            nxt = nxt + pred.std * eps
            fed.append(nxt)
        if not windowed:
            continue
        if buffer is not None:
            buffer[:, H + j] = nxt
        else:
            window = torch.cat([window[:, 1:], nxt[:, None]], dim=1)
    out = _stacked(preds, keep)
    if fed:
        out["sample"] = torch.stack(fed, 1)
    return out


def sequence_rollout(net: Any, states: Tensor, controls: Tensor, wind: Tensor, first: int,
                     steps: int, keep: tuple[str, ...] = ()) -> dict[str, Tensor]:
    """Stateful rollouts begun after every sample of a sequence from `first` on.

    One teacher-forced encoder pass over the recorded `states` (``net.begin_sequence``)
    gives the first prediction of L = T - `first` rollouts and their stream states; each
    then feeds its own predicted mean back (``net.advance``), all L x B in one batch. Row
    ``b * L + i`` is the rollout from sample ``first + i`` of sequence b, the same as
    `rollout` from that sample's whole history (``states[b, :first + i + 1]``).

    Args:
        net: a stateful predictor (``net.stateful``) in the increment frame.
        states: the recorded samples (B, T, 12): a history and the L - 1 samples after it.
        controls: (B, >= T + steps - 1, 4), the record from the first sample on.
        wind: (B, >= T + steps - 1, 3), likewise.
        first: the sample after which the first rollout begins (the history's last, H - 1).
        steps: the predicted samples of each rollout.
        keep: as for `rollout`.

    Returns:
        As `rollout`, with B * L rows.
    """
    B, T, _ = states.shape
    L = T - first
    every = getattr(net, "reencode_every", None)
    if every is not None and every < steps:
        raise ValueError(f"{steps}-step rollouts begun along a sequence advance their hidden "
                         f"state throughout, but net.reencode_every={every} asks for a "
                         "re-encoding within them: use reencode_every >= the rollout horizon, "
                         "or schedule.rollout_starts=1")
    if controls.shape[1] < T + steps - 1 or wind.shape[1] < T + steps - 1:
        raise ValueError(f"{steps}-step rollouts from the last {L} of {T} samples need "
                         f"{T + steps - 1} control and wind samples, got {controls.shape[1]}")
    pred, stream = net.begin_sequence(states, controls[:, :T], wind[:, :T], first)
    preds = [pred]
    for j in range(1, steps):  # every rollout feeds its sample first + i + j at step j
        c = controls[:, first + j:first + j + L].reshape(B * L, -1)
        w = wind[:, first + j:first + j + L].reshape(B * L, -1)
        pred, stream = net.advance(stream, pred.mean, c, w)
        preds.append(pred)
    return _stacked(preds, keep)


def _stacked(preds: list[Prediction], keep: tuple[str, ...]) -> dict[str, Tensor]:
    """A rollout's per-step predictions stacked on axis 1: ``mean``, ``std`` if any, `keep`."""
    out = {"mean": torch.stack([p.mean for p in preds], 1)}
    if preds[0].std is not None:
        out["std"] = torch.stack([p.std for p in preds], 1)
    out.update({k: torch.stack([p.extras[k] for p in preds], 1) for k in keep})
    return out


def sample_rollout(net: Predictor, states: Tensor, controls: Tensor, wind: Tensor, steps: int,
                   particles: int, generator: torch.Generator) -> Tensor:
    """Trajectory sampling: `particles` sampled rollouts per start, in one batch.

    Args:
        net: as for `rollout`.
        states: as for `rollout` (B starts).
        controls: as for `rollout`.
        wind: as for `rollout`.
        steps: as for `rollout`.
        particles: N, the sampled trajectories per start.
        generator: the source of every draw (seeded by the caller: same seed, same samples).

    Returns:
        The sampled states (B, N, steps, 12). With a zero std they equal the deterministic
        rollout exactly.

    Raises:
        NoVarianceHeadError: the net predicts no std.
    """
    if particles < 1:
        raise ValueError(f"trajectory sampling needs at least 1 particle, got {particles}")
    B = states.shape[0]
    rep = lambda x: x.repeat_interleave(particles, dim=0)  # noqa: E731  start-major rows
    out = rollout(net, rep(states), rep(controls), rep(wind), steps, generator=generator)
    return out["sample"].view(B, particles, steps, -1)
