"""The lean GPU path, tested on the CPU.

A training step with no device-to-host read (``lean_step``), its deferred non-finite check,
and windows kept on the training device (``data.on_device``).

A CPU has no host-device boundary, so these tests count the reads that would cross it
(``Tensor.item``, ``bool``, ``float``, ``int``, ``tolist``, ``cpu``, ``numpy``: the Python
methods; a sync inside a C++ operator, such as ``nonzero`` or boolean-mask indexing, is not
seen) and put the windows on torch's ``meta`` device, which holds shapes only: every gather
on it is a gather that stayed there.
"""

from __future__ import annotations

import sys
from collections import Counter
from types import SimpleNamespace

import lightning as L
import pytest
import torch

from ustar.callbacks.progress import LeanProgressBar
from ustar.cli.train import ConfigError, is_lean, make_datamodule, validate
from ustar.data.datamodule import FlightDataModule, ShardedBatchSampler
from ustar.lit.dynamics import DynamicsModule, NonFiniteLossError
from ustar.utils.build import build

READS = ("item", "__bool__", "__float__", "__int__", "tolist", "cpu", "numpy")


def count_reads(monkeypatch: pytest.MonkeyPatch) -> Counter:
    """Count host reads of tensors from outside torch.

    The optimizer's CPU step counters are torch's own and stay on the host on a GPU too.
    """
    counts: Counter = Counter()
    for name in READS:
        original = getattr(torch.Tensor, name)

        def counted(self, *args, _original=original, _name=name):
            caller = sys._getframe(1).f_globals.get("__name__", "")
            if not caller.startswith("torch."):
                counts[f"{caller}.{_name}"] += 1
            return _original(self, *args)

        monkeypatch.setattr(torch.Tensor, name, counted)
    return counts


def fit(cfg, monkeypatch: pytest.MonkeyPatch, steps: int, lean: bool,
        experiment: str = "E2") -> tuple[int, dict[str, torch.Tensor]]:
    """Host reads of `steps` training steps of `experiment`, and the weights they end with."""
    c = cfg(f"experiment={experiment}", "data.batch_size=8", "data.train_stride=1")
    dm = make_datamodule(c, horizon=1)
    dm.prepare_data()
    dm.setup()
    L.seed_everything(0)
    module: DynamicsModule = build(c.model)
    module.net.norm.set(dm.stats)
    every = 1000 if lean else 1
    module.read_every = every
    trainer = L.Trainer(accelerator="cpu", max_epochs=1, limit_train_batches=steps,
                        limit_val_batches=0, num_sanity_val_steps=0, logger=False,
                        enable_checkpointing=False, log_every_n_steps=every,
                        callbacks=[LeanProgressBar(refresh_rate=every)], enable_model_summary=False)
    with monkeypatch.context() as patch:
        counts = count_reads(patch)
        trainer.fit(module, datamodule=dm)
    return sum(counts.values()), {k: v.clone() for k, v in module.state_dict().items()}


def test_a_lean_step_reads_nothing_back_and_trains_the_same_weights(cfg, monkeypatch) -> None:
    few, _ = fit(cfg, monkeypatch, 2, lean=True)
    many, lean_weights = fit(cfg, monkeypatch, 6, lean=True)
    assert many == few  # four more steps, not one more read
    default_few, _ = fit(cfg, monkeypatch, 2, lean=False)
    default_many, weights = fit(cfg, monkeypatch, 6, lean=False)
    assert default_many - default_few >= 4  # the per-step check and progress bar read
    assert weights.keys() == lean_weights.keys()
    for key, value in weights.items():
        torch.testing.assert_close(lean_weights[key], value, rtol=0, atol=0)


@pytest.mark.parametrize("experiment", ["E5", "E5s"])
def test_the_hybrid_forward_reads_nothing_back(cfg, monkeypatch, experiment: str) -> None:
    """The prior, the gate and the variance head, window and stateful encoders (stage 1)."""
    assert (fit(cfg, monkeypatch, 6, True, experiment)[0]
            == fit(cfg, monkeypatch, 2, True, experiment)[0])


def test_a_lean_step_stops_a_non_finite_run_before_any_checkpoint(cfg) -> None:
    c = cfg("experiment=E2")
    dm = make_datamodule(c, horizon=1)
    dm.prepare_data()
    dm.setup()
    module: DynamicsModule = build(c.model)
    module.net.norm.set(dm.stats)
    module.read_every = 10
    batch = next(iter(dm.train_dataloader()))
    module.training_step(batch, 0)
    module.on_save_checkpoint({})  # every loss so far was finite
    with torch.no_grad():
        next(module.net.encoder.parameters()).fill_(float("nan"))
    module.training_step(batch, 1)  # flagged on the device, not read: no error yet
    module.training_step(batch, 2)
    with pytest.raises(NonFiniteLossError, match=r"in 2 of the steps \d+-\d+ .*lean_step=false"):
        module.on_save_checkpoint({})
    with pytest.raises(NonFiniteLossError):  # it stands: an exception handler's save too
        module.on_save_checkpoint({})


def test_lean_step_is_on_for_a_gpu_and_off_for_the_cpu(cfg) -> None:
    assert not is_lean(cfg("experiment=E2"))  # the tests' trainer.accelerator=cpu
    assert is_lean(cfg("experiment=E2", "lean_step=true"))
    assert is_lean(cfg("experiment=E2", "trainer.accelerator=gpu"))
    assert not is_lean(cfg("experiment=E2", "trainer.accelerator=gpu", "lean_step=false"))
    with pytest.raises(ConfigError, match="lean_step=sometimes: use true, false or auto"):
        validate(cfg("experiment=E2", "lean_step=sometimes"))
    with pytest.raises(ConfigError, match="DataLoader workers cannot reach"):
        validate(cfg("experiment=E2", "data.on_device=true", "data.num_workers=1"))
    with pytest.raises(ConfigError, match=r"data\.on_device=gpu: use true, false or auto"):
        validate(cfg("experiment=E2", "data.on_device=gpu"))
    with pytest.raises(ConfigError, match=r"data\.on_device=1: use true, false or auto"):
        validate(cfg("experiment=E2", "data.on_device=1"))
    with pytest.raises(ConfigError, match=r"log_every_n_steps=0: a lean step"):
        validate(cfg("experiment=E2", "lean_step=true", "trainer.log_every_n_steps=0"))
    validate(cfg("experiment=E2", "trainer.log_every_n_steps=0"))  # not lean: Lightning's own


def test_windows_on_the_device_are_gathered_there_in_the_same_order(tiny_root) -> None:
    dm = FlightDataModule(str(tiny_root), history=50, horizon=4, batch_size=16, seed=3)
    dm.setup()
    dm.trainer = SimpleNamespace(strategy=SimpleNamespace(root_device=torch.device("meta")),
                                 world_size=1, global_rank=0)
    loader = dm.train_dataloader()
    gather = loader.dataset.__getitems__
    asked: list = []
    loader.dataset.__getitems__ = lambda index: asked.append(index) or gather(index)
    batches = list(loader)
    assert asked and all(i.device.type == "meta" for i in asked)  # indices made there too
    assert all(b.states.device.type == "meta" and b.future.device.type == "meta"
               and b.episode.device.type == "meta" for b in batches)
    assert next(iter(dm.val_dataloader())).states.device.type == "meta"
    dm.on_device = False
    assert next(iter(dm.train_dataloader())).states.device.type == "cpu"
    # the device order is the CPU loader's: the same draws from the same shuffle stream
    n, size = 37, 8
    for n in (37, 32):  # a partial last batch, and none
        on_device = ShardedBatchSampler(n, size, torch.Generator().manual_seed(5),
                                        device=torch.device("cpu"))
        on_host = ShardedBatchSampler(n, size, torch.Generator().manual_seed(5))
        for taken in (2, 4, 5, 6, 2):  # epochs cut short (limit_train_batches) and whole
            assert ([b.tolist() for _, b in zip(range(taken), on_device)]
                    == [b for _, b in zip(range(taken), on_host)])
            assert on_device.order.generator.get_state().equal(
                on_host.order.generator.get_state())
    sequential = ShardedBatchSampler(n, size, device=torch.device("cpu"))
    assert torch.cat(list(sequential)).tolist() == list(range(n))
