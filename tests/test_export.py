"""Export (ustar.export): ONNX and TorchScript files agree with PyTorch on real windows.

Tiny smoke runs of E2 (GRU, no physics), E5 (gated physics + residual, Gaussian head) and E7
(physics + FNO) on the synthetic dataset, exported once per module in each format.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.conftest import _composer
from ustar.channels import STATE_NAMES
from ustar.cli.train import run
from ustar.data.episodes import load_dataset, sha256_file
from ustar.export import ExportError, check_format, export_run, read_metadata, run_file
from ustar.models.rollout import rollout
from ustar.runs import load_run
from ustar.utils.build import build

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = ("E2", "E5", "E7")
#: float32 parity of an exported file with PyTorch (issue #12: <= 1e-5), relative + absolute.
TOL = 1e-5
#: The rollout of the issue: 50 steps fed back, to the same tolerance (measured: 1e-6).
ROLLOUT_STEPS = 50


@pytest.fixture(scope="module")
def runs(tiny_root: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("export")
    out = {}
    for variant in VARIANTS:
        out[variant] = base / variant
        run(_composer(tiny_root, base)(f"experiment={variant}",
                                       f"paths.output_dir={out[variant]}"))
    return out


@pytest.fixture(scope="module")
def exported(runs: dict[str, Path]) -> Callable[[str, str], Path]:
    """A function (variant, fmt) -> the run's export, made once per module."""
    made: dict[tuple[str, str], Path] = {}

    def get(variant: str, fmt: str) -> Path:
        if (variant, fmt) not in made:
            if fmt == "onnx":
                pytest.importorskip("onnxruntime", reason="ONNX export needs the export extra")
            suffix = check_format(fmt)
            made[variant, fmt] = export_run(runs[variant], fmt,
                                            runs[variant] / "export" / f"onestep{suffix}")
        return made[variant, fmt]

    return get


@pytest.fixture(scope="module")
def windows(tiny_root: Path) -> tuple[torch.Tensor, ...]:
    """Real history windows (H = 50) from both test episodes, ending all along them."""
    h = 50
    states, controls, wind = [], [], []
    for ep in load_dataset(tiny_root, ["test"]).episodes("test"):
        for end in range(h, ep.length, 37):
            states.append(ep.states[end - h:end])
            controls.append(ep.controls[end - h:end])
            wind.append(ep.wind[end - h:end])
    return tuple(torch.from_numpy(np.stack(a)).float() for a in (states, controls, wind))


@pytest.mark.parametrize(("variant", "fmt"), [
    # ONNX export takes about 20 s a variant: E5's (the richest) runs by default, the rest -m slow
    pytest.param(v, f, marks=[pytest.mark.slow] * (f == "onnx" and v != "E5"))
    for v in VARIANTS for f in ("onnx", "torchscript")])
def test_export_matches_pytorch_on_real_windows(variant: str, fmt: str, runs, exported,
                                                windows) -> None:
    path = exported(variant, fmt)
    _, module, _ = load_run(runs[variant])
    with torch.no_grad():
        pred = module.net.eval()(*windows)
    want = [pred.mean] if pred.std is None else [pred.mean, pred.std]
    assert (pred.std is not None) == (variant == "E5")  # deterministic variants: no std output
    for batch in (len(windows[0]), 1):  # the batch dimension is dynamic
        got = run_file(path, fmt, tuple(t[:batch] for t in windows))
        assert len(got) == len(want)
        for have, expected in zip(got, want):
            np.testing.assert_allclose(have, expected[:batch].numpy(), rtol=TOL, atol=TOL)


def test_metadata_describes_the_inputs(runs, exported) -> None:
    for fmt in ("onnx", "torchscript"):
        path = exported("E5", fmt)
        meta = read_metadata(path, fmt)
        assert meta["variant"] == "E5" and meta["history"] == 50 and meta["dt_s"] == 0.02
        assert meta["inputs"]["states"] == list(STATE_NAMES)
        assert meta["input_modes"] == {"states": "clean", "wind": "true"}
        assert meta["outputs"] == ["mean", "std"]
        assert meta["checkpoint_sha256"] == sha256_file(runs["E5"] / "checkpoints/last.ckpt")
    assert read_metadata(exported("E2", "torchscript"), "torchscript")["outputs"] == ["mean"]


def test_rollout_driven_from_onnxruntime_matches_pytorch(runs, exported, tiny_root) -> None:
    h, start = 50, 60
    ep = load_dataset(tiny_root, ["test"]).episodes("test")[0]
    first = start - h + 1
    drive = slice(first, start + ROLLOUT_STEPS)
    tensor = lambda a: torch.from_numpy(a[None]).float()  # noqa: E731
    states, controls, wind = (tensor(ep.states[first:start + 1]), tensor(ep.controls[drive]),
                              tensor(ep.wind[drive]))
    _, module, _ = load_run(runs["E5"])
    with torch.no_grad():
        ref = rollout(module.net.eval(), states, controls, wind, ROLLOUT_STEPS)["mean"][0]
    ort = pytest.importorskip("onnxruntime", reason="ONNX export needs the export extra")
    session = ort.InferenceSession(str(exported("E5", "onnx")),
                                   providers=["CPUExecutionProvider"])
    history, c, w = states.numpy(), controls.numpy(), wind.numpy()
    means = []
    for j in range(ROLLOUT_STEPS):  # feed the mean back; controls and wind from the record
        mean, _ = session.run(None, {"states": history, "controls": c[:, j:j + h],
                                     "wind": w[:, j:j + h]})
        means.append(mean[0])
        history = np.concatenate([history[:, 1:], mean[:, None]], axis=1)
    diff = np.abs(np.stack(means) - ref.numpy())
    assert (diff <= TOL * (1 + np.abs(ref.numpy()))).all(), diff.max()


def test_gate_fixed_checkpoint_predicts_identically_after_loading(cfg, windows) -> None:
    net = build(cfg("experiment=E5").model).net.eval()
    with torch.no_grad():
        net.log_lambda.fill_(0.5)  # lambda != 1, so a fixed gate changes the prediction
        free = net(*windows).mean
        net.gate_fixed = True
        fixed = net(*windows).mean
    assert not torch.equal(free, fixed)
    state = net.state_dict()
    assert bool(state["gate_fixed_flag"])
    fresh = build(cfg("experiment=E5").model).net.eval()
    assert not fresh.gate_fixed
    fresh.load_state_dict(state)
    assert fresh.gate_fixed
    with torch.no_grad():
        assert torch.equal(fresh(*windows).mean, fixed)
    net.gate_fixed = False  # and back: loading a free state releases a fixed gate
    fresh.load_state_dict(net.state_dict())
    assert not fresh.gate_fixed
    with torch.no_grad():
        assert torch.equal(fresh(*windows).mean, free)


def test_export_errors_name_the_fix(runs, tmp_path: Path, monkeypatch) -> None:
    with pytest.raises(ExportError, match="format=tflite: not a known export format; use one "
                                          "of onnx, torchscript"):
        export_run(runs["E2"], "tflite", tmp_path / "x")
    with pytest.raises(ExportError, match=r"out=.* is a folder"):
        export_run(runs["E2"], "torchscript", tmp_path)
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # as if it were not installed
    with pytest.raises(ExportError, match=r"needs onnxruntime, .*pip install 'ustar\[export\]'"):
        export_run(runs["E2"], "onnx", tmp_path / "x.onnx")
    assert not list(tmp_path.iterdir())


def test_missing_extra_is_one_line_exit_2(runs, tmp_path: Path, monkeypatch, capsys) -> None:
    from ustar.cli.export import main

    monkeypatch.setitem(sys.modules, "onnxruntime", None)
    monkeypatch.setattr(sys, "argv", ["ustar.export", f"run={runs['E2']}", "format=onnx",
                                      f"out={tmp_path / 'e2.onnx'}"])
    with pytest.raises(SystemExit) as stop:
        main()
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: format=onnx needs onnxruntime, which is not installed: pip install "
                   "'ustar[export]' (or pip install onnxruntime)"]
    assert not (tmp_path / "e2.onnx").exists()


def test_unknown_format_from_the_command_line(tmp_path: Path) -> None:
    out = tmp_path / "model.tflite"
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    proc = subprocess.run([sys.executable, "-m", "ustar.export", f"run={tmp_path}",
                           "format=tflite", f"out={out}"], cwd=ROOT, capture_output=True,
                          text=True, timeout=300, env={**env, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "error: format=tflite: not a known export format; use one of onnx, torchscript"]
    assert not out.exists()



def test_command_line_export_checks_and_describes_the_file(runs, monkeypatch, capsys) -> None:
    from ustar.cli.export import main

    monkeypatch.setattr(sys, "argv", ["ustar.export", f"run={runs['E5']}",
                                      "format=torchscript"])
    main()  # out=null: RUN_DIR/export/onestep.pt, self-checked at conf/export.yaml's tolerance
    out = capsys.readouterr().out.splitlines()
    path = runs["E5"] / "export" / "onestep.pt"
    assert out[0] == f"exported: {path.resolve()}"
    assert out[1].strip() == ("E5 (seed 42), dt 0.02 s: inputs states (B, 50, 12), controls "
                              "(B, 50, 4), wind (B, 50, 3); outputs mean, std (B, 12)")
    assert read_metadata(path, "torchscript")["outputs"] == ["mean", "std"]


def test_an_export_that_disagrees_with_pytorch_writes_nothing(runs, tmp_path: Path,
                                                              monkeypatch) -> None:
    import ustar.export

    real = ustar.export.run_file
    monkeypatch.setattr(ustar.export, "run_file",
                        lambda *a: tuple(x + 1e-3 for x in real(*a)))  # a broken exporter
    with pytest.raises(ExportError, match=r"mean differs from PyTorch's by up to 0\.001"):
        export_run(runs["E2"], "torchscript", tmp_path / "e2.pt", tolerance=TOL)
    assert not list(tmp_path.iterdir())  # neither the file nor a temporary one
