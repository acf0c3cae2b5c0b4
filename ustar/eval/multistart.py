"""Rollout starts and trajectory metrics shared by the point and the uncertainty evaluation.

A *start* is a point of an episode where a rollout begins from the record (the H samples
before it are its warm start: the clean states, or in another input mode what the network
reads, `ustar.data.inputs.episode_inputs`; the truth it is scored on is always clean).
`rollout_starts` places them every ``evaluation.multi_start.start_every_s`` from the first
warm start on, each rolled ``evaluation.multi_start.horizon_s``; the deterministic
multi-start metrics (`multistart_metrics`, keys ``<subset>/ms_...``) and the
rollout-uncertainty scoring (`ustar.eval.rollout_uncertainty`) use the same grid.
`trajectory_metrics` is the one definition of the horizon metrics (instantaneous error at h
and RMSE over [0, h], pooled over the trajectories that reach h) for whole-episode rollouts,
multi-start rollouts and single episodes (per_episode.csv).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from ustar.channels import STATE_NAMES
from ustar.data.episodes import Episode
from ustar.data.inputs import InputModes, episode_inputs
from ustar.errors import UserError
from ustar.models.rollout import Predictor, rollout
from ustar.types import ATTITUDE, POSITION_SLICE, PSI_INDEX, RATES, VELOCITY


def diverged_mask(pred: np.ndarray, truth: np.ndarray, limits: dict[str, float]) -> np.ndarray:
    """True where a rollout state is non-finite or physically absurd (SPEC §4).

    Shapes: pred, truth (..., 12) -> (...,) bool.
    """
    bad = ~np.isfinite(pred).all(axis=-1)
    with np.errstate(invalid="ignore"):
        bad |= (np.abs(pred[..., VELOCITY]) > limits["max_abs_velocity_mps"]).any(axis=-1)
        bad |= (np.abs(pred[..., RATES]) > limits["max_abs_rate_radps"]).any(axis=-1)
        phi_theta = slice(ATTITUDE.start, PSI_INDEX)
        bad |= (np.abs(pred[..., phi_theta]) > limits["max_abs_phi_theta_rad"]).any(axis=-1)
        dist = np.linalg.norm(pred[..., POSITION_SLICE] - truth[..., POSITION_SLICE], axis=-1)
        bad |= dist > limits["max_position_error_m"]
    return bad


@dataclass(frozen=True)
class Start:
    """One rollout start: episode, first predicted sample and number of predicted steps.

    Episode `episode` (index into the subset's list), first predicted sample `index`, and the
    number of predicted `steps`.
    """

    episode: int
    index: int
    steps: int


def rollout_starts(episodes: Sequence[Episode], history: int, every: int,
                   steps: int) -> list[Start]:
    """Starts every `every` samples from the first warm start on, each rolled `steps` steps.

    An episode shorter than H + steps gets one start, rolled to its end.
    """
    if every < 1 or steps < 1:
        raise ValueError(f"rollout starts need every >= 1 and steps >= 1, got {every}, {steps}")
    out = []
    for i, ep in enumerate(episodes):
        if ep.length < history + 1:
            continue
        if ep.length < history + steps:
            out.append(Start(i, history, ep.length - history))
            continue
        out += [Start(i, s, steps) for s in range(history, ep.length - steps + 1, every)]
    return out


def check_settings(settings: Mapping[str, Any]) -> dict[str, Any]:
    """``evaluation.multi_start`` checked before any work; returns it."""
    ms = settings.get("multi_start")
    if not isinstance(ms, Mapping):
        raise UserError("evaluation.multi_start is missing; see conf/evaluation/default.yaml "
                        "for its keys (enabled, start_every_s, horizon_s, batch_starts)")
    for key in ("start_every_s", "horizon_s"):
        v = ms.get(key)
        if isinstance(v, bool) or not isinstance(v, int | float) or not v > 0:
            raise UserError(f"evaluation.multi_start.{key}={v!r}: a positive number [s]")
    b = ms.get("batch_starts")
    if isinstance(b, bool) or not isinstance(b, int) or b < 1:
        raise UserError(f"evaluation.multi_start.batch_starts={b!r}: a positive integer")
    if not isinstance(ms.get("enabled"), bool):
        raise UserError(f"evaluation.multi_start.enabled={ms.get('enabled')!r}: true or false")
    return dict(ms)


def subset_starts(episodes: Sequence[Episode], history: int, dt: float,
                  settings: Mapping[str, Any]) -> list[Start]:
    """The multi-start grid of `rollout_starts` from ``evaluation.multi_start``."""
    ms = settings["multi_start"]
    return rollout_starts(episodes, history, max(1, round(float(ms["start_every_s"]) / dt)),
                          round(float(ms["horizon_s"]) / dt))


def start_batches(starts: Sequence[Start], batch: int) -> list[list[int]]:
    """Start indices in batches of equal steps, at most `batch` starts each."""
    by_steps: dict[int, list[int]] = {}
    for j, s in enumerate(starts):
        by_steps.setdefault(s.steps, []).append(j)
    return [idx[a:a + batch] for _, idx in sorted(by_steps.items())
            for a in range(0, len(idx), batch)]


def start_inputs(episodes: Sequence[Episode], starts: Sequence[Start], history: int,
                 device: torch.device, given: Sequence[tuple[np.ndarray, np.ndarray]]
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, np.ndarray]:
    """Warm starts, the record of controls and wind, and the true states of equal-step starts.

    `given`: each episode's (states, wind) as the network reads them (`episodes_given`); the
    true states are the clean record whatever the network reads.
    """
    n = starts[0].steps
    def cut(arrays: Sequence[np.ndarray], a: int, b: int) -> np.ndarray:
        return np.stack([arrays[s.episode][s.index + a:s.index + b] for s in starts])
    t = lambda x: torch.from_numpy(x).float().to(device)  # noqa: E731
    return (t(cut([g[0] for g in given], -history, 0)),
            t(cut([e.controls for e in episodes], -history, n - 1)),
            t(cut([g[1] for g in given], -history, n - 1)),
            cut([e.states for e in episodes], 0, n).astype(np.float64))


def episodes_given(episodes: Sequence[Episode], inputs: InputModes | None, seed: int
                   ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each episode's (states, wind) in `inputs` (None: clean states, true wind).

    `ustar.data.inputs.episode_inputs` per episode; `seed`: the dataset's (its manifest's),
    for the estimated wind. In the clean default these are the episode's own arrays.
    """
    return [episode_inputs(e, inputs or InputModes(), seed) for e in episodes]


def cut_diverged(pred: np.ndarray, truth: np.ndarray, limits: Mapping[str, float]) -> np.ndarray:
    """NaN from each trajectory's first diverged step on (SPEC §4). pred (..., n, 12)."""
    bad = np.logical_or.accumulate(diverged_mask(pred, truth, dict(limits)), axis=-1)
    return np.where(bad[..., None], np.nan, pred)


@torch.no_grad()
def deterministic_rollouts(net: Predictor, episodes: Sequence[Episode], starts: list[Start],
                           history: int, limits: Mapping[str, float], batch_starts: int,
                           device: torch.device, inputs: InputModes | None = None,
                           seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The mean rollout from every start, NaN after divergence, and the truth (B, n, 12).

    Starts of equal length go through the model `batch_starts` at a time. `inputs`: what the
    warm starts and the wind hold (`ustar.data.inputs`; None: clean states, true wind), as
    in the whole-episode rollouts; `seed` the dataset's.
    """
    n_max = max(s.steps for s in starts)
    pred = np.full((len(starts), n_max, len(STATE_NAMES)), np.nan)
    truth = pred.copy()
    given = episodes_given(episodes, inputs, seed)
    for idx in start_batches(starts, batch_starts):
        group = [starts[j] for j in idx]
        s, c, w, tr = start_inputs(episodes, group, history, device, given)
        n = group[0].steps
        mean = rollout(net, s, c, w, n)["mean"].double().cpu().numpy()
        pred[idx, :n] = cut_diverged(mean, tr, limits)
        truth[idx, :n] = tr
    return pred, truth


def nan_rmse(err: np.ndarray, axis: Any = None) -> np.ndarray:
    """RMSE ignoring NaN (diverged or padded samples); NaN where nothing is left."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.sqrt(np.nanmean(err**2, axis=axis))


@dataclass
class Curves:
    """Per-step curves of trajectories (n_max,): `inst`, `cum`, `pos` and `alive`.

    Instantaneous all-state RMSE `inst`, RMSE over [0, t] `cum`, per-axis position RMSE `pos`
    [m] and trajectories scored `alive`.
    """

    inst: np.ndarray
    cum: np.ndarray
    pos: np.ndarray
    alive: np.ndarray


def _padded(arrays: Sequence[np.ndarray]) -> np.ndarray:
    """(T_i, k) arrays NaN-padded to the longest and stacked: (E, n_max, k)."""
    n_max = max(len(a) for a in arrays)
    return np.stack([np.concatenate([a, np.full((n_max - len(a), a.shape[1]), np.nan)])
                     for a in arrays])


def horizon_curves(z_err: Sequence[np.ndarray], pos_err: Sequence[np.ndarray]) -> Curves:
    """The per-step curves of trajectories' normalised errors and position errors.

    Normalised errors (T_i, 12) and position errors (T_i, 3) [m]; each step pools the
    trajectories that reach it, NaN (diverged) ignored.
    """
    zr = _padded(z_err)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN steps
        sq = np.nanmean(zr**2, axis=(0, 2))  # (n_max,)
        inst = np.sqrt(sq)
        cum = np.sqrt(np.nancumsum(sq) / np.cumsum(np.isfinite(sq)).clip(min=1))
        pos = nan_rmse(_padded(pos_err), axis=(0, 2))
        alive = np.isfinite(zr).all(axis=2).sum(axis=0)
    return Curves(inst, cum, pos, alive)


def position_norms(pos_err: Sequence[np.ndarray]) -> tuple[float, float]:
    """Euclidean position error [m]: RMS over every scored sample and mean per-trajectory maximum.

    Its RMS over every scored sample, and the mean over trajectories of each trajectory's
    maximum (sqrt(3) x the per-axis RMS for isotropic errors). NaN (diverged) samples are left
    out; a trajectory with none left, too.
    """
    dist = [np.linalg.norm(p, axis=1) for p in pos_err]
    flat = np.concatenate(dist)
    peaks = [float(np.nanmax(d)) for d in dist if np.isfinite(d).any()]
    return float(nan_rmse(flat)), float(np.mean(peaks)) if peaks else math.nan


def trajectory_metrics(p: str, z_err: Sequence[np.ndarray], pos_err: Sequence[np.ndarray],
                       dt: float, horizons_s: Sequence[float], count: str
                       ) -> tuple[dict[str, float], Curves]:
    """Horizon and position metrics of trajectories, keys prefixed `p`.

    ``rollout_rmse`` (all steps), ``rollout_pos_rmse_m`` (per-axis RMS),
    ``rollout_pos_euclid_rms_m`` and ``rollout_pos_euclid_max_m`` (`position_norms`),
    ``rollout_err@<h>s`` (all-state RMSE at step h), ``rollout_rmse@<h>s`` (over [0, h])
    and ``<count>@<h>s`` (trajectories scored at h), for the horizons the trajectories reach.
    """
    m: dict[str, float] = {}
    m[f"{p}rollout_pos_rmse_m"] = float(nan_rmse(np.concatenate(pos_err)))
    m[f"{p}rollout_pos_euclid_rms_m"], m[f"{p}rollout_pos_euclid_max_m"] = \
        position_norms(pos_err)
    m[f"{p}rollout_rmse"] = float(nan_rmse(np.concatenate(z_err)))
    curves = horizon_curves(z_err, pos_err)
    for h in horizons_s:
        n = round(h / dt)
        if n <= len(curves.inst):
            key = f"{float(h):g}s"
            m[f"{p}rollout_err@{key}"] = float(curves.inst[n - 1])
            m[f"{p}rollout_rmse@{key}"] = float(curves.cum[n - 1])
            # horizon metrics pool the trajectories not diverged by then: say how many
            m[f"{p}{count}@{key}"] = float(curves.alive[n - 1])
    return m, curves


def multistart_metrics(p: str, pred: np.ndarray, truth: np.ndarray, starts: Sequence[Start],
                       state_std: np.ndarray, dt: float, horizons_s: Sequence[float]
                       ) -> tuple[dict[str, float], dict[int, dict[str, float]]]:
    """Metrics of multi-start rollouts (B, n, 12) (NaN after divergence), pooled and per episode.

    Keys ``<p>ms_<trajectory_metrics key>`` (counts ``ms_rollout_starts@<h>s``) plus
    ``ms_starts`` and ``ms_diverged_starts``, and the same per episode index (pooled over that
    episode's starts; keys without `p`, for per_episode.csv).
    """
    def errors(js: Sequence[int]) -> tuple[list[np.ndarray], list[np.ndarray]]:
        z, pos = [], []
        for j in js:
            n = starts[j].steps
            z.append((pred[j, :n] - truth[j, :n]) / state_std)
            pos.append(pred[j, :n, POSITION_SLICE] - truth[j, :n, POSITION_SLICE])
        return z, pos

    diverged = ~np.isfinite(pred[:, :, 0])
    steps = np.array([s.steps for s in starts])
    gone = diverged[np.arange(len(starts)), steps - 1]
    m, _ = trajectory_metrics(f"{p}ms_", *errors(range(len(starts))), dt, horizons_s,
                              "rollout_starts")
    m[f"{p}ms_starts"] = float(len(starts))
    m[f"{p}ms_diverged_starts"] = float(gone.sum())
    per_episode: dict[int, dict[str, float]] = {}
    for e in sorted({s.episode for s in starts}):
        js = [j for j, s in enumerate(starts) if s.episode == e]
        per_episode[e], _ = trajectory_metrics("ms_", *errors(js), dt, horizons_s,
                                               "rollout_starts")
    return m, per_episode
