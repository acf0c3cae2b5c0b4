"""The next-state predictor behind every variant E1-E8 (SPEC §3, our Table 4).

One module, configured by which blocks it has; each ``conf/experiment/E*.yaml`` picks them:

========  ===========  ========  =====  ========  ===========================================
variant   physics      encoder   gate   variance  next-state map
========  ===========  ========  =====  ========  ===========================================
E1        yes          --        --     --        d' = d + dt F
E2        --           GRU       --     --        x' = x + NN(history)
E3        yes          GRU       --     --        d' = d + dt (F + r)
E4        yes          GRU       yes    --        d' = d + dt (lambda F + g * r)
E5        yes          GRU       yes    yes       E4 + Gaussian head
E6        --           FNO       --     --        as E2
E7, E8    yes          FNO       --     --        as E3
========  ===========  ========  =====  ========  ===========================================

F is the physics prior's RK4-averaged derivative of the dynamic states d = (u..r) over the
step (``(rk4(x) - x) / dt``), r the learned derivative residual and g the state-dependent
gate. Kinematic states follow from d and d' exactly as the data reconstruct them
(``kinematic_step``), so the residual variants predict position and attitude physically.
Inputs are normalised inside the module (statistics in buffers, saved in every checkpoint).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import torch
from torch import Tensor, nn

from ustar.channels import HEADING_RELATIVE
from ustar.data.inputs import input_width, model_modes, network_channels
from ustar.data.normalization import Statistics
from ustar.frames import apply_increment, heading_frame, increment_frame, ned_marginal_std
from ustar.nn.encoders import GRUEncoder, encoder_spec
from ustar.nn.heads import GaussianHead, ResidualHead, SigmoidGate
from ustar.physics import kinematic_step, rk4_step
from ustar.types import DYNAMIC, DYNAMIC_DIM, INPUT_DIM, PSI_INDEX, STATE_DIM, Prediction
from ustar.utils.build import build


class Normalizer(nn.Module):
    """Training-set statistics as buffers: they travel with the state dict (SPEC §2)."""

    state_mean: Tensor
    state_std: Tensor
    input_mean: Tensor
    input_std: Tensor
    delta_mean: Tensor
    delta_std: Tensor
    fitted: Tensor

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("state_mean", torch.zeros(STATE_DIM))
        self.register_buffer("state_std", torch.ones(STATE_DIM))
        self.register_buffer("input_mean", torch.zeros(INPUT_DIM))
        self.register_buffer("input_std", torch.ones(INPUT_DIM))
        self.register_buffer("delta_mean", torch.zeros(STATE_DIM))
        self.register_buffer("delta_std", torch.ones(STATE_DIM))
        self.register_buffer("fitted", torch.tensor(False))

    def set(self, stats: Statistics) -> None:
        """Copy fitted statistics in (in place, so optimisers and devices are unaffected)."""
        for name, value in stats.__dict__.items():
            getattr(self, name).copy_(value)
        self.fitted.fill_(True)

    def statistics(self) -> Statistics:
        """The statistics held."""
        return Statistics(self.state_mean, self.state_std, self.input_mean, self.input_std,
                          self.delta_mean, self.delta_std)


def _mirror_gate_flag(module: nn.Module, incompatible_keys: Any) -> None:
    """After ``load_state_dict``: the forward's plain bool follows the loaded buffer."""
    assert isinstance(module, NextStatePredictor)
    module._gate_fixed = bool(module.gate_fixed_flag)


#: How a history's samples enter the encoder (``model.net.history_frame``):
#: ``current``: position and heading relative to the current (last) sample, in its heading
#: frame (SPEC §2; the window encoders' default); ``start``: the same, but relative to a
#: stateful rollout's start sample for every later sample; ``increment``: heading and
#: position as increments from each sample's predecessor (the stateful encoder's default;
#: `ustar.frames.increment_frame`).
HISTORY_FRAMES = ("current", "start", "increment")


def resolve_history_frame(frame: str | None, stateful: bool) -> str:
    """The history frame a predictor uses: `frame`, or the default for its encoder.

    Raises:
        ValueError: an unknown frame, ``current`` with a stateful encoder (whose hidden state
            would have to be re-expressed at every step), or ``start`` with a window encoder
            (which re-encodes every window in its own frame, so has no rollout start).
    """
    if frame is None:
        return "increment" if stateful else "current"
    if frame not in HISTORY_FRAMES:
        raise ValueError(f"model.net.history_frame={frame!r} is not one of "
                         f"{'|'.join(HISTORY_FRAMES)} (or null for the encoder's default)")
    if stateful and frame == "current":
        raise ValueError("model.net.history_frame=current moves with every sample, which a "
                         "stateful encoder cannot follow without re-encoding: use increment "
                         "or start, or null for the default (increment)")
    if not stateful and frame == "start":
        raise ValueError("model.net.history_frame=start is the frame of a stateful rollout's "
                         "start sample; a window encoder re-encodes every window: use current "
                         "or increment, or model/encoder=gru_stateful")
    return frame


class StreamState(NamedTuple):
    """What a stateful rollout carries between steps (`NextStatePredictor.advance`)."""

    hidden: Tensor     # the encoder's hidden state (layers, B, hidden)
    reference: Tensor  # the start sample (B, 12) (frame "start") or the last sample fed


class NextStatePredictor(nn.Module):
    """Predicts x_{k+1} from the history at k; see the module docstring for the variants.

    Args:
        dt: the sample interval [s].
        physics: spec of the physics prior (``_target_`` + kwargs), or None.
        encoder: spec of the history encoder (``_target_`` + kwargs, conf/model/encoder), or
            None (physics only).
        head: residual head kwargs (hidden, layers).
        gate: gate kwargs (hidden, init_logit), or None for no gate.
        uncertainty: Gaussian head kwargs (hidden, min_std, init_std), or None.
        lambda_init: initial value of the global physics coefficient (gated models).
        attitude_scheme: how `kinematic_step` integrates the Euler angles ("euler" matches
            JSBSim's recorded attitude about 200x closer than "heun", docs/physics.md).
        inputs: the input modes trained on (``{states, wind}``, `ustar.data.inputs`; None:
            clean states and true wind). They fix the input width (+1 ``held`` flag channel
            when observed, -3 wind channels when withheld) and are recorded in the
            checkpoint's hparams, so loading rebuilds the same network.
        history_frame: how history samples enter the encoder (`HISTORY_FRAMES`); None:
            ``increment`` for a stateful encoder, ``current`` (SPEC §2) otherwise.
    """

    gate_fixed_flag: Tensor  # the buffer behind `gate_fixed`

    def __init__(self, dt: float, physics: dict[str, Any] | None = None,
                 encoder: dict[str, Any] | None = None, head: dict[str, Any] | None = None,
                 gate: dict[str, Any] | None = None, uncertainty: dict[str, Any] | None = None,
                 lambda_init: float = 1.0, attitude_scheme: str = "euler",
                 inputs: dict[str, Any] | None = None,
                 history_frame: str | None = None) -> None:
        super().__init__()
        if physics is None and encoder is None:
            raise ValueError("a predictor needs a physics prior, an encoder, or both")
        if gate is not None and (physics is None or encoder is None):
            raise ValueError("the gate fuses physics with a residual: it needs both "
                             "model.net.physics and model.net.encoder")
        self.dt = float(dt)
        self.attitude_scheme = attitude_scheme
        self.inputs = model_modes(inputs)
        self.norm = Normalizer()
        self.physics = build(physics) if physics is not None else None
        self.encoder: nn.Module | None = None
        width = 0
        self.head: nn.Module | None = None
        if encoder is not None:
            self.encoder = build(encoder_spec(encoder), in_features=input_width(self.inputs))
            width = int(self.encoder.out_features)  # type: ignore[arg-type]
            # residual models learn the 6 dynamic derivatives, data models all 12 increments
            out = DYNAMIC_DIM if self.physics is not None else STATE_DIM
            self.head = ResidualHead(width, out, **(head or {}))
        self.history_frame = resolve_history_frame(
            history_frame, bool(getattr(self.encoder, "stateful", False)))
        self.gate = None
        self.log_lambda: nn.Parameter | None = None
        if gate is not None:
            assert self.encoder is not None
            gate_in = width + 2 * DYNAMIC_DIM
            self.gate = SigmoidGate(gate_in, DYNAMIC_DIM, **gate)
            # lambda = exp(log_lambda) stays positive: the physics branch can shrink, not flip
            self.log_lambda = nn.Parameter(torch.tensor(float(lambda_init)).log())
        self.variance = None
        if uncertainty is not None:
            if self.encoder is None:
                raise ValueError("the Gaussian head reads the encoder's features: "
                                 "model.net.uncertainty needs model.net.encoder")
            self.variance = GaussianHead(width, STATE_DIM, **uncertainty)
        # Stage switch (SPEC §3.1, set by StageSchedule): stage 1 holds gate and lambda at 1.
        # A buffer, so a checkpoint saved in that stage predicts the same after loading; the
        # forward reads its mirror, a plain bool, so it never syncs with the device and its
        # branch is fixed when the model is traced or exported.
        self.register_buffer("gate_fixed_flag", torch.tensor(False))
        self._gate_fixed = False
        self.register_load_state_dict_post_hook(_mirror_gate_flag)

    @property
    def gate_fixed(self) -> bool:
        """Whether the gate and lambda are held at 1 (E5 stage 1)."""
        return self._gate_fixed

    @gate_fixed.setter
    def gate_fixed(self, value: bool) -> None:
        self._gate_fixed = bool(value)
        self.gate_fixed_flag.fill_(self._gate_fixed)

    @property
    def probabilistic(self) -> bool:
        """Whether predictions carry a std."""
        return self.variance is not None

    @property
    def physics_coefficient(self) -> Tensor | None:
        """The global physics coefficient lambda (gated models)."""
        return None if self.log_lambda is None else self.log_lambda.exp()

    def features(self, states: Tensor, controls: Tensor, wind: Tensor,
                 reference: Tensor | None = None) -> Tensor:
        """Normalised network input per history sample, in the history frame.

        Frame ``current``: the heading frame of the last sample (SPEC §2), or of `reference`
        (B, 12), the start sample of a ``start``-frame rollout. Frame ``increment``: heading
        and position as increments from the predecessor, `reference` being the sample before
        the first (None: the first takes its successor's increment); those channels are
        z-scored with the one-step increment statistics (``delta``), which they follow.

        Shapes: states (B, H, 12), controls (B, H, 4), wind (B, H, 3) -> (B, H, 19)
        """
        mean, std = self.norm.input_mean, self.norm.input_std
        if self.history_frame == "increment":
            rel, wind_h = increment_frame(states, wind, reference)
            hr = HEADING_RELATIVE
            mean = torch.cat([mean[:hr.start], self.norm.delta_mean[hr], mean[hr.stop:]])
            std = torch.cat([std[:hr.start], self.norm.delta_std[hr], std[hr.stop:]])
        else:
            rel, wind_h = heading_frame(states, wind, reference)
        x = torch.cat([rel, controls, wind_h], dim=-1)
        return network_channels((x - mean) / std, states, self.inputs)

    def forward(self, states: Tensor, controls: Tensor, wind: Tensor) -> Prediction:
        """Next state from a history (physical units in and out).

        Shapes: states (B, H, 12), controls (B, H, 4), wind (B, H, 3) -> mean (B, 12)
        """
        feats = None
        if self.encoder is not None:
            feats = self.encoder(self.features(states, controls, wind))
        return self._predict(feats, states[:, -1], controls[:, -1], wind[:, -1])

    # -- incremental (stateful encoder) interface: what `rollout` drives -----------------
    @property
    def stateful(self) -> bool:
        """Whether rollouts advance the encoder's state instead of re-encoding a sliding window.

        The state advances by `begin`/`advance` (``model/encoder=gru_stateful``).
        """
        return bool(getattr(self.encoder, "stateful", False))

    @property
    def reencode_every(self) -> int | None:
        """Rollout steps between re-encodings of a stateful rollout's window (None: never).

        Set by ``model.net.encoder.reencode_every`` (or ``evaluation.reencode_every`` for an
        evaluation); see `ustar.models.rollout.rollout`.
        """
        return self.encoder.reencode_every if self.stateful else None  # type: ignore[union-attr]

    def begin(self, states: Tensor, controls: Tensor, wind: Tensor
              ) -> tuple[Prediction, StreamState]:
        """Encode a history once; the first prediction equals ``forward``'s.

        Every later sample enters relative to its predecessor (frame ``increment``) or to
        this history's last sample, the rollout's start (frame ``start``), so the hidden
        state never has to be re-expressed.
        Shapes: as ``forward``; the stream state carries the encoder's hidden state and the
        reference sample (B, 12): the history's last sample in both frames.
        """
        assert isinstance(self.encoder, GRUEncoder) and self.encoder.stateful
        last = states[:, -1]
        feats, hidden = self.encoder.begin(self.features(states, controls, wind))
        return (self._predict(feats, last, controls[:, -1], wind[:, -1]),
                StreamState(hidden, last))

    def advance(self, stream: StreamState, x: Tensor, c: Tensor, w: Tensor
                ) -> tuple[Prediction, StreamState]:
        """Append one sample and predict the next state: one GRU step, no re-encoding.

        The sample is the state x (B, 12), its controls c (B, 4) and wind w (B, 3).
        """
        assert isinstance(self.encoder, GRUEncoder)
        f = self.features(x[:, None], c[:, None], w[:, None], stream.reference)[:, 0]
        feats, hidden = self.encoder.advance(f, stream.hidden)
        # frame "increment": the next sample's predecessor is x; frame "start": the start
        ref = x if self.history_frame == "increment" else stream.reference
        return self._predict(feats, x, c, w), StreamState(hidden, ref)

    def sequence(self, states: Tensor, controls: Tensor, wind: Tensor, first: int
                 ) -> Prediction:
        """One-step predictions after every sample from `first` on, in one encoder pass.

        The prediction after sample k uses the samples 0..k, as a stateful rollout that began
        on the first `first` + 1 samples and was fed the recorded ones after them (teacher
        forcing); the one after sample `first` is ``forward``'s on ``states[:, :first + 1]``.
        Needs a stateful encoder in the increment frame (`StageSchedule`'s sequence training).

        Shapes: states (B, T, 12), controls (B, T, 4), wind (B, T, 3) -> mean
        (B * (T - first), 12), rows ordered sequence-major.
        """
        return self._sequence(states, controls, wind, first)[0]

    def begin_sequence(self, states: Tensor, controls: Tensor, wind: Tensor, first: int
                       ) -> tuple[Prediction, StreamState]:
        """`sequence`, plus the stream state of a rollout begun after each of those samples.

        Row i of the stream continues the rollout whose first prediction is row i of the
        prediction, exactly as `begin` on that sample's whole history would (rollout
        training from sequences, ``schedule.rollout_starts``). Needs a one-layer GRU: the
        sequence pass gives every sample's hidden state only for the top layer.
        """
        assert isinstance(self.encoder, GRUEncoder)
        if self.encoder.gru.num_layers != 1:
            raise ValueError("rollouts begun along a sequence need a one-layer GRU "
                             f"(model.net.encoder.layers=1), not {self.encoder.gru.num_layers}")
        pred, feats = self._sequence(states, controls, wind, first)
        reference = states[:, first:].reshape(-1, states.shape[-1])
        return pred, StreamState(feats[None], reference)

    def _sequence(self, states: Tensor, controls: Tensor, wind: Tensor, first: int
                  ) -> tuple[Prediction, Tensor]:
        """`sequence`'s prediction and the encoder features (B * (T - first), hidden) behind it."""
        assert isinstance(self.encoder, GRUEncoder) and self.history_frame == "increment"
        feats = self.encoder.sequence(self.features(states, controls, wind))[:, first:]
        feats = feats.reshape(-1, feats.shape[-1])
        flat = lambda t: t[:, first:].reshape(-1, t.shape[-1])  # noqa: E731
        return self._predict(feats, flat(states), flat(controls), flat(wind)), feats

    def _predict(self, feats: Tensor | None, x: Tensor, c: Tensor, w: Tensor) -> Prediction:
        """The next state from the encoder's features and the current sample (x, c, w)."""
        extras: dict[str, Tensor] = {}
        if self.physics is None:  # data-driven: increments of all 12 states, heading frame
            assert self.head is not None and feats is not None
            delta = self.norm.delta_mean + self.head(feats) * self.norm.delta_std
            mean = apply_increment(x, delta)
        else:
            d = x[:, DYNAMIC]
            if self.inputs["wind"] == "withheld":
                # trained without wind, the prior saw zero wind: so it does whatever the
                # caller passes (Model.step, an exported graph), as the encoder drops it
                w = torch.zeros_like(w)
            F = (rk4_step(self.physics, x, c, w, self.dt)[:, DYNAMIC] - d) / self.dt
            drift = F
            if self.head is not None:
                assert feats is not None
                scale = self.norm.delta_std[DYNAMIC] / self.dt  # derivative units
                r = self.head(feats) * scale
                lam = torch.ones((), device=x.device) if self.log_lambda is None else (
                    self.log_lambda.exp())
                if self.gate is not None and not self.gate_fixed:
                    assert self.log_lambda is not None
                    gate_in = torch.cat([feats, F / scale, (d - self.norm.state_mean[DYNAMIC])
                                         / self.norm.state_std[DYNAMIC]], dim=-1)
                    g = self.gate(gate_in)
                else:
                    g = torch.ones_like(r)
                    lam = torch.ones((), device=x.device)
                drift = lam * F + g * r
                extras.update(physics=lam * F, residual=g * r, physics_raw=F)
                if self.gate is not None:
                    extras["gate"] = g
            mean = kinematic_step(x, d + self.dt * drift, self.dt,
                                  attitude_scheme=self.attitude_scheme)
        std = None
        if self.variance is not None:
            assert feats is not None
            # the head's position std is in the heading frame, like its scale: report NED
            std = ned_marginal_std(self.variance(feats) * self.norm.delta_std,
                                   x[:, PSI_INDEX])
        return Prediction(mean=mean, std=std, extras=extras)
