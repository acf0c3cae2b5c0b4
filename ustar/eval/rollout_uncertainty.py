"""Rollout uncertainty: interval scores of multi-start rollouts and their calibration.

Interval scores per horizon and group, and their horizon-dependent calibration, fitted on val
rollouts only (docs/uncertainty.md).

Its starts are the multi-start grid of `ustar.eval.multistart` (``evaluation.multi_start``:
a start every ``start_every_s`` after the first warm start, each rolled ``horizon_s``; an
episode too short for that gets one start, rolled to its end). A predictive
*distribution* of the rollout is given as its moments at every step, ``center`` and
``std`` (B, n, 12): from trajectory sampling (`sampled_moments`, the particles of the
Gaussian head) or from a seed ensemble (`ustar.eval.ensemble`). Its central interval at
coverage c is ``center ± z_c · s · std``, with s = 1 raw and s = the fitted scale calibrated.

Scored at each horizon h of ``evaluation.horizons_s`` (the state h seconds after the start),
pooled over the starts that reach h and the states of a group:
``rollout_picp95@<h>s/<group>`` (the share of true states inside), ``rollout_mpiw95@...``
(the mean width) and ``rollout_is95@...`` (the interval score of Gneiting & Raftery 2007:
width + (2/alpha) x the distance by which the truth falls outside; lower is better), in
physical units per group; the ``dynamic`` group mixes m/s and rad/s, so its widths and
scores are in normalised units (divided by the training state std).

Calibration (`fit_rollout_calibration`): per horizon and physical group (velocity, rates,
attitude, position; the dynamic group follows), the split-conformal scale s = the
ceil((n+1) c)-th smallest of |e| / (z_c · std) over the n = starts x states of the group's
val rollouts, so that the scaled interval covers c of them. Pooling the group's three states
triples n (8 val episodes give only 32 starts at 5 s spacing, whose 95 % rank would be their
maximum); the price is that states of one group share their scale. Between the fitted
horizons (the fan chart draws every step) the scale is interpolated linearly in horizon
(`scale_at`).
"""

from __future__ import annotations

import logging
import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ustar.channels import STATE_NAMES, UNCERTAINTY_GROUPS, UNITS
from ustar.data.episodes import Episode, load_dataset
from ustar.data.inputs import InputModes
from ustar.errors import UserError
from ustar.eval.calibration import (
    DEFAULT_INPUTS,
    FIT_SUBSET,
    Calibration,
    CalibrationError,
    FittedOn,
    RunIdentity,
    load_calibration,
    run_inputs,
    save_calibration,
)
from ustar.eval.calibration import check_settings as check_calibration
from ustar.eval.multistart import (
    Start,
    cut_diverged,
    episodes_given,
    start_batches,
    start_inputs,
    subset_starts,
)
from ustar.eval.multistart import check_settings as check_starts
from ustar.metrics.functional import gaussian_z
from ustar.models.rollout import NoVarianceHeadError, Predictor, sample_rollout
from ustar.runs import check_own_data

log = logging.getLogger(__name__)

#: The disjoint groups the rollout calibration pools (the dynamic group is velocity + rates).
FIT_GROUPS = ("velocity", "rates", "attitude", "position")
#: The rollout calibration's format (the ``rollout`` part of RUN_DIR/calibration.json).
ROLLOUT_CALIBRATION_VERSION = 1
METHOD = "conformal_scale"


class RolloutCalibrationError(UserError):
    """A stored rollout calibration that does not fit this evaluation."""


@dataclass
class Moments:
    """A rollout's predictive distribution per start and step (physical units).

    Shapes: center, std, truth (B, n, 12), NaN after a start's last step (or where every
    particle diverged); diverged (B, n) the share of a start's particles diverged by then;
    parts: named components of `std` scored on their own (the ensemble's ``epistemic`` and
    ``aleatoric`` std), each (B, n, 12).
    """

    starts: list[Start]
    center: np.ndarray
    std: np.ndarray
    truth: np.ndarray
    diverged: np.ndarray
    parts: dict[str, np.ndarray] = field(default_factory=dict)


def horizon_steps(horizons_s: Sequence[float], dt: float) -> dict[str, int]:
    """Horizon label (``"0.5s"``, as in ``rollout_err@0.5s``) -> step count."""
    return {f"{float(h):g}s": round(float(h) / dt) for h in horizons_s}


def _empty(starts: list[Start]) -> Moments:
    n = max(s.steps for s in starts)
    nan = np.full((len(starts), n, len(STATE_NAMES)), np.nan)
    return Moments(starts, nan.copy(), nan.copy(), nan.copy(), np.zeros((len(starts), n)))


def subset_generator(seed: int, subset: str, device: torch.device) -> torch.Generator:
    """The generator of one subset's draws, from (seed, subset name).

    The same draws whichever other subsets are evaluated, and in whatever order.
    """
    words = np.random.SeedSequence([int(seed), *subset.encode()]).generate_state(2)
    g = torch.Generator(device=device)
    g.manual_seed(int(words[0]) << 32 | int(words[1]))
    return g


@torch.no_grad()
def sampled_moments(net: Predictor, episodes: Sequence[Episode], starts: list[Start],
                    history: int, particles: int, generator: torch.Generator,
                    limits: Mapping[str, float], batch_starts: int,
                    device: torch.device, inputs: InputModes | None = None,
                    seed: int = 0) -> Moments:
    """Trajectory sampling from every start: the particles' mean and std (ddof 1) per step.

    A particle is cut at its divergence (SPEC §4 limits) and leaves the moments from then
    on; `diverged` counts it. Starts are batched `batch_starts` at a time, times
    `particles` rows (the batch size changes which draw goes where, not their law).
    `inputs`: what the warm starts and the wind hold (None: clean states, true wind; as in
    `ustar.eval.multistart.deterministic_rollouts`), `seed` the dataset's.
    """
    out = _empty(starts)
    given = episodes_given(episodes, inputs, seed)
    for idx in start_batches(starts, batch_starts):
        group = [starts[j] for j in idx]
        s, c, w, truth = start_inputs(episodes, group, history, device, given)
        n = group[0].steps
        x = sample_rollout(net, s, c, w, n, particles, generator).double().cpu().numpy()
        x = cut_diverged(x, truth[:, None], limits)  # (b, N, n, 12)
        alive = np.isfinite(x).all(axis=-1).sum(axis=1)  # (b, n)
        with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all particles diverged
            out.center[idx, :n] = np.nanmean(x, axis=1)
            out.std[idx, :n] = np.nanstd(x, axis=1, ddof=1) if particles > 1 else 0.0
        out.truth[idx, :n] = truth
        out.diverged[idx, :n] = 1.0 - alive / particles
    return out


def _scorable(center: np.ndarray, std: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(B,) the starts whose interval exists at a step: finite center, spread and truth.

    The spread is NaN where fewer than two of a start's particles are left (a sample std
    needs two), so such a start is not scored rather than scored as a miss.
    """
    return (np.isfinite(center).all(axis=1) & np.isfinite(std).all(axis=1)
            & np.isfinite(truth).all(axis=1))


def _at(a: np.ndarray, n: int) -> np.ndarray:
    """The values at step n (1-based) of (B, steps, ...) arrays."""
    return a[:, n - 1]


def interval_metrics(p: str, m: Moments, dt: float, horizons_s: Sequence[float],
                     coverage: float, state_std: np.ndarray,
                     scale: np.ndarray | None = None, tag: str = "",
                     counts: bool = True) -> dict[str, float]:
    """PICP, MPIW and interval score per horizon and group (see the module docstring).

    Args:
        p: the key prefix (``"<subset>/"``).
        m: the rollouts' moments.
        dt: sample period [s].
        horizons_s: horizons [s]; those beyond the rollouts are left out.
        coverage: nominal level of the central Gaussian intervals.
        state_std: (12,) training std per state: the ``dynamic`` group's widths and scores
            are divided by it (mixed units).
        scale: per fitted horizon and state (len(horizons_s), 12) the calibration scale;
            None: raw intervals.
        tag: the key suffix after the metric name (``"_cal"`` for calibrated ones).
        counts: add ``<p>rollout_starts@<h>s`` (starts scored) and
            ``<p>rollout_diverged_particles@<h>s`` (raw intervals only).

    Keys: ``<p>rollout_{picp,mpiw,is}<c><tag>@<h>s/<group>`` and the counts.
    """
    c = f"{round(100 * coverage):d}"
    z = gaussian_z(coverage)
    alpha = 1.0 - coverage
    out: dict[str, float] = {}
    for k, (label, n) in enumerate(horizon_steps(horizons_s, dt).items()):
        if n > m.center.shape[1]:
            continue
        center, std, truth = _at(m.center, n), _at(m.std, n), _at(m.truth, n)
        ok = _scorable(center, std, truth)
        half = z * std[ok] * (1.0 if scale is None else scale[k])
        err = truth[ok] - center[ok]
        inside = np.abs(err) <= half
        width = 2.0 * half
        with np.errstate(invalid="ignore"):  # inf widths of an infinite scale
            score = width + (2.0 / alpha) * np.maximum(np.abs(err) - half, 0.0)
        for g, idx in UNCERTAINTY_GROUPS.items():
            cols = idx
            norm = state_std[cols] if g == "dynamic" else 1.0  # mixed units: normalised
            key = f"@{label}/{g}"
            # no start scored, or no scale fitted (too few val starts reached h): NaN
            scored = ok.any() and (scale is None or bool(np.isfinite(scale[k][cols]).all()))
            out[f"{p}rollout_picp{c}{tag}{key}"] = float(inside[:, cols].mean()) if scored \
                else math.nan
            out[f"{p}rollout_mpiw{c}{tag}{key}"] = float((width[:, cols] / norm).mean()) \
                if scored else math.nan
            out[f"{p}rollout_is{c}{tag}{key}"] = float((score[:, cols] / norm).mean()) \
                if scored else math.nan
        if counts and scale is None:
            out[f"{p}rollout_starts@{label}"] = float(ok.sum())
            reached = np.isfinite(_at(m.truth, n)).all(axis=1)
            out[f"{p}rollout_diverged_particles@{label}"] = float(
                _at(m.diverged, n)[reached].mean()) if reached.any() else math.nan
    return out


def fit_rollout_calibration(m: Moments, dt: float, horizons_s: Sequence[float],
                            coverage: float, fitted_on: Mapping[str, Any]) -> dict[str, Any]:
    """Per horizon and group, the split-conformal scale of the raw interval (module docstring).

    Args:
        m: the val rollouts' moments (never test or OOD).
        dt: sample period [s].
        horizons_s: the horizons fitted [s].
        coverage: nominal level of the central Gaussian intervals.
        fitted_on: what the fit saw (subset, episode ids, starts, particles), stored with it.

    Returns:
        The ``rollout`` part of the calibration file: method, coverage, horizons, states,
        ``scale`` (one row of 12 per horizon, the group's scale at each of its states; None
        where too few starts reached the horizon or the quantile is infinite) and
        `fitted_on`.

    Raises:
        RolloutCalibrationError: no val start reaches the shortest horizon.
    """
    z = gaussian_z(coverage)
    rows: list[list[float | None]] = []
    counts = []
    for n in horizon_steps(horizons_s, dt).values():
        if n > m.center.shape[1]:
            rows.append([None] * len(STATE_NAMES))
            counts.append(0)
            continue
        center, std, truth = _at(m.center, n), _at(m.std, n), _at(m.truth, n)
        ok = _scorable(center, std, truth)
        counts.append(int(ok.sum()))
        err = np.abs(truth[ok] - center[ok])
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(err == 0, 0.0, err / (z * std[ok]))
        row: list[float | None] = [None] * len(STATE_NAMES)
        for g in FIT_GROUPS:  # one scale per physical group, pooled over its states
            idx = UNCERTAINTY_GROUPS[g]
            value = _conformal(ratio[:, idx].ravel(), coverage)
            row[idx] = [value] * len(row[idx])
        rows.append(row)
    if not counts or counts[0] == 0:
        raise RolloutCalibrationError(
            "no val rollout reaches the shortest horizon: the rollout calibration needs the "
            "val subset's episodes (40-47) to be at least H + h long")
    return {"version": ROLLOUT_CALIBRATION_VERSION, "method": METHOD, "coverage": coverage,
            "horizons_s": [float(h) for h in horizons_s], "states": list(STATE_NAMES),
            "scale": rows, "starts": counts, "fitted_on": dict(fitted_on)}


def _conformal(ratio: np.ndarray, coverage: float) -> float | None:
    """The ceil((n+1) c)-th smallest ratio (split-conformal).

    None if n is too small for that rank or the value is infinite.
    """
    n = ratio.size
    rank = math.ceil((n + 1) * coverage)
    if n == 0 or rank > n:
        return None
    v = float(np.sort(ratio)[rank - 1])
    return v if math.isfinite(v) else None


def scale_table(fit: Mapping[str, Any], horizons_s: Sequence[float],
                coverage: float) -> np.ndarray:
    """The fitted scales as an array (len(horizons_s), 12), NaN where none was fitted.

    Raises:
        RolloutCalibrationError: the fit is of another format, level, state order or
            horizon set than this evaluation asks for.
    """
    problems = []
    if fit.get("version") != ROLLOUT_CALIBRATION_VERSION or fit.get("method") != METHOD:
        problems.append(f"format {fit.get('method')!r} v{fit.get('version')!r}, expected "
                        f"{METHOD!r} v{ROLLOUT_CALIBRATION_VERSION}")
    if fit.get("coverage") != coverage:
        problems.append(f"coverage {fit.get('coverage')!r}, expected {coverage}")
    if list(fit.get("states", [])) != list(STATE_NAMES):
        problems.append("another state order")
    if [float(h) for h in fit.get("horizons_s", [])] != [float(h) for h in horizons_s]:
        problems.append(f"horizons {fit.get('horizons_s')!r}, expected {list(horizons_s)}")
    if problems:
        raise RolloutCalibrationError(
            "the stored rollout calibration does not fit this evaluation (" + "; ".join(problems)
            + "): delete the run's calibration file (or its 'rollout' part) and rerun "
            "`python eval.py run=RUN_DIR` to refit it on val")
    return np.array([[math.nan if v is None else v for v in row] for row in fit["scale"]],
                    dtype=np.float64)


def scale_at(table: np.ndarray, horizons_s: Sequence[float], t_s: np.ndarray) -> np.ndarray:
    """The scale at rollout times `t_s` (K,) -> (K, 12).

    Linear in horizon between the fitted ones and constant outside them.
    """
    h = np.asarray(horizons_s, dtype=np.float64)
    return np.stack([np.interp(t_s, h, table[:, i]) for i in range(table.shape[1])], axis=1)


# --------------------------------------------------------------------------- evaluation
SAMPLING = ("auto", True, False)


def check_settings(settings: Mapping[str, Any]) -> dict[str, Any]:
    """``evaluation.rollout_uncertainty`` checked before any work; returns it."""
    r = settings.get("rollout_uncertainty")
    if not isinstance(r, Mapping):
        raise RolloutCalibrationError("evaluation.rollout_uncertainty is missing; see "
                                      "conf/evaluation/default.yaml for its keys")
    if r.get("sampling") not in SAMPLING:
        raise RolloutCalibrationError(
            f"evaluation.rollout_uncertainty.sampling={r.get('sampling')!r}: auto (models "
            "with a Gaussian head), true (required) or false")
    for key in ("particles", "ensemble_particles", "batch_starts"):
        v = r.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise RolloutCalibrationError(
                f"evaluation.rollout_uncertainty.{key}={v!r}: a positive integer")
    if r.get("particles") < 2:
        raise RolloutCalibrationError(
            "evaluation.rollout_uncertainty.particles=1: the particles' spread needs >= 2")
    check_starts(settings)
    c = r.get("coverage")
    if isinstance(c, bool) or not isinstance(c, int | float) or not 0 < c < 1:
        raise RolloutCalibrationError(
            f"evaluation.rollout_uncertainty.coverage={c!r}: a level in (0, 1), e.g. 0.95")
    if isinstance(r.get("seed"), bool) or not isinstance(r.get("seed"), int):
        raise RolloutCalibrationError(
            f"evaluation.rollout_uncertainty.seed={r.get('seed')!r}: an integer")
    return dict(r)


MomentsOf = Any  # Callable[[str, Sequence[Episode], list[Start]], Moments]


@dataclass
class RolloutUncertainty:
    """Metrics of every subset, the moments behind them (figures) and the fit applied."""

    metrics: dict[str, float]
    moments: dict[str, Moments]
    scale: np.ndarray | None
    episodes: dict[str, Sequence[Episode]]


def score_subsets(moments_of: MomentsOf, subsets: Mapping[str, Sequence[Episode]],
                  history: int, dt: float, state_std: np.ndarray, settings: Mapping[str, Any],
                  fit: Mapping[str, Any] | None) -> RolloutUncertainty:
    """Raw and (with a `fit`) calibrated interval metrics of every subset's rollouts."""
    r = settings["rollout_uncertainty"]
    horizons, coverage = settings["horizons_s"], float(r["coverage"])
    table = None if fit is None else scale_table(fit, horizons, coverage)
    metrics: dict[str, float] = {}
    moments: dict[str, Moments] = {}
    for name, episodes in subsets.items():
        starts = subset_starts(episodes, history, dt, settings)
        if not starts:
            continue
        m = moments_of(name, episodes, starts)
        moments[name] = m
        metrics.update(interval_metrics(f"{name}/", m, dt, horizons, coverage, state_std))
        for part, std in m.parts.items():  # raw intervals of each component alone
            metrics.update(interval_metrics(f"{name}/", replace(m, std=std), dt, horizons,
                                            coverage, state_std, tag=f"_{part}",
                                            counts=False))
        if table is not None:
            metrics.update(interval_metrics(f"{name}/", m, dt, horizons, coverage, state_std,
                                            scale=table, tag="_cal"))
    return RolloutUncertainty(metrics, moments, table, dict(subsets))


def fit_on_val(moments_of: MomentsOf, val: Sequence[Episode], history: int, dt: float,
               settings: Mapping[str, Any], fitted_on: Mapping[str, Any]) -> dict[str, Any]:
    """The rollout calibration fitted on the val episodes' rollouts."""
    r = settings["rollout_uncertainty"]
    starts = subset_starts(val, history, dt, settings)
    if not starts:
        raise RolloutCalibrationError("the val subset has no episode long enough for a "
                                      "rollout; the rollout calibration needs val episodes")
    m = moments_of(FIT_SUBSET, val, starts)
    return fit_rollout_calibration(m, dt, settings["horizons_s"], float(r["coverage"]),
                                   fitted_on)


def sampler(net: Any, history: int, settings: Mapping[str, Any],
            inputs: InputModes | None = None, seed: int = 0) -> MomentsOf:
    """`moments_of` by trajectory sampling of `net` (seeded per subset) in `inputs`.

    `inputs` and `seed` (the dataset's) as in `sampled_moments`.
    """
    r = settings["rollout_uncertainty"]
    device = net.norm.state_mean.device

    def moments_of(name: str, episodes: Sequence[Episode], starts: list[Start]) -> Moments:
        g = subset_generator(int(r["seed"]), name, device)
        return sampled_moments(net, episodes, starts, history, int(r["particles"]), g,
                               settings["divergence"], int(r["batch_starts"]), device,
                               inputs, seed)
    return moments_of


def wants_sampling(net: Any, settings: Mapping[str, Any]) -> bool:
    """Whether `eval.py run=` samples this model's rollouts (`sampling`: auto/true/false).

    Raises:
        NoVarianceHeadError: ``sampling: true`` for a model without a Gaussian head.
    """
    mode = check_settings(settings)["sampling"]
    if mode is True and not net.probabilistic:
        raise NoVarianceHeadError(
            "evaluation.rollout_uncertainty.sampling=true: trajectory sampling needs a model "
            "with a Gaussian head (E5), this run has none; for its rollout uncertainty use "
            "the seed ensemble, python eval.py ensemble=SWEEP_DIR (or sampling=auto)")
    return bool(mode) and net.probabilistic


def fitted_inputs(fit: Mapping[str, Any]) -> str:
    """The input modes a stored rollout fit was sampled in (no key: clean, true wind)."""
    on = fit.get("fitted_on")
    return str(on.get("inputs", DEFAULT_INPUTS)) if isinstance(on, Mapping) else DEFAULT_INPUTS


def evaluate_run_rollouts(run_dir: Any, cfg: Any, net: Any, ckpt: Any,
                          subsets: Mapping[str, Sequence[Episode]],
                          settings: Mapping[str, Any],
                          progress: Callable[[str], None] | None = None,
                          inputs: InputModes | None = None, seed: int = 0
                          ) -> RolloutUncertainty | None:
    """`evaluate_run`'s hook: sampled rollout intervals of every subset, raw and calibrated.

    The calibration is the ``rollout`` part of RUN_DIR/calibration.json: loaded, or fitted
    on the val episodes of the run's own dataset in the run's own input modes (as the
    one-step part: the model as it is used) and saved beside the one-step part; a stored fit
    made in other input modes is refitted. The subsets are sampled in `inputs` (None:
    clean states, true wind; `seed` their dataset's): a cross-mode evaluation applies the
    run's calibration, as its one-step intervals do. None when the model is not sampled
    (`wants_sampling`). `progress` is called with each subset's name (val for the fit) once
    its rollouts are sampled.
    """
    if not wants_sampling(net, settings):
        return None
    history, dt = int(cfg.data.history), float(net.dt)
    state_std = net.norm.state_std.double().cpu().numpy()
    own = run_inputs(cfg)

    def tracked(sample: MomentsOf) -> MomentsOf:
        def moments_of(name: str, episodes: Sequence[Episode], starts: Any) -> Moments:
            m = sample(name, episodes, starts)
            if progress is not None:
                progress(name)
            return m
        return moments_of

    c = check_calibration(settings)
    fit = None
    if c["method"] != "none":
        identity = RunIdentity.of(cfg, ckpt)
        try:
            cal = load_calibration(run_dir, identity)
        except CalibrationError:
            if not c["refit"]:
                raise
            cal = None
        fit = None if cal is None or c["refit"] else cal.rollout
        if fit is not None and fitted_inputs(fit) != own.label:
            # a fit without the key was sampled on clean val inputs (before the rollouts
            # read the run's input modes)
            log.info("%s's rollout part was fitted with inputs %s, the run reads %s: "
                     "refitting it", run_dir, fitted_inputs(fit), own.label)
            fit = None
        if fit is not None:
            scale_table(fit, settings["horizons_s"],
                        float(settings["rollout_uncertainty"]["coverage"]))  # refuse misfits
        else:
            root = Path(str(cfg.data.root)).resolve()
            check_own_data(run_dir, root, "its rollout calibration (fitted on the val episodes)")
            val = load_dataset(root, [FIT_SUBSET], verify=bool(cfg.data.get("verify", True)))
            episodes = val.episodes(FIT_SUBSET)
            r = settings["rollout_uncertainty"]
            fit_sample = sampler(net, history, settings, own, int(val.manifest.get("seed") or 0))
            fit = fit_on_val(tracked(fit_sample), episodes, history, dt, settings, {
                "subset": FIT_SUBSET, "episodes": [e.id for e in episodes],
                "data_root": str(root), "particles": int(r["particles"]),
                "seed": int(r["seed"]),
                "start_every_s": float(settings["multi_start"]["start_every_s"]),
                # written only for realistic inputs, as the file's own fitted_on
                **({} if own.label == DEFAULT_INPUTS else {"inputs": own.label})})
            fitted = cal.fitted_on if cal is not None else FittedOn(
                FIT_SUBSET, [e.id for e in episodes], str(root),
                run_inputs(cfg).label)
            save_calibration(run_dir, Calibration(identity, fitted,
                                                  None if cal is None else cal.one_step, fit))
    return score_subsets(tracked(sampler(net, history, settings, inputs, seed)), subsets,
                         history, dt, state_std, settings, fit)


# --------------------------------------------------------------------------- figures
#: Fan chart panels: states drawn as they are, and altitude = -pos_d.
FAN_STATES = ("u", "w", "q")


def write_rollout_figures(ru: RolloutUncertainty, settings: Mapping[str, Any], out: Path,
                          dt: float, source: str = "trajectory sampling") -> list[Path]:
    """Fig. 15, the fan chart, and Fig. 16, coverage against horizon.

    Fig. 15 is the fan chart of the first start of the ID and wind-OOD episodes of the figures
    (calibrated bands where a fit exists).
    """
    from ustar.eval import figures

    r, fig_cfg = settings["rollout_uncertainty"], settings["figures"]
    horizons = [float(h) for h in settings["horizons_s"]]
    written: list[Path] = []
    picks = {"test": ("id", fig_cfg["id_episode"]), "ood_wind": ("ood_wind",
                                                                 fig_cfg["ood_wind_episode"])}
    for subset, (tag, wanted) in picks.items():
        m, eps = ru.moments.get(subset), ru.episodes.get(subset)
        if m is None or eps is None:
            continue
        ids = [eps[s.episode].id for s in m.starts]
        j = ids.index(wanted) if wanted in ids else 0
        start, n = m.starts[j], m.starts[j].steps
        t = np.arange(1, n + 1) * dt
        scale = np.ones((n, len(STATE_NAMES))) if ru.scale is None else \
            scale_at(ru.scale, horizons, t)
        center, std, truth = m.center[j, :n], m.std[j, :n] * scale, m.truth[j, :n]
        cols = [STATE_NAMES.index(s) for s in FAN_STATES]
        down = STATE_NAMES.index("pos_d")
        flip = np.array([1.0] * len(cols) + [-1.0])  # altitude = -pos_d
        pick = [*cols, down]
        ne = [STATE_NAMES.index("pos_n"), STATE_NAMES.index("pos_e")]
        err_h = np.linalg.norm(truth[:, ne] - center[:, ne], axis=1)
        sigma_h = np.sqrt((std[:, ne] ** 2).mean(axis=1))
        labels = [f"{s} [{UNITS[s]}]" for s in FAN_STATES] + ["altitude [m]"]
        bands = "calibrated on val" if ru.scale is not None else "raw"
        path = out / f"fig15_rollout_fan_{tag}.png"
        figures.plot_rollout_fan(
            path, t, truth[:, pick] * flip, center[:, pick] * flip, std[:, pick], labels,
            r["fan_levels"], horizontal=(err_h, sigma_h),
            title=f"Rollout from t = {eps[start.episode].t[start.index]:g} s, {subset} episode "
                  f"{ids[j]}: {source}, bands {bands}")
        written.append(path)
    c = f"{round(100 * float(r['coverage'])):d}"
    steps = horizon_steps(horizons, dt)
    # the horizons every subset's rollouts reach (short episodes reach only the first ones)
    shown = [(h, lab) for h, lab in zip(horizons, steps) if all(
        f"{s}/rollout_picp{c}@{lab}/dynamic" in ru.metrics for s in ru.moments)]
    coverage: dict[str, dict[str, dict[str, np.ndarray]]] = {}
    for subset in ru.moments if shown else ():
        coverage[subset] = {g: {kind: np.array([ru.metrics[f"{subset}/rollout_picp{c}{tag}@"
                                                            f"{lab}/{g}"] for _, lab in shown])
                                for kind, tag in (("raw", ""), ("calibrated", "_cal"))
                                if f"{subset}/rollout_picp{c}{tag}@{shown[0][1]}/{g}"
                                in ru.metrics}
                            for g in UNCERTAINTY_GROUPS}
    if coverage:
        path = out / "fig16_rollout_coverage.png"
        figures.plot_rollout_coverage(
            path, np.array([h for h, _ in shown]), coverage, float(r["coverage"]),
            controls=settings["diagnostic_subsets"],
            title=f"Rollout {c} % interval coverage against horizon ({source})")
        written.append(path)
    return written
