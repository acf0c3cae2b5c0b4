"""``python eval.py ensemble=SWEEP_DIR``: the seed runs of one variant as a deep ensemble.

The members are every run folder below SWEEP_DIR (`ustar.runs.find_runs`) that holds a
checkpoint. From the same multi-start rollouts as `ustar.eval.rollout_uncertainty`:

- epistemic spread: the variance over members of their deterministic (mean) rollouts;
- aleatoric spread: the mean over members of their trajectory-sampled variance
  (``ensemble_particles`` particles each), for members with a Gaussian head; 0 otherwise;
- the predictive distribution: center = the members' mean rollout, std = sqrt(epistemic +
  aleatoric), the first two moments of the equal-weight mixture (each member's component
  centred on its mean rollout). Variants without a head (E2-E4, E6-E8) get the epistemic
  part alone.

It writes the rollout interval keys of a single run (raw, each component alone as
``rollout_picp95_epistemic@...`` / ``_aleatoric``, and calibrated with a scale fitted on the
val rollouts of the members' dataset) into ``SWEEP_DIR/ensemble/`` (``ensemble_<dataset>/``
on another dataset, ``subset=.../`` for some subsets): ``metrics.json``, ``report.md``,
``figures/``; the calibration is ``SWEEP_DIR/ensemble/calibration.json`` whatever dataset
is evaluated, fitted on the members' own val episodes, and names the members' checkpoints
(seed and SHA-256: a moved sweep folder keeps it, other checkpoints are refused).
"""

from __future__ import annotations

import json
import logging
import math
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ustar.data.episodes import (
    Episode,
    atomic_write_json,
    atomic_write_text,
    load_dataset,
    read_manifest,
    sha256_file,
)
from ustar.errors import UserError
from ustar.eval.calibration import FIT_SUBSET
from ustar.eval.calibration import check_settings as check_calibration
from ustar.eval.multistart import deterministic_rollouts
from ustar.eval.rollout_uncertainty import (
    Moments,
    RolloutUncertainty,
    Start,
    check_settings,
    fit_on_val,
    sampled_moments,
    scale_table,
    score_subsets,
    subset_generator,
    write_rollout_figures,
)
from ustar.provenance import code_provenance
from ustar.runs import check_own_data, check_scored_data, find_runs, is_run_folder, load_run

log = logging.getLogger(__name__)

ENSEMBLE_DIR = "ensemble"
CALIBRATION_FILE = "calibration.json"
VERSION = 1


class EnsembleError(UserError):
    """A sweep folder that cannot be taken as an ensemble (too few runs, mixed variants)."""


def ensemble_members(sweep_dir: str | Path) -> list[Path]:
    """The run folders of one variant below `sweep_dir`, in (seed, folder) order.

    Raises:
        EnsembleError: fewer than 2 runs with a checkpoint, more than one variant, or two
            runs of one seed; the message lists the runs found.
    """
    base = Path(sweep_dir)
    if not base.is_dir():
        raise EnsembleError(f"ensemble={base}: no such folder; give a sweep folder holding "
                            "the seed runs of one variant (outputs/multirun/<time>)")
    records = [r for r in find_runs(base, unique=False) if is_run_folder(r.folder)]
    found = "; ".join(f"{r.variant} seed {r.seed} ({r.folder})" for r in records) or "none"
    variants = sorted({r.variant for r in records})
    if len(records) < 2:
        raise EnsembleError(f"ensemble={base}: an ensemble needs at least 2 trained runs of "
                            f"one variant, found {len(records)}: {found}")
    if len(variants) > 1:
        raise EnsembleError(f"ensemble={base} mixes variants {', '.join(variants)}; an "
                            f"ensemble is the seed runs of one variant. Runs found: {found}. "
                            "Copy one variant's runs into a folder of their own")
    seeds = [r.seed for r in records]
    if len(set(seeds)) < len(seeds):
        raise EnsembleError(f"ensemble={base}: two runs share a seed (members must differ "
                            f"in their seed); runs found: {found}")
    return [r.folder for r in records]


def _mixture(det: np.ndarray, ale_var: np.ndarray | None) -> tuple[np.ndarray, ...]:
    """Center, epistemic and aleatoric variance of M members' rollouts (M, B, n, 12)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # steps every member diverged at
        center = np.nanmean(det, axis=0)
        epi = np.nanvar(det, axis=0)  # ddof 0: the mixture's moments
        ale = np.zeros_like(epi) if ale_var is None else np.nanmean(ale_var, axis=0)
    # one member left has no spread between members: no interval there, so the start is not
    # scored at that step (as a start with one particle left, `rollout_uncertainty`)
    epi[np.isfinite(det).sum(axis=0) < 2] = np.nan
    return center, epi, ale


def evaluate_ensemble(sweep_dir: str | Path, settings: dict[str, Any],
                      subsets: Sequence[str] | None = None, data_root: str | None = None,
                      out_dir: str | Path | None = None) -> dict[str, Any]:
    """Evaluate the ensemble of `sweep_dir`'s runs (module docstring); returns its metrics."""
    r = check_settings(settings)
    c = check_calibration(settings)
    folders = ensemble_members(sweep_dir)
    loaded = [load_run(f) for f in folders]
    cfgs = [cfg for cfg, _, _ in loaded]
    nets = [module.net for _, module, _ in loaded]
    for what, values in (("data.root", {str(Path(str(x.data.root)).resolve()) for x in cfgs}),
                         ("data.history", {int(x.data.history) for x in cfgs}),
                         ("dt", {float(n.dt) for n in nets})):
        if len(values) > 1:
            raise EnsembleError(f"ensemble={sweep_dir}: the members differ in {what} "
                                f"({sorted(map(str, values))}); members must be trained on "
                                "the same dataset and protocol")
    for n in nets:
        n.eval()
    history, dt = int(cfgs[0].data.history), float(nets[0].dt)
    own_root = Path(str(cfgs[0].data.root)).resolve()
    root = Path(data_root).resolve() if data_root is not None else own_root
    wanted = list(subsets or settings["subsets"])
    manifest = read_manifest(root)  # before any work: each member's data as it trained on it
    timings = sorted({check_scored_data(f, root, manifest) for f in folders})
    if root == own_root:
        for f in folders:
            check_own_data(f, own_root, "its own-data scores")
    base = Path(sweep_dir) / (ENSEMBLE_DIR if root == own_root else f"{ENSEMBLE_DIR}_{root.name}")
    out = Path(out_dir) if out_dir is not None else (
        base / ("subset=" + "+".join(wanted)) if subsets else base)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    device = nets[0].norm.state_mean.device
    limits, batch = settings["divergence"], int(r["batch_starts"])
    heads = [n.probabilistic for n in nets]

    def moments_of(name: str, episodes: Sequence[Episode], starts: list[Start]) -> Moments:
        det, truth, ale = [], None, []
        for k, net in enumerate(nets):
            pred, truth = deterministic_rollouts(net, episodes, starts, history, limits,
                                                 batch, device)
            det.append(pred)
            if heads[k]:
                g = subset_generator(int(r["seed"]), f"{name}/member{k}", device)
                s = sampled_moments(net, episodes, starts, history,
                                    int(r["ensemble_particles"]), g, limits, batch, device)
                ale.append(s.std ** 2)
        center, epi, ale_var = _mixture(np.stack(det), np.stack(ale) if ale else None)
        assert truth is not None
        parts = {"epistemic": np.sqrt(epi)}
        if ale:
            parts["aleatoric"] = np.sqrt(ale_var)
        alive = np.isfinite(np.stack(det)).all(axis=-1).mean(axis=0)
        return Moments(starts, center, np.sqrt(epi + ale_var), truth, 1.0 - alive, parts)

    members = [{"folder": str(f), "seed": int(cfg.seed), "checkpoint": ckpt.name,
                "checkpoint_sha256": sha256_file(ckpt)}
               for f, (cfg, _, ckpt) in zip(folders, loaded)]
    identity = {"variant": str(cfgs[0].name), "members": members}
    fit = None
    if c["method"] != "none":
        cal_file = Path(sweep_dir) / ENSEMBLE_DIR / CALIBRATION_FILE  # own data's val, always
        fit = _load_fit(cal_file, identity, settings, refit=bool(c["refit"]))
        if fit is None:
            for f in folders:
                check_own_data(f, own_root, "its calibration (fitted on the val episodes)")
            val = load_dataset(own_root, [FIT_SUBSET],
                               verify=bool(cfgs[0].data.get("verify", True))).episodes(FIT_SUBSET)
            fit = fit_on_val(moments_of, val, history, dt, settings, {
                "subset": FIT_SUBSET, "episodes": [e.id for e in val],
                "data_root": str(own_root), "ensemble_particles": int(r["ensemble_particles"]),
                "seed": int(r["seed"]),
                "start_every_s": float(settings["multi_start"]["start_every_s"])})
            cal_file.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_json(cal_file, {"version": VERSION, "ensemble": identity, "rollout": fit})
    dataset = load_dataset(root, wanted, verify=bool(cfgs[0].data.get("verify", True)))
    state_std = nets[0].norm.state_std.double().cpu().numpy()
    ru = score_subsets(moments_of, {s: dataset.episodes(s) for s in wanted}, history, dt,
                       state_std, settings, fit)
    metrics: dict[str, Any] = {
        "ensemble/variant": identity["variant"], "ensemble/members": float(len(nets)),
        "ensemble/seeds": ",".join(str(m["seed"]) for m in members),
        "ensemble/with_gaussian_head": float(sum(heads)),
        "rollout/source": f"seed ensemble of {len(nets)} {identity['variant']} runs",
        "data/root": str(root), "data/own_dataset": root == own_root,
        "data/trained_input_timing": ",".join(timings), **code_provenance(),
        **ru.metrics}
    metrics = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
               for k, v in metrics.items()}
    atomic_write_json(out / "metrics.json", metrics)
    paths = write_rollout_figures(ru, settings, out / "figures", dt, source="seed ensemble") \
        if settings["figures"]["enabled"] else []
    atomic_write_text(out / "report.md", _report(sweep_dir, identity, metrics, wanted, ru,
                                                 paths, settings))
    return metrics


def _load_fit(path: Path, identity: dict[str, Any], settings: dict[str, Any],
              refit: bool) -> dict[str, Any] | None:
    """The stored ensemble calibration if it is this ensemble's (else refused), or None."""
    if refit or not path.is_file():
        return None
    try:
        obj = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise EnsembleError(f"{path}: cannot read it ({err}); delete it or refit with "
                            "evaluation.calibration.refit=true") from None
    if not isinstance(obj, dict) or obj.get("version") != VERSION \
            or not isinstance(obj.get("rollout"), dict):
        raise EnsembleError(f"{path} is not an ensemble calibration of version {VERSION}; "
                            "delete it or refit with evaluation.calibration.refit=true")
    def members(ident: Any) -> Any:  # the checkpoints, wherever the sweep folder now is
        if not isinstance(ident, dict) or not isinstance(ident.get("members"), list):
            return None
        return ident.get("variant"), [(m.get("seed"), m.get("checkpoint_sha256"))
                                      for m in ident["members"] if isinstance(m, dict)]

    if members(obj.get("ensemble")) != members(identity):
        raise EnsembleError(f"{path} was fitted for other members (variant, seeds or "
                            "checkpoints differ); refit it with "
                            "evaluation.calibration.refit=true (overwrites it) or remove it")
    scale_table(obj["rollout"], settings["horizons_s"],
                float(settings["rollout_uncertainty"]["coverage"]))
    return obj["rollout"]


def _report(sweep_dir: str | Path, identity: dict[str, Any], metrics: dict[str, Any],
            subsets: Sequence[str], ru: RolloutUncertainty, paths: Sequence[Path],
            settings: dict[str, Any]) -> str:
    """``report.md`` of the ensemble: members, the rollout-uncertainty tables, figures."""
    from ustar.eval.report import rollout_uncertainty_lines

    label = {s: s + (" (stored-noise diagnostic control)" if s in settings["diagnostic_subsets"]
                     else "") for s in subsets}
    lines = [f"# Seed ensemble of {identity['variant']}", "", f"Sweep: `{sweep_dir}`", "",
             f"Dataset: `{metrics['data/root']}`" + ("" if metrics["data/own_dataset"] else
                                                   " (**not the members' own dataset**)"), "",
             "Members: " + ", ".join(f"seed {m['seed']} (`{m['folder']}`)"
                                     for m in identity["members"]), "",
             "Spread: epistemic = variance of the members' mean rollouts; aleatoric = mean "
             "of their trajectory-sampled variance (members with a Gaussian head: "
             f"{metrics['ensemble/with_gaussian_head']:.0f}); total = their sum. Columns "
             "`_epistemic` / `_aleatoric` in metrics.json score each part alone."]
    lines += rollout_uncertainty_lines(metrics, list(ru.moments) or list(subsets), label,
                                       int(settings["report"]["digits"]))
    lines += ["", "## Figures", "", *[f"![{p.stem}](figures/{p.name})" for p in paths]]
    return "\n".join(lines) + "\n"
