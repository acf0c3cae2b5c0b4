"""Realistic network inputs: observed states and estimated or withheld wind (SPEC §6).

The one home of the input modes (``data.inputs`` for training, ``evaluation.inputs`` for
evaluation, docs/data.md "Input modes"). Targets and metrics always stay on the clean
states; only what the model reads changes:

- ``states: clean`` reads the simulator states; ``observed`` reads the ``obs_*`` columns
  (clean state + noise, SPEC §1.4). A sample with ``obs_available`` false is replaced by the
  last available one (hold-last-value; before the episode's first available sample the
  stored value is kept), and the network gets one more input channel, ``held``: 1 where a
  history sample repeats its predecessor exactly, which is where it was held. The flag is
  derived from the held history itself, so a recursive rollout, whose fed-back predictions
  are always fresh, needs no separate flag stream; the first sample of a window has no
  predecessor and reads 0.
- ``wind: true`` reads the simulated wind; ``estimated`` a seeded model of an onboard
  estimate (`estimated_wind`); ``withheld`` zero wind: the network gets no wind channels
  and the physics prior, reading the same zero wind, assumes still air.

The physics prior of the residual variants is evaluated at the input state (the observed one
in ``observed`` mode, what a real aircraft has) with the input wind.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from scipy.signal import lfilter
from torch import Tensor

from ustar.channels import CONTROL_DIM, INPUT_DIM, STATE_DIM, STATE_NAMES, WIND_DIM
from ustar.data.episodes import DatasetError, Episode
from ustar.errors import ConfigError

STATE_MODES = ("clean", "observed")
WIND_MODES = ("true", "estimated", "withheld")
OBSERVED_COLUMNS: tuple[str, ...] = (*(f"obs_{s}" for s in STATE_NAMES), "obs_available")
#: spawn-key tag of the wind estimate's stream: SeedSequence(dataset seed, (episode id, tag))
#: lies outside the generator's own child streams (episode id, 0..9) (SPEC §1)
WIND_ESTIMATE_STREAM = 1000


@dataclass(frozen=True)
class WindEstimate:
    """Parameters of the estimated-wind model (conf/data/inputs/wind_estimate.yaml)."""

    tau_s: float         # first-order lag time constant
    bias_sd_mps: float   # sd of the per-episode constant bias, per axis
    noise_sd_mps: float  # sd of the white noise per sample, per axis
    vertical: bool       # false: the estimate has no vertical component (PX4 estimates none)


@dataclass(frozen=True)
class InputModes:
    """What the network reads: ``states`` in STATE_MODES, ``wind`` in WIND_MODES."""

    states: str = "clean"
    wind: str = "true"
    estimate: WindEstimate | None = None

    @property
    def default(self) -> bool:
        """Clean states and the true wind: the inputs of every run before #14."""
        return self.states == "clean" and self.wind == "true"

    @property
    def label(self) -> str:
        """``states=<mode>,wind=<mode>`` (metrics and report labels)."""
        return f"states={self.states},wind={self.wind}"


def input_modes(spec: Mapping[str, Any] | None, where: str = "data.inputs",
                require_estimate: bool = True) -> InputModes:
    """Validated modes from a config block (None: the clean default).

    `require_estimate`: ``estimated`` wind needs the estimate's parameters (the network's modes
    do not).

    Raises:
        ConfigError: an unknown mode, or ``estimated`` wind without its parameters.
    """
    if spec is None:
        return InputModes()
    states = str(spec.get("states") or "clean")
    wind = spec.get("wind")
    wind = "true" if wind is None or wind is True else str(wind)  # YAML reads `true` as a bool
    if states not in STATE_MODES:
        raise ConfigError(f"{where}.states={states!r} is not an input mode; choose one of "
                          f"{'|'.join(STATE_MODES)}")
    if wind not in WIND_MODES:
        raise ConfigError(f"{where}.wind={wind!r} is not an input mode; choose one of "
                          f"{'|'.join(WIND_MODES)}")
    est = spec.get("wind_estimate")
    estimate = None
    if est is not None:
        try:
            estimate = WindEstimate(float(est["tau_s"]), float(est["bias_sd_mps"]),
                                    float(est["noise_sd_mps"]), bool(est["vertical"]))
        except (KeyError, TypeError, ValueError) as err:
            raise ConfigError(f"{where}.wind_estimate needs numbers tau_s, bias_sd_mps, "
                              f"noise_sd_mps and a bool vertical ({err}); see "
                              "conf/data/inputs/wind_estimate.yaml") from None
        if estimate.tau_s <= 0 or estimate.bias_sd_mps < 0 or estimate.noise_sd_mps < 0:
            raise ConfigError(f"{where}.wind_estimate: tau_s must be > 0 and the sds >= 0, "
                              f"got {est}")
    if wind == "estimated" and estimate is None and require_estimate:
        raise ConfigError(f"{where}.wind=estimated needs {where}.wind_estimate (tau_s, "
                          "bias_sd_mps, noise_sd_mps, vertical)")
    return InputModes(states, wind, estimate)


def model_modes(spec: Mapping[str, Any] | None) -> dict[str, str]:
    """The part of the modes the network's shape depends on (its ``inputs`` kwarg)."""
    modes = input_modes(spec, "model.net.inputs", require_estimate=False)
    return {"states": modes.states, "wind": modes.wind}


# -- the network's input channels ---------------------------------------------------------
def input_width(spec: Mapping[str, Any] | None) -> int:
    """Channels per history sample: 19, + 1 flag when observed, - 3 wind when withheld."""
    modes = input_modes(spec, "model.net.inputs", require_estimate=False)
    return (INPUT_DIM + (modes.states == "observed")
            - (WIND_DIM if modes.wind == "withheld" else 0))


def network_channels(z: Tensor, states: Tensor, spec: Mapping[str, Any] | None) -> Tensor:
    """The normalised inputs `z` (B, H, 19) in the network's channels for the mode.

    Withheld wind drops the wind channels; observed states append the ``held`` flag
    (1 where a sample of `states` (B, H, 12) equals its predecessor, i.e. was held).
    """
    modes = input_modes(spec, "model.net.inputs", require_estimate=False)
    if modes.wind == "withheld":
        z = z[..., :STATE_DIM + CONTROL_DIM]
    if modes.states == "observed":
        held = torch.zeros_like(states[..., :1])
        held[..., 1:, 0] = (states[..., 1:, :] == states[..., :-1, :]).all(-1).to(z.dtype)
        z = torch.cat([z, held], dim=-1)
    return z


# -- the input arrays of an episode ------------------------------------------------------
def require_observed(episodes: Sequence[Episode], source: str) -> None:
    """Raise `DatasetError` unless every episode holds the observed columns."""
    for ep in episodes:
        missing = [c for c in OBSERVED_COLUMNS if c not in ep.extra]
        if missing:
            raise DatasetError(f"{source}: episode {ep.id} has no columns {missing}, which "
                               "states=observed reads; use states=clean or a dataset that "
                               "stores them (SPEC §1.1)")


def observed_states(episode: Episode) -> np.ndarray:
    """The ``obs_*`` columns (T, 12), each unavailable sample holding the last available one."""
    require_observed([episode], f"episode {episode.id}")
    obs = np.stack([episode.extra[f"obs_{s}"] for s in STATE_NAMES], axis=1)
    available = episode.extra["obs_available"] > 0.5
    steps = np.arange(episode.length)
    # before the first available sample there is nothing to hold: the first sample's stored
    # value is held, or, where that is no number (a gap in a real log), the first available
    first = 0
    if not np.isfinite(obs[0]).all():
        if not available.any():
            raise DatasetError(f"episode {episode.id}: no sample has obs_available = 1 and "
                               "its first obs_* values are not finite, so states=observed "
                               "has nothing to hold; drop the episode or use states=clean")
        first = int(np.argmax(available))
    last = np.maximum.accumulate(np.where(available, steps, first))
    return obs[last]


def estimate_stream(seed: int, episode_id: int) -> np.random.Generator:
    """The estimate's random stream: derived from (dataset seed, episode id) only."""
    seq = np.random.SeedSequence(int(seed), spawn_key=(int(episode_id), WIND_ESTIMATE_STREAM))
    return np.random.default_rng(seq)


def estimated_wind(episode: Episode, estimate: WindEstimate, seed: int) -> np.ndarray:
    """A seeded onboard wind estimate (T, 3): lagged true wind + bias + white noise.

    ``lag_k = lag_{k-1} + a (w_k - lag_{k-1})``, ``a = 1 - exp(-dt / tau)``, starting at
    the true wind (an estimator that has converged before the episode), plus a constant
    bias per episode and axis, N(0, bias_sd^2), and white noise N(0, noise_sd^2) per sample.
    Without `estimate.vertical` the down component is 0. Same (seed, id), same bytes.
    """
    w = episode.wind
    dt = float(episode.t[1] - episode.t[0]) if episode.length > 1 else 1.0
    a = 1.0 - np.exp(-dt / estimate.tau_s)
    lag, _ = lfilter([a], [1.0, a - 1.0], w, axis=0, zi=(1.0 - a) * w[:1])
    rng = estimate_stream(seed, episode.id)
    bias = rng.standard_normal(WIND_DIM) * estimate.bias_sd_mps
    noise = rng.standard_normal(w.shape) * estimate.noise_sd_mps
    out = lag + bias + noise
    if not estimate.vertical:
        out[:, 2] = 0.0
    return out


def episode_inputs(episode: Episode, modes: InputModes, seed: int
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The states (T, 12) and wind (T, 3) the network reads from `episode` in `modes`.

    `seed`: the dataset's seed (its manifest's), for the estimated wind.
    """
    states = observed_states(episode) if modes.states == "observed" else episode.states
    if modes.wind == "estimated":
        assert modes.estimate is not None  # input_modes refuses estimated without one
        wind = estimated_wind(episode, modes.estimate, seed)
    elif modes.wind == "withheld":
        wind = np.zeros_like(episode.wind)
    else:
        wind = episode.wind
    return states, wind


# -- evaluation: which modes, and what the results are labelled ---------------------------
#: What the stored columns of a dataset kind (its manifest's ``kind``) already are: a PX4
#: log holds the EKF's state estimates (its obs_* columns repeat them) and the log's own
#: wind estimate, so no noise or wind-estimate model is applied on top (docs/real-flight.md).
LOGGED: dict[str, InputModes] = {"px4": InputModes("observed", "estimated")}


@dataclass(frozen=True)
class EvaluationInputs:
    """The modes of one evaluation: as asked, as applied to the stored columns, and as trained.

    `modes` as asked, `applied` the transform of the stored columns (a logged estimate is used
    as is), `trained` the run's own modes.
    """

    modes: InputModes
    applied: InputModes
    trained: InputModes
    logged: InputModes | None

    @property
    def cross_mode(self) -> bool:
        """Evaluated in other modes than trained (asked, or forced by a logged dataset)."""
        held = self.logged or self.modes
        return ((self.modes.states, self.modes.wind) != (self.trained.states, self.trained.wind)
                or (held.states, held.wind) != (self.modes.states, self.modes.wind))

    def metrics(self) -> dict[str, Any]:
        """The ``inputs/...`` keys of metrics.json that label the result."""
        out: dict[str, Any] = {"inputs/states": self.modes.states, "inputs/wind": self.modes.wind,
                               "inputs/trained": self.trained.label,
                               "inputs/cross_mode": self.cross_mode,
                               "inputs/data": ("simulated" if self.logged is None
                                               else f"logged ({self.logged.label})")}
        if self.applied.wind == "estimated" and self.applied.estimate is not None:
            out.update({f"inputs/wind_estimate/{k}": v
                        for k, v in self.applied.estimate.__dict__.items()})
        return out


def _mode(value: Any) -> str | None:
    return None if value is None else ("true" if value is True else str(value))


def evaluation_inputs(trained: Mapping[str, Any] | None, asked: Mapping[str, Any] | None,
                      kind: str | None = None) -> EvaluationInputs:
    """The modes to evaluate a run in.

    Args:
        trained: the run's ``data.inputs`` (None: a run from before #14, clean and true).
        asked: ``evaluation.inputs``; a null ``states``/``wind`` takes the run's own mode,
            a null ``wind_estimate`` the run's own estimate parameters.
        kind: the dataset manifest's ``kind`` (``px4``: logged inputs, `LOGGED`).
    """
    run = input_modes(trained, "the run's data.inputs", require_estimate=False)
    asked = dict(asked or {})
    estimate = (trained or {}).get("wind_estimate") or asked.get("wind_estimate")
    modes = input_modes({"states": _mode(asked.get("states")) or run.states,
                         "wind": _mode(asked.get("wind")) or run.wind,
                         "wind_estimate": estimate}, "evaluation.inputs")
    logged = LOGGED.get(str(kind))
    applied = modes if logged is None else InputModes(
        modes.states, "true" if modes.wind == "estimated" else modes.wind)
    return EvaluationInputs(modes, applied, run, logged)
