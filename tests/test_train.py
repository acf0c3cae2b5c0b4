"""Training end to end on the tiny dataset: runs, stages, resume, checkpoints, E8 from E7."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml

from ustar.callbacks.stage_schedule import StageSchedule
from ustar.cli.train import ConfigError, run, validate
from ustar.errors import UserError, user_error_in
from ustar.lit.dynamics import DynamicsModule
from ustar.utils.build import build

ROOT = Path(__file__).resolve().parents[1]


def trainable_groups(module: DynamicsModule) -> set[str]:
    return {g for g, ps in module.parameter_groups().items() if all(p.requires_grad for p in ps)}


def test_e2_smoke_run_writes_metrics_logs_and_checkpoints(cfg) -> None:
    c = cfg("experiment=E2")
    metrics = run(c)
    out = Path(c.paths.output_dir)
    saved = json.loads((out / "metrics.json").read_text())
    assert saved == metrics
    for key in ("val/one_step_rmse", "test/one_step_rmse"):
        assert 0 < saved[key] < 1.0
    assert (out / "checkpoints" / "last.ckpt").is_file()
    assert (out / "checkpoints" / "best.ckpt").is_file()
    assert list((out / "tensorboard").glob("events.out.tfevents.*"))
    assert (out / "config.yaml").is_file()
    assert "code/git_commit" in saved and "code/torch" in saved  # provenance recorded
    assert 50 < saved["resources/peak_rss_mb"] < 64_000  # this process's peak, in MB


def test_same_seed_gives_same_metrics_on_cpu(cfg, tmp_path: Path, monkeypatch) -> None:
    """The same metrics, also when the second run's step is lean (``lean_step=true``)."""
    reads: list[int] = []
    read = DynamicsModule.read_nonfinite
    monkeypatch.setattr(DynamicsModule, "read_nonfinite",
                        lambda self: reads.append(self.read_every) or read(self))
    a = run(cfg("experiment=E3", f"paths.output_dir={tmp_path / 'a'}"))
    assert set(reads) == {1}
    reads.clear()
    b = run(cfg("experiment=E3", f"paths.output_dir={tmp_path / 'b'}", "lean_step=true",
                "trainer.log_every_n_steps=3"))
    assert set(reads) == {3}  # run() wired the lean step
    drop = {k for k in a if k.startswith(("time/", "resources/"))}  # the machine's, not the run's
    assert {k: v for k, v in a.items() if k not in drop} == {
        k: v for k, v in b.items() if k not in drop}


def test_e1_is_evaluated_without_training(cfg) -> None:
    c = cfg("experiment=E1")
    metrics = run(c)
    assert "time/train_s" not in metrics
    assert metrics["test/one_step_rmse"] > 0
    state = torch.load(Path(c.paths.output_dir) / "checkpoints/last.ckpt", weights_only=True)
    assert "state_dict" in state


def test_e5_stages_set_parameters_losses_and_horizon(cfg) -> None:
    c = cfg("experiment=E5", "budget.epoch_scale=0.05")  # 3 4 2 2 2 1 epochs
    module: DynamicsModule = build(c.model)
    plan = validate(c)
    schedule = plan.schedule
    assert isinstance(schedule, StageSchedule)
    assert plan.horizon == 8 and plan.init is None and plan.resume is None
    assert schedule.epochs == [3, 4, 2, 2, 2, 1]
    expected = [  # (stage index, trainable groups, loss terms, horizon, gate fixed)
        (0, {"encoder", "head"}, {"mse"}, 1, True),
        (1, {"encoder", "head", "gate"}, {"mse"}, 1, False),
        (2, {"physics", "encoder", "head", "gate"} & set(module.parameter_groups()),
         {"mse", "deriv"}, 3, False),
        (3, {"encoder", "head", "gate"}, {"rollout"}, 8, False),
        (4, {"variance"}, {"nll"}, 1, False),
        (5, {"encoder", "head", "gate", "variance"}, {"nll", "rollout"}, 8, False),
    ]
    starts = [0, 3, 7, 9, 11, 13]
    for (index, groups, terms, horizon, fixed), epoch in zip(expected, starts):
        for e in (epoch, epoch + schedule.epochs[index] - 1):
            assert schedule.apply(module, e) == index
            assert trainable_groups(module) == groups
            assert set(module.loss_weights) == terms
            assert module.horizon == horizon
            assert module.net.gate_fixed is fixed
    # lambda trains with the gate, never in the warm-up
    schedule.apply(module, 0)
    assert not module.net.log_lambda.requires_grad
    schedule.apply(module, 3)
    assert module.net.log_lambda.requires_grad


def test_gate_fixed_means_gate_and_lambda_are_one(cfg, tiny_root) -> None:
    from ustar.data.datamodule import FlightDataModule

    module: DynamicsModule = build(cfg("experiment=E4").model)
    dm = FlightDataModule(str(tiny_root), batch_size=8)
    dm.setup()
    module.net.norm.set(dm.stats)
    batch = next(iter(dm.val_dataloader()))
    with torch.no_grad():
        module.net.log_lambda.fill_(0.5)
        module.net.gate_fixed = True
        fixed = module.predict_window(batch)
        module.net.gate_fixed = False
        free = module.predict_window(batch)
    torch.testing.assert_close(fixed.extras["physics"], fixed.extras["physics_raw"])
    assert not torch.allclose(free.extras["physics"], free.extras["physics_raw"])


def test_resumed_run_reapplies_its_stage(cfg, tmp_path: Path) -> None:
    # six one-epoch stages of two batches; the first run is cut off after three epochs
    first = cfg("experiment=E5", f"paths.output_dir={tmp_path / 'a'}", "trainer.max_steps=6",
                "data.batch_size=8")
    run(first)
    last = tmp_path / "a/checkpoints/last.ckpt"
    state = torch.load(last, weights_only=True)
    assert state["global_step"] == 6
    resumed = cfg("experiment=E5", f"paths.output_dir={tmp_path / 'b'}", f"ckpt_path={last}",
                  "data.batch_size=8")
    run(resumed)
    final = torch.load(tmp_path / "b/checkpoints/last.ckpt", weights_only=True)
    assert final["global_step"] == 12
    (record,) = [v for k, v in final["callbacks"].items() if "StageSchedule" in k]
    # stages 0-2 ran before the cut, 3-5 after: the resumed run started in stage 3, not 0
    assert record["applied"] == [0, 1, 2, 3, 4, 5]


@pytest.mark.parametrize("workers", [0, 1])
def test_resumed_run_ends_with_the_weights_of_an_uninterrupted_one(cfg, tmp_path: Path,
                                                                    workers: int) -> None:
    # E2: two one-epoch stages of three batches, cut after the first epoch; the shuffle
    # stream is restored from the checkpoint, so epoch 2 sees the same batches
    common = ("experiment=E2", "data.batch_size=8", "budget.limit_train_batches=3",
              f"data.num_workers={workers}")
    run(cfg(*common, f"paths.output_dir={tmp_path / 'whole'}"))
    run(cfg(*common, f"paths.output_dir={tmp_path / 'cut'}", "trainer.max_steps=3"))
    cut = tmp_path / "cut/checkpoints/last.ckpt"
    assert torch.load(cut, weights_only=True)["global_step"] == 3
    run(cfg(*common, f"paths.output_dir={tmp_path / 'resumed'}", f"ckpt_path={cut}"))
    whole = torch.load(tmp_path / "whole/checkpoints/last.ckpt", weights_only=True)
    resumed = torch.load(tmp_path / "resumed/checkpoints/last.ckpt", weights_only=True)
    assert whole["global_step"] == resumed["global_step"] == 6
    for k, v in whole["state_dict"].items():
        assert torch.equal(v, resumed["state_dict"][k]), k
    # without the stored stream the second epoch would replay the first epoch's order
    assert "train_shuffle_state" in resumed["FlightDataModule"]


def test_last_checkpoint_is_written_every_epoch_when_validation_is_not(cfg, tmp_path: Path
                                                                      ) -> None:
    # validating every 2nd epoch must not leave a run cut after epoch 1 with nothing to resume
    run(cfg("experiment=E2", "data.batch_size=8", "budget.limit_train_batches=3",
            "trainer.check_val_every_n_epoch=2", "trainer.max_steps=3",
            f"paths.output_dir={tmp_path}"))
    last = torch.load(tmp_path / "checkpoints/last.ckpt", weights_only=True)
    assert (last["epoch"], last["global_step"]) == (0, 3)


@pytest.mark.slow  # two spawned processes: about 40 s on 2 cores
def test_ddp_on_two_cpu_processes_equals_one_process_and_resumes(cfg, tmp_path: Path) -> None:
    """trainer=ddp (gloo, 2 spawned CPU processes) trains what one process trains.

    E5's six stages (7 epochs) of three batches of 8 (4 per rank), so the stage schedule's
    freezing runs under DDP too; then a DDP run cut after 9 steps and resumed ends with the
    uncut run's weights.
    """
    common = ("experiment=E5", "budget.epoch_scale=0.02", "data.batch_size=8",
              "budget.limit_train_batches=3", "torch_threads=1")
    ddp = ("trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2")
    one = run(cfg(*common, f"paths.output_dir={tmp_path / 'one'}"))
    two = run(cfg(*common, *ddp, "logger=csv", f"paths.output_dir={tmp_path / 'two'}"))
    single = torch.load(tmp_path / "one/checkpoints/last.ckpt", weights_only=True)
    shared = torch.load(tmp_path / "two/checkpoints/last.ckpt", weights_only=True)
    assert single["global_step"] == shared["global_step"] == 21  # 7 epochs x 3 batches
    # rank 0 logged the epochs and the module's hyperparameters; this process's headline row
    # and run keys did not delete them
    assert sorted(epoch_rows(tmp_path / "two")) == list(range(7))
    assert any(k.startswith("lr-") and r[k] for r in csv_rows(tmp_path / "two") for k in r)
    hparams = yaml.safe_load((tmp_path / "two/csv/hparams.yaml").read_text())
    assert {"net", "horizon", "seed", "schedule.stages"} <= set(hparams)
    for k, v in single["state_dict"].items():
        torch.testing.assert_close(shared["state_dict"][k], v, rtol=1e-4, atol=1e-6)
    for key in ("val/one_step_rmse", "test/one_step_rmse", "test/one_step_nll"):
        assert two[key] == pytest.approx(one[key], rel=1e-4), key
    run(cfg(*common, *ddp, f"paths.output_dir={tmp_path / 'cut'}", "trainer.max_steps=9"))
    cut = tmp_path / "cut/checkpoints/last.ckpt"
    assert torch.load(cut, weights_only=True)["global_step"] == 9
    run(cfg(*common, *ddp, f"paths.output_dir={tmp_path / 'resumed'}", f"ckpt_path={cut}"))
    resumed = torch.load(tmp_path / "resumed/checkpoints/last.ckpt", weights_only=True)
    assert resumed["global_step"] == 21
    for k, v in shared["state_dict"].items():
        torch.testing.assert_close(resumed["state_dict"][k], v, rtol=1e-5, atol=1e-7)


@pytest.mark.slow  # two spawned processes, twice: about 30 s on 2 cores
@pytest.mark.parametrize("lean", ["false", "true"])
def test_a_ddp_rank_stops_a_diverged_run_as_a_user_error(cfg, tmp_path: Path, lean: str) -> None:
    """A rank's NonFiniteLossError reaches the launching process as the same user error.

    Also with the lean step, whose count the ranks sum, so both stop at the same read.
    """
    with pytest.raises(UserError, match="NaN or inf" if lean == "true" else "loss is nan"):
        run(cfg("experiment=E2", "trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2",
                "data.batch_size=8", "torch_threads=2", "model.optimizer.lr=1e30",
                f"lean_step={lean}", "trainer.log_every_n_steps=2",
                f"paths.output_dir={tmp_path}"))
    assert not (tmp_path / "checkpoints/last.ckpt").exists()


def test_a_ddp_ranks_trace_names_the_user_error_it_raised() -> None:
    trace = ("\n\n-- Process 1 terminated with the following error:\nTraceback (most recent "
             "call last):\n  File \"x.py\", line 1, in f\n    raise NonFiniteLossError(\n"
             "ustar.lit.dynamics.NonFiniteLossError: the training loss is nan (terms ['mse'])\n")
    assert str(user_error_in(trace)) == "the training loss is nan (terms ['mse'])"
    assert user_error_in(trace.replace("ustar.lit.dynamics.", "other.")) is None
    chained = (trace + "\nDuring handling of the above exception, another exception "
               "occurred:\n\nTraceback (most recent call last):\n  File \"y.py\", line 2"
               "\nRuntimeError: NCCL watchdog\n")
    assert user_error_in(chained) is None  # the final exception is not the user's
    assert user_error_in("Traceback ...\nRuntimeError: CUDA out of memory\n") is None
    empty = ("Traceback (most recent call last):\n  File \"x.py\", line 1\n"
             "ustar.errors.ConfigError\n")
    assert str(user_error_in(empty)) == ""  # a user error with no message is still one
    # a message that itself holds a traceback line is still the user error's message
    quoted = trace.rstrip() + "\nTraceback (most recent call last):\n  quoted from a log\n"
    assert str(user_error_in(quoted)).endswith("quoted from a log")
    # and a real chain after it is still followed to its final exception
    assert user_error_in(quoted + chained[len(trace):]) is None


@pytest.mark.parametrize(("n", "batch", "world"), [(37, 8, 2), (37, 8, 4), (17, 6, 3),
                                                   (9, 4, 4), (16, 8, 2)])
def test_ddp_shards_are_equal_slices_of_the_single_process_batches(n: int, batch: int,
                                                                   world: int) -> None:
    """Every rank gets an equal, non-empty slice of each single-process batch.

    Together the slices are that batch (the last partial one less its len % world windows).
    """
    from torch.utils.data import BatchSampler, RandomSampler

    from ustar.data.datamodule import ShardedBatchSampler

    one = list(BatchSampler(RandomSampler(range(n), generator=torch.Generator().manual_seed(3)),
                            batch, drop_last=False))
    ranks = [list(ShardedBatchSampler(n, batch, torch.Generator().manual_seed(3), r, world))
             for r in range(world)]
    assert all(len(r) == len(ranks[0]) == len(ShardedBatchSampler(
        n, batch, torch.Generator(), 0, world)) for r in ranks)
    kept = [b for b in one if len(b) >= world]
    for i, whole in enumerate(kept):
        shares = [r[i] for r in ranks]
        assert len({len(x) for x in shares}) == 1 and shares[0]
        joined = [j for x in shares for j in x]
        assert joined == whole[:len(whole) // world * world]


def test_ddp_refuses_a_batch_that_does_not_split_evenly(cfg) -> None:
    with pytest.raises(ConfigError, match=r"data.batch_size=10 does not divide by "
                                          r"trainer.devices=4.*use data.batch_size=8"):
        validate(cfg("experiment=E2", "trainer=ddp", "trainer.accelerator=cpu",
                     "trainer.devices=4", "data.batch_size=10"))


def test_checkpoint_reloads_with_weights_only_and_predicts_the_same(cfg, tiny_root) -> None:
    from ustar.data.datamodule import FlightDataModule

    c = cfg("experiment=E5")
    run(c)
    path = Path(c.paths.output_dir) / "checkpoints/best.ckpt"
    loaded = DynamicsModule.load_from_checkpoint(path, weights_only=True, map_location="cpu")
    reference: DynamicsModule = build(c.model)
    reference.load_state_dict(torch.load(path, weights_only=True)["state_dict"])
    assert bool(loaded.net.norm.fitted)
    dm = FlightDataModule(str(tiny_root), batch_size=8)
    dm.setup()
    batch = next(iter(dm.test_dataloader()))
    loaded.eval(), reference.eval()
    with torch.no_grad():
        a, b = loaded.predict_window(batch), reference.predict_window(batch)
    torch.testing.assert_close(a.mean, b.mean)
    torch.testing.assert_close(a.std, b.std)


def test_one_batch_overfits(cfg, tiny_root) -> None:
    from ustar.data.datamodule import FlightDataModule
    from ustar.lit import losses

    torch.manual_seed(0)
    module: DynamicsModule = build(cfg("experiment=E3", "model.net.encoder.hidden=32").model)
    dm = FlightDataModule(str(tiny_root), batch_size=16)
    dm.setup()
    module.net.norm.set(dm.stats)
    batch = next(iter(dm.train_dataloader()))
    opt = torch.optim.Adam(module.parameters(), lr=3e-3)

    def loss() -> torch.Tensor:
        pred = module.predict_window(batch)
        return losses.mse(pred.mean, batch.future[:, 0], module.net.norm.delta_std,
                          batch.states[:, -1])

    start = float(loss())
    for _ in range(100):
        opt.zero_grad()
        value = loss()
        value.backward()
        opt.step()
    assert float(loss()) < 0.1 * start


def test_rollout_training_reduces_the_multistep_loss(cfg, tiny_root) -> None:
    from ustar.data.datamodule import FlightDataModule
    from ustar.lit import losses
    from ustar.models.rollout import rollout

    torch.manual_seed(0)
    module: DynamicsModule = build(cfg("experiment=E2", "model.net.encoder.hidden=32").model)
    dm = FlightDataModule(str(tiny_root), batch_size=16, horizon=8)
    dm.setup()
    module.net.norm.set(dm.stats)
    batch = next(iter(dm.train_dataloader()))
    norm = module.net.norm
    opt = torch.optim.Adam(module.parameters(), lr=1e-3)

    def loss() -> torch.Tensor:
        out = rollout(module.net, batch.states, batch.controls, batch.wind, 8)
        return losses.weighted(out["mean"], None, batch.states[:, -1], batch.future,
                               {"rollout": 1.0}, norm.delta_std, module.net.dt)["total"]

    start = float(loss())
    for _ in range(25):
        opt.zero_grad()
        loss().backward()
        opt.step()
    assert float(loss()) < 0.7 * start


def test_e8_starts_from_e7(cfg, tmp_path: Path) -> None:
    e7 = cfg("experiment=E7", f"paths.output_dir={tmp_path / 'e7'}")
    run(e7)
    with pytest.raises(ConfigError, match="train it first"):
        validate(cfg("experiment=E8"))
    with pytest.raises(ConfigError, match="no such checkpoint"):
        validate(cfg("experiment=E8", f"init_from={tmp_path / 'missing'}"))
    e8 = cfg("experiment=E8", f"init_from={tmp_path / 'e7'}",
             f"paths.output_dir={tmp_path / 'e8'}", "schedule.stages.0.horizon=20")
    module = build(e8.model)
    from ustar.cli.train import checkpoint_file, load_weights

    load_weights(module, checkpoint_file(tmp_path / "e7", "init_from"))
    e7_state = torch.load(tmp_path / "e7/checkpoints/last.ckpt", weights_only=True)["state_dict"]
    for k, v in module.state_dict().items():
        torch.testing.assert_close(v, e7_state[k])
    metrics = run(e8)
    assert metrics["test/one_step_rmse"] > 0


def test_e8_sweep_finds_the_e7_run_of_its_own_seed(cfg, tmp_path: Path) -> None:
    import shutil

    from ustar.cli.train import init_checkpoint

    sweep = tmp_path / "e7_sweep"
    run(cfg("experiment=E7", f"paths.output_dir='{sweep / 'experiment=E7,seed=42'}'"))
    # a second seed's run: the same files under another seed (training it again is slow)
    other = sweep / "nested" / "experiment=E7,seed=142"
    shutil.copytree(sweep / "experiment=E7,seed=42", other)
    config = other / "config.yaml"
    config.write_text(config.read_text().replace("\nseed: 42\n", "\nseed: 142\n"))
    (other / "checkpoints" / "last.ckpt").write_bytes(b"")  # a different file to point at

    assert init_checkpoint(sweep, "E7", 42) == sweep / "experiment=E7,seed=42/checkpoints/last.ckpt"
    assert init_checkpoint(sweep, "E7", 142) == other / "checkpoints/last.ckpt"
    # a run folder or a file is used as given, whatever the seed
    assert init_checkpoint(other, "E7", 42) == other / "checkpoints/last.ckpt"
    with pytest.raises(ConfigError, match=r"no finished E7 run\(s\) with seed 7 .*\[42, 142\]"):
        init_checkpoint(sweep, "E7", 7)
    with pytest.raises(ConfigError, match="no finished E2 run"):
        init_checkpoint(sweep, "E2", 42)
    with pytest.raises(ConfigError, match=r"no checkpoints/last\.ckpt"):
        init_checkpoint(sweep, None, 42)  # without a required variant there is no search
    # an unfinished run (a checkpoint, no metrics.json yet) is never picked, and two
    # evaluated runs of another variant do not get in the way
    crashed = sweep / "crashed" / "experiment=E7,seed=142"
    shutil.copytree(other, crashed)
    (crashed / "metrics.json").unlink()
    assert init_checkpoint(sweep, "E7", 142) == other / "checkpoints/last.ckpt"
    for twin in ("a", "b"):
        e2 = sweep / twin / "experiment=E2,seed=42"
        (e2 / "eval").mkdir(parents=True)
        (e2 / "config.yaml").write_text("name: E2\nseed: 42\n")
        (e2 / "eval" / "metrics.json").write_text("{}")
    assert init_checkpoint(sweep, "E7", 42) == sweep / "experiment=E7,seed=42/checkpoints/last.ckpt"
    shutil.copytree(other, sweep / "again" / "experiment=E7,seed=142")
    with pytest.raises(ConfigError, match="2 finished E7 run"):
        init_checkpoint(sweep, "E7", 142)
    # validate() resolves it before any work
    with pytest.raises(ConfigError, match="seed 7"):
        validate(cfg("experiment=E8", f"init_from={sweep}", "seed=7"))
    validate(cfg("experiment=E8", f"init_from={sweep}", "seed=42",
                 "schedule.stages.0.horizon=20"))


def test_e8_refuses_a_checkpoint_of_another_variant(cfg, tmp_path: Path) -> None:
    run(cfg("experiment=E2", f"paths.output_dir={tmp_path / 'e2'}"))
    with pytest.raises(ConfigError,
                       match="is a run of E2; this experiment starts from a trained E7"):
        validate(cfg("experiment=E8", f"init_from={tmp_path / 'e2'}",
                     "schedule.stages.0.horizon=20", f"paths.output_dir={tmp_path / 'e8'}"))
    # a bare checkpoint (no run folder to name its variant) is refused by its weights
    bare = tmp_path / "bare.ckpt"
    bare.write_bytes((tmp_path / "e2/checkpoints/last.ckpt").read_bytes())
    with pytest.raises(ConfigError, match=r"does not match.*start from a E7 run"):
        run(cfg("experiment=E8", f"init_from={bare}",
                "schedule.stages.0.horizon=20", f"paths.output_dir={tmp_path / 'e8'}"))


def test_e9_fine_tunes_e5_and_refuses_anything_else(cfg, tmp_path: Path) -> None:
    """E9 = E5 + the 250-step rollout stage: it needs an E5 run, and starts from its weights."""
    with pytest.raises(ConfigError, match="starts from a trained E5 run: train it first"):
        validate(cfg("experiment=E9"))
    run(cfg("experiment=E4", f"paths.output_dir={tmp_path / 'e4'}"))
    with pytest.raises(ConfigError,
                       match="is a run of E4; this experiment starts from a trained E5"):
        validate(cfg("experiment=E9", f"init_from={tmp_path / 'e4'}"))
    run(cfg("experiment=E5", "budget.epoch_scale=0.05", f"paths.output_dir={tmp_path / 'e5'}"))
    e9 = cfg("experiment=E9", f"init_from={tmp_path / 'e5'}", "schedule.stages.0.horizon=20",
             f"paths.output_dir={tmp_path / 'e9'}")
    plan = validate(e9)
    assert plan.init == tmp_path / "e5/checkpoints/last.ckpt"
    assert [s["horizon"] for s in plan.schedule.stages] == [20]
    from ustar.cli.train import load_weights

    module = build(e9.model)
    load_weights(module, plan.init, "E5")  # what run() starts from: E5's weights, all of them
    e5_state = torch.load(plan.init, weights_only=True)["state_dict"]
    for k, v in module.state_dict().items():
        torch.testing.assert_close(v, e5_state[k])
    # the prior's (scaled) buffers come with the weights: another fidelity is refused
    with pytest.raises(ConfigError, match=r"trained with fidelity=exact.*asks for fidelity=coarse"):
        validate(cfg("experiment=E9", f"init_from={tmp_path / 'e5'}", "fidelity=coarse",
                     "schedule.stages.0.horizon=20"))
    metrics = run(e9)
    assert metrics["run/init_from"] == str(plan.init)
    assert metrics["test/one_step_rmse"] > 0 and "test/one_step_picp95" in metrics


@pytest.mark.parametrize(("override", "message"), [
    ("model.net.encoder._target_=torch.nn.LSTM", "is not a known encoder"),
    ("+trainer.max_epochs=99", "the stage schedule sets the epochs"),
    ("trainer.check_val_every_n_epoch=0", r"check_val_every_n_epoch=0: not an integer >= 1"),
    ("trainer.check_val_every_n_epoch=1.5", r"check_val_every_n_epoch=1.5: not an integer"),
    ("model.net.encoder=null", "no variant chosen.*experiment=E1 ... E9"),
    ("trainer.check_val_every_n_epoch=null", r"val_check_interval.*\(it is None\)"),
    ("schedule.stages.1.horizon=500", "exceeds|needs"),
    ("schedule.stages.0.train=[wings]", "unknown parameter group"),
    ("schedule.stages.0.epochs=0", "must be >= 1"),
    ("schedule.stages.0.train=[gate]", "does not have"),
    ("+schedule.stages.0.loss.nll=1.0", "needs a variance head"),
    ("+schedule.stages.0.loss.deriv=1.0", "needs horizon >= 2"),
    ("compile=true", "has no such prior"),  # E2 is data only
    ("compile=yes", "not true or false"),
])
def test_config_errors_are_caught_before_training(cfg, override: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        validate(cfg("experiment=E2", override))


def test_two_job_multirun_writes_two_folders(tiny_root, tmp_path: Path) -> None:
    cmd = [sys.executable, str(ROOT / "train.py"), "-m", "experiment=E1", "seed=1,2",
           f"data.root={tiny_root}", "data.generator=from_manifest", "eval=false",
           f"paths.log_dir={tmp_path}",
           "trainer.enable_progress_bar=false"]
    subprocess.run(cmd, check=True, cwd=ROOT, capture_output=True, timeout=300)
    folders = sorted(p.parent.name for p in tmp_path.glob("multirun/*/*/metrics.json"))
    assert folders == [f"data.generator=from_manifest,eval=False,experiment=E1,seed={seed},"
                       "trainer.enable_progress_bar=False" for seed in (1, 2)]


def test_validation_by_steps_only_is_accepted(cfg) -> None:
    validate(cfg("experiment=E2", "trainer.check_val_every_n_epoch=null",
                 "+trainer.val_check_interval=2"))


def test_compile_is_accepted_for_a_variant_with_the_prior(cfg) -> None:
    validate(cfg("experiment=E5s", "compile=true"))  # the compiled path: tests/test_physics.py


def test_every_epoch_logs_its_wall_time(cfg) -> None:
    """``time/epoch_s`` per epoch: what benchmarks/full_protocol.py reads."""
    import csv

    c = cfg("experiment=E2", "logger=csv")
    run(c)
    with (Path(c.paths.output_dir) / "csv" / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    times = {int(r["epoch"]): float(r["time/epoch_s"]) for r in rows if r.get("time/epoch_s")}
    assert sorted(times) == [0, 1]  # E2's two stages, one epoch each at the smoke budget
    assert all(t > 0 for t in times.values())


def epoch_rows(run_dir: Path) -> dict[int, float]:
    """``time/epoch_s`` by epoch from a run's ``logger=csv`` log."""
    import csv

    with (run_dir / "csv" / "metrics.csv").open() as f:
        return {int(r["epoch"]): float(r["time/epoch_s"]) for r in csv.DictReader(f)
                if r.get("time/epoch_s")}


def csv_rows(run_dir: Path) -> list[dict[str, str]]:
    import csv

    with (run_dir / "csv" / "metrics.csv").open() as f:
        return list(csv.DictReader(f))


def test_a_run_resumed_into_its_own_folder_continues_its_csv_log(cfg, tmp_path: Path) -> None:
    # Lightning's CSVLogger deletes an existing metrics.csv; logger=csv keeps the rows before
    # the checkpoint and drops what came after it (here: the cut run's final scores)
    common = ("experiment=E2", "logger=csv", "data.batch_size=8",
              "budget.limit_train_batches=3", "trainer.log_every_n_steps=1",
              f"paths.output_dir={tmp_path}")
    run(cfg(*common, "trainer.max_steps=3"))
    assert sorted(epoch_rows(tmp_path)) == [0]
    def losses(rows: list[dict[str, str]]) -> list[tuple[str, str, str]]:
        return [(r["epoch"], r["step"], r["train/loss"]) for r in rows if r.get("train/loss")]

    first = losses(csv_rows(tmp_path))
    run(cfg(*common, f"ckpt_path={tmp_path / 'checkpoints/last.ckpt'}"))
    rows = csv_rows(tmp_path)
    assert sorted(epoch_rows(tmp_path)) == [0, 1]  # the epoch before the cut is still there
    assert losses(rows)[:3] == first  # unchanged, and once
    assert [int(r["step"]) for r in rows if r.get("train/loss")] == list(range(6))
    assert sum(1 for r in rows if r.get("test/one_step_rmse")) == 2  # one final, one headline
    lr_steps = sorted({int(r["step"]) for r in rows for k in r if k.startswith("lr-") and r[k]})
    assert lr_steps[0] == 0  # LearningRateMonitor's rows (no epoch column) are kept too
    # a new run in the same folder starts a new log, as Lightning's does
    run(cfg(*common))
    assert [int(r["step"]) for r in csv_rows(tmp_path) if r.get("train/loss")] == list(range(6))
