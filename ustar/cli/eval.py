"""What ``python eval.py`` does with its config (conf/eval.yaml)."""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from ustar.cli.app import quote_path_arguments, run_app, user_errors
from ustar.data.episodes import MANIFEST
from ustar.errors import ConfigError
from ustar.utils.build import allow_target, to_plain

log = logging.getLogger(__name__)


def subsets_of(cfg: DictConfig) -> list[str] | None:
    """The subsets asked for: ``subset=`` (a name or list), else a data config's, else None."""
    if cfg.get("subset") is not None:
        value = to_plain(cfg.subset)
        return [value] if isinstance(value, str) else list(value)
    data = cfg.get("data")
    if data is not None and data.get("subsets") is not None:
        return list(data.subsets)
    return None


def main_eval(cfg: DictConfig) -> dict[str, Any]:
    """Evaluate ``run=``, aggregate ``aggregate=`` or ``ensemble=``; exactly one is given."""
    if sum(cfg.get(k) is not None for k in ("run", "aggregate", "ensemble")) != 1:
        raise ConfigError("give exactly one of run=RUN_DIR (evaluate a trained run), "
                          "aggregate=MULTIRUN_DIR (summarise evaluated runs over seeds) or "
                          "ensemble=SWEEP_DIR (one variant's seed runs as an ensemble)")
    import torch

    from ustar.cli.train import thread_count

    torch.set_num_threads(thread_count(cfg.get("torch_threads")))
    for target in cfg.allow_targets:  # the user's own classes, trusted by name
        allow_target(str(target))
    if cfg.aggregate is not None:
        from ustar.eval.aggregate import aggregate

        result = aggregate(cfg.aggregate, **to_plain(cfg.evaluation.aggregate))
        log.info("summary written: %s", result["files"])
        print(f"summary: {result['files']['md']}")
        return result
    if cfg.get("ensemble") is not None:
        from ustar.eval.ensemble import evaluate_ensemble

        data = None if cfg.get("data") is None else str(cfg.data.root)
        result = evaluate_ensemble(cfg.ensemble, to_plain(cfg.evaluation), subsets_of(cfg),
                                   data_root=data)
        print(f"ensemble evaluation written below {cfg.ensemble}")
        return result
    from ustar.eval.run import evaluate_run, evaluation_dir

    settings = to_plain(cfg.evaluation)
    subsets = subsets_of(cfg)
    data_root = None if cfg.get("data") is None else str(cfg.data.root)
    made_by = None if cfg.get("data") is None else cfg.data.get("make")
    if made_by and not (Path(data_root) / MANIFEST).is_file():
        raise ConfigError(f"data.root={data_root} holds no dataset (no {MANIFEST}); "
                          f"make it first: {made_by}")
    # a partial evaluation gets its own folder, so subset sweeps never collide; another
    # dataset gets RUN_DIR/eval_<its folder name>/, never taken for the run's own results
    out = evaluation_dir(cfg.run, data_root, subsets if cfg.get("subset") is not None else None,
                         inputs=settings.get("inputs"),
                         reencode_every=settings.get("reencode_every"))
    if cfg.checkpoint != "last":  # another model than the run's final one: its own folder
        out = out / f"checkpoint={cfg.checkpoint}"
    metrics = evaluate_run(cfg.run, settings, subsets, data_root=data_root, out_dir=out,
                           checkpoint=str(cfg.checkpoint), progress=bool(cfg.progress))
    print(f"evaluation written to {out} (report.md, metrics.json, figures/)")
    return metrics


#: Arguments that name folders or files, quoted before Hydra parses them (multirun job
#: folders hold ``=`` and ``,``; `ustar.cli.app.quote_path_arguments`).
PATH_ARGUMENTS = ("run", "aggregate", "ensemble", "data.root")


def evaluate(cfg: DictConfig) -> None:
    """The Hydra task: `main_eval`, reported by `user_errors`."""
    with user_errors("rerun the same command (every file is written atomically)"):
        main_eval(cfg)


def main() -> Any:
    """``python eval.py`` and ``ustar-eval`` (conf/eval.yaml)."""
    sys.argv = quote_path_arguments(sys.argv, PATH_ARGUMENTS)
    return run_app(evaluate, "eval")
