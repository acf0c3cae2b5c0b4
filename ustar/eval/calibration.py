"""Post-hoc calibration of a run's uncertainty, fitted on val only (SPEC §6): one home.

A run's calibration lives in ``RUN_DIR/calibration.json`` beside ``config.yaml``. It is
fitted on the val episodes of the run's own dataset (never on test or OOD), saved once,
and applied by every later evaluation of that checkpoint, on any dataset of the same schema.
docs/uncertainty.md explains the methods and their limits.

The API (everything a caller needs)::

    cal = load_calibration(run_dir, RunIdentity.of(cfg, ckpt))   # None if there is none
    cal = Calibration(run=..., fitted_on=FittedOn(...), one_step=fit_one_step(...))
    save_calibration(run_dir, cal)                                  # atomic, versioned JSON
    std_cal = cal.one_step.std(std, level=0.95)                     # calibrated sigma, (..., 12)
    factors = cal.one_step.factors(levels)                          # (L, 12) multipliers of sigma
    ensure_one_step(run_dir, cfg, net, ckpt, settings)              # evaluate_run's hook

File format (version 1, keys sorted)::

    {"version": 1,
     "run": {"name": "E5", "checkpoint": "last.ckpt", "checkpoint_sha256": "<hex>"},
     "fitted_on": {"subset": "val", "episodes": [40, ..., 47], "data_root": "/abs/path"},
     "one_step": {"method": "scale", "states": {"u": {"scale": 1.31}, ...}}
              or {"method": "conformal", "states": {"u": {"0.05": q, ..., "0.95": q}, ...}},
     "rollout": null or the rollout part (its own fit; opaque to this module, kept as is)}

One-step methods, both per state and episode-weighted (windows of one episode overlap and
their errors are autocorrelated, so each val episode counts once, whatever its length):

- ``scale``: ``s = sqrt(mean over episodes of (mean over the episode's windows of
  (e / sigma)^2))``; calibrated sigma = s * sigma at every level.
- ``conformal``: ``q_c`` = the episode-weighted empirical c-quantile of ``|e| / sigma``
  (each window weighs 1 / (episodes * windows of its episode)); the level-c interval is
  ``mean ± q_c * sigma``, i.e. a Gaussian interval with sigma scaled by ``q_c / z_c``
  (``z_c = Φ⁻¹((1+c)/2)``). NLL uses the 95 % level's factor (``uncertainty.mpiw_coverage``):
  the Gaussian whose central interval at that level is the conformal one.

Both are represented by `OneStepCalibration.factors`: the multiplier of the raw sigma per
nominal level and state, so one set of metric functions scores raw and calibrated alike.
A file that does not match the run (another variant or name, checkpoint, or format version)
is refused with a `CalibrationError` naming what differs.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ustar.channels import STATE_NAMES
from ustar.data.episodes import atomic_write_json, load_dataset, sha256_file
from ustar.data.inputs import InputModes, input_modes, require_observed
from ustar.errors import UserError
from ustar.metrics.functional import gaussian_z, nominal_levels
from ustar.runs import check_own_data
from ustar.utils.build import to_plain

if TYPE_CHECKING:
    from omegaconf import DictConfig

    from ustar.data.episodes import Episode
    from ustar.models.predictor import NextStatePredictor

CALIBRATION_FILE = "calibration.json"
VERSION = 1
#: One-step methods of ``evaluation.calibration.method``; "none" reports raw metrics only.
METHODS = ("scale", "conformal", "none")
#: The subset every calibration is fitted on (SPEC §6: val, never test or OOD).
FIT_SUBSET = "val"
#: `InputModes().label`: clean states, true wind (every run before #14)
DEFAULT_INPUTS = InputModes().label
log = logging.getLogger(__name__)


class CalibrationError(UserError):
    """A calibration file or setting that cannot be used; the message names what differs."""


def level_key(level: float) -> str:
    """A nominal level as a JSON key: 0.95 -> "0.95", 0.9 -> "0.9"."""
    return f"{float(level):g}"


@dataclass(frozen=True)
class RunIdentity:
    """What a calibration belongs to: the run's name (variant) and its exact checkpoint."""

    name: str
    checkpoint: str
    checkpoint_sha256: str

    @classmethod
    def of(cls, cfg: DictConfig, ckpt: Path) -> RunIdentity:
        """The identity of a loaded run (`ustar.runs.load_run`'s config and checkpoint)."""
        return cls(str(cfg.name), Path(ckpt).name, sha256_file(ckpt))


@dataclass(frozen=True)
class FittedOn:
    """The data a calibration was fitted on: subset, episode ids, dataset folder."""

    subset: str
    episodes: list[int]
    data_root: str
    inputs: str = DEFAULT_INPUTS  # the input modes of the fit: the run's own (data.inputs)
    # the precision of the one-step errors fitted (`one_step_predictions`); files written
    # before the evaluation scored them in float64 (2026-12-22) hold float32 fits
    one_step_dtype: str = "float64"


@dataclass(frozen=True)
class OneStepCalibration:
    """Per-state one-step calibration; ``states[name]`` as in the module docstring."""

    method: str
    states: dict[str, dict[str, float]]

    def factor(self, level: float) -> np.ndarray:
        """Multiplier of the raw sigma for the central interval at `level`, (12,)."""
        if self.method == "scale":
            return np.array([self.states[n]["scale"] for n in STATE_NAMES])
        key = level_key(level)
        if key not in self.states[STATE_NAMES[0]]:
            raise CalibrationError(
                f"the conformal calibration has no quantile for level {key} (it has "
                f"{sorted(self.states[STATE_NAMES[0]], key=float)}); refit it with "
                "evaluation.calibration.refit=true")
        z = gaussian_z(level)
        return np.array([self.states[n][key] / z for n in STATE_NAMES])

    def factors(self, levels: Sequence[float]) -> np.ndarray:
        """`factor` at each level, (L, 12)."""
        return np.stack([self.factor(c) for c in levels])

    def std(self, std: np.ndarray, level: float) -> np.ndarray:
        """Calibrated sigma for the interval at `level`: raw std (..., 12) times `factor`."""
        return np.asarray(std) * self.factor(level)


@dataclass
class Calibration:
    """A run's calibration file: identity, fit data, one-step part, rollout part."""

    run: RunIdentity
    fitted_on: FittedOn
    one_step: OneStepCalibration | None = None
    rollout: dict[str, Any] | None = field(default=None)

    def to_json(self) -> dict[str, Any]:
        """The file's content (plain JSON types)."""
        return {
            "version": VERSION,
            "run": {"name": self.run.name, "checkpoint": self.run.checkpoint,
                    "checkpoint_sha256": self.run.checkpoint_sha256},
            "fitted_on": {"subset": self.fitted_on.subset,
                          "episodes": [int(i) for i in self.fitted_on.episodes],
                          "data_root": self.fitted_on.data_root,
                          # written only for realistic inputs: clean runs' files stay as they were
                          **({} if self.fitted_on.inputs == DEFAULT_INPUTS
                             else {"inputs": self.fitted_on.inputs}),
                          "one_step_dtype": self.fitted_on.one_step_dtype},
            "one_step": None if self.one_step is None else {
                "method": self.one_step.method,
                "states": {n: {k: float(v) for k, v in self.one_step.states[n].items()}
                           for n in STATE_NAMES}},
            "rollout": self.rollout,
        }

    @classmethod
    def from_json(cls, obj: Any, source: str) -> Calibration:
        """Validate a parsed file (only the keys of the format; values checked) and build it."""
        def bad(what: str) -> CalibrationError:
            return CalibrationError(f"{source}: {what}; delete the file or refit with "
                                    "evaluation.calibration.refit=true")

        if not isinstance(obj, dict):
            raise bad("not a calibration file (a JSON object expected)")
        if obj.get("version") != VERSION:
            raise bad(f"format version {obj.get('version')!r}, this ustar reads {VERSION}")
        run, fit = obj.get("run"), obj.get("fitted_on")
        if not isinstance(run, dict) or not all(
                isinstance(run.get(k), str) for k in ("name", "checkpoint", "checkpoint_sha256")):
            raise bad("'run' needs the strings name, checkpoint and checkpoint_sha256")
        if not isinstance(fit, dict) or not isinstance(fit.get("subset"), str) \
                or not isinstance(fit.get("data_root"), str) \
                or not isinstance(fit.get("episodes"), list) \
                or not all(isinstance(i, int) for i in fit["episodes"]):
            raise bad("'fitted_on' needs subset, data_root (strings) and episodes (ids)")
        if not isinstance(fit.get("inputs", DEFAULT_INPUTS), str):
            raise bad("'fitted_on.inputs' must be a string like 'states=observed,wind=true'")
        one = obj.get("one_step")
        one_step = None
        if one is not None:
            if not isinstance(one, dict) or one.get("method") not in ("scale", "conformal"):
                raise bad("'one_step.method' must be 'scale' or 'conformal'")
            states = one.get("states")
            if not isinstance(states, dict) or set(states) != set(STATE_NAMES):
                raise bad(f"'one_step.states' must name exactly the states {list(STATE_NAMES)}")
            keys = {"scale"} if one["method"] == "scale" else set(states[STATE_NAMES[0]])
            for n in STATE_NAMES:
                entry = states[n]
                if not isinstance(entry, dict) or set(entry) != keys or not keys:
                    raise bad(f"'one_step.states.{n}' must hold the keys {sorted(keys)}")
                for k, v in entry.items():
                    if not (isinstance(v, int | float) and not isinstance(v, bool)
                            and math.isfinite(v) and v > 0):
                        raise bad(f"'one_step.states.{n}.{k}' = {v!r} is not a positive number")
                    if one["method"] == "conformal":
                        try:
                            gaussian_z(float(k))
                        except ValueError:
                            raise bad(f"'one_step.states.{n}': {k!r} is not a level in (0, 1)") \
                                from None
            one_step = OneStepCalibration(
                one["method"], {n: {k: float(v) for k, v in states[n].items()}
                                for n in STATE_NAMES})
        rollout = obj.get("rollout")
        if rollout is not None and not isinstance(rollout, dict):
            raise bad("'rollout' must be an object or null")
        return cls(RunIdentity(run["name"], run["checkpoint"], run["checkpoint_sha256"]),
                   FittedOn(fit["subset"], list(fit["episodes"]), fit["data_root"],
                            fit.get("inputs", DEFAULT_INPUTS),
                            str(fit.get("one_step_dtype", "float32"))),
                   one_step, rollout)


def calibration_path(run_dir: str | Path) -> Path:
    """``RUN_DIR/calibration.json``."""
    return Path(run_dir) / CALIBRATION_FILE


def load_calibration(run_dir: str | Path, expected: RunIdentity) -> Calibration | None:
    """The run's calibration, or None if it has none.

    Raises:
        CalibrationError: unreadable or invalid file, or one fitted for another run
            (name, checkpoint file or checkpoint SHA-256 differ: each difference named).
    """
    path = calibration_path(run_dir)
    if not path.is_file():
        return None
    try:
        obj = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise CalibrationError(f"{path}: cannot read it ({err}); delete it or refit with "
                               "evaluation.calibration.refit=true") from None
    cal = Calibration.from_json(obj, str(path))
    diffs = [f"{k} {getattr(cal.run, k)!r} (the run has {getattr(expected, k)!r})"
             for k in ("name", "checkpoint", "checkpoint_sha256")
             if getattr(cal.run, k) != getattr(expected, k)]
    if diffs:
        raise CalibrationError(f"{path} belongs to another run: " + "; ".join(diffs)
                               + ". Refit it for this run with evaluation.calibration.refit=true"
                               " (overwrites it) or remove it")
    return cal


def save_calibration(run_dir: str | Path, cal: Calibration) -> Path:
    """Write ``RUN_DIR/calibration.json`` atomically; returns its path."""
    path = calibration_path(run_dir)
    atomic_write_json(path, cal.to_json())
    return path


# --------------------------------------------------------------------------- fitting
def _episode_weights(episode_index: np.ndarray) -> np.ndarray:
    """Weight 1 / (episodes * windows of its episode) per window.

    Each episode sums to 1 / episodes, so long episodes do not outweigh short ones.
    """
    _, inverse, counts = np.unique(episode_index, return_inverse=True, return_counts=True)
    return 1.0 / (len(counts) * counts[inverse])


def weighted_quantile(values: np.ndarray, weights: np.ndarray, q: float) -> float:
    """Smallest value whose cumulative weight reaches `q` of the total (inverse weighted CDF)."""
    order = np.argsort(values, kind="stable")
    cum = np.cumsum(weights[order])
    k = int(np.searchsorted(cum, q * cum[-1], side="left"))
    return float(values[order][min(k, len(values) - 1)])


def fit_one_step(err: np.ndarray, std: np.ndarray, episode_index: np.ndarray, method: str,
                 levels: Sequence[float], min_factor: float) -> OneStepCalibration:
    """Fit a per-state one-step calibration from val errors (module docstring).

    Args:
        err: (N, 12) errors mean - target, any units.
        std: (N, 12) predicted std, same units.
        episode_index: (N,) the episode of each window (for the episode weighting).
        method: "scale" or "conformal".
        levels: nominal levels the conformal quantiles are fitted at.
        min_factor: floor of every fitted scale or quantile (in sigma units), so that a
            state predicted exactly on val keeps a positive interval.
    """
    if method not in ("scale", "conformal"):
        raise CalibrationError(f"evaluation.calibration.method={method!r}: fit one of "
                               "'scale', 'conformal'")
    ratio = np.abs(np.asarray(err, dtype=np.float64)) / np.asarray(std, dtype=np.float64)
    if ratio.ndim != 2 or ratio.shape[1] != len(STATE_NAMES) or len(ratio) == 0:
        raise ValueError(f"fit_one_step needs errors of shape (N>0, {len(STATE_NAMES)}), "
                         f"got {ratio.shape}")
    if not np.isfinite(ratio).all():
        raise ValueError("fit_one_step: non-finite errors or std on the val windows")
    w = _episode_weights(np.asarray(episode_index))
    states: dict[str, dict[str, float]] = {}
    for j, n in enumerate(STATE_NAMES):
        if method == "scale":
            states[n] = {"scale": max(math.sqrt(float(w @ ratio[:, j] ** 2)), min_factor)}
        else:
            states[n] = {level_key(c): max(weighted_quantile(ratio[:, j], w, c), min_factor)
                         for c in levels}
    return OneStepCalibration(method, states)


def fit_levels(unc: Mapping[str, Any]) -> list[float]:
    """Every nominal level the evaluation reports (``evaluation.uncertainty``), sorted."""
    levels = {*nominal_levels(**unc["calibration_levels"]), *map(float, unc["picp_coverages"]),
              float(unc["mpiw_coverage"])}
    return sorted(levels)


def check_settings(settings: Mapping[str, Any]) -> dict[str, Any]:
    """``evaluation.calibration`` checked before any work; returns it."""
    c = settings.get("calibration")
    if not isinstance(c, Mapping):
        raise CalibrationError("evaluation.calibration is missing; see "
                               "conf/evaluation/default.yaml for its keys")
    if c.get("method") not in METHODS:
        raise CalibrationError(f"evaluation.calibration.method={c.get('method')!r}: choose "
                               f"one of {', '.join(METHODS)}")
    if not isinstance(c.get("refit"), bool):
        raise CalibrationError(f"evaluation.calibration.refit={c.get('refit')!r}: true or false")
    f = c.get("min_factor")
    if not (isinstance(f, int | float) and not isinstance(f, bool) and math.isfinite(f)
            and f > 0):
        raise CalibrationError(f"evaluation.calibration.min_factor={f!r}: a positive number")
    return dict(c)


def run_inputs(cfg: DictConfig) -> InputModes:
    """The input modes a run was trained on (``data.inputs``; the clean default if absent)."""
    return input_modes(to_plain(cfg.data.get("inputs")), "the run's data.inputs")


def val_errors(net: NextStatePredictor, episodes: Sequence[Episode], history: int,
               batch_size: int, inputs: InputModes | None = None, seed: int = 0
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One-step errors (N, 12), std (N, 12) and episode index (N,) of every val window.

    The history holds `inputs` (None: clean states and true wind); `seed` is the dataset's,
    for the wind estimate.
    """
    from ustar.eval.evaluate import one_step_predictions

    pred = one_step_predictions(net, episodes, history, batch_size, inputs, seed)
    index = np.repeat(np.array([e.id for e in episodes]),
                      [e.length - history for e in episodes])
    return pred["mean"] - pred["target"], pred["std"], index


def ensure_one_step(run_dir: str | Path, cfg: DictConfig, net: NextStatePredictor,
                    ckpt: Path, settings: Mapping[str, Any]) -> Calibration | None:
    """The run's one-step calibration for `evaluate_run`: loaded, or fitted and saved.

    None for ``method: none`` and for models without a variance head. Fits (on the val
    episodes of the run's own dataset, ``cfg.data.root``) when the run has no calibration
    file, when it has no one-step part, or with ``refit: true``; a saved fit of another
    method is refused (refit to change it). The rollout part of an existing file is kept.
    """
    c = check_settings(settings)
    if c["method"] == "none" or not net.probabilistic:
        return None
    identity = RunIdentity.of(cfg, ckpt)
    modes = run_inputs(cfg)
    cal = None
    try:
        cal = load_calibration(run_dir, identity)
    except CalibrationError:
        if not c["refit"]:  # refit overwrites an invalid or foreign file
            raise
    stale = cal is not None and cal.fitted_on.inputs != modes.label
    if stale:  # fitted before #14's fix on clean inputs: the run reads other ones
        log.info("%s was fitted with inputs %s, the run reads %s: refitting",
                 calibration_path(run_dir), cal.fitted_on.inputs, modes.label)
    old_dtype = (cal is not None and cal.one_step is not None
                 and cal.fitted_on.one_step_dtype != FittedOn.one_step_dtype)
    if old_dtype:  # fitted on float32 errors, whose rounding the float64 scores no longer hold
        log.info("%s's one-step part was fitted on %s errors, the evaluation scores float64: "
                 "refitting it", calibration_path(run_dir), cal.fitted_on.one_step_dtype)
    if (cal is not None and cal.one_step is not None and not c["refit"] and not stale
            and not old_dtype):
        if cal.one_step.method != c["method"]:
            raise CalibrationError(
                f"{calibration_path(run_dir)} holds a {cal.one_step.method!r} calibration, "
                f"evaluation.calibration.method={c['method']!r}; add "
                "evaluation.calibration.refit=true to refit it with the new method")
        if cal.one_step.method == "conformal":  # every reported level must be fitted
            cal.one_step.factors(fit_levels(settings["uncertainty"]))
        return cal
    root = Path(str(cfg.data.root)).resolve()
    check_own_data(run_dir, root, "its calibration (fitted on the val episodes)")
    val = load_dataset(root, [FIT_SUBSET], verify=bool(cfg.data.get("verify", True)))
    episodes = val.episodes(FIT_SUBSET)
    if modes.states == "observed":
        require_observed(episodes, f"{root}/{FIT_SUBSET}")
    # fitted in the run's own input modes: the intervals of the model as it is used
    err, std, index = val_errors(net, episodes, int(cfg.data.history),
                                 int(settings["batch_size"]), modes,
                                 int(val.manifest.get("seed") or 0))
    one = fit_one_step(err, std, index, c["method"], fit_levels(settings["uncertainty"]),
                       float(c["min_factor"]))
    fitted = FittedOn(FIT_SUBSET, [e.id for e in episodes], str(root), modes.label)
    keep = None if cal is None or stale else cal.rollout
    cal = Calibration(identity, fitted, one, keep)
    save_calibration(run_dir, cal)
    return cal
