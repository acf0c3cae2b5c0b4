"""The Python API: a trained run as a model you call from your own simulator or controller.

```python
import ustar
model = ustar.load_run("outputs/runs/E5/<time>")   # weights, normalisation, config
pred = model.predict(episode)                      # one-step: mean (and std) per state
traj = model.simulate(episode, start=k, steps=n)   # recursive rollout, true controls and wind
```

An *episode* is a pandas DataFrame, or a dict of 1-D numpy arrays, with the dataset's column
names (SPEC §1.1, ``ustar.channels``): the 12 states ``u v w p q r phi theta psi pos_n pos_e
pos_d``, the 4 controls ``elevator aileron rudder throttle`` and the NED wind ``wind_n
wind_e wind_d``, in SI units (m, m/s, rad, rad/s; controls normalised), sampled at the
run's ``dt``. Other columns are ignored. Only the samples a call reads must be finite: the
future states of a frame you fill with planned controls may be NaN.

Outputs are DataFrames on the episode's index, columns ``<state>_mean`` (and
``<state>_std`` for models with a variance head), in the state's unit (``ustar.channels.UNITS``).
See docs/api.md.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from statistics import NormalDist
from typing import Any, NamedTuple

import numpy as np
import pandas as pd
import torch
from torch import Tensor

from ustar.channels import CONTROL_NAMES, STATE_NAMES, WIND_NAMES
from ustar.data.episodes import Episode
from ustar.data.episodes import load_dataset as _load_dataset
from ustar.data.inputs import OBSERVED_COLUMNS, InputModes, episode_inputs, input_modes
from ustar.errors import UserError
from ustar.eval.calibration import Calibration, RunIdentity, load_calibration
from ustar.eval.evaluate import one_step_predictions
from ustar.frames import continuous_headings
from ustar.models.predictor import NextStatePredictor
from ustar.models.rollout import rollout, sample_rollout
from ustar.runs import load_run as _load_run

EpisodeLike = pd.DataFrame | Mapping[str, Any]

#: The columns a model reads, in the order of its state, control and wind channels.
INPUT_COLUMNS: tuple[str, ...] = (*STATE_NAMES, *CONTROL_NAMES, *WIND_NAMES)


class InputError(UserError):
    """An episode handed to the API that the model cannot read (columns, length, values)."""


class Step(NamedTuple):
    """The one-step map's output, physical units: ``mean`` (B, 12); ``std`` (B, 12) or None."""

    mean: Tensor
    std: Tensor | None


def _columns(episode: EpisodeLike, extra: Sequence[str] = ()) -> dict[str, np.ndarray]:
    """The model's input columns (and the `extra` ones) of an episode as float64 arrays.

    All of one length.
    """
    if isinstance(episode, pd.DataFrame):
        present = set(map(str, episode.columns))
        get = lambda c: episode[c].to_numpy()  # noqa: E731
    elif isinstance(episode, Mapping):
        present = set(episode)
        get = lambda c: np.asarray(episode[c])  # noqa: E731
    else:
        raise InputError(f"an episode must be a pandas DataFrame or a dict of numpy arrays, "
                         f"got {type(episode).__name__}")
    wanted = (*INPUT_COLUMNS, *extra)
    missing = [c for c in wanted if c not in present]
    if missing:
        raise InputError(f"the episode has no column(s) {missing}; it needs {list(wanted)} "
                         "(SPEC §1.1 names, SI units)")
    cols: dict[str, np.ndarray] = {}
    for c in wanted:
        try:
            arr = np.asarray(get(c), dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise InputError(f"column {c!r} is not numeric: {err}") from err
        if arr.ndim != 1:
            raise InputError(f"column {c!r} must be one-dimensional, got shape {arr.shape}")
        cols[c] = arr
    lengths = {len(a) for a in cols.values()}
    if len(lengths) != 1:
        raise InputError(f"the episode's columns differ in length: "
                         f"{ {c: len(a) for c, a in cols.items()} }")
    continuous_headings(cols)  # the heading frame subtracts headings: no 2 pi jumps
    return cols


def _require_finite(cols: dict[str, np.ndarray], names: Sequence[str], rows: slice,
                    index: pd.Index) -> None:
    for c in names:
        bad = ~np.isfinite(cols[c][rows])
        if bad.any():
            first = index[rows][int(np.argmax(bad))]
            raise InputError(f"column {c!r} is not finite at row {first!r} "
                             f"({int(bad.sum())} such rows among those this call reads); "
                             "fill or drop them first")


def _index(episode: EpisodeLike, length: int) -> pd.Index:
    return episode.index if isinstance(episode, pd.DataFrame) else pd.RangeIndex(length)


class Model:
    """A trained run, ready to call: weights, normalisation and the config it was trained with.

    Attributes:
        net: the next-state predictor (a ``torch.nn.Module``, in eval mode).
        config: the run's resolved training config (``config.yaml``).
        folder: the run folder; ``checkpoint`` the file the weights came from.
        calibration: the run's post-hoc calibration (``calibration.json``, fitted on val;
            docs/uncertainty.md), or None.
        name, seed, history, dt: the variant, training seed, history length H and step [s].
    """

    def __init__(self, net: NextStatePredictor, config: Any, folder: Path,
                 checkpoint: Path, calibration: Calibration | None = None) -> None:
        self.net = net.eval()
        self.config = config
        self.folder = folder
        self.checkpoint = checkpoint
        self.calibration = calibration
        self.name = str(config.name)
        self.seed = int(config.seed)
        self.history = int(config.data.history)
        self.dt = float(net.dt)
        # the run's input modes (ustar.data.inputs): observed runs read the episode's obs_*
        # columns (held at obs_available = 0); the given wind is the aircraft's own (an
        # estimate for an estimated-wind run: no estimate model on top); withheld: zero wind
        trained = input_modes(config.data.get("inputs"), "the run's data.inputs",
                              require_estimate=False)
        self.inputs = InputModes(trained.states,
                                 "true" if trained.wind == "estimated" else trained.wind)
        self._extra = OBSERVED_COLUMNS if trained.states == "observed" else ()

    def __repr__(self) -> str:
        return (f"Model({self.name}, seed={self.seed}, H={self.history}, dt={self.dt} s, "
                f"probabilistic={self.probabilistic}, from {self.checkpoint})")

    @property
    def probabilistic(self) -> bool:
        """Whether the model has a Gaussian variance head (E5), so outputs carry a std."""
        return self.net.variance is not None

    @property
    def device(self) -> torch.device:
        """Where the weights live (``model.to("cuda")`` moves them)."""
        return self.net.norm.state_mean.device

    def to(self, device: str | torch.device) -> Model:
        """Move the weights to `device`; returns the model."""
        self.net.to(device)
        return self

    @torch.no_grad()
    def step(self, states: Tensor, controls: Tensor, wind: Tensor) -> Step:
        """The tensor-level one-step map, for batch use (physical units, float32).

        Args:
            states: (B, H, 12) the history's states (a run trained on ``states=observed``:
                as an estimator gives them, the last value held over a gap).
            controls: (B, H, 4) the history's controls.
            wind: (B, H, 3) the history's wind (ignored by a run trained with
                ``wind=withheld``, whose prior sees still air, as in training).

        Returns:
            The predicted state one step after the last history sample.
        """
        pred = self.net(states.to(self.device), controls.to(self.device), wind.to(self.device))
        return Step(pred.mean, pred.std)

    def _episode(self, cols: dict[str, np.ndarray]) -> Episode:
        n = len(cols[STATE_NAMES[0]])
        return Episode(id=-1, subset="api", t=np.arange(n) * self.dt,
                       states=np.stack([cols[c] for c in STATE_NAMES], axis=1),
                       controls=np.stack([cols[c] for c in CONTROL_NAMES], axis=1),
                       wind=np.stack([cols[c] for c in WIND_NAMES], axis=1),
                       extra={c: cols[c] for c in self._extra})

    def _frame(self, mean: np.ndarray, std: np.ndarray | None, index: pd.Index) -> pd.DataFrame:
        data = {f"{s}_mean": mean[:, i] for i, s in enumerate(STATE_NAMES)}
        if std is not None:
            data.update({f"{s}_std": std[:, i] for i, s in enumerate(STATE_NAMES)})
        return pd.DataFrame(data, index=index)

    def predict(self, episode: EpisodeLike, calibrated: bool = True,
                batch_size: int = 4096) -> pd.DataFrame:
        """One-step predictions for every row of `episode`.

        Row t holds the prediction of the state at t from the H samples ending at t-1 (NaN
        where t < H): the same windows as the evaluation's one-step metrics (SPEC §4). The
        std is calibrated where the run has a one-step calibration, unless `calibrated` is
        False (the head's raw std).
        """
        cols = _columns(episode, self._extra)
        n = len(cols[STATE_NAMES[0]])
        index = _index(episode, n)
        if n < self.history + 1:
            raise InputError(f"the episode has {n} rows; a one-step prediction needs at least "
                             f"H + 1 = {self.history + 1}")
        _require_finite(cols, INPUT_COLUMNS, slice(0, n - 1), index)
        out = one_step_predictions(self.net, [self._episode(cols)], self.history, batch_size,
                                   self.inputs)
        mean = np.full((n, len(STATE_NAMES)), np.nan)
        mean[self.history:] = out["mean"]
        std = None
        if "std" in out:
            std = np.full_like(mean, np.nan)
            std[self.history:] = out["std"]
            if calibrated and self.calibration is not None and self.calibration.one_step:
                # a conformal calibration has a factor per level: take the one the
                # evaluation's NLL uses (the run's evaluation.uncertainty.mpiw_coverage)
                level = float(self.config.evaluation.uncertainty.mpiw_coverage)
                std = self.calibration.one_step.std(std, level)
        return self._frame(mean, std, index)

    @torch.no_grad()
    def simulate(self, episode: EpisodeLike, start: int, steps: int, samples: int = 0,
                 quantiles: Sequence[float] = (0.05, 0.25, 0.5, 0.75, 0.95), seed: int = 0,
                 calibrated: bool = True) -> pd.DataFrame:
        """Recursive rollout from the true history ending at row `start`.

        Driven by the episode's controls and wind (SPEC §4: only the states are fed back).

        Returns `steps` rows, on the episode's index rows start+1 .. start+steps. The states
        after `start` are not read (they may be NaN); the controls and wind of rows
        start-H+1 .. start+steps-1 are.

        With ``samples=0``: the deterministic rollout, ``<state>_mean``. With ``samples=N``
        (models with a Gaussian head): trajectory sampling, N particles each feeding back its
        own draw of the head (seeded by `seed`), giving ``<state>_mean`` (the particles'
        mean), ``<state>_std`` and ``<state>_q<pct>`` per quantile. Where the run has a
        rollout calibration (fitted on val rollouts at 95 %, per horizon and group;
        docs/uncertainty.md) the spread is scaled by it, interpolated in horizon, unless
        `calibrated` is False; the quantiles are Gaussian around the mean with that spread.
        """
        cols = _columns(episode, self._extra)
        n = len(cols[STATE_NAMES[0]])
        index = _index(episode, n)
        first = start - self.history + 1
        if first < 0:
            raise InputError(f"start={start}: the history of H = {self.history} samples ending "
                             f"there begins before row 0; use start >= {self.history - 1}")
        if steps < 1 or start + steps > n - 1:
            raise InputError(f"steps={steps} from start={start} needs rows up to "
                             f"{start + steps}, the episode has {n} (rows 0..{n - 1}); "
                             "use 1 <= steps <= n - 1 - start")
        if samples < 0 or (samples and not self.probabilistic):
            raise InputError(f"samples={samples}: trajectory sampling needs samples >= 1 and a "
                             f"model with a Gaussian head ({self.name} has none); for the "
                             "others use the seed ensemble, `python eval.py ensemble=SWEEP_DIR`")
        bad_q = [q for q in quantiles if not 0.0 < q < 1.0]
        if bad_q:
            raise InputError(f"quantiles must lie in (0, 1), got {bad_q}")
        _require_finite(cols, STATE_NAMES, slice(first, start + 1), index)
        _require_finite(cols, (*CONTROL_NAMES, *WIND_NAMES), slice(first, start + steps), index)
        ep = self._episode(cols)
        states, wind = episode_inputs(ep, self.inputs, 0)

        def tensor(a: np.ndarray) -> Tensor:
            return torch.from_numpy(a[None]).float().to(self.device)

        drive = slice(first, start + steps)  # controls and wind from the first history sample
        args = (tensor(states[first:start + 1]), tensor(ep.controls[drive]),
                tensor(wind[drive]), steps)
        rows = index[start + 1:start + steps + 1]
        if not samples:
            out = rollout(self.net, *args)
            return self._frame(out["mean"][0].double().cpu().numpy(), None, rows)
        generator = torch.Generator(device=self.device).manual_seed(int(seed))
        x = sample_rollout(self.net, *args, samples, generator)[0].double().cpu().numpy()
        with warnings.catch_warnings():  # a particle that diverged to inf/NaN leaves the moments
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(x, axis=0)
            std = np.nanstd(x, axis=0, ddof=1) if samples > 1 else np.zeros_like(mean)
        if calibrated:
            std = std * self._rollout_scale(steps)
        frame = self._frame(mean, std, rows)
        for q in quantiles:
            z = NormalDist().inv_cdf(q)
            for i, s in enumerate(STATE_NAMES):
                frame[f"{s}_q{100 * q:02g}"] = mean[:, i] + z * std[:, i]
        return frame

    def _rollout_scale(self, steps: int) -> np.ndarray:
        """The rollout calibration's scale of the spread at steps 1..`steps`, (steps, 12).

        Ones without a rollout calibration (and for groups it could not fit).
        """
        from ustar.eval.rollout_uncertainty import scale_at, scale_table

        fit = None if self.calibration is None else self.calibration.rollout
        if not fit:
            return np.ones((steps, len(STATE_NAMES)))
        horizons = [float(h) for h in fit["horizons_s"]]
        table = scale_table(fit, horizons, fit["coverage"])
        scale = scale_at(table, horizons, np.arange(1, steps + 1) * self.dt)
        return np.where(np.isfinite(scale), scale, 1.0)

def load_run(path: str | os.PathLike[str]) -> Model:
    """A trained run folder (or its checkpoint's folder) as a `Model` on the CPU.

    The weights come from the run's final checkpoint (``checkpoints/last.ckpt``), loaded
    with ``weights_only=True``; the normalisation statistics travel inside it, and the
    run's ``calibration.json`` (if any) is checked against that checkpoint and applied.
    """
    config, module, ckpt = _load_run(path)
    run = ckpt.parent.parent  # the run folder (also when given its checkpoints/ folder)
    calibration = load_calibration(run, RunIdentity.of(config, ckpt))
    return Model(module.net, config, run, ckpt, calibration)


def load_dataset(root: str | os.PathLike[str],
                 subsets: Sequence[str] | None = None) -> dict[str, list[pd.DataFrame]]:
    """A dataset folder as DataFrames: ``{subset: [episode, ...]}`` in id order.

    Every file is checked against the manifest's checksums first. Each frame holds every
    stored column (SPEC §1.1); ``frame.attrs`` has the episode's ``id``, ``subset`` and
    generation ``params``.
    """
    dataset = _load_dataset(root, subsets)
    frames: dict[str, list[pd.DataFrame]] = {}
    for subset in dataset.subsets:
        frames[subset] = []
        for ep in dataset.episodes(subset):
            frame = ep.to_table().to_pandas()
            frame.attrs.update(id=ep.id, subset=ep.subset, params=ep.params)
            frames[subset].append(frame)
    return frames
