"""Every experiment composes and builds; each variant's forward has the right form."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from ustar.cli.train import make_datamodule
from ustar.data.datamodule import FlightDataModule
from ustar.models.rollout import rollout
from ustar.types import STATE_DIM
from ustar.utils.build import build

CONF = Path(__file__).parents[1] / "conf"
EXPERIMENTS = sorted(p.stem for p in (CONF / "experiment").glob("E*.yaml"))


@pytest.fixture(scope="module")
def tiny_batch(tiny_root: Path):
    """A batch of real windows (horizon 8) and the fitted statistics."""
    dm = FlightDataModule(str(tiny_root), history=50, horizon=8, batch_size=16)
    dm.setup()
    return next(iter(dm.train_dataloader())), dm.stats


def test_there_are_the_papers_eight_experiments_and_ours() -> None:
    # the paper's eight, then ours (E9: E5 + rollout fine-tune); variants of them carry a
    # suffix (E5s: E5 with the stateful encoder, E5ss and E5sr: trained on sequences, E5sre:
    # re-encoding its rollouts; E5p: E5 pulled toward its prior)
    assert [f"E{i}" for i in range(1, 10)] == [e for e in EXPERIMENTS if e[1:].isdigit()]


@pytest.mark.jsbsim  # the prior-accuracy check at the end needs a real aircraft's data
@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_variant_forward(cfg, jsbsim_batch, experiment: str) -> None:
    batch, stats = jsbsim_batch
    module = build(cfg(f"experiment={experiment}", "init_from=null").model)
    module.net.norm.set(stats)
    with torch.no_grad():
        pred = module.predict_window(batch)
    assert pred.mean.shape == (batch.size, STATE_DIM)
    assert torch.isfinite(pred.mean).all()
    if experiment in ("E5", "E5s", "E5ss", "E5sr", "E5sre", "E5p", "E9"):  # a Gaussian head
        assert pred.std is not None and pred.std.shape == pred.mean.shape
        assert bool((pred.std > 0).all())
    else:
        assert pred.std is None
    if experiment in ("E4", "E5", "E5s", "E5ss", "E5sr", "E5sre", "E5p", "E9"):  # gated
        gate = pred.extras["gate"]
        assert gate.shape == (batch.size, 6)
        assert bool(((gate > 0) & (gate < 1)).all())
        assert module.net.physics_coefficient.item() == pytest.approx(1.0)
    # untrained learned variants start at their prior: next state close to the record
    err = (pred.mean - batch.future[:, 0]).abs() / stats.delta_std
    assert float(err[:, :6].median()) < 20.0


def test_physics_only_has_no_trainable_parameters(cfg) -> None:
    module = build(cfg("experiment=E1").model)
    assert not [p for p in module.parameters() if p.requires_grad]


def test_rollout_buffer_and_autograd_paths_agree(cfg, tiny_batch) -> None:
    """The in-place buffer (no grad) and the concatenating path (grad) give one rollout."""
    batch, stats = tiny_batch
    module = build(cfg("experiment=E3").model)
    module.net.norm.set(stats)
    with torch.no_grad():
        a = rollout(module.net, batch.states, batch.controls, batch.wind, 8)["mean"]
    b = rollout(module.net, batch.states, batch.controls, batch.wind, 8)["mean"]
    assert b.requires_grad
    torch.testing.assert_close(a, b.detach())
    # the first step equals the one-step prediction
    torch.testing.assert_close(a[:, 0], module.predict_window(batch).mean.detach())


def test_rollout_needs_enough_controls(cfg, tiny_batch) -> None:
    batch, _ = tiny_batch
    module = build(cfg("experiment=E2").model)
    with pytest.raises(ValueError, match="needs 58 control"):
        rollout(module.net, batch.states, batch.controls[:, :50], batch.wind, 9)


def test_windows_are_views_of_one_array(tiny_root: Path) -> None:
    dm = FlightDataModule(str(tiny_root), history=50, horizon=4)
    dm.setup()
    data = dm.windows("train", 4)
    item = data[3]
    assert item.states.untyped_storage().data_ptr() == data.base.untyped_storage().data_ptr()
    ep = dm.episodes("train")[0]
    torch.testing.assert_close(item.states[0].double(), torch.from_numpy(ep.states[3:53]),
                               rtol=0, atol=1e-4 * (1 + abs(ep.states).max()))
    torch.testing.assert_close(item.future[0, 0].double(), torch.from_numpy(ep.states[53]),
                               rtol=1e-6, atol=1e-4)
    # 3 episodes of 201 samples: 201 - 50 - 4 + 1 windows each
    assert len(data) == 3 * (201 - 50 - 4 + 1)


def test_split_is_by_episode(tiny_root: Path) -> None:
    dm = FlightDataModule(str(tiny_root))
    dm.setup()
    ids = {s: {e.id for e in dm.episodes(s)} for s in ("train", "val", "test")}
    assert not (ids["train"] & ids["val"]) and not (ids["train"] & ids["test"])
    assert not (ids["val"] & ids["test"])


def test_statistics_come_from_training_episodes_only(tiny_root: Path) -> None:
    dm = FlightDataModule(str(tiny_root))
    dm.setup()
    import numpy as np

    train = np.concatenate([e.states for e in dm.episodes("train")])
    torch.testing.assert_close(dm.stats.state_mean, torch.from_numpy(train.mean(0)).float())


def test_make_datamodule_serves_the_longest_stage_horizon(cfg) -> None:
    dm = make_datamodule(cfg("experiment=E2"), horizon=8)
    assert dm.horizon == 8 and dm.history == 50


def _rotate(x: torch.Tensor, wind: torch.Tensor, a: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Turn a whole scenario by `a` about the down axis: headings, positions and wind."""
    import math

    c, s = math.cos(a), math.sin(a)
    x = x.clone()
    n, e = x[..., 9].clone(), x[..., 10].clone()
    x[..., 9], x[..., 10] = c * n - s * e, s * n + c * e
    x[..., 8] = x[..., 8] + a
    w = wind.clone()
    w[..., 0], w[..., 1] = c * wind[..., 0] - s * wind[..., 1], s * wind[..., 0] + c * wind[..., 1]
    return x, w


@pytest.mark.parametrize("experiment", ["E2", "E3", "E6"])
def test_predictions_turn_with_the_scenario(cfg, tiny_batch, experiment: str) -> None:
    """SPEC §2: no network sees the absolute heading; a turned scenario gives a turned answer."""
    batch, stats = tiny_batch
    torch.manual_seed(0)
    module = build(cfg(f"experiment={experiment}").model)
    module.net.norm.set(stats)
    torch.nn.init.normal_(module.net.head.net[-1].weight, std=0.05)  # a non-trivial output
    H = batch.history
    with torch.no_grad():
        ref = module.net(batch.states, batch.controls[:, :H], batch.wind[:, :H]).mean
        states, wind = _rotate(batch.states, batch.wind[:, :H], 1.1)
        turned = module.net(states, batch.controls[:, :H], wind).mean
    expected, _ = _rotate(ref, batch.wind[:, 0], 1.1)
    torch.testing.assert_close(turned.double(), expected.double(), rtol=1e-4, atol=2e-3)
