"""The pull of the hybrid toward the physics prior (``model.prior_penalty``, issue 15 §3)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from ustar.cli.train import ConfigError, validate
from ustar.data.episodes import load_dataset
from ustar.data.normalization import fit_statistics
from ustar.data.windows import WindowDataset
from ustar.lit import losses
from ustar.lit.dynamics import DynamicsModule
from ustar.models.rollout import rollout
from ustar.types import DYNAMIC, Window
from ustar.utils.build import build, to_plain


def test_prior_deviation_is_the_scaled_gap_between_the_hybrid_and_the_prior() -> None:
    F = torch.tensor([[[2.0, -1.0, 0.5, 0.0, 1.0, 4.0]]])
    scale = torch.tensor([1.0, 2.0, 0.5, 1.0, 1.0, 4.0])
    # the bare prior (lambda = 1, no residual) deviates by nothing
    assert float(losses.prior_deviation(F, torch.zeros_like(F), F, scale)) == 0.0
    lam, r = 0.5, torch.tensor([[[1.0, 1.0, 1.0, 1.0, 1.0, 1.0]]])
    dev = ((lam * F + r - F) / scale) ** 2
    got = losses.prior_deviation(lam * F, r, F, scale)
    assert math.isclose(float(got), float(dev.mean()), rel_tol=1e-6)


def _e3(cfg, tiny_root: Path, penalty: float, horizon: int = 1
        ) -> tuple[DynamicsModule, Window]:
    """An untrained E3 module normalised on the tiny data, and 16 training windows."""
    c = cfg("experiment=E3", f"model.prior_penalty={penalty}")
    torch.manual_seed(0)
    module: DynamicsModule = build(c.model)
    data = load_dataset(str(tiny_root), ["train"])
    module.net.norm.set(fit_statistics(data.episodes("train"), int(c.data.history)))
    windows = WindowDataset(data.episodes("train"), int(c.data.history), horizon, stride=20)
    module.horizon = horizon
    module.log = module.log_dict = lambda *a, **k: None  # type: ignore[method-assign]
    return module, windows.__getitems__(list(range(16)))


@pytest.mark.parametrize("horizon", [1, 8])
def test_the_penalty_adds_the_weighted_deviation_of_the_rollout(cfg, tiny_root,
                                                                horizon) -> None:
    with torch.no_grad():
        plain, batch = _e3(cfg, tiny_root, 0.0, horizon)
        pulled, _ = _e3(cfg, tiny_root, 2.5, horizon)
        pulled.net.head.net[-1].weight.normal_(std=0.1)  # a residual worth penalising
        plain.net.load_state_dict(pulled.net.state_dict())
        out = rollout(pulled.net, batch.states, batch.controls, batch.wind, horizon,
                      ("physics", "residual", "physics_raw"))
        scale = pulled.net.norm.delta_std[DYNAMIC] / pulled.net.dt
        dev = losses.prior_deviation(out["physics"], out["residual"], out["physics_raw"],
                                     scale)
        assert float(dev) > 0
        gap = pulled.training_step(batch, 0) - plain.training_step(batch, 0)
    assert math.isclose(float(gap), 2.5 * float(dev), rel_tol=1e-4)


def test_the_penalty_shrinks_the_learned_residual(cfg, tiny_root) -> None:
    """Training on the pull alone drives the residual toward zero; the mse alone does not."""
    def residual_after(penalty: float, mse: float) -> float:
        module, batch = _e3(cfg, tiny_root, penalty)
        module.loss_weights = {"mse": mse}
        module.net.head.net[-1].weight.data.normal_(std=0.1)
        opt = torch.optim.Adam(module.net.head.parameters(), lr=1e-2)
        for _ in range(30):
            opt.zero_grad()
            module.training_step(batch, 0).backward()
            opt.step()
        with torch.no_grad():
            pred = module.predict_window(batch)
        return float((pred.extras["residual"] / (module.net.norm.delta_std[DYNAMIC]
                                                 / module.net.dt)).pow(2).mean())

    assert residual_after(100.0, 1e-6) < 0.1 * residual_after(0.0, 1.0)


def test_prior_penalty_is_recorded_and_logged(cfg) -> None:
    c = cfg("experiment=E3", "model.prior_penalty=0.5")
    module: DynamicsModule = build(c.model)
    assert module.prior_penalty == 0.5 and module.hparams["prior_penalty"] == 0.5
    assert to_plain(cfg("experiment=E3").model)["prior_penalty"] == 0.0


@pytest.mark.parametrize(("overrides", "message"), [
    (("experiment=E2", "model.prior_penalty=0.1"), "E2 has no residual"),
    (("experiment=E1", "model.prior_penalty=0.1"), "E1 has no residual"),
    (("experiment=E5", "model.prior_penalty=-1"), "not a number >= 0"),
])
def test_prior_penalty_without_a_residual_is_a_config_error(cfg, overrides, message) -> None:
    with pytest.raises(ConfigError, match=message):
        validate(cfg(*overrides))
