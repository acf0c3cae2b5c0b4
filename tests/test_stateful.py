"""The stateful GRU encoder (issue 11, section 1).

Exactness of the incremental path, the rollouts that use it, E5s training and the config error.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import Tensor, nn

from ustar.cli.train import ConfigError, run, validate
from ustar.data.episodes import load_dataset
from ustar.data.normalization import fit_statistics
from ustar.lit.dynamics import DynamicsModule
from ustar.models.predictor import NextStatePredictor
from ustar.models.rollout import rollout, sample_rollout
from ustar.utils.build import build, to_plain


@pytest.fixture
def e5s(cfg, tiny_root: Path) -> tuple[NextStatePredictor, Tensor, Tensor, Tensor]:
    """An untrained E5s predictor normalised on the tiny data, and up to 3 test episodes' records.

    The records (states, controls, wind) as float tensors.
    """
    c = cfg("experiment=E5s")
    torch.manual_seed(0)
    module: DynamicsModule = build(c.model)
    data = load_dataset(str(tiny_root), ["train", "test"])
    module.net.norm.set(fit_statistics(data.episodes("train"), int(c.data.history)))
    eps = data.episodes("test")[:3]
    n = min(len(e.states) for e in eps)
    stack = lambda k: torch.from_numpy(np.stack([getattr(e, k)[:n] for e in eps])).float()  # noqa: E731
    return module.net.eval(), stack("states"), stack("controls"), stack("wind")


def test_advancing_the_hidden_state_equals_encoding_the_grown_sequence() -> None:
    from ustar.nn.encoders import GRUEncoder

    torch.manual_seed(0)
    enc = GRUEncoder(19, hidden=16, layers=2, stateful=True)
    x = torch.randn(4, 30, 19)
    feat, h = enc.begin(x[:, :10])
    for k in range(10, 30):
        feat, h = enc.advance(x[:, k], h)
        whole, h_whole = enc.begin(x[:, :k + 1])
        assert torch.allclose(feat, whole, atol=1e-6) and torch.allclose(h, h_whole, atol=1e-6)
    assert torch.equal(enc(x), enc.begin(x)[0])  # forward is the same one pass


@pytest.mark.parametrize("frame", ["increment", "start"])
def test_stateful_rollout_equals_a_naive_loop(e5s, frame) -> None:
    net, states, controls, wind = e5s
    net.history_frame = frame
    H, K = 50, 30
    assert net.stateful
    with torch.no_grad():
        out = rollout(net, states[:, :H], controls, wind, K)
        # re-encode the whole grown sequence: every sample against its predecessor
        # (increment), or every sample in the start sample's frame (start)
        ref = None if frame == "increment" else states[:, H - 1]
        grown = states[:, :H]
        for j in range(K):
            feats = net.encoder(net.features(grown, controls[:, :H + j], wind[:, :H + j], ref))
            pred = net._predict(feats, grown[:, -1], controls[:, H - 1 + j], wind[:, H - 1 + j])
            assert torch.allclose(out["mean"][:, j], pred.mean, rtol=1e-5, atol=1e-4)
            assert torch.allclose(out["std"][:, j], pred.std, rtol=1e-5, atol=1e-6)
            grown = torch.cat([grown, pred.mean[:, None]], dim=1)
        # the first step is the one-step prediction, and that one is the window encoder's
        one = net(states[:, :H], controls[:, :H], wind[:, :H])
        assert torch.equal(out["mean"][:, 0], one.mean)
        net.encoder.stateful = False
        window = rollout(net, states[:, :H], controls, wind, K)["mean"]
        assert torch.equal(window[:, 0], one.mean)
        if frame == "start":  # the frames differ after step 1
            assert not torch.equal(window, out["mean"])
    # with autograd (rollout training) the stateful path gives the same numbers
    net.encoder.stateful = True
    trained = rollout(net, states[:, :H], controls, wind, 5)["mean"]
    assert torch.allclose(trained.detach(), out["mean"][:, :5], atol=1e-5)
    trained.sum().backward()
    assert all(math.isfinite(float(p.grad.abs().sum())) for p in net.encoder.parameters())


def test_e5s_defaults_to_the_increment_frame(cfg, e5s) -> None:
    assert e5s[0].history_frame == "increment"
    assert build(cfg("experiment=E5").model).net.history_frame == "current"
    start = build(cfg("experiment=E5s", "model.net.history_frame=start").model)
    assert start.net.history_frame == "start"


def test_increment_frame_is_local_and_invariant(e5s) -> None:
    """Features of the increment frame depend on each sample and its predecessor only.

    So they are unchanged when the flight is moved and turned, and the features of a
    sample far along a flight are those of the same two samples anywhere else.
    """
    from ustar.frames import increment_frame

    _, states, _, wind = e5s
    x, w = states[:, :80].double(), wind[:, :80].double()
    turn = 1.3  # move the whole flight 5 km and turn it 1.3 rad about the down axis
    c, s = math.cos(turn), math.sin(turn)
    moved = x.clone()
    moved[..., 9] = c * x[..., 9] - s * x[..., 10] + 5000.0
    moved[..., 10] = s * x[..., 9] + c * x[..., 10] - 3000.0
    moved[..., 11] = x[..., 11] - 40.0
    moved[..., 8] = x[..., 8] + turn
    w_moved = w.clone()
    w_moved[..., 0] = c * w[..., 0] - s * w[..., 1]
    w_moved[..., 1] = s * w[..., 0] + c * w[..., 1]
    a, b = increment_frame(x, w), increment_frame(moved, w_moved)
    assert torch.allclose(a[0], b[0], atol=1e-9) and torch.allclose(a[1], b[1], atol=1e-9)
    # sample k against k-1 is the same whether the window starts at 0 or at k-1
    k = 60
    late = increment_frame(x[:, k:k + 1], w[:, k:k + 1], previous=x[:, k - 1])
    assert torch.allclose(late[0][:, 0], a[0][:, k]) and torch.allclose(late[1][:, 0], a[1][:, k])
    # numpy and torch agree
    n = increment_frame(x.numpy(), w.numpy())
    assert np.allclose(n[0], a[0].numpy()) and np.allclose(n[1], a[1].numpy())
    # a window's first sample takes its successor's increment
    assert torch.equal(a[0][:, 0, 8:], a[0][:, 1, 8:])


@pytest.mark.parametrize(("overrides", "message"), [
    (("experiment=E5s", "model.net.history_frame=current"), "cannot follow without re-encoding"),
    (("experiment=E5", "model.net.history_frame=start"), "a window encoder re-encodes"),
    (("experiment=E5", "model.net.history_frame=ned"), "is not one of current|start|increment"),
])
def test_a_history_frame_the_encoder_cannot_use_is_a_config_error(cfg, overrides,
                                                                  message) -> None:
    with pytest.raises(ConfigError, match=message):
        validate(cfg(*overrides))


def test_sequence_predictions_are_the_teacher_forced_stateful_ones(e5s) -> None:
    """One encoder pass gives, after every sample, what begin/advance on the record gives."""
    net, states, controls, wind = e5s
    H, L = 50, 12
    T = H + L - 1
    with torch.no_grad():
        seq = net.sequence(states[:, :T], controls[:, :T], wind[:, :T], H - 1)
        B = len(states)
        mean, std = seq.mean.view(B, L, 12), seq.std.view(B, L, 12)
        pred, stream = net.begin(states[:, :H], controls[:, :H], wind[:, :H])
        assert torch.equal(pred.mean, net(states[:, :H], controls[:, :H], wind[:, :H]).mean)
        for j in range(L):
            if j:  # feed the recorded sample, not the prediction
                k = H - 1 + j
                pred, stream = net.advance(stream, states[:, k], controls[:, k], wind[:, k])
            assert torch.allclose(mean[:, j], pred.mean, rtol=1e-5, atol=1e-4), j
            assert torch.allclose(std[:, j], pred.std, rtol=1e-5, atol=1e-6), j


def _module_and_batch(c, e5s, targets: int, count: int) -> tuple[DynamicsModule, object]:
    """`c`'s module with the `e5s` weights, logging off, and `count` training windows.

    The windows serve `targets` future samples (``schedule.max_targets``).
    """
    from ustar.data.windows import WindowDataset

    module: DynamicsModule = build(c.model)
    module.net.load_state_dict(e5s[0].state_dict())
    module.log = module.log_dict = lambda *a, **k: None  # type: ignore[method-assign]
    data = load_dataset(str(c.data.root), ["train"])
    windows = WindowDataset(data.episodes("train"), 50, targets, stride=10)
    return module, windows.__getitems__(list(range(count)))


def test_sequence_training_scores_batch_size_targets_per_step(cfg, e5s) -> None:
    from ustar.callbacks.stage_schedule import StageSchedule

    c = cfg("experiment=E5s", "schedule.sequence=8")
    schedule = StageSchedule(to_plain(c.schedule.stages), sequence=8)
    assert schedule.max_targets == 8 and schedule.max_horizon == 8
    module, batch = _module_and_batch(c, e5s, schedule.max_targets, 32)
    for epoch, want in ((0, 8), (sum(schedule.epochs[:3]), 1)):  # one-step, then 8-step
        schedule.apply(module, epoch)
        assert module.sequence == want
    schedule.apply(module, 0)
    out, current, future = module._sequence_predictions(batch, ())
    assert out["mean"].shape == (32, 1, 12) and current.shape == (32, 12)  # 4 windows x 8
    assert torch.equal(current[:8], torch.cat([batch.states[0, -1:], batch.future[0, :7]]))
    assert torch.equal(future[:8, 0], batch.future[0, :8])
    loss = module.training_step(batch, 0)
    assert math.isfinite(float(loss.detach()))


def test_e5s_trains_with_sequences_at_smoke_budget(cfg) -> None:
    metrics = run(cfg("experiment=E5s", "schedule.sequence=4"))
    assert math.isfinite(metrics["val/one_step_rmse"])


@pytest.mark.parametrize(("overrides", "message"), [
    (("experiment=E5", "schedule.sequence=8"), "encoder is not stateful"),
    (("experiment=E5s", "schedule.sequence=8", "model.net.history_frame=start"),
     "needs model.net.history_frame=increment"),
    (("experiment=E5s", "schedule.sequence=8", "data.inputs.states=observed"),
     "feeds the recorded future states"),
    (("experiment=E5s", "schedule.sequence=64", "data.batch_size=16"),
     "longer than data.batch_size=16"),
    (("experiment=E5s", "schedule.sequence=0"), "not an integer >= 1"),
    (("experiment=E5", "schedule.rollout_starts=8"), "encoder is not stateful"),
    (("experiment=E5s", "schedule.rollout_starts=8", "model.net.encoder.layers=2"),
     "only a one-layer GRU exposes"),
    (("experiment=E5s", "schedule.rollout_starts=8", "data.inputs.states=observed"),
     "schedule.rollout_starts=1"),
    (("experiment=E5s", "schedule.rollout_starts=-1"), "not an integer >= 1"),
])
def test_sequence_training_that_would_not_be_exact_is_a_config_error(cfg, overrides,
                                                                     message) -> None:
    with pytest.raises(ConfigError, match=message):
        validate(cfg(*overrides))


def test_a_stateful_checkpoint_from_before_history_frame_keeps_its_start_frame(cfg) -> None:
    """Runs trained before the key existed used the start frame: they load and resume so."""
    from ustar.runs import load_run

    c = cfg("experiment=E5s", "eval=false")
    run(c)
    ckpt = Path(c.paths.output_dir) / "checkpoints" / "last.ckpt"
    state = torch.load(ckpt, weights_only=True)
    del state["hyper_parameters"]["net"]["history_frame"]  # as such a run wrote it
    torch.save(state, ckpt)
    assert load_run(c.paths.output_dir)[1].net.history_frame == "start"
    with pytest.raises(ConfigError, match=r"differs in \['history_frame'\]"):
        validate(cfg("experiment=E5s", f"ckpt_path={c.paths.output_dir}"))
    validate(cfg("experiment=E5s", "model.net.history_frame=start",
                 f"ckpt_path={c.paths.output_dir}"))


class ZeroStd(nn.Module):
    """A variance head that predicts std 0 (heading-frame scale: its output times delta_std)."""

    def forward(self, feats: Tensor) -> Tensor:
        return torch.zeros(feats.shape[0], 12)


def test_zero_variance_sampling_equals_the_deterministic_stateful_rollout(e5s) -> None:
    net, states, controls, wind = e5s
    net.variance = ZeroStd()
    with torch.no_grad():
        samples = sample_rollout(net, states[:, :50], controls, wind, 20, particles=4,
                                 generator=torch.Generator().manual_seed(0))
        rep = lambda x: x.repeat_interleave(4, dim=0)  # noqa: E731  the same B * N rows
        det = rollout(net, rep(states[:, :50]), rep(controls), rep(wind), 20)["mean"]
    assert torch.equal(samples, det.view(len(states), 4, 20, 12))


def test_e5s_trains_at_smoke_budget(cfg) -> None:
    metrics = run(cfg("experiment=E5s"))
    assert 0 < metrics["val/one_step_rmse"] < 10.0 and math.isfinite(metrics["test/one_step_rmse"])


@pytest.mark.parametrize("overrides", [
    ("experiment=E5s", "model.net.encoder._target_=ustar.nn.encoders.TransformerEncoder"),
    ("experiment=E5", "model/encoder=tcn", "+model.net.encoder.stateful=true"),
])
def test_stateful_with_an_encoder_that_cannot_be_is_a_config_error(cfg, overrides) -> None:
    with pytest.raises(ConfigError, match="stateful=true needs an encoder that advances"):
        validate(cfg(*overrides))


def test_trainer_gpu_without_cuda_names_the_cpu_preset(cfg) -> None:
    if torch.cuda.is_available():
        pytest.skip("this machine has a CUDA GPU")
    with pytest.raises(ConfigError, match=r"needs a CUDA GPU.*use trainer=cpu"):
        validate(cfg("experiment=E2", "trainer=gpu", "trainer.accelerator=gpu"))
    assert cfg("experiment=E2", "trainer=cpu").trainer.accelerator == "cpu"


def test_thread_count_default(monkeypatch) -> None:
    from ustar.cli.train import physical_cores, thread_count

    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    assert thread_count(3) == 3
    assert thread_count(None) == physical_cores() >= 1  # no Hydra launcher: the cores
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    assert thread_count(None) == 1


def test_rollouts_begun_along_a_sequence_are_those_from_each_whole_history(e5s) -> None:
    """Rollout i of `sequence_rollout` is `rollout` from the history up to its start."""
    from ustar.models.rollout import sequence_rollout

    net, states, controls, wind = e5s
    H, L, K = 50, 6, 5
    T = H + L - 1
    with torch.no_grad():
        out = sequence_rollout(net, states[:, :T], controls, wind, H - 1, K, ("gate",))
        B = len(states)
        assert out["mean"].shape == (B * L, K, 12) and out["gate"].shape == (B * L, K, 6)
        for i in range(L):
            h = H + i  # the history of rollout i: every sample up to its start
            ref = rollout(net, states[:, :h], controls, wind, K, ("gate",))
            rows = slice(i, None, L)  # sequence-major rows: b * L + i
            for key in ("mean", "std", "gate"):
                assert torch.allclose(out[key][rows], ref[key], rtol=1e-5, atol=1e-4), (i, key)
        # the predictions are fed back: a rollout's later steps differ from teacher forcing
        forced = net.sequence(states[:, :T + 1], controls[:, :T + 1], wind[:, :T + 1],
                              H - 1).mean.view(B, L + 1, 12)
        assert not torch.allclose(out["mean"].view(B, L, K, 12)[:, 0, 1], forced[:, 1],
                                  atol=1e-6)


def test_rollout_training_from_sequences_scores_its_windows_targets(cfg, e5s) -> None:
    from ustar.callbacks.stage_schedule import StageSchedule

    c = cfg("experiment=E5s", "schedule.rollout_starts=4")
    schedule = StageSchedule(to_plain(c.schedule.stages), rollout_starts=4)
    assert schedule.max_targets == 8 + 3  # the last start's 8-step rollout
    module, batch = _module_and_batch(c, e5s, schedule.max_targets, 16)
    rollout_epoch = sum(schedule.epochs[:3])  # stage 4: 8-step rollouts
    for epoch, want in ((0, 1), (rollout_epoch, 4)):
        schedule.apply(module, epoch)
        assert module.sequence == want
    assert "4 starts per sequence" in schedule.describe(3)
    out, current, future = module._sequence_predictions(batch, ())
    assert out["mean"].shape == (16, 8, 12) and current.shape == (16, 12)  # 4 windows x 4
    assert torch.equal(current[:4], torch.cat([batch.states[0, -1:], batch.future[0, :3]]))
    for i in range(4):  # rollout i of window 0 targets the 8 samples after its start
        assert torch.equal(future[i], batch.future[0, i:i + 8])
    loss = module.training_step(batch, 0)
    assert math.isfinite(float(loss.detach()))


def test_e5s_trains_with_rollouts_from_sequences_at_smoke_budget(cfg) -> None:
    metrics = run(cfg("experiment=E5s", "schedule.sequence=4", "schedule.rollout_starts=4"))
    assert math.isfinite(metrics["val/one_step_rmse"])


def test_reencoding_every_step_is_the_window_rollout_in_the_increment_frame(e5s) -> None:
    """reencode_every=1 begins afresh on the trailing window at every step: E5's rollout path."""
    net, states, controls, wind = e5s
    H, K = 50, 12
    net.encoder.reencode_every = 1
    with torch.no_grad():
        every = rollout(net, states[:, :H], controls, wind, K)
        net.encoder.stateful = False  # the window path in the same (increment) frame
        window = rollout(net, states[:, :H], controls, wind, K)
    assert torch.allclose(every["mean"], window["mean"], rtol=1e-5, atol=1e-5)
    assert torch.allclose(every["std"], window["std"], rtol=1e-5, atol=1e-7)
    net.encoder.stateful = True  # with autograd (rollout training): the same, and it trains
    trained = rollout(net, states[:, :H], controls, wind, 4)["mean"]
    assert torch.allclose(trained.detach(), every["mean"][:, :4], atol=1e-5)
    trained.sum().backward()
    assert all(math.isfinite(float(p.grad.abs().sum())) for p in net.encoder.parameters())


@pytest.mark.parametrize("every", [4, 7])
def test_reencoding_restarts_the_hidden_state_every_r_steps(e5s, every) -> None:
    """Step j's prediction encodes the samples from the last re-encoding's window on.

    The re-encoding at step s begins on the H samples before it (history and fed-back
    predictions alike), and the steps up to the next one advance from there, so step j sees
    the H + (j - s) samples from s on, the first of them without a predecessor.
    """
    net, states, controls, wind = e5s
    torch.manual_seed(1)
    for p in net.head.parameters():  # a residual that reads its features (init: about 0)
        nn.init.normal_(p, std=0.3)
    gru = net.encoder.gru  # a GRU that remembers (update gate near 1, time constant ~30
    with torch.no_grad():  # steps), so the samples a re-encoding drops still show
        gru.bias_ih_l0[gru.hidden_size:2 * gru.hidden_size] = 3.5
    H, K = 50, 30
    net.encoder.reencode_every = every
    assert net.reencode_every == every
    with torch.no_grad():
        out = rollout(net, states[:, :H], controls, wind, K)
        grown = states[:, :H]
        for j in range(K):
            s = j // every * every
            feats = net.encoder(net.features(grown[:, s:], controls[:, s:H + j],
                                             wind[:, s:H + j]))
            pred = net._predict(feats, grown[:, -1], controls[:, H - 1 + j], wind[:, H - 1 + j])
            assert torch.allclose(out["mean"][:, j], pred.mean, rtol=1e-5, atol=1e-4)
            grown = torch.cat([grown, pred.mean[:, None]], dim=1)
        net.encoder.reencode_every = None
        never = rollout(net, states[:, :H], controls, wind, K)["mean"]
        net.encoder.reencode_every = K  # no step of a K-step rollout is a multiple of K but 0
        assert torch.equal(rollout(net, states[:, :H], controls, wind, K)["mean"], never)
    assert torch.equal(out["mean"][:, :every], never[:, :every])
    assert not torch.allclose(out["mean"], never, rtol=1e-4)


def test_a_sequence_rollout_refuses_a_reencoding_within_it(e5s) -> None:
    from ustar.models.rollout import sequence_rollout

    net, states, controls, wind = e5s
    net.encoder.reencode_every = 4
    with pytest.raises(ValueError, match="reencode_every=4 asks for a re-encoding"):
        sequence_rollout(net, states[:, :60], controls, wind, 49, 8)


@pytest.mark.parametrize(("overrides", "message"), [
    (("experiment=E5", "+model.net.encoder.reencode_every=8"), "not stateful"),
    (("experiment=E5s", "model.net.encoder.reencode_every=0"), "an integer >= 1, or null"),
    (("experiment=E5s", "model.net.encoder.reencode_every=true"), "an integer >= 1, or null"),
    (("experiment=E5s", "schedule.rollout_starts=8", "model.net.encoder.reencode_every=4"),
     "re-encodes within the 8-step rollouts"),
])
def test_a_reencoding_period_that_cannot_apply_is_a_config_error(cfg, overrides,
                                                                 message) -> None:
    with pytest.raises(ConfigError, match=message):
        validate(cfg(*overrides))


def test_an_evaluation_with_another_reencoding_period_is_written_apart(cfg, tmp_path) -> None:
    """evaluation.reencode_every: same one-step scores, other rollouts, own folder."""
    import json

    from ustar.errors import UserError
    from ustar.eval.run import evaluate_run, evaluation_dir

    run_dir = tmp_path / "e5s"
    c = cfg("experiment=E5s", "eval=false", f"paths.output_dir={run_dir}")
    validate(cfg("experiment=E5s", "model.net.encoder.reencode_every=50"))  # allowed
    run(c)
    settings = {**to_plain(c.evaluation), "subsets": ["test"],
                "figures": {**to_plain(c.evaluation.figures), "enabled": False}}
    own = evaluate_run(run_dir, settings)
    asked = {**settings, "reencode_every": 5}
    out = evaluation_dir(run_dir, reencode_every=5)
    assert out == run_dir / "eval" / "reencode=5"
    assert evaluation_dir(run_dir, reencode_every=None) == run_dir / "eval"
    other = evaluate_run(run_dir, asked, out_dir=out)
    assert own["rollout/reencode_every"] is None and other["rollout/reencode_every"] == 5
    assert json.loads((out / "metrics.json").read_text())["rollout/reencode_every"] == 5
    assert other["test/one_step_rmse"] == own["test/one_step_rmse"]
    assert other["test/rollout_rmse@2s"] != own["test/rollout_rmse@2s"]
    e5 = tmp_path / "e5"
    run(cfg("experiment=E5", "eval=false", f"paths.output_dir={e5}"))
    with pytest.raises(UserError, match=r"evaluation\.reencode_every=5 re-encodes"):
        evaluate_run(e5, asked)


def test_e5sre_trains_as_e5s_and_reencodes_only_its_rollouts(cfg, tmp_path) -> None:
    """Its 8-step training rollouts never reach a re-encoding: E5s's weights, bit for bit.

    So E5sre evaluated with ``evaluation.reencode_every=never`` scores E5s's rollouts.
    """
    from ustar.errors import UserError
    from ustar.eval.run import evaluate_run, evaluation_dir
    from ustar.runs import load_run

    weights, scores = {}, {}
    for name in ("E5s", "E5sre"):
        c = cfg(f"experiment={name}", "eval=false", f"paths.output_dir={tmp_path / name}")
        run(c)
        net = load_run(tmp_path / name)[1].net
        weights[name] = net.state_dict()
        assert net.reencode_every == (8 if name == "E5sre" else None)
        ev = to_plain(c.evaluation)
        settings = {**ev, "subsets": ["test"], "reencode_every": "never",
                    "figures": {**ev["figures"], "enabled": False},
                    "rollout_uncertainty": {**ev["rollout_uncertainty"], "sampling": False}}
        scores[name] = evaluate_run(tmp_path / name, settings)
    assert weights["E5s"].keys() == weights["E5sre"].keys()
    assert all(torch.equal(weights["E5s"][k], weights["E5sre"][k]) for k in weights["E5s"])
    # never is E5s's own period (its own folder), E5sre's other one (reencode=never/)
    assert evaluation_dir(tmp_path / "E5s", reencode_every="never") == tmp_path / "E5s" / "eval"
    out = evaluation_dir(tmp_path / "E5sre", reencode_every="never")
    assert out == tmp_path / "E5sre" / "eval" / "reencode=never"
    assert (out / "metrics.json").is_file()
    assert scores["E5sre"]["rollout/reencode_every"] is None
    rollouts = [k for k in scores["E5s"] if k.startswith("test/") and "rollout" in k]
    assert rollouts and all(scores["E5s"][k] == scores["E5sre"][k] for k in rollouts)
    with pytest.raises(UserError, match=r"integer >= 1, never \(never re-encode\) or null"):
        evaluate_run(tmp_path / "E5sre", {**settings, "reencode_every": "sometimes"})
