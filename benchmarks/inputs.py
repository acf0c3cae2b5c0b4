"""Cost of the realistic input modes (#14), side by side with clean inputs.

    python benchmarks/inputs.py                      # the default dataset's train/test subsets
    python benchmarks/inputs.py --root DIR --experiment E5

For each mode (clean+true, observed+true, clean+estimated, observed+estimated, clean+withheld)
prints, as medians over repeats with the modes timed in turn:
- train step [ms]: one E5 training step (forward, loss, backward, optimiser) on a batch of
  the mode's windows (batch_size from conf, horizon --horizon);
- windows [s]: building the training windows of the mode (once per run: the input transform);
- eval [s]: one-step predictions of every test window plus the full-episode rollouts
  (`one_step_predictions`, `rollout_episodes`), the transform included.
The target (issue 14): observed and estimated within +5 % of clean for the step and the eval.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from hydra import compose, initialize_config_dir

from ustar.data.episodes import load_dataset
from ustar.data.inputs import input_modes
from ustar.data.normalization import fit_statistics
from ustar.data.windows import WindowDataset
from ustar.eval.evaluate import one_step_predictions, rollout_episodes
from ustar.lit import losses
from ustar.models.rollout import rollout
from ustar.utils.build import build, to_plain

CONF = str(Path(__file__).resolve().parents[1] / "conf")
MODES = (("clean", "true"), ("observed", "true"), ("clean", "estimated"),
         ("observed", "estimated"), ("clean", "withheld"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--root", default=None, help="dataset folder (default: conf's)")
    parser.add_argument("--experiment", default="E5")
    parser.add_argument("--horizon", type=int, default=1, help="training rollout steps")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=4,
                        help="test episodes evaluated (0: time the training step only)")
    parser.add_argument("--steps", type=int, default=1,
                        help="training steps per timed sample (their mean is one sample)")
    parser.add_argument("--train-episodes", type=int, default=None,
                        help="training episodes windowed (default: all)")
    args = parser.parse_args()
    over = [f"experiment={args.experiment}", "paths.output_dir=unused"]
    if args.root:
        over.append(f"data.root={args.root}")
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose("train", overrides=over)
    data = load_dataset(str(cfg.data.root), ["train", "test"])
    seed = int(data.manifest.get("seed") or 0)
    train = data.episodes("train")[: args.train_episodes]
    test = data.episodes("test")[: args.episodes] if args.episodes > 0 else []
    H, bs = int(cfg.data.history), int(cfg.data.batch_size)
    stats = fit_statistics(train, H)
    estimate = to_plain(cfg.data.inputs.wind_estimate)
    rows: dict[str, dict[str, list[float]]] = {}
    nets, batches, evals = {}, {}, {}
    for states, wind in MODES:
        key = f"{states}+{wind}"
        modes = input_modes({"states": states, "wind": wind, "wind_estimate": estimate})
        cfg.data.inputs.states, cfg.data.inputs.wind = states, wind
        torch.manual_seed(0)
        module = build(cfg.model)
        module.net.norm.set(stats)
        nets[key] = module
        t = time.perf_counter()
        windows = WindowDataset(train, H, args.horizon, 1, modes, seed)
        rows[key] = {"windows": [time.perf_counter() - t], "step": [], "eval": []}
        idx = np.random.default_rng(0).choice(len(windows), bs, replace=False).tolist()
        batches[key] = windows.__getitems__(idx)
        evals[key] = modes
    opts = {key: torch.optim.AdamW(m.net.parameters(), lr=1e-4) for key, m in nets.items()}
    for _ in range(args.repeats):  # modes in turn, so load changes hit each alike
        for key, module in nets.items():
            net, batch, opt = module.net, batches[key], opts[key]
            net.train()
            t = time.perf_counter()
            for _ in range(args.steps):
                out = rollout(net, batch.states, batch.controls, batch.wind, args.horizon)
                terms = losses.weighted(out["mean"], out.get("std"), batch.states[:, -1],
                                        batch.future, {"mse": 1.0}, net.norm.delta_std, net.dt)
                opt.zero_grad()
                terms["total"].backward()
                opt.step()
            rows[key]["step"].append(1000 * (time.perf_counter() - t) / args.steps)
            if not test:
                continue
            net.eval()
            t = time.perf_counter()
            with torch.no_grad():
                one_step_predictions(net, test, H, 4096, evals[key], seed)
                rollout_episodes(net, test, H, evals[key], seed)
            rows[key]["eval"].append(time.perf_counter() - t)
    clean = rows["clean+true"]
    print(f"{args.experiment}, batch {bs}, horizon {args.horizon}, {len(test)} test episodes, "
          f"{torch.get_num_threads()} threads, median of {args.repeats}")
    print("| inputs | train step [ms] | vs clean | windows [s] | eval [s] | vs clean |")
    print("|---|---|---|---|---|---|")
    for key, r in rows.items():
        step = np.median(r["step"])
        ev = np.median(r["eval"]) if r["eval"] else float("nan")
        d_step = step / np.median(clean["step"]) - 1
        d_eval = ev / np.median(clean["eval"]) - 1 if r["eval"] else float("nan")
        print(f"| {key} | {step:.1f} | {d_step:+.1%} | {r['windows'][0]:.2f} | {ev:.2f} | "
              f"{d_eval:+.1%} |")


if __name__ == "__main__":
    main()
