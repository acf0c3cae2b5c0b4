"""How long a variant's full protocol takes here, from one real epoch of each of its stages.

Runs ``train.py experiment=<E> budget=full eval=false`` with every stage cut to one epoch:
the real data module, Lightning loop, callbacks and validation pass, on the full dataset.
Each epoch's wall time (``time/epoch_s``, which `StageSchedule` logs, its validation pass
included) times that stage's configured epochs, summed over the stages, is the estimate.
One epoch per stage carries this machine's epoch-to-epoch noise (about 10-20 % on a shared
2-core machine), and the first stage's epoch its warm-up too; Trainer set-up and the final
evaluation are not in it.

    python benchmarks/full_protocol.py --experiment E5sr                  # 2-3 minutes
    python benchmarks/full_protocol.py --experiment E5 --threads 2 --json # about 11 minutes
    python benchmarks/full_protocol.py --experiment E5s schedule.sequence=16   # overrides

The dataset is the default one (``data.root``; generated first if missing, seconds).
"""

from __future__ import annotations

import argparse
import csv
import json
import tempfile
from pathlib import Path

from hydra import compose, initialize_config_dir

from ustar.callbacks.stage_schedule import scaled_epochs
from ustar.cli.train import run

CONF = str(Path(__file__).resolve().parents[1] / "conf")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--experiment", default="E5sr")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch threads (default: train.py's, the physical cores)")
    parser.add_argument("--json", action="store_true", help="also print one JSON line")
    parser.add_argument("overrides", nargs="*", help="more train.py overrides (key=value)")
    args = parser.parse_args()
    out = Path(tempfile.mkdtemp(prefix="full_protocol_"))
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        full = compose("train", overrides=[f"experiment={args.experiment}", "budget=full",
                                           *args.overrides])
        stages = list(full.schedule.stages)
        epochs = [scaled_epochs(int(s.epochs), float(full.budget.epoch_scale)) for s in stages]
        probe = [f"schedule.stages.{i}.epochs=1" for i in range(len(stages))]
        cfg = compose("train", overrides=[
            f"experiment={args.experiment}", "budget=full", "eval=false", "logger=csv",
            f"paths.output_dir={out}", f"torch_threads={args.threads or 'null'}",
            *probe, *args.overrides])
    run(cfg)
    seconds: dict[int, float] = {}
    with (out / "csv" / "metrics.csv").open() as f:
        for row in csv.DictReader(f):
            if row.get("time/epoch_s"):
                seconds[int(row["epoch"])] = float(row["time/epoch_s"])
    total = 0.0
    print(f"{args.experiment}, budget=full, one epoch of each stage ({out}):")
    print(f"{'stage':28s} {'horizon':>7s} {'epoch s':>8s} {'epochs':>6s} {'stage min':>9s}")
    per_stage = []
    for i, (stage, n) in enumerate(zip(stages, epochs)):
        t = seconds[i]
        total += n * t
        per_stage.append(round(t, 1))
        print(f"{i + 1} {stage.name:26s} {int(stage.get('horizon', 1)):7d} {t:8.1f} {n:6d} "
              f"{n * t / 60:9.1f}")
    print(f"full protocol: {total / 3600:.2f} h ({total:.0f} s) of training")
    if args.json:
        print(json.dumps({"experiment": args.experiment, "epoch_s": per_stage,
                          "epochs": epochs, "full_estimate_s": round(total)}))


if __name__ == "__main__":
    main()
