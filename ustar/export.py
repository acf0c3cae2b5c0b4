"""Export a trained run's one-step map for onboard and external use (ONNX, TorchScript).

```python
from ustar.export import export_run
export_run("outputs/runs/E5/<time>", "onnx", "e5.onnx")      # or "torchscript", "e5.pt"
```

or ``python -m ustar.export run=RUN_DIR format=onnx out=FILE`` (conf/export.yaml).

The exported graph is the predictor's forward with the normalisation inside: physical units
in and out, float32, any batch size B, the run's history length H::

    inputs   states (B, H, 12), controls (B, H, 4), wind (B, H, 3)   (SPEC §1.1 order, SI)
    outputs  mean (B, 12): the state one step (dt) after the last history sample
             std (B, 12):  its predictive std, for variants with a Gaussian head (E5) only;
                           deterministic variants have no std output (a zero would read as
                           certainty). The std is the raw head's, before any post-hoc
                           calibration (RUN_DIR/calibration.json).

Each file carries a JSON description (`metadata`: variant, H, dt, channel names and units,
the checkpoint's SHA-256): ONNX under the model's ``metadata_props["ustar"]``, TorchScript
as the extra file ``ustar.json``. The file is written atomically, after the exported model
has been run on a check batch and found to agree with PyTorch.
"""

from __future__ import annotations

import copy
import importlib
import json
import logging
import math
import os
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from ustar.channels import CONTROL_DIM, CONTROL_NAMES, STATE_DIM, STATE_NAMES, UNITS, WIND_NAMES
from ustar.data.episodes import _atomic_replace, sha256_file
from ustar.errors import UserError
from ustar.models.predictor import NextStatePredictor
from ustar.nn.encoders import SpectralConv1d
from ustar.runs import load_run

#: What an exported file's `metadata` says it is (bump when inputs or outputs change).
FORMAT_ID = "ustar-onestep/1"
#: Export formats, the file suffix each is written with, and the packages each needs.
FORMATS: dict[str, tuple[str, tuple[str, ...]]] = {
    "onnx": (".onnx", ("onnx", "onnxscript", "onnxruntime")),
    "torchscript": (".pt", ()),
}
#: The pip extra that installs every format's packages.
EXTRA = "export"
INPUT_NAMES = ("states", "controls", "wind")
OUTPUT_NAMES = ("mean", "std")
#: The name of the metadata entry (ONNX ``metadata_props`` key; TorchScript ``<name>.json``).
METADATA_KEY = "ustar"
#: Example batch sizes: the export traces at one size and checks at another, so a batch size
#: fixed into the graph by mistake cannot pass (a batch of 1 would let torch.export
#: specialise the dimension).
TRACE_BATCH, CHECK_BATCH = 2, 3


class ExportError(UserError):
    """An export that cannot be made as asked (format, missing package, output path)."""


class OneStep(nn.Module):
    """The one-step map as an export sees it: tensors in, a tuple of tensors out.

    The library's predictor returns a `ustar.types.Prediction` (mean, std, named extras),
    which exporters cannot carry; this returns ``(mean,)`` or ``(mean, std)``.
    """

    def __init__(self, net: NextStatePredictor) -> None:
        super().__init__()
        self.net = net

    def forward(self, states: Tensor, controls: Tensor, wind: Tensor) -> tuple[Tensor, ...]:
        """Shapes: states (B, H, 12), controls (B, H, 4), wind (B, H, 3) -> (B, 12) each."""
        pred = self.net(states, controls, wind)
        return (pred.mean,) if pred.std is None else (pred.mean, pred.std)


class RealSpectralConv1d(nn.Module):
    """`SpectralConv1d` in real arithmetic, for ONNX: no complex tensors and no DFT operator.

    The same map, written out: the lowest `m` Fourier coefficients of each channel as
    products with cosine and sine rows (``X_k = sum_t x_t exp(-2 pi i k t / T)``), their
    complex product with the weights in real and imaginary parts, and the inverse real
    transform of those `m` modes (the others zero: ``x_t = sum_k c_k / T (Yr_k cos - Yi_k
    sin)(2 pi k t / T)``, ``c_k`` = 1 for the mean and the Nyquist mode, else 2, as
    ``irfft`` takes them). Matrix products, because onnxruntime's DFT of a length that is
    not a power of two costs O(T^2) per channel. Shares the original's weight.
    """

    def __init__(self, conv: SpectralConv1d) -> None:
        super().__init__()
        self.modes = conv.modes
        self.weight = conv.weight  # (C_in, C_out, modes, 2): real and imaginary parts

    def forward(self, x: Tensor) -> Tensor:
        """Shapes: x (B, C, T) -> (B, C, T)."""
        T = x.shape[-1]  # fixed by the run's history: the basis is a constant of the graph
        m = min(self.modes, T // 2 + 1)
        k = torch.arange(m, device=x.device)
        # k t reduced mod T in integers first, so every angle is in [0, 2 pi) and exact
        turns = (k[:, None] * torch.arange(T, device=x.device)[None, :]) % T
        angle = turns.to(x.dtype) * (2 * math.pi / T)
        cos, sin = torch.cos(angle), torch.sin(angle)  # (m, T)
        xr, xi = x @ cos.T, -(x @ sin.T)  # (B, C, m)
        wr, wi = self.weight[..., :m, 0], self.weight[..., :m, 1]

        def mix(a: Tensor, b: Tensor) -> Tensor:
            return torch.einsum("bit,iot->bot", a, b)

        weight = torch.full((m,), 2.0 / T, dtype=x.dtype, device=x.device)
        weight[0] = 1.0 / T
        if T % 2 == 0 and m == T // 2 + 1:
            weight[-1] = 1.0 / T  # the Nyquist mode
        yr = (mix(xr, wr) - mix(xi, wi)) * weight
        yi = (mix(xr, wi) + mix(xi, wr)) * weight
        return yr @ cos - yi @ sin


def _real_spectral(module: nn.Module) -> None:
    """Replace every `SpectralConv1d` below `module` by its `RealSpectralConv1d`, in place."""
    for name, child in module.named_children():
        if isinstance(child, SpectralConv1d):
            setattr(module, name, RealSpectralConv1d(child))
        else:
            _real_spectral(child)


def check_format(fmt: str) -> str:
    """The format's file suffix, once its packages import.

    Raises:
        ExportError: an unknown format, or a package of its extra that is not installed.
    """
    if fmt not in FORMATS:
        raise ExportError(f"format={fmt}: not a known export format; use one of "
                          f"{', '.join(FORMATS)}")
    suffix, packages = FORMATS[fmt]
    missing = []
    for name in packages:
        try:
            importlib.import_module(name)
        except ImportError:
            missing.append(name)
    if missing:
        verb = "is" if len(missing) == 1 else "are"
        raise ExportError(f"format={fmt} needs {', '.join(missing)}, which {verb} not "
                          f"installed: pip install 'ustar[{EXTRA}]' (or pip install "
                          f"{' '.join(missing)})")
    return suffix


def example_inputs(net: NextStatePredictor, history: int, batch: int,
                   seed: int = 0) -> tuple[Tensor, Tensor, Tensor]:
    """A plausible input batch: each channel near the training mean, within a tenth of its std.

    The statistics are those the checkpoint carries. For tracing and self-checks only.
    """
    gen = torch.Generator().manual_seed(seed)
    norm = net.norm

    def near(mean: Tensor, std: Tensor) -> Tensor:
        z = torch.randn(batch, history, mean.numel(), generator=gen)
        return mean.cpu() + 0.1 * std.cpu() * z

    inputs = slice(STATE_DIM, STATE_DIM + CONTROL_DIM), slice(STATE_DIM + CONTROL_DIM, None)
    return (near(norm.state_mean, norm.state_std),
            near(norm.input_mean[inputs[0]], norm.input_std[inputs[0]]),
            near(norm.input_mean[inputs[1]], norm.input_std[inputs[1]]))  # heading-frame wind


def metadata(config: Any, net: NextStatePredictor, checkpoint: Path,
             outputs: tuple[str, ...]) -> dict[str, Any]:
    """What an exported file says about itself: enough to build its inputs elsewhere."""
    return {
        "format": FORMAT_ID,
        "variant": str(config.name),
        "seed": int(config.seed),
        "history": int(config.data.history),
        "dt_s": float(net.dt),
        "inputs": {"states": list(STATE_NAMES), "controls": list(CONTROL_NAMES),
                   "wind": list(WIND_NAMES)},
        # what the run was trained on (ustar.data.inputs): withheld wind is ignored by the
        # graph; observed states want what an estimator gives, the last value held over gaps
        "input_modes": dict(net.inputs),
        "outputs": list(outputs),
        "units": dict(UNITS),
        "checkpoint": checkpoint.name,
        "checkpoint_sha256": sha256_file(checkpoint),
    }


def _torchscript(model: OneStep, example: tuple[Tensor, ...], outputs: tuple[str, ...],
                 meta: str) -> Callable[[Path], None]:
    # the tracer warns about the shape checks and constant tables of the physics prior: they
    # hold for any batch size (the check batch differs from the traced one)
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        traced = torch.jit.trace(model, example, check_trace=False)

    def write(path: Path) -> None:
        torch.jit.save(traced, str(path), _extra_files={f"{METADATA_KEY}.json": meta})

    return write


def _onnx(model: OneStep, example: tuple[Tensor, ...], outputs: tuple[str, ...],
          meta: str) -> Callable[[Path], None]:
    _real_spectral(model)
    batch = torch.export.Dim("batch", min=1)
    registry = logging.getLogger("torch.onnx._internal.exporter._registration")
    level = registry.level
    registry.setLevel(logging.ERROR)  # not "torchvision is not installed" for each of its ops
    try:
        with warnings.catch_warnings():  # the exporter's deprecation notes
            warnings.simplefilter("ignore")
            program = torch.onnx.export(
                model, example, dynamo=True, input_names=list(INPUT_NAMES),
                output_names=list(outputs), verify=False, verbose=False,
                dynamic_shapes={name: {0: batch} for name in INPUT_NAMES})
    finally:
        registry.setLevel(level)
    assert program is not None
    program.model.metadata_props[METADATA_KEY] = meta

    def write(path: Path) -> None:
        program.save(str(path))

    return write


def run_file(path: str | os.PathLike[str], fmt: str,
             inputs: tuple[Tensor, ...]) -> tuple[np.ndarray, ...]:
    """Run an exported file on `inputs` (states, controls, wind): its outputs as arrays.

    ONNX files run in onnxruntime on the CPU, TorchScript files in ``torch.jit``.
    """
    if fmt == "onnx":
        import onnxruntime as ort

        session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        feed = {n: t.numpy() for n, t in zip(INPUT_NAMES, inputs)}
        return tuple(session.run(None, feed))
    loaded = torch.jit.load(str(path), map_location="cpu")
    with torch.no_grad():
        return tuple(t.numpy() for t in loaded(*inputs))


def read_metadata(path: str | os.PathLike[str], fmt: str) -> dict[str, Any]:
    """The `metadata` an exported file carries."""
    if fmt == "onnx":
        import onnx

        props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
        return json.loads(props[METADATA_KEY])
    extra = {f"{METADATA_KEY}.json": ""}
    torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    return json.loads(extra[f"{METADATA_KEY}.json"])


def export_run(run_dir: str | os.PathLike[str], fmt: str, out: str | os.PathLike[str],
               tolerance: float | None = None) -> Path:
    """Export the one-step map of the run in `run_dir` to `out` (see the module docstring).

    Args:
        run_dir: a training run folder (its final checkpoint is exported).
        fmt: ``"onnx"`` or ``"torchscript"`` (`FORMATS`).
        out: the file to write (its folder is created).
        tolerance: if given, the written model must reproduce PyTorch's outputs on a check
            batch to this relative and absolute tolerance, or nothing is written.

    Returns:
        The written file.

    Raises:
        ExportError: an unknown format, a missing package, an output path that is a
            folder, or an exported model that disagrees with PyTorch.
        ustar.runs.RunError: a run folder that cannot be loaded.
    """
    check_format(fmt)
    out = Path(out)
    if out.is_dir():
        raise ExportError(f"out={out} is a folder; give the file to write, e.g. "
                          f"out={out / ('onestep' + FORMATS[fmt][0])}")
    config, module, ckpt = load_run(run_dir)
    net = module.net.float().eval()
    history = int(config.data.history)
    # a copy per export: exporters trace the module, and must not leave traced tensors in
    # the physics prior's caches of the caller's model
    model = OneStep(copy.deepcopy(net)).eval()
    example = example_inputs(net, history, TRACE_BATCH)
    # one eager call first: the physics prior builds constant tables lazily, in module-level
    # caches, which must hold real tensors before an exporter traces with fake ones
    with torch.no_grad():
        outputs = OUTPUT_NAMES[:len(model(*example))]
    meta = json.dumps(metadata(config, net, ckpt, outputs), sort_keys=True)
    make = _onnx if fmt == "onnx" else _torchscript
    write = make(model, example, outputs, meta)

    def write_checked(path: Path) -> None:
        write(path)
        if tolerance is None:
            return
        check = example_inputs(net, history, CHECK_BATCH, seed=1)
        with torch.no_grad():
            pred = net(*check)
        expected = [pred.mean] if pred.std is None else [pred.mean, pred.std]
        got = run_file(path, fmt, check)
        shapes = [tuple(a.shape) for a in got]
        if shapes != [tuple(t.shape) for t in expected]:
            raise ExportError(f"the exported {fmt} model returns shapes {shapes} for a batch "
                              f"of {CHECK_BATCH}; nothing written. Please report this with "
                              "the run's config.yaml")
        for name, want, have in zip(OUTPUT_NAMES, expected, got):
            diff = np.abs(have - want.numpy())
            if (diff > tolerance * (1 + np.abs(want.numpy()))).any():
                raise ExportError(f"the exported {fmt} model's {name} differs from PyTorch's "
                                  f"by up to {diff.max():.3g} on the check batch (tolerance "
                                  f"{tolerance:g}); nothing written. Please report this with "
                                  "the run's config.yaml")

    _atomic_replace(out, write_checked)
    return out


if __name__ == "__main__":  # python -m ustar.export: the app is ustar.cli.export
    from ustar.cli.export import main

    main()
