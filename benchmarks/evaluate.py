"""Evaluation speed: one run on all five subsets, rollout cost per step, one-step latency.

    python benchmarks/evaluate.py                       # E5 smoke run on the default dataset
    python benchmarks/evaluate.py --run RUN_DIR         # an existing trained run

Prints the seconds to evaluate the run (every metric, figures and report), the recursive
rollout's milliseconds per step against one one-step forward of the same batch (all
episodes of the test subset; target ratio <= 1.3) and the one-step latency at batch 1 and 256.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from hydra import compose, initialize_config_dir

from ustar.cli.train import run
from ustar.data.episodes import load_dataset
from ustar.eval.evaluate import cost, median_ms
from ustar.eval.run import evaluate_run, load_run
from ustar.models.rollout import rollout
from ustar.utils.build import to_plain

CONF = str(Path(__file__).resolve().parents[1] / "conf")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run", help="a trained run folder (default: make an E5 smoke run)")
    parser.add_argument("--experiment", default="E5")
    parser.add_argument("--steps", type=int, default=100, help="rollout steps timed")
    args = parser.parse_args()
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose("train", overrides=[f"experiment={args.experiment}", "budget=smoke",
                                          "eval=false", "paths.output_dir=unused"])
    run_dir = args.run
    if run_dir is None:
        run_dir = str(Path(tempfile.mkdtemp()) / "run")
        cfg.paths.output_dir = run_dir
        cfg.trainer.enable_progress_bar = False
        run(cfg)
    settings = to_plain(cfg.evaluation)
    start = time.perf_counter()
    evaluate_run(run_dir, settings)
    total = time.perf_counter() - start
    _, module, _ = load_run(run_dir)
    net = module.net
    run_cfg = load_run(run_dir)[0]
    episodes = load_dataset(run_cfg.data.root, ["test"]).episodes("test")
    H = int(run_cfg.data.history)
    states = torch.from_numpy(np.stack([e.states[:H] for e in episodes])).float()
    controls = torch.from_numpy(np.stack([e.controls for e in episodes])).float()
    wind = torch.from_numpy(np.stack([e.wind for e in episodes])).float()
    with torch.no_grad():
        one = median_ms(lambda: net(states, controls[:, :H], wind[:, :H]))
        per_step = median_ms(lambda: rollout(net, states, controls, wind, args.steps),
                             repeats=5, warmup=1) / args.steps
        costs = cost(net, episodes, H, settings["cost"])
    print(f"run {run_dir} ({run_cfg.name}); torch threads {torch.get_num_threads()}")
    print(f"evaluate on {settings['subsets']}: {total:.1f} s")
    print(f"one-step forward, batch {len(episodes)}: {one:.3f} ms; rollout: {per_step:.3f} ms "
          f"per step; ratio {per_step / one:.3f} (target <= 1.3)")
    print(f"one-step latency: batch 1 {costs['cost/one_step_ms_b1']:.3f} ms, batch 256 "
          f"{costs['cost/one_step_ms_b256']:.3f} ms; parameters {costs['cost/params']:.0f}")


if __name__ == "__main__":
    main()
