"""A run's figures (SPEC §4.1) and its ``report.md``, from the evaluation's results."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from ustar.eval import figures
from ustar.eval.evaluate import SubsetResult
from ustar.metrics.functional import gaussian_z
from ustar.models.predictor import NextStatePredictor
from ustar.runs import TENSORBOARD_DIR
from ustar.types import STATE_GROUPS, STATE_NAMES


def _pick(results: SubsetResult, episode_id: int | None) -> Any:
    eps = results.episodes
    for r in eps:
        if r.episode.id == episode_id:
            return r
    return eps[0]


def write_figures(results: dict[str, SubsetResult], net: NextStatePredictor,
                  settings: dict[str, Any], out: Path) -> list[Path]:
    """The per-run figures of SPEC §4.1 that apply to this model and these subsets."""
    fig_cfg = settings["figures"]
    shown = [STATE_NAMES.index(s) for s in fig_cfg["states_shown"]]
    names = [STATE_NAMES[i] for i in shown]
    written: list[Path] = []

    def save(fn: Any, name: str, *args: Any, **kwargs: Any) -> None:
        path = out / name
        fn(path, *args, **kwargs)
        written.append(path)

    def states_fig(r: Any, name: str, title: str) -> None:
        ep = r.episode
        save(figures.plot_states, name, ep.t, ep.states[:, shown], r.one_step[:, shown],
             r.rollout[:, shown], names=names, title=title)

    if "test" in results:
        r = _pick(results["test"], fig_cfg["id_episode"])
        states_fig(r, "fig03_id_prediction.png", f"ID test episode {r.episode.id}")
        save(figures.plot_trajectory_3d, "fig08_trajectory_id.png",
             r.episode.states[:, 9:12], r.rollout[:, 9:12],
             title=f"3-D trajectory, test episode {r.episode.id}")
    wind = results.get("ood_wind")
    if wind is not None:
        r = _pick(wind, fig_cfg["ood_wind_episode"])
        ep = r.episode
        states_fig(r, "fig04_ood_wind_prediction.png", f"Wind-OOD episode {ep.id}")
        from ustar.metrics.derivatives import state_derivatives

        k = slice(r.episode.length - len(r.one_step[~np.isnan(r.one_step[:, 0])]), None)
        save(figures.plot_derivatives, "fig06_derivatives.png", ep.t[k],
             state_derivatives(ep.states[k], net.dt)[:, shown],
             state_derivatives(r.one_step[k], net.dt)[:, shown], names=names,
             title=f"Derivatives, wind-OOD episode {ep.id}")
        best = max(((x, seg) for x in wind.episodes for seg in x.segments),
                   key=lambda xs: float(xs[0].score[xs[1][0]:xs[1][1]].mean()), default=None)
        if best is not None:
            x, seg = best
            fast = [STATE_NAMES.index(s) for s in settings["maneuver"]["fast_states"]]
            save(figures.plot_maneuver_segment, "fig07_maneuver_segment.png", x.episode.t,
                 x.episode.states[:, fast], x.rollout[:, fast], seg,
                 names=settings["maneuver"]["fast_states"], score=x.score,
                 title=f"Highest-scoring segment, episode {x.episode.id}")
        save(figures.plot_trajectory_3d, "fig08_trajectory_ood_wind.png", ep.states[:, 9:12],
             r.rollout[:, 9:12], title=f"3-D trajectory, wind-OOD episode {ep.id}")
        if r.gate is not None:
            k = ~np.isnan(r.gate[:, 0])
            save(figures.plot_gate_heatmap, "fig13_gate_heatmap.png", ep.t[k], r.gate[k],
                 title=f"Gate, wind-OOD episode {ep.id}")
        if wind.coverage is not None:
            nominal, observed = wind.coverage
            save(figures.plot_reliability, "fig11_reliability_ood_wind.png", nominal,
                 {"ood_wind": observed})
    grouped = {s: {g: res.metrics[f"{s}/rmse_{g}"] for g in STATE_GROUPS}
               for s, res in results.items()}
    save(figures.plot_grouped_rmse, "fig05_grouped_rmse.png", grouped)
    curves = {s: np.array([h["rmse"] for h in res.horizons]) for s, res in results.items()
              if res.horizons}
    if curves:
        n = min(len(c) for c in curves.values())
        save(figures.plot_horizon_error, "fig09_horizon_error.png",
             np.arange(1, n + 1) * net.dt, {s: c[:n] for s, c in curves.items()})
    if net.probabilistic and "test" in results:
        r = _pick(results["test"], fig_cfg["id_episode"])
        k = ~np.isnan(r.one_step[:, 0])
        assert r.one_step_std is not None
        save(figures.plot_one_step_intervals, "fig10_one_step_intervals.png", r.episode.t[k],
             r.episode.states[k][:, shown], r.one_step[k][:, shown],
             r.one_step_std[k][:, shown], gaussian_z(settings["uncertainty"]["mpiw_coverage"]),
             names=names, title=f"One-step means with 95 % intervals, episode {r.episode.id}")
    return written


def report_markdown(run_dir: Path, cfg: DictConfig, metrics: dict[str, Any],
                    subsets: Sequence[str], diagnostic: Sequence[str],
                    figure_paths: Sequence[Path]) -> str:
    """``report.md``: the run's tables (SPEC §4) and its figures."""
    def f(key: str, fmt: str = ".6g") -> str:
        v = metrics.get(key)
        return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)

    label = {s: s + (" (stored-noise diagnostic control)" if s in diagnostic else "")
             for s in subsets}

    def subset_table(title: str, columns: Sequence[tuple[str, str, str]],
                     intro: str | None = None) -> list[str]:
        """A section with one row per subset; columns are (header, key suffix, format)."""
        rows = [f"| {label[s]} | " + " | ".join(f(f"{s}/{key}", fmt) for _, key, fmt in columns)
                + " |" for s in subsets]
        return ["", f"## {title}", "", *([intro, ""] if intro else []),
                "| subset | " + " | ".join(h for h, _, _ in columns) + " |",
                "|---|" + "---|" * len(columns), *rows]

    g = ".6g"
    lines = [f"# Evaluation of {cfg.name} (seed {cfg.seed})", "", f"Run: `{run_dir}`"]
    lines += subset_table("One-step and rollout (Table 5)", [
        ("one-step RMSE (norm.)", "one_step_rmse", g), ("velocity m/s", "rmse_velocity_mps", g),
        ("rates rad/s", "rmse_rates_radps", g), ("attitude rad", "rmse_attitude_rad", g),
        ("position m", "rmse_position_m", g), ("rollout pos. RMSE m", "rollout_pos_rmse_m", ".2f"),
        ("(JSBSim ref.)", "rollout_pos_rmse_m_jsb", ".2f"), ("20 s RMSE", "rollout_rmse@20s", g),
        ("diverged", "diverged_episodes", ".0f")])
    hs = [k.split("@")[1] for k in metrics if k.startswith(f"{subsets[0]}/rollout_rmse@")]
    if hs:
        lines += subset_table("Horizon-wise rollout RMSE over [0, h] (Table 7)",
                              [(h, f"rollout_rmse@{h}", g) for h in hs])
    if any(k.endswith("/picp95") for k in metrics):
        lines += subset_table("One-step uncertainty (Table 8)", [
            ("NLL", "nll", g), ("PICP90", "picp90", g), ("PICP95", "picp95", g),
            ("MPIW95 (norm.)", "mpiw95", g), ("calibration error", "calibration_error", g)])
    lines += subset_table("High-maneuver segments", [
        ("segments", "maneuver_segments", ".0f"), ("samples", "maneuver_samples", ".0f"),
        ("seconds", "maneuver_seconds", ".2f"), ("fast-state RMSE mean", "fast_state_rmse_mean", g),
        ("SD", "fast_state_rmse_sd", g)])
    if "gate/lambda" in metrics:
        lines += subset_table("Gate", [(f"g_{n} mean", f"gate_mean_{n}", ".3f")
                                       for n in STATE_NAMES[:6]],
                              intro=f"lambda: {f('gate/lambda')} (initial "
                                    f"{f('gate/lambda_init')})")
    lines += ["", "## Cost", "", f"parameters {f('cost/params', '.0f')}; one-step "
              f"{f('cost/one_step_ms_b256', '.3f')} ms at batch 256, "
              f"{f('cost/one_step_ms_b1', '.3f')} ms at batch 1; rollout "
              f"{f('cost/rollout_ms_per_step', '.3f')} ms per step; device "
              f"{metrics.get('cost/device', '?')}", "", "## Figures", ""]
    lines += [f"![{p.stem}](figures/{p.name})" for p in figure_paths]
    return "\n".join(lines) + "\n"


def log_figures_to_tensorboard(run_dir: Path, paths: Sequence[Path]) -> None:
    """Add each PNG to the run's TensorBoard log (tag ``eval/<figure name>``)."""
    from matplotlib.image import imread
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(log_dir=str(run_dir / TENSORBOARD_DIR))
    try:
        for p in paths:
            image = imread(p)[..., :3]  # (H, W, 3) float in [0, 1]
            writer.add_image(f"eval/{p.stem}", image, dataformats="HWC")
    finally:
        writer.close()
