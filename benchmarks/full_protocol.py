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
    python benchmarks/full_protocol.py --run RUN_DIR   # a real run's own epochs, per stage

The dataset is the default one (``data.root``; generated first if missing, seconds).
``--run`` trains nothing: it reads a finished or running training run's ``time/epoch_s``
(its TensorBoard log) and sums them by the stage layout of its config.yaml, with each
started stage projected to its configured epochs from the epochs done.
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


def measured(run_dir: Path) -> dict:
    """Per-stage wall time of a training run from its logged ``time/epoch_s``; prints a table."""
    import yaml

    from ustar.runs import CONFIG_FILE

    cfg = yaml.safe_load((run_dir / CONFIG_FILE).read_text())  # numbers only, nothing built
    stages = cfg["schedule"]["stages"]
    epochs = [scaled_epochs(int(s["epochs"]), float(cfg["budget"]["epoch_scale"]))
              for s in stages]
    seconds = logged_epoch_seconds(run_dir)
    print(f"{cfg['name']} ({run_dir}), its own epochs:")
    print(f"{'stage':28s} {'horizon':>7s} {'epochs':>9s} {'mean s':>7s} {'done min':>8s} "
          f"{'stage min':>9s}")
    first, done, projected, rows = 0, 0.0, 0.0, []
    for i, (stage, n) in enumerate(zip(stages, epochs)):
        times = [seconds[e] for e in range(first, first + n) if e in seconds]
        first += n
        mean = sum(times) / len(times) if times else float("nan")
        done += sum(times)
        projected += n * mean if times else 0.0
        rows.append({"stage": i + 1, "name": stage["name"], "epochs": n, "run": len(times),
                     "mean_epoch_s": round(mean, 2) if times else None,
                     "stage_s": round(sum(times), 1)})
        print(f"{i + 1} {stage['name']:26s} {int(stage.get('horizon', 1)):7d} "
              f"{len(times):4d}/{n:<4d} {mean:7.1f} {sum(times) / 60:8.1f} "
              f"{(n * mean / 60 if times else float('nan')):9.1f}")
    complete = all(r["run"] == r["epochs"] for r in rows)
    print(f"{'training' if complete else 'so far'}: {done / 3600:.2f} h ({done:.0f} s)"
          + ("" if complete else f"; the started stages, each projected to its epochs: "
             f"{projected:.0f} s (stages not started are not in it)"))
    return {"run": str(run_dir), "stages": rows, "seconds": round(done), "complete": complete,
            "started_stages_projected_s": round(projected)}


def logged_epoch_seconds(run_dir: Path) -> dict[int, float]:
    """Each epoch's logged ``time/epoch_s``: from the run's CSV log, else its TensorBoard one."""
    from ustar.runs import TENSORBOARD_DIR

    table = run_dir / "csv" / "metrics.csv"  # logger=csv
    if table.is_file():
        with table.open() as f:
            return {int(row["epoch"]): float(row["time/epoch_s"]) for row in csv.DictReader(f)
                    if row.get("time/epoch_s")}
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    log = EventAccumulator(str(run_dir / TENSORBOARD_DIR), size_guidance={"scalars": 0})
    log.Reload()
    if "time/epoch_s" not in log.Tags()["scalars"]:
        raise SystemExit(f"{run_dir}: no time/epoch_s logged yet (neither csv/metrics.csv "
                         f"nor {TENSORBOARD_DIR}/ holds one)")
    epoch_at = {e.step: int(e.value) for e in log.Scalars("epoch")}
    return {epoch_at[e.step]: e.value for e in log.Scalars("time/epoch_s")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run", type=Path, help="report a training run's own epochs instead")
    parser.add_argument("--experiment", default="E5sr")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch threads (default: train.py's, the physical cores)")
    parser.add_argument("--json", action="store_true", help="also print one JSON line")
    parser.add_argument("overrides", nargs="*", help="more train.py overrides (key=value)")
    args = parser.parse_args()
    if args.run is not None:
        result = measured(args.run)
        if args.json:
            print(json.dumps(result))
        return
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
    seconds = logged_epoch_seconds(out)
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
