"""Evaluate one predictor on episodes: every metric of SPEC §4 (docs/evaluation.md).

`evaluate_subset` runs the one-step protocol (clean history, all windows), the recursive
rollout (all episodes of the subset as one batch, warm start of H clean samples), the
derivative-consistency, high-maneuver, uncertainty and gate analyses, and returns flat
metrics plus the arrays the figures and CSV files need.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import Tensor

from ustar.channels import UNCERTAINTY_GROUPS
from ustar.data.episodes import Episode
from ustar.data.inputs import InputModes, episode_inputs
from ustar.data.windows import WindowDataset
from ustar.eval.calibration import OneStepCalibration
from ustar.eval.maneuver import maneuver_score, segments
from ustar.eval.multistart import (
    deterministic_rollouts,
    diverged_mask,
    multistart_metrics,
    subset_starts,
    trajectory_metrics,
)
from ustar.eval.multistart import nan_rmse as _nan_rmse
from ustar.eval.stats import spearman
from ustar.metrics import regression_metrics, z_scored
from ustar.metrics.collection import coverage_key
from ustar.metrics.derivatives import state_derivatives
from ustar.metrics.functional import (
    calibration_error,
    coverage_curve,
    gaussian_nll,
    mpiw,
    nominal_levels,
    picp,
)
from ustar.models.predictor import NextStatePredictor
from ustar.models.rollout import rollout
from ustar.types import (
    DYNAMIC,
    DYNAMIC_DIM,
    JSB_POSITION_NAMES,
    POSITION_SLICE,
    STATE_GROUPS,
    STATE_NAMES,
    Window,
)


@dataclass
class EpisodeResult:
    """Per-episode arrays (physical units) for figures and CSV rows.

    Shapes: t (T,); truth (T, 12); one_step (T, 12) NaN for the first H samples;
    one_step_std like one_step or None; rollout (T, 12) with the warm start = truth and NaN
    after divergence; gate (T, 6) or None; score (T,).
    """

    episode: Episode
    one_step: np.ndarray
    one_step_std: np.ndarray | None
    rollout: np.ndarray
    diverged_at: int | None
    gate: np.ndarray | None
    score: np.ndarray
    segments: list[tuple[int, int]]
    row: dict[str, Any] = field(default_factory=dict)


@dataclass
class SubsetResult:
    """Flat metrics (``<subset>/...``), per-horizon rows, segment rows, per-episode results."""

    metrics: dict[str, float]
    horizons: list[dict[str, Any]]
    segment_rows: list[dict[str, Any]]
    episodes: list[EpisodeResult]
    coverage: tuple[np.ndarray, np.ndarray] | None = None
    #: observed coverage per uncertainty group at the nominal levels of `coverage`:
    #: ``{"raw": {group: (L,)}, "calibrated": {group: (L,)}}`` ("calibrated" only if fitted)
    reliability: dict[str, dict[str, np.ndarray]] | None = None


@torch.no_grad()
def one_step_predictions(net: NextStatePredictor, episodes: Sequence[Episode], history: int,
                         batch_size: int, inputs: InputModes | None = None,
                         seed: int = 0) -> dict[str, np.ndarray]:
    """One-step predictions of every window, in episode then time order.

    The history holds `inputs` (`ustar.data.inputs`; None: clean states and true wind; `seed`
    the dataset's) and the targets are the clean states.

    Returns arrays with one row per window: ``mean`` (N, 12), ``std`` (N, 12) if any,
    ``target`` (N, 12), ``x`` (N, 12) the current input state, ``wind`` (N, 3) the current
    input wind,
    and gated models' ``gate``, ``physics``, ``residual``, ``physics_raw`` (N, 6).

    Computed in float64 (windows and a float64 copy of `net`): in float32 a position of
    2 km or a heading of 6 rad alone rounds by up to 6e-5 m and 2.4e-7 rad, the size of a
    physics-based model's whole one-step position and heading error, so those scores (and
    the derivative ones built on them) would measure the rounding, not the model.
    """
    data = WindowDataset(episodes, history, 1, inputs=inputs, seed=seed, dtype=torch.float64)
    net = copy.deepcopy(net).double()
    device = net.norm.state_mean.device  # the windows go where the weights are
    out: dict[str, list[Tensor]] = {}
    for start in range(0, len(data), batch_size):
        batch = data.__getitems__(list(range(start, min(start + batch_size, len(data)))))
        pred = net(batch.states.to(device), batch.controls.to(device), batch.wind.to(device))
        parts = {"mean": pred.mean, "target": batch.future[:, 0], "x": batch.states[:, -1],
                 "wind": batch.wind[:, -1], **pred.extras}
        if pred.std is not None:
            parts["std"] = pred.std
        for k, v in parts.items():
            out.setdefault(k, []).append(v.double().cpu())
    return {k: torch.cat(v).numpy() for k, v in out.items()}


@torch.no_grad()
def rollout_episodes(net: NextStatePredictor, episodes: Sequence[Episode],
                     history: int, inputs: InputModes | None = None,
                     seed: int = 0) -> list[np.ndarray]:
    """Recursive rollout of each episode to its end, equal lengths batched together.

    The warm start and the wind record are the `inputs` (`ustar.data.inputs`: in observed
    mode the first H observed, held samples, then the model's own predictions; the input
    wind throughout). Returns one (T, 12) array per episode: the warm start (first H
    samples) is the clean record, the rest predicted.
    """
    results: list[np.ndarray | None] = [None] * len(episodes)
    lengths = sorted({e.length for e in episodes})
    for length in lengths:
        idx = [i for i, e in enumerate(episodes) if e.length == length]
        given = [episode_inputs(episodes[i], inputs or InputModes(), seed) for i in idx]
        states = torch.from_numpy(np.stack([s for s, _ in given])).float()
        controls = torch.from_numpy(np.stack([episodes[i].controls for i in idx])).float()
        wind = torch.from_numpy(np.stack([w for _, w in given])).float()
        steps = length - history
        out = rollout(net, states[:, :history], controls, wind, steps)["mean"].double().numpy()
        for j, i in enumerate(idx):
            results[i] = np.concatenate([episodes[i].states[:history], out[j]])
    return [r for r in results if r is not None]


def _group_rmse(err: np.ndarray, prefix: str) -> dict[str, float]:
    """RMSE per physical group and per state of errors (N, 12) (NaNs ignored)."""
    out = {f"{prefix}rmse_{g}": float(_nan_rmse(err[:, list(idx)]))
           for g, idx in STATE_GROUPS.items()}
    out.update({f"{prefix}rmse_{n}": float(_nan_rmse(err[:, i]))
                for i, n in enumerate(STATE_NAMES)})
    return out


def evaluate_subset(net: NextStatePredictor, name: str, episodes: Sequence[Episode],
                    history: int, settings: dict[str, Any],
                    calibration: OneStepCalibration | None = None,
                    inputs: InputModes | None = None, seed: int = 0,
                    progress: Callable[[str], None] | None = None) -> SubsetResult:
    """All metrics of one subset; see the module docstring. Keys start with ``<name>/``.

    `calibration` (fitted on val, `ustar.eval.calibration`) adds the calibrated one-step
    uncertainty keys (``..._cal``). `inputs`: what the one-step windows and the rollouts'
    warm starts and wind hold (None: clean states, true wind); `seed` the dataset's.
    `progress` is called with each finished phase: ``one-step``, ``rollouts``,
    ``multi-start`` (`evaluate_run`'s progress bar).
    """
    done = progress or (lambda phase: None)
    net.eval()
    norm = net.norm.statistics()
    state_mean, state_std = norm.state_mean.double().numpy(), norm.state_std.double().numpy()
    p = f"{name}/"
    pred = one_step_predictions(net, episodes, history, int(settings["batch_size"]),
                                inputs, seed)
    m, coverage, reliability = one_step_metrics(pred, state_mean, state_std,
                                                settings["uncertainty"], p, calibration)
    split = _split_by_episode(pred, episodes, history)
    m.update(derivative_metrics(split["mean"], split["target"], net.dt, p))
    done("one-step")
    rolls = rollout_episodes(net, episodes, history, inputs, seed)
    results, rolled = [], []
    segment_rows: list[dict[str, Any]] = []
    for i, (ep, roll) in enumerate(zip(episodes, rolls)):
        r = score_rollout(ep, roll, history, state_std, settings["divergence"])
        score, segs, rows = maneuver_rows(name, ep, r.rollout, history, state_std,
                                          net.dt, settings["maneuver"])
        segment_rows += rows
        results.append(_episode_result(name, ep, r, score, segs, split, i, history,
                                       state_std, net.dt))
        rolled.append(r)
    rollout_m, horizons = rollout_metrics(name, rolled, net.dt, settings["horizons_s"])
    m.update(rollout_m)
    for r, roll in zip(results, rolled):  # per-episode horizon values (episode bootstrap)
        one, _ = trajectory_metrics("", [roll.z_err], [roll.pos_err], net.dt,
                                    settings["horizons_s"], "rollout_episodes")
        r.row.update({k: v for k, v in one.items()
                      if k not in r.row and not k.startswith("rollout_episodes@")})
    if "std" in pred:
        coverage_rows(results, split, state_std, settings["uncertainty"], calibration)
    done("rollouts")
    ms_m, ms_rows = multistart_subset(net, name, episodes, history, state_std, settings,
                                      inputs, seed)
    done("multi-start" if (settings.get("multi_start") or {}).get("enabled") else
         "multi-start (off)")
    m.update(ms_m)
    for i, row in ms_rows.items():
        results[i].row.update({k: v for k, v in row.items()
                               if not k.startswith("ms_rollout_starts@")})
    m.update(maneuver_metrics(segment_rows, settings["maneuver"]["fast_states"], p))
    if "gate" in pred:  # gated models
        m.update(gate_statistics(pred, net.dt, p))
    return SubsetResult(m, horizons, segment_rows, results, coverage, reliability)


def multistart_subset(net: NextStatePredictor, name: str, episodes: Sequence[Episode],
                      history: int, state_std: np.ndarray, settings: dict[str, Any],
                      inputs: InputModes | None = None, seed: int = 0
                      ) -> tuple[dict[str, float], dict[int, dict[str, float]]]:
    """Deterministic multi-start rollouts (``evaluation.multi_start``): metrics, per-episode rows.

    The subset's ``<name>/ms_...`` metrics and per-episode rows (`ustar.eval.multistart`); none
    when disabled or no episode holds a start. `inputs` and `seed` as in `rollout_episodes`.
    """
    ms = settings.get("multi_start") or {}
    if not ms.get("enabled", False):
        return {}, {}
    starts = subset_starts(episodes, history, net.dt, settings)
    if not starts:
        return {}, {}
    device = net.norm.state_mean.device
    pred, truth = deterministic_rollouts(net, episodes, starts, history,
                                         settings["divergence"], int(ms["batch_starts"]),
                                         device, inputs, seed)
    return multistart_metrics(f"{name}/", pred, truth, starts, state_std, net.dt,
                              settings["horizons_s"])


#: every state pooled (no key suffix), then each uncertainty group (``/<group>``)
POOLED_AND_GROUPS: tuple[tuple[str, slice], ...] = (("", slice(None)),
                                                    *UNCERTAINTY_GROUPS.items())


def raw_and_calibrated(calibration: OneStepCalibration | None
                       ) -> list[tuple[str, OneStepCalibration | None]]:
    """(key suffix, calibration) of the raw intervals and, if fitted, the calibrated ones."""
    return [("", None), *([("_cal", calibration)] if calibration is not None else [])]


def coverage_rows(results: Sequence[EpisodeResult], split: dict[str, list[np.ndarray]],
                  state_std: np.ndarray, unc: dict[str, Any],
                  calibration: OneStepCalibration | None = None) -> None:
    """Each episode's one-step PICP at every ``picp_coverages`` level, raw and calibrated.

    The ``picp<c>[_cal][/<group>]`` columns of per_episode.csv (the keys of
    `group_uncertainty`, `UNCERTAINTY_GROUPS`); pooled over the subset's windows they give
    the subset's keys, and the aggregate's episode bootstrap resamples them.
    """
    for i, r in enumerate(results):
        err = torch.from_numpy(split["err"][i] / state_std)
        std = torch.from_numpy(split["std"][i] / state_std)
        zero = torch.zeros_like(err)
        for suffix, cal in raw_and_calibrated(calibration):
            for c in unc["picp_coverages"]:
                # the calibrated sigma: the raw one times the val-fitted factor per state
                s = std if cal is None else std * torch.from_numpy(cal.factor(c))
                for g, idx in POOLED_AND_GROUPS:
                    key = f"picp{coverage_key(c)}{suffix}{f'/{g}' if g else ''}"
                    r.row[key] = float(picp(err[:, idx], s[:, idx], zero[:, idx], c))


def one_step_metrics(pred: dict[str, np.ndarray], state_mean: np.ndarray,
                     state_std: np.ndarray, unc: dict[str, Any], p: str,
                     calibration: OneStepCalibration | None = None
                     ) -> tuple[dict[str, float], tuple[np.ndarray, np.ndarray] | None,
                                dict[str, dict[str, np.ndarray]] | None]:
    """One-step metrics of every window, the reliability curve and its per-group curves.

    The metrics are z-scored and grouped RMSE and uncertainty; the reliability curve (nominal,
    observed) is that of probabilistic models, with their per-group curves raw and calibrated
    (`group_uncertainty`).
    """
    m: dict[str, float] = {}
    levels = nominal_levels(**unc["calibration_levels"])
    metrics = regression_metrics(p, "std" in pred, picp_coverages=unc["picp_coverages"],
                                 mpiw_coverage=unc["mpiw_coverage"], calibration_levels=levels)
    t = torch.from_numpy
    z_mean, z_std, z_target = z_scored(t(pred["mean"]), t(pred["std"]) if "std" in pred else None,
                                       t(pred["target"]), t(state_mean), t(state_std))
    metrics.update(preds=z_mean, std=z_std, target=z_target)
    for k, v in metrics.compute().items():
        m[k.replace(f"{p}rmse", f"{p}one_step_rmse")] = float(v)
    m.update(_group_rmse(pred["mean"] - pred["target"], p))
    coverage = reliability = None
    if z_std is not None:
        nominal, observed = coverage_curve(z_mean, z_std, z_target, levels)
        coverage = (nominal.numpy(), observed.numpy())
        zc = float(torch.distributions.Normal(0, 1).icdf(
            torch.tensor(0.5 + unc["mpiw_coverage"] / 2)))
        width = 2 * zc * pred["std"]
        for g, idx in STATE_GROUPS.items():
            m[f"{p}mpiw95_{g}"] = float(width[:, list(idx)].mean())
        group_m, reliability = group_uncertainty(pred, (z_mean, z_std, z_target), unc, levels,
                                                 p, calibration)
        m.update(group_m)
    return m, coverage, reliability


def group_uncertainty(pred: dict[str, np.ndarray], z: tuple[Tensor, Tensor, Tensor],
                      unc: dict[str, Any], levels: Sequence[float], p: str,
                      calibration: OneStepCalibration | None
                      ) -> tuple[dict[str, float], dict[str, dict[str, np.ndarray]]]:
    """Uncertainty metrics per group (`UNCERTAINTY_GROUPS`), raw and calibrated (SPEC §6).

    Keys, each raw and with ``_cal`` (the calibrated sigma of `calibration`; the pooled raw
    keys come from the metric collection): ``picp<c>`` per `picp_coverages`, ``mpiw<c>``
    [norm.], ``calibration_error`` and ``nll``, pooled (normalised NLL) and per group as
    ``<key>/<group>`` (NLL per group in physical units: log densities of m/s, rad/s, rad,
    m). Returns them and the per-group reliability curves at `levels`.
    """
    z_mean, z_std, z_target = z
    phys = tuple(torch.from_numpy(pred[k]) for k in ("mean", "std", "target"))
    width_level = float(unc["mpiw_coverage"])
    m: dict[str, float] = {}
    curves: dict[str, dict[str, np.ndarray]] = {}
    for suffix, cal in raw_and_calibrated(calibration):
        def factor(level: float, idx: slice, cal: OneStepCalibration | None = cal
                   ) -> Tensor | float:
            """Multiplier of the raw sigma at `level` for the states `idx` (1: raw)."""
            return 1.0 if cal is None else torch.from_numpy(cal.factor(level)[idx])

        curves["raw" if cal is None else "calibrated"] = curve = {}
        for g, idx in POOLED_AND_GROUPS:
            if cal is None and not g:
                continue  # the raw pooled keys: the metric collection's, unchanged
            key = f"/{g}" if g else ""
            zm, zs, zt = z_mean[:, idx], z_std[:, idx], z_target[:, idx]
            for c in unc["picp_coverages"]:
                m[f"{p}picp{coverage_key(c)}{suffix}{key}"] = float(
                    picp(zm, zs * factor(c, idx), zt, c))
            m[f"{p}mpiw{coverage_key(width_level)}{suffix}{key}"] = float(
                mpiw(zs * factor(width_level, idx), width_level))
            f = None if cal is None else torch.from_numpy(cal.factors(levels)[:, idx])
            m[f"{p}calibration_error{suffix}{key}"] = float(
                calibration_error(zm, zs, zt, levels, factors=f))
            nll_args = (zm, zs, zt) if not g else tuple(a[:, idx] for a in phys)
            m[f"{p}nll{suffix}{key}"] = float(gaussian_nll(
                nll_args[0], nll_args[1] * factor(width_level, idx), nll_args[2]))
            if g:
                curve[g] = coverage_curve(zm, zs, zt, levels, factors=f)[1].numpy()
    return m, curves


def _split_by_episode(pred: dict[str, np.ndarray], episodes: Sequence[Episode],
                      history: int) -> dict[str, list[np.ndarray]]:
    """The window rows of `pred` back into episodes (once, not per episode); adds ``err``."""
    bounds = np.cumsum([0, *[e.length - history for e in episodes]])
    per_ep = lambda a: [a[s:e] for s, e in zip(bounds[:-1], bounds[1:])]  # noqa: E731
    split = {k: per_ep(v) for k, v in pred.items()}
    split["err"] = per_ep(pred["mean"] - pred["target"])
    return split


def derivative_metrics(means: Sequence[np.ndarray], targets: Sequence[np.ndarray], dt: float,
                       p: str) -> dict[str, float]:
    """Derivative consistency: FD of each episode's one-step sequence vs FD of the clean one.

    RMSE per physical group.
    """
    d_err = np.concatenate([state_derivatives(mean, dt) - state_derivatives(truth, dt)
                            for mean, truth in zip(means, targets)])
    return {f"{p}deriv_rmse_{g.split('_')[0]}": float(_nan_rmse(d_err[:, list(idx)]))
            for g, idx in STATE_GROUPS.items()}


@dataclass
class RolloutErrors:
    """One episode's rollout, NaN from its divergence on, and its errors after the warm start.

    Shapes: rollout (T, 12); z_err (T-H, 12) in state-std units; pos_err, pos_err_jsb,
    ref_gap (T-H, 3) [m] (the JSBSim ones None where the episode has no JSBSim position).
    """

    rollout: np.ndarray
    diverged_at: int | None
    z_err: np.ndarray
    pos_err: np.ndarray
    pos_err_jsb: np.ndarray | None
    ref_gap: np.ndarray | None


def score_rollout(ep: Episode, roll: np.ndarray, history: int, state_std: np.ndarray,
                  limits: dict[str, float]) -> RolloutErrors:
    """Cut a rollout at its first diverged sample (SPEC §4) and take its errors."""
    bad = diverged_mask(roll, ep.states, limits)
    bad[:history] = False
    first_bad = int(np.argmax(bad)) if bad.any() else None
    roll = roll.copy()
    if first_bad is not None:
        roll[first_bad:] = np.nan
    steps = slice(history, None)
    pos = roll[steps, POSITION_SLICE]
    jsb_err = gap = None
    if all(c in ep.extra for c in JSB_POSITION_NAMES):
        jsb = np.stack([ep.extra[c] for c in JSB_POSITION_NAMES], axis=1)[steps]
        jsb_err, gap = pos - jsb, ep.states[steps, POSITION_SLICE] - jsb
    return RolloutErrors(roll, first_bad, (roll[steps] - ep.states[steps]) / state_std,
                         pos - ep.states[steps, POSITION_SLICE], jsb_err, gap)


def maneuver_rows(name: str, ep: Episode, roll: np.ndarray, history: int,
                  state_std: np.ndarray, dt: float, mcfg: dict[str, Any]
                  ) -> tuple[np.ndarray, list[tuple[int, int]], list[dict[str, Any]]]:
    """The episode's maneuver score, its high-maneuver segments and a rollout RMSE row per segment.

    One row per segment with the rollout's fast-state RMSE there.
    """
    fast = [STATE_NAMES.index(s) for s in mcfg["fast_states"]]
    score = maneuver_score(ep.states, dt, rate_scale_radps=mcfg["rate_scale_radps"],
                           accel_scale_mps2=mcfg["accel_scale_mps2"],
                           rate_weight=mcfg["rate_weight"])
    segs = segments(score, ep.t, history, quantile=mcfg["quantile"],
                    merge_gap_s=mcfg["merge_gap_s"], min_duration_s=mcfg["min_duration_s"])
    rows = []
    for a, b in segs:
        e_seg = roll[a:b] - ep.states[a:b]
        row = {"subset": name, "episode": ep.id, "start_s": float(ep.t[a]),
               "stop_s": float(ep.t[b - 1]), "samples": b - a,
               "mean_score": float(score[a:b].mean()),
               "fast_state_rmse": float(_nan_rmse(e_seg[:, fast] / state_std[fast]))}
        row.update({f"rmse_{STATE_NAMES[j]}": float(_nan_rmse(e_seg[:, j])) for j in fast})
        rows.append(row)
    return score, segs, rows


def _episode_result(name: str, ep: Episode, r: RolloutErrors, score: np.ndarray,
                    segs: list[tuple[int, int]], split: dict[str, list[np.ndarray]], i: int,
                    history: int, state_std: np.ndarray, dt: float) -> EpisodeResult:
    """Episode `i`'s arrays on its own time axis (NaN before the history) and its CSV row."""
    def padded(key: str, width: int) -> np.ndarray | None:
        if key not in split:
            return None
        out = np.full((ep.length, width), np.nan)
        out[history:] = split[key][i]
        return out

    n20 = round(20 / dt)  # a rollout shorter than 20 s (a real-flight segment) has no 20 s score
    row = {
        "subset": name, "episode": ep.id,
        "one_step_rmse": float(_nan_rmse(split["err"][i] / state_std)),
        "rollout_pos_rmse_m": float(_nan_rmse(r.pos_err)),
        "rollout_rmse@20s": float(_nan_rmse(r.z_err[:n20])) if len(r.z_err) >= n20 else math.nan,
        "diverged_at_s": None if r.diverged_at is None else float(ep.t[r.diverged_at]),
        "maneuver_segments": len(segs),
    }
    one = padded("mean", ep.states.shape[1])
    assert one is not None
    return EpisodeResult(ep, one, padded("std", ep.states.shape[1]), r.rollout, r.diverged_at,
                         padded("gate", DYNAMIC_DIM), score, segs, row)


def rollout_metrics(name: str, rolled: Sequence[RolloutErrors], dt: float,
                    horizons_s: Sequence[float]) -> tuple[dict[str, float], list[dict[str, Any]]]:
    """Pooled rollout metrics and the per-step horizon table.

    The metrics are `trajectory_metrics` (counts ``rollout_episodes@<h>s``); the table's rows
    are the ``horizons.csv`` rows.

    Episodes of unequal length (real flights) are NaN-padded: each horizon step pools the
    episodes that reach it, and says how many.
    """
    p = f"{name}/"
    m, c = trajectory_metrics(p, [r.z_err for r in rolled], [r.pos_err for r in rolled], dt,
                              horizons_s, "rollout_episodes")
    jsb = [r for r in rolled if r.pos_err_jsb is not None]
    if jsb:
        m[f"{p}rollout_pos_rmse_m_jsb"] = float(_nan_rmse(np.concatenate(
            [r.pos_err_jsb for r in jsb])))  # type: ignore[misc]
        m[f"{p}position_reference_gap_m"] = float(_nan_rmse(np.concatenate(
            [r.ref_gap for r in jsb])))  # type: ignore[misc]
    m[f"{p}diverged_episodes"] = float(sum(r.diverged_at is not None for r in rolled))
    horizons = [{"subset": name, "step": j + 1, "t_s": (j + 1) * dt, "rmse": float(c.inst[j]),
                 "rmse_cum": float(c.cum[j]), "pos_err_m": float(c.pos[j]),
                 "episodes": int(c.alive[j])} for j in range(len(c.inst))]
    return m, horizons


def maneuver_metrics(segment_rows: Sequence[dict[str, Any]], fast_states: Sequence[str],
                     p: str) -> dict[str, float]:
    """Segment counts and the fast-state rollout RMSE over the high-maneuver segments."""
    m: dict[str, float] = {}
    fast_rmse = [r["fast_state_rmse"] for r in segment_rows if math.isfinite(r["fast_state_rmse"])]
    m[f"{p}maneuver_segments"] = float(len(segment_rows))
    m[f"{p}maneuver_samples"] = float(sum(r["samples"] for r in segment_rows))
    m[f"{p}maneuver_seconds"] = float(sum(r["stop_s"] - r["start_s"] for r in segment_rows))
    m[f"{p}fast_state_rmse_mean"] = float(np.mean(fast_rmse)) if fast_rmse else math.nan
    m[f"{p}fast_state_rmse_sd"] = float(np.std(fast_rmse, ddof=1)) if len(fast_rmse) > 1 \
        else math.nan
    for s in fast_states:
        vals = [r[f"rmse_{s}"] for r in segment_rows]
        m[f"{p}maneuver_rmse_{s}"] = float(np.nanmean(vals)) if vals else math.nan
    return m


def gate_statistics(pred: dict[str, np.ndarray], dt: float, prefix: str) -> dict[str, float]:
    """Gate mean/SD/min, residual contribution, wind split and Spearman correlations.

    The raw physics mismatch of state i is ``|F_i - (d_{k+1,i} - d_{k,i}) / dt|``: the
    prior's step-averaged derivative against the recorded one-step derivative.
    """
    g = pred["gate"]
    out: dict[str, float] = {}
    wind_mag = np.linalg.norm(pred["wind"], axis=1)
    high = wind_mag > np.median(wind_mag)
    true_deriv = (pred["target"][:, DYNAMIC] - pred["x"][:, DYNAMIC]) / dt
    mismatch = np.abs(pred["physics_raw"] - true_deriv)
    phys, resid = np.abs(pred["physics"]).mean(0), np.abs(pred["residual"]).mean(0)
    for i, n in enumerate(STATE_NAMES[DYNAMIC]):
        out[f"{prefix}gate_mean_{n}"] = float(g[:, i].mean())
        out[f"{prefix}gate_sd_{n}"] = float(g[:, i].std(ddof=1)) if len(g) > 1 else math.nan
        out[f"{prefix}gate_min_{n}"] = float(g[:, i].min())
        out[f"{prefix}residual_fraction_{n}"] = float(resid[i] / (phys[i] + resid[i]))
        out[f"{prefix}gate_wind_change_{n}"] = float(g[high, i].mean() - g[~high, i].mean()) \
            if high.any() and (~high).any() else math.nan
        out[f"{prefix}gate_spearman_wind_{n}"] = spearman(g[:, i], wind_mag)[0]
        out[f"{prefix}gate_spearman_mismatch_{n}"] = spearman(g[:, i], mismatch[:, i])[0]
    return out


def median_ms(fn: Callable[[], Any], repeats: int = 20, warmup: int = 3) -> float:
    """Median wall time of `fn()` in milliseconds, after `warmup` untimed calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1000.0 * float(np.median(times))


@torch.no_grad()
def cost(net: NextStatePredictor, episodes: Sequence[Episode], history: int,
         settings: dict[str, Any], inputs: InputModes | None = None,
         seed: int = 0) -> dict[str, Any]:
    """Parameter count, one-step latency per batch size, rollout time per step (median).

    Timed on windows holding `inputs` (None: clean states, true wind).
    """
    net.eval()
    data = WindowDataset(episodes, history, 1, inputs=inputs, seed=seed)
    reps, warm = int(settings["repeats"]), int(settings["warmup"])
    out: dict[str, Any] = {"cost/params": float(sum(p.numel() for p in net.parameters()))}

    for bs in settings["batch_sizes"]:
        idx = [i % len(data) for i in range(int(bs))]
        batch = data.__getitems__(idx)
        def forward(b: Window = batch) -> Any:
            return net(b.states, b.controls, b.wind)

        out[f"cost/one_step_ms_b{bs}"] = median_ms(forward, reps, warm)
    steps = int(settings["rollout_steps"])
    ep = [e for e in episodes if e.length >= history + steps]
    states = torch.from_numpy(np.stack([e.states[:history] for e in ep])).float()
    controls = torch.from_numpy(np.stack([e.controls[: history + steps] for e in ep])).float()
    wind = torch.from_numpy(np.stack([e.wind[: history + steps] for e in ep])).float()
    out["cost/rollout_ms_per_step"] = median_ms(
        lambda: rollout(net, states, controls, wind, steps), reps, warm) / steps
    out["cost/rollout_batch"] = float(len(ep))
    out["cost/device"] = str(next(iter(net.norm.buffers())).device) + (
        f" ({torch.get_num_threads()} threads)")
    return out
