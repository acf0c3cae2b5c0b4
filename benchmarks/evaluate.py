"""Evaluation speed: one run on all five subsets, rollout cost per step, one-step latency.

    python benchmarks/evaluate.py                       # E5 smoke run on the default dataset
    python benchmarks/evaluate.py --run RUN_DIR         # an existing trained run

Prints the seconds to evaluate the run (every metric, figures and report; for a model with a
Gaussian head this includes trajectory sampling, N = 32 particles per start, and the val
calibration of the rollout intervals), the recursive rollout's milliseconds per step against
one one-step forward of the same batch (all episodes of the test subset; target ratio <= 1.3),
the evaluation rollout per step through the window and the stateful encoder path of the same
GRU weights (issue 11: stateful / window), and the stateful path re-encoding its window every
``--reencode`` steps (default 50),
the sampled rollout's cost per particle-step at N = 1, 8, 32 particles against the
deterministic rollout's cost per sample-step at the same total batch (target <= 1.2) and the
one-step latency at batch 1 and 256.

``--device cuda`` times the rollouts on the GPU (the net and the episodes moved there once,
the clock read after ``torch.cuda.synchronize``) and leaves out the whole evaluation and the
one-step latency table, which run on the CPU as evaluation does.

    python benchmarks/evaluate.py --run RUN_DIR --device cuda
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Sequence
from functools import partial
from pathlib import Path

import bench_timing  # benchmarks/ is the script's folder: on the path
import numpy as np
import torch
from hydra import compose, initialize_config_dir

from ustar.cli.train import run
from ustar.data.episodes import load_dataset
from ustar.eval.evaluate import cost, median_ms
from ustar.eval.run import evaluate_run, load_run
from ustar.models.rollout import rollout, sample_rollout
from ustar.nn.encoders import GRUEncoder
from ustar.utils.build import to_plain

CONF = str(Path(__file__).resolve().parents[1] / "conf")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run", help="a trained run folder (default: make an E5 smoke run)")
    parser.add_argument("--experiment", default="E5")
    parser.add_argument("--steps", type=int, default=100, help="rollout steps timed")
    parser.add_argument("--batch", type=int, default=256,
                        help="total rows (starts x particles) of the sampling comparison")
    parser.add_argument("--skip-eval", action="store_true",
                        help="time only the rollouts, not the whole evaluation")
    parser.add_argument("--reencode", type=int, nargs="*", default=[50],
                        help="also time the stateful path re-encoding every R steps "
                             "(model.net.encoder.reencode_every), for each R given; none: "
                             "leave it out")
    parser.add_argument("--device", default="cpu",
                        help="where the rollouts are timed: cpu, or cuda (implies --skip-eval)")
    args = parser.parse_args()
    device = bench_timing.device_or_exit(args.device, "benchmarks/evaluate.py")
    on_gpu = device.type == "cuda"
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose("train", overrides=[f"experiment={args.experiment}", "budget=smoke",
                                          "eval=false", "paths.output_dir=unused"])
    run_dir = args.run
    if run_dir is None:
        run_dir = str(Path(tempfile.mkdtemp()) / "run")
        cfg.paths.output_dir = run_dir
        cfg.trainer.enable_progress_bar = False
        run(cfg)
        torch.use_deterministic_algorithms(False)  # the smoke run's Trainer left them on
        torch.backends.cudnn.deterministic = False
    settings = to_plain(cfg.evaluation)
    start = time.perf_counter()
    if not (args.skip_eval or on_gpu):
        evaluate_run(run_dir, settings)
    total = time.perf_counter() - start
    _, module, _ = load_run(run_dir)
    cpu_net = module.net
    run_cfg = load_run(run_dir)[0]
    episodes = load_dataset(run_cfg.data.root, ["test"]).episodes("test")
    H = int(run_cfg.data.history)
    states = torch.from_numpy(np.stack([e.states[:H] for e in episodes])).float().to(device)
    controls = torch.from_numpy(np.stack([e.controls for e in episodes])).float().to(device)
    wind = torch.from_numpy(np.stack([e.wind for e in episodes])).float().to(device)
    net = cpu_net.to(device)
    with torch.no_grad():
        one = median_ms(synced_call(device, lambda: net(states, controls[:, :H], wind[:, :H])))
        per_step = median_ms(synced_call(device, lambda: rollout(net, states, controls, wind,
                                                            args.steps)),
                             repeats=5, warmup=1) / args.steps
        encoders = encoder_paths(net, states, controls, wind, args.steps, args.reencode)
    sampling = sampling_costs(net, states, controls, wind, args.steps, args.batch) \
        if net.probabilistic else {}
    with torch.no_grad():
        costs = {} if on_gpu else cost(cpu_net, episodes, H, settings["cost"])
    where = (torch.cuda.get_device_name(device) if on_gpu
             else f"cpu, torch threads {torch.get_num_threads()}")
    print(f"run {run_dir} ({run_cfg.name}); device {where}")
    if not (args.skip_eval or on_gpu):
        print(f"evaluate on {settings['subsets']}: {total:.1f} s")
    for n, (det_us, sam_us) in sampling.items():
        print(f"sampled rollout, N = {n:2d} ({args.batch // n} starts x {n}): "
              f"{sam_us:.2f} us per particle-step; deterministic, batch {args.batch}: "
              f"{det_us:.2f} us per sample-step; ratio {sam_us / det_us:.3f} (target <= 1.2)")
    print(f"one-step forward, batch {len(episodes)}: {one:.3f} ms; rollout: {per_step:.3f} ms "
          f"per step; ratio {per_step / one:.3f} (target <= 1.3)")
    for name, ms in encoders.items():
        print(f"evaluation rollout ({name}): {ms:.3f} ms per step (batch "
              f"{len(episodes)}, {args.steps} steps)")
    for name in list(encoders)[1:]:
        print(f"{name} / window: {encoders[name] / encoders['window']:.3f}")
    if costs:
        print(f"one-step latency: batch 1 {costs['cost/one_step_ms_b1']:.3f} ms, batch 256 "
              f"{costs['cost/one_step_ms_b256']:.3f} ms; parameters {costs['cost/params']:.0f}")


def synced_call(device: torch.device, fn):
    """`fn`, returning once `device` has finished it (for wall-clock timing)."""
    def call():
        out = fn()
        bench_timing.synced(device)
        return out
    return call


def encoder_paths(net, states, controls, wind, steps: int, reencode: Sequence[int] = ()
                  ) -> dict[str, float]:
    """Milliseconds per rollout step of a GRU net's window and stateful paths over the same weights.

    The window encoder re-encodes H samples per step; the stateful one takes one GRU step per
    step (model/encoder=gru_stateful, in its increment frame), and for each R in `reencode`
    also re-encodes its trailing window every R steps (``reencode_every``). They are timed
    in turn; {} for other encoders.
    """
    if not isinstance(net.encoder, GRUEncoder):
        return {}
    was = net.encoder.stateful, net.history_frame, net.encoder.reencode_every
    paths = {"window": (False, "current", None), "stateful": (True, "increment", None)}  # E5, E5s
    for every in reencode:
        paths[f"stateful, re-encoding every {every} steps"] = (True, "increment", every)
    out: dict[str, list[float]] = {name: [] for name in paths}
    for k in range(4):  # the first round warms up
        for name, (stateful, frame, every) in paths.items():
            net.encoder.stateful, net.history_frame = stateful, frame
            net.encoder.reencode_every = every
            t0 = bench_timing.synced(states.device)
            rollout(net, states, controls, wind, steps)
            if k:
                out[name].append(1e3 * (bench_timing.synced(states.device) - t0) / steps)
    net.encoder.stateful, net.history_frame, net.encoder.reencode_every = was
    return {name: float(np.median(v)) for name, v in out.items()}


def sampling_costs(net, states, controls, wind, steps: int, batch: int, repeats: int = 3
                   ) -> dict[int, tuple[float, float]]:
    """Per N: (deterministic us per sample-step, sampled us per particle-step).

    Both at `batch` rows in total (the episodes repeated to fill them). The two are timed in
    turn, `repeats` times after one warm-up pair, so load on a shared machine hits both alike.
    """
    out = {}
    for n in (1, 8, 32):
        starts = max(1, batch // n)
        rows = starts * n
        start_idx = torch.arange(starts, device=states.device) % len(states)
        row_idx = torch.arange(rows, device=states.device) % len(states)
        det = partial(rollout, net, states[row_idx], controls[row_idx], wind[row_idx], steps)
        sam = partial(sample_rollout, net, states[start_idx], controls[start_idx],
                      wind[start_idx], steps, n,
                      torch.Generator(states.device).manual_seed(0))
        times: dict[str, list[float]] = {"det": [], "sam": []}
        with torch.no_grad():
            for k in range(repeats + 1):
                for name, fn in (("det", det), ("sam", sam)):
                    t0 = bench_timing.synced(states.device)
                    fn()
                    if k:  # the first pair warms up
                        times[name].append(bench_timing.synced(states.device) - t0)
        per = {k: 1e6 * float(np.median(v)) / (steps * rows) for k, v in times.items()}
        out[n] = (per["det"], per["sam"])
    return out


if __name__ == "__main__":
    main()
