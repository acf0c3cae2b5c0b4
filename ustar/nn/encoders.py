"""Temporal encoders: a history (B, H, F) becomes one feature vector (B, E).

All share the interface ``Encoder(in_features, ...)`` with an ``out_features`` attribute, so a
variant switches encoder by config (``model/encoder=tcn``).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


class GRUEncoder(nn.Module):
    """A GRU over the history; the last hidden state is the feature (the default encoder).

    ``stateful=True`` (``model/encoder=gru_stateful``) lets a rollout encode the history once
    (`begin`) and then advance the hidden state by one GRU step per predicted sample
    (`advance`): O(H + K) for a K-step rollout instead of the window path's O(H K). The
    predictor then feeds every sample in a frame that does not move (each sample against its
    predecessor), see `NextStatePredictor.begin`. The weights are the same either way: the
    flag changes only how a rollout drives them, never the one-step prediction.

    ``reencode_every=R`` (stateful only) restarts the hidden state every R rollout steps by
    encoding the rollout's trailing window of H samples afresh (`ustar.models.rollout`), so
    the GRU never runs more than H + R - 1 steps from a zero state: R = 1 re-encodes every
    step, as a window encoder does; None (the default) never re-encodes.
    """

    #: whether this encoder can advance its state one sample at a time
    can_be_stateful = True

    def __init__(self, in_features: int, hidden: int = 128, layers: int = 1,
                 dropout: float = 0.0, stateful: bool = False,
                 reencode_every: int | None = None) -> None:
        super().__init__()
        problem = check_reencode(stateful, reencode_every)
        if problem:
            raise ValueError(problem)
        self.gru = nn.GRU(in_features, hidden, num_layers=layers, batch_first=True,
                          dropout=dropout if layers > 1 else 0.0)
        self.out_features = hidden
        self.stateful = bool(stateful)
        self.reencode_every = None if reencode_every is None else int(reencode_every)

    def forward(self, x: Tensor) -> Tensor:
        """Shapes: x (B, H, F) -> (B, hidden)."""
        _, h = self.gru(x)  # h (layers, B, hidden)
        return h[-1]

    def begin(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Encode a whole sequence once.

        Shapes: x (B, H, F) -> feature (B, hidden), hidden state (layers, B, hidden).
        """
        _, h = self.gru(x)
        return h[-1], h

    def advance(self, x: Tensor, h: Tensor) -> tuple[Tensor, Tensor]:
        """One more sample. Shapes: x (B, F), h (layers, B, hidden) -> as `begin`."""
        _, h = self.gru(x[:, None], h)
        return h[-1], h

    def sequence(self, x: Tensor) -> Tensor:
        """The feature after every sample of a sequence (sequence training).

        Shapes: x (B, T, F) -> (B, T, hidden); its [:, k] is `begin`'s feature of x[:, :k+1]
        and, with one layer, also its hidden state.
        """
        out, _ = self.gru(x)
        return out


class TCNEncoder(nn.Module):
    """Causal dilated 1-D convolutions (dilation doubling per block) with residual links.

    With kernel k and n blocks the receptive field is 1 + 2 (k-1)(2^n - 1) samples; the
    feature is the output at the current (last) sample.
    """

    def __init__(self, in_features: int, hidden: int = 64, blocks: int = 4,
                 kernel_size: int = 3) -> None:
        super().__init__()
        self.inp = nn.Conv1d(in_features, hidden, 1)
        self.first = nn.ModuleList(nn.Conv1d(hidden, hidden, kernel_size, dilation=2**i)
                                   for i in range(blocks))
        self.second = nn.ModuleList(nn.Conv1d(hidden, hidden, kernel_size, dilation=2**i)
                                    for i in range(blocks))
        self.pads = [(kernel_size - 1) * 2**i for i in range(blocks)]
        self.out_features = hidden

    def forward(self, x: Tensor) -> Tensor:
        """Shapes: x (B, H, F) -> (B, hidden)."""
        h = self.inp(x.transpose(1, 2))  # (B, hidden, H)
        for c1, c2, pad in zip(self.first, self.second, self.pads):
            y = torch.relu(c1(nn.functional.pad(h, (pad, 0))))  # left pad: causal
            y = c2(nn.functional.pad(y, (pad, 0)))
            h = torch.relu(h + y)
        return h[:, :, -1]


class TransformerEncoder(nn.Module):
    """A small causal-free Transformer over the history; the last token is the feature."""

    def __init__(self, in_features: int, d_model: int = 64, heads: int = 4, layers: int = 2,
                 dim_feedforward: int = 128, dropout: float = 0.0, max_len: int = 512) -> None:
        super().__init__()
        self.embed = nn.Linear(in_features, d_model)
        pos = torch.arange(max_len)[:, None]
        freq = torch.exp(torch.arange(0, d_model, 2) * (-math.log(10000.0) / d_model))
        pe = torch.zeros(max_len, d_model)
        pe[:, 0::2], pe[:, 1::2] = torch.sin(pos * freq), torch.cos(pos * freq)
        self.positions: Tensor
        self.register_buffer("positions", pe, persistent=False)
        layer = nn.TransformerEncoderLayer(d_model, heads, dim_feedforward, dropout,
                                           batch_first=True, norm_first=True)
        self.body = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        self.out_features = d_model

    def forward(self, x: Tensor) -> Tensor:
        """Shapes: x (B, H, F) -> (B, d_model)."""
        H = x.shape[1]
        h = self.embed(x) + self.positions[-H:]  # position counted back from the current sample
        return self.body(h)[:, -1]


class SpectralConv1d(nn.Module):
    """Fourier layer: multiply the lowest `modes` frequencies by learned complex weights."""

    def __init__(self, channels: int, modes: int) -> None:
        super().__init__()
        self.modes = modes
        scale = 1.0 / channels
        self.weight = nn.Parameter(scale * torch.randn(channels, channels, modes, 2))

    def forward(self, x: Tensor) -> Tensor:
        """Shapes: x (B, C, T) -> (B, C, T)."""
        xf = torch.fft.rfft(x, dim=-1)  # (B, C, T//2+1)
        m = min(self.modes, xf.shape[-1])
        w = torch.view_as_complex(self.weight[..., :m, :].contiguous())
        out = torch.zeros_like(xf)
        out[..., :m] = torch.einsum("bit,iot->bot", xf[..., :m], w)
        return torch.fft.irfft(out, n=x.shape[-1], dim=-1)


class FNOEncoder(nn.Module):
    """1-D Fourier neural operator over the history's time axis (the operator encoder of E6-E8).

    Why an FNO rather than DeepONet: the input here is a function of time sampled on a fixed
    grid (the 1 s history), and the FNO maps that whole function to an output function on the
    same grid with global, resolution-independent spectral mixing, while DeepONet's branch
    net would flatten the history into a vector and lose its time structure. The layers map
    the history function to a latent function of time; its value at the current sample
    parameterises the next-state increment, and the future-state function over the horizon
    is produced by applying that map recursively, which the 50- and 250-step rollout training
    of E6-E8 supervises directly. The history is padded (reflection-free zero padding) to
    reduce the periodic wrap-around of the FFT.
    """

    def __init__(self, in_features: int, width: int = 64, modes: int = 16, layers: int = 4,
                 padding: int = 8) -> None:
        super().__init__()
        self.lift = nn.Linear(in_features + 1, width)  # + normalised time coordinate
        self.spectral = nn.ModuleList(SpectralConv1d(width, modes) for _ in range(layers))
        self.pointwise = nn.ModuleList(nn.Conv1d(width, width, 1) for _ in range(layers))
        self.padding = padding
        self.out_features = width

    def forward(self, x: Tensor) -> Tensor:
        """Shapes: x (B, H, F) -> (B, width)."""
        B, H, _ = x.shape
        grid = torch.linspace(-1.0, 0.0, H, device=x.device, dtype=x.dtype)
        h = self.lift(torch.cat([x, grid.expand(B, H)[..., None]], dim=-1)).transpose(1, 2)
        h = nn.functional.pad(h, (0, self.padding))
        for i, (spec, point) in enumerate(zip(self.spectral, self.pointwise)):
            h = spec(h) + point(h)
            if i < len(self.spectral) - 1:
                h = nn.functional.gelu(h)
        return h[:, :, H - 1]


#: The encoders a config may name by ``_target_`` (conf/model/encoder/<name>.yaml), by name.
ENCODERS: dict[str, type[nn.Module]] = {
    "gru": GRUEncoder,
    "tcn": TCNEncoder,
    "transformer": TransformerEncoder,
    "fno": FNOEncoder,
}
#: The ``_target_`` of each registered encoder (the config check accepts only these).
ENCODER_TARGETS: tuple[str, ...] = tuple(f"{c.__module__}.{c.__qualname__}"
                                         for c in ENCODERS.values())


def check_stateful(spec: dict[str, object]) -> str | None:
    """Why an encoder spec asking for ``stateful: true`` cannot have it, or None if it can.

    None too if it does not ask. Only encoders with ``can_be_stateful`` step one sample at a
    time.
    """
    if not spec.get("stateful"):
        return None
    cls = {t: c for t, c in zip(ENCODER_TARGETS, ENCODERS.values())}.get(str(spec.get("_target_")))
    if cls is not None and getattr(cls, "can_be_stateful", False):
        return None
    able = [n for n, c in ENCODERS.items() if getattr(c, "can_be_stateful", False)]
    return (f"model.net.encoder.stateful=true needs an encoder that advances its state one "
            f"sample at a time ({'|'.join(able)}), but model.net.encoder._target_ is "
            f"{spec.get('_target_')!r}, which re-encodes its whole window; use "
            "model/encoder=gru_stateful, or drop model.net.encoder.stateful")


def check_reencode(stateful: object, every: object,
                   key: str = "model.net.encoder.reencode_every", never: str | None = None
                   ) -> str | None:
    """Why `key` (the rollout steps between re-encodings) cannot be `every`, or None if it can.

    `never`: the word that `key` takes for "never re-encode" (an evaluation's, whose null
    means the run's own period); None: null says never.
    """
    if every is None:
        return None
    valid = "integer >= 1, " + (f"{never} (never re-encode) or null (the run's own period)"
                                if never else "or null (never re-encode)")
    says_never = never is not None and every == never
    if not says_never and (isinstance(every, bool) or not isinstance(every, int) or every < 1):
        return f"{key}={every!r}: the rollout steps between re-encodings must be an {valid}"
    if not stateful:
        return (f"{key}={every} re-encodes a stateful rollout's window, and this encoder is "
                "not stateful (it re-encodes every step anyway): use a model/encoder="
                "gru_stateful run (E5s), or drop reencode_every")
    return None


def encoder_spec(spec: dict[str, object]) -> dict[str, object]:
    """An encoder spec with its ``_target_``.

    Specs saved before encoders were built by ``_target_`` name them instead (``{name: gru,
    hidden: 128}``), and still load.
    """
    if "_target_" in spec or "name" not in spec:
        return dict(spec)
    out = {k: v for k, v in spec.items() if k != "name"}
    cls = ENCODERS.get(str(spec["name"]))
    out["_target_"] = f"{cls.__module__}.{cls.__qualname__}" if cls else str(spec["name"])
    return out
