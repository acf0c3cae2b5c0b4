"""ustar.frames: one convention for every rotation, numpy and torch alike; the layer rule."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from ustar import frames
from ustar.channels import STATE_DIM
from ustar.physics import body_to_ned

PACKAGE = Path(__file__).resolve().parents[1] / "ustar"
RNG = np.random.default_rng(0)


def _states(n: int = 6, h: int = 5) -> np.ndarray:
    x = RNG.normal(size=(n, h, STATE_DIM))
    x[..., 8] = RNG.uniform(-7, 7, size=(n, h))  # unwrapped heading
    return x


@pytest.mark.parametrize("fn", ["heading_frame", "heading_frame_increment", "apply_increment",
                                "heading_error", "ned_marginal_std"])
def test_numpy_and_torch_give_the_same_numbers(fn: str) -> None:
    x, w = _states(), RNG.normal(size=(6, 5, 3))
    args = {
        "heading_frame": (x, w),
        "heading_frame_increment": (x[:, 0], x[:, 1]),
        "apply_increment": (x[:, 0], x[:, 1]),
        "heading_error": (x, x[:, ::-1], x[:, -1]),
        "ned_marginal_std": (np.abs(x[:, 0]), x[:, 0, 8]),
    }[fn]
    out_np = getattr(frames, fn)(*args)
    out_t = getattr(frames, fn)(*(torch.from_numpy(np.ascontiguousarray(a)) for a in args))
    pairs = zip(out_np, out_t) if fn == "heading_frame" else [(out_np, out_t)]
    for a, b in pairs:
        assert isinstance(a, np.ndarray) and isinstance(b, torch.Tensor)
        np.testing.assert_allclose(b.numpy(), a, rtol=1e-12, atol=1e-12)


def test_increment_round_trip_and_a_turned_aircraft_sees_the_same_increment() -> None:
    x0, x1 = _states()[:, 0], _states()[:, 1]
    d = frames.heading_frame_increment(x0, x1)
    np.testing.assert_allclose(frames.apply_increment(x0, d), x1, atol=1e-12)
    # turn the whole scene by 90 deg about down: the heading-frame increment is unchanged
    turn = np.pi / 2
    def turned(x: np.ndarray) -> np.ndarray:
        y = x.copy()
        y[:, 8] += turn
        y[:, 9], y[:, 10] = -x[:, 10], x[:, 9]  # rotate (north, east) by +90 deg
        return y
    np.testing.assert_allclose(frames.heading_frame_increment(turned(x0), turned(x1)), d,
                               atol=1e-12)


def test_one_rotation_convention_everywhere() -> None:
    euler = RNG.uniform(-1.2, 1.2, size=(50, 3))
    euler[:, 2] = RNG.uniform(-3.1, 3.1, size=50)  # any heading (quaternion_to_euler wraps psi)
    to_body = frames.dcm_ned_to_body(*euler.T)
    # the physics prior's fused body-to-NED matrix is its transpose
    r = body_to_ned(*torch.from_numpy(euler).T).numpy()
    np.testing.assert_allclose(r, np.swapaxes(to_body, -1, -2), atol=1e-12)
    # the quaternion of the same attitude gives the same matrix and the same angles
    q = frames.euler_to_quaternion(euler)
    np.testing.assert_allclose(frames.quaternion_to_dcm(q), r, atol=1e-12)
    np.testing.assert_allclose(frames.quaternion_to_euler(q), euler, atol=1e-12)


def test_frames_load_without_torch() -> None:
    code = "import sys, ustar.frames, ustar.data.generation.sim; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


def _all_imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    out = []
    for sub in ast.walk(tree):
        if isinstance(sub, ast.ImportFrom) and sub.module:
            out.append(sub.module)
        elif isinstance(sub, ast.Import):
            out.extend(a.name for a in sub.names)
    return out


LIBRARY = ("physics", "nn", "metrics", "data", "models", "lit")
ABOVE = ("ustar.eval", "ustar.training", "ustar.cli", "ustar.runs", "ustar.api")


@pytest.mark.parametrize("package", LIBRARY)
def test_layer_rule_no_arrow_runs_back_up(package: str) -> None:
    """The library below the entry points never imports evaluation, training or the CLI.

    Every import counts, lazy ones in functions too, except a module's
    ``if __name__ == "__main__"`` block (the `python -m` shim of a command).
    """
    bad = []
    for path in sorted((PACKAGE / package).rglob("*.py")):
        tree = ast.parse(path.read_text())
        main_blocks = [n for n in tree.body
                       if isinstance(n, ast.If) and "__main__" in ast.unparse(n.test)]
        skip = {id(s) for b in main_blocks for s in ast.walk(b)}
        for sub in ast.walk(tree):
            if id(sub) in skip:
                continue
            mods = [sub.module] if isinstance(sub, ast.ImportFrom) and sub.module else (
                [a.name for a in sub.names] if isinstance(sub, ast.Import) else [])
            bad += [f"{path.relative_to(PACKAGE.parent)}: {m}" for m in mods
                    if any(m == a or m.startswith(a + ".") for a in ABOVE)]
    assert not bad, "upward imports:\n" + "\n".join(bad)


def test_frames_and_channels_import_nothing_of_ustar_above_the_schema() -> None:
    assert [m for m in _all_imports(PACKAGE / "frames.py") if m.startswith("ustar")] == [
        "ustar.channels"]
    assert not [m for m in _all_imports(PACKAGE / "channels.py") if m.startswith("ustar")]
