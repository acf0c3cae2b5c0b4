"""``python eval.py run=RUN_DIR``: evaluate one trained run and write its report.

Writes into ``RUN_DIR/eval/``: ``metrics.json`` (flat keys), ``per_episode.csv``,
``horizons.csv``, ``segments.csv``, ``calibration.csv`` (probabilistic models), the figures
of SPEC §4.1 that apply (PNG, also logged to the run's TensorBoard) and ``report.md``.
On a dataset other than the run's own (``data.root=OTHER``) the same files go to
``RUN_DIR/eval_<dataset folder name>/`` instead (`evaluation_dir`), so they are never taken
for the run's test results. A probabilistic run's one-step calibration
(``RUN_DIR/calibration.json``, `ustar.eval.calibration`) is fitted on the val episodes of
its own dataset when it has none, and applied on every subset.
"""

from __future__ import annotations

import csv
import io
import logging
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

from ustar.channels import STATE_NAMES
from ustar.data.episodes import atomic_write_json, atomic_write_text, load_dataset, read_manifest
from ustar.data.inputs import evaluation_inputs, require_observed
from ustar.errors import ConfigError
from ustar.eval.calibration import check_settings, ensure_one_step
from ustar.eval.evaluate import SubsetResult, cost, evaluate_subset
from ustar.eval.report import log_figures_to_tensorboard, report_markdown, write_figures
from ustar.eval.rollout_uncertainty import evaluate_run_rollouts, wants_sampling
from ustar.nn.encoders import check_reencode
from ustar.provenance import code_provenance
from ustar.runs import (
    CONFIG_FILE,
    EVAL_DIR,
    check_own_data,
    check_scored_data,
    load_run,
    run_folder,
)
from ustar.utils.build import to_plain

log = logging.getLogger(__name__)


def _csv(rows: Sequence[dict[str, Any]]) -> str:
    if not rows:
        return ""
    keys = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def _same_path(a: str | Path, b: str | Path) -> bool:
    return Path(a).expanduser().resolve() == Path(b).expanduser().resolve()


#: ``evaluation.reencode_every``'s word for rollouts that never re-encode (null: the run's own)
NEVER = "never"


def reencode_period(asked: int | str) -> int | None:
    """The re-encoding period that ``evaluation.reencode_every`` = `asked` (not null) sets."""
    return None if asked == NEVER else int(asked)


def evaluation_dir(run_dir: str | Path, data_root: str | None = None,
                   subsets: Sequence[str] | None = None,
                   inputs: dict[str, Any] | None = None,
                   reencode_every: int | str | None = None) -> Path:
    """Where an evaluation of `run_dir` writes.

    ``RUN_DIR/eval/`` on the run's own dataset; ``RUN_DIR/eval_<dataset folder name>/``
    on any other (`data_root` not the run's ``data.root``); in input modes other than the
    run's (`inputs`: ``evaluation.inputs``) the subfolder ``inputs=<states>+<wind>/``; with
    a re-encoding period other than the run's (`reencode_every`:
    ``evaluation.reencode_every``) the subfolder ``reencode=<R>/``; with `subsets` (a
    partial evaluation) the subfolder ``subset=<names joined by +>/``.
    """
    import yaml

    run_dir = run_folder(run_dir)
    base = run_dir / EVAL_DIR
    config = run_dir / CONFIG_FILE  # a folder without one is refused by load_run
    raw = (yaml.safe_load(config.read_text()) or {}) if config.is_file() else {}
    own = raw.get("data", {})
    if data_root is not None and not _same_path(data_root, own.get("root", "")):
        base = run_dir / f"{EVAL_DIR}_{Path(data_root).expanduser().resolve().name}"
    if inputs is not None:
        ev = evaluation_inputs(own.get("inputs"), inputs)
        if (ev.modes.states, ev.modes.wind) != (ev.trained.states, ev.trained.wind):
            base = base / f"inputs={ev.modes.states}+{ev.modes.wind}"
    encoder = ((raw.get("model") or {}).get("net") or {}).get("encoder") or {}
    if reencode_every is not None and \
            reencode_period(reencode_every) != encoder.get("reencode_every"):
        base = base / f"reencode={reencode_every}"
    return base / ("subset=" + "+".join(subsets)) if subsets else base


def evaluate_run(run_dir: str | Path, settings: dict[str, Any],
                 subsets: Sequence[str] | None = None, data_root: str | None = None,
                 out_dir: str | Path | None = None, checkpoint: str = "last",
                 progress: bool = False) -> dict[str, Any]:
    """Evaluate a run on `subsets` (default: settings['subsets']) and write its report.

    `data_root`: another dataset of the same schema (default: the run's own); `out_dir`:
    default `evaluation_dir` (``RUN_DIR/eval/``); `checkpoint`: ``last`` (the final
    model) or ``best`` (`ustar.runs.load_run`); `progress`: a progress bar on stderr over
    the evaluation's phases (the calibration, each subset's one-step windows, rollouts and
    multi-start rollouts, each subset's sampled rollouts and their val fit, the figures and
    report).
    """
    run_dir = run_folder(run_dir)
    check_settings(settings)
    cfg, module, ckpt = load_run(run_dir, checkpoint)
    net = module.net
    sampled = wants_sampling(net, settings)  # rollout-uncertainty settings refused up front
    reencode = settings.get("reencode_every")
    problem = check_reencode(net.stateful, reencode, "evaluation.reencode_every", NEVER)
    if problem:
        raise ConfigError(problem)
    if reencode is not None and reencode_period(reencode) != net.reencode_every:
        # the rollouts of another re-encoding period than the run's own; the one-step
        # predictions are the same. Its stored rollout calibration was fitted on the run's
        # own rollouts (and one fitted here would be fitted with R), so sampled rollouts
        # are skipped.
        net.encoder.reencode_every = reencode_period(reencode)
        sampled = False
    root = data_root or cfg.data.root
    wanted = list(subsets or settings["subsets"])
    if subsets is None and "split" in cfg.data and _same_path(root, cfg.data.root):
        wanted = ["test"]  # own flights (ustar.data.own): the OOD subsets are JSBSim's
    trained_timing = check_scored_data(run_dir, root, read_manifest(root))
    if _same_path(root, cfg.data.root):
        check_own_data(run_dir, root, "its own-data scores")
    dataset = load_dataset(root, wanted, verify=bool(cfg.data.get("verify", True)))
    history = int(cfg.data.history)
    # the input modes (ustar.data.inputs): the run's own unless evaluation.inputs says
    # otherwise; the result is labelled with both, never a silent mismatch
    ev = evaluation_inputs(to_plain(cfg.data.get("inputs")), settings.get("inputs"),
                           dataset.manifest.get("kind"))
    if ev.applied.states == "observed":
        for s in wanted:
            require_observed(dataset.episodes(s), f"{root}/{s}")
    seed = int(dataset.manifest.get("seed") or 0)
    out = Path(out_dir) if out_dir is not None else evaluation_dir(
        run_dir, data_root, inputs=settings.get("inputs"), reencode_every=reencode)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    own = _same_path(root, cfg.data.root)
    metrics: dict[str, Any] = {"run/name": str(cfg.name), "run/seed": int(cfg.seed),
                               "run/checkpoint": str(ckpt), "data/root": str(root),
                               "data/seed": dataset.manifest.get("seed"),
                               "data/own_dataset": own, "data/trained_input_timing": trained_timing,
                               **ev.metrics(), **code_provenance()}
    if net.stateful:
        metrics["rollout/reencode_every"] = net.reencode_every
    for s in settings["diagnostic_subsets"]:  # ood_noise: a control, or a robustness test
        metrics[f"inputs/role/{s}"] = "robustness" if ev.modes.states == "observed" else (
            "control")
    phases = 2 + 3 * len(wanted) + (1 + len(wanted) if sampled else 0)
    bar = tqdm(total=phases, desc=f"evaluating {cfg.name}", unit="phase", disable=not progress,
               mininterval=0)  # phases are seconds apart: show every one

    def done(phase: str) -> None:
        bar.set_postfix_str(f"{phase} done", refresh=False)
        bar.update(1)

    try:  # the bar is closed however the evaluation ends
        cal = ensure_one_step(run_dir, cfg, net, ckpt, settings)
        done("calibration")
        one_step = None if cal is None else cal.one_step
        if cal is not None and one_step is not None:
            metrics["calibration/method"] = one_step.method
            fit = cal.fitted_on
            metrics["calibration/fitted_on"] = (f"{fit.subset} episodes {fit.episodes} of "
                                                f"{fit.data_root}")
            metrics["calibration/fitted_inputs"] = fit.inputs
            level = float(settings["uncertainty"]["mpiw_coverage"])
            metrics.update({f"calibration/factor/{n}": float(f) for n, f in
                            zip(STATE_NAMES, one_step.factor(level))})
        results: dict[str, SubsetResult] = {}
        for s in wanted:
            log.info("evaluating %s on %s", cfg.name, s)
            results[s] = evaluate_subset(net, s, dataset.episodes(s), history, settings,
                                         calibration=one_step, inputs=ev.applied, seed=seed,
                                         progress=lambda phase, s=s: done(f"{s} {phase}"))
            metrics.update(results[s].metrics)
        rollouts = None
        if sampled:
            left = bar.n + 1 + len(wanted)  # the val fit (or its stored result) and each subset
            rollouts = evaluate_run_rollouts(
                run_dir, cfg, net, ckpt, {s: dataset.episodes(s) for s in wanted}, settings,
                progress=lambda name: done(f"{name} sampled rollouts"), inputs=ev.applied,
                seed=seed)
            if bar.n < left:  # a stored fit (or a subset without a start): no sampling
                bar.set_postfix_str("stored rollout fit", refresh=False)
                bar.update(left - bar.n)
        if rollouts is not None:
            metrics.update(rollouts.metrics)
        lam = net.physics_coefficient
        if lam is not None:
            metrics["gate/lambda"] = float(lam.detach())
            metrics["gate/lambda_init"] = float(module.hparams["net"].get("lambda_init", 1.0))
        metrics.update(cost(net, dataset.episodes(wanted[0]), history, settings["cost"],
                            ev.applied, seed))
        metrics = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                   for k, v in metrics.items()}
        atomic_write_json(out / "metrics.json", metrics)
        atomic_write_text(out / "per_episode.csv",
                          _csv([e.row for r in results.values() for e in r.episodes]))
        atomic_write_text(out / "horizons.csv",
                          _csv([h for r in results.values() for h in r.horizons]))
        atomic_write_text(out / "segments.csv",
                          _csv([row for r in results.values() for row in r.segment_rows]))
        if any(r.coverage is not None for r in results.values()):
            rows = [{"subset": s, "nominal": float(n), "observed": float(o)}
                    for s, r in results.items() if r.coverage is not None
                    for n, o in zip(*r.coverage)]
            atomic_write_text(out / "calibration.csv", _csv(rows))
            rows = [{"subset": s, "group": g, "intervals": kind, "nominal": float(n),
                     "observed": float(o)}
                    for s, r in results.items() if r.coverage is not None and r.reliability
                    for kind, groups in r.reliability.items() for g, obs in groups.items()
                    for n, o in zip(r.coverage[0], obs)]
            atomic_write_text(out / "reliability_groups.csv", _csv(rows))
        paths: list[Path] = []
        if settings["figures"]["enabled"]:
            paths = write_figures(results, net, settings, out / "figures", rollouts)
            log_figures_to_tensorboard(run_dir, paths)
        atomic_write_text(out / "report.md", report_markdown(
            run_dir, cfg, metrics, wanted, settings["diagnostic_subsets"], paths,
            digits=int(settings["report"]["digits"])))
        done("figures and report")
        return metrics
    finally:
        bar.close()
