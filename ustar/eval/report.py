"""A run's figures (SPEC §4.1) and its ``report.md``, from the evaluation's results."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from ustar.channels import (
    DYNAMIC,
    POSITION_SLICE,
    STATE_GROUPS,
    STATE_NAMES,
    UNCERTAINTY_GROUPS,
    UNITS,
)
from ustar.eval import figures
from ustar.eval.evaluate import SubsetResult
from ustar.eval.rollout_uncertainty import RolloutUncertainty, write_rollout_figures
from ustar.metrics.functional import gaussian_z
from ustar.models.predictor import NextStatePredictor
from ustar.runs import TENSORBOARD_DIR


def _pick(results: SubsetResult, episode_id: int | None) -> Any:
    eps = results.episodes
    for r in eps:
        if r.episode.id == episode_id:
            return r
    return eps[0]


def write_figures(results: dict[str, SubsetResult], net: NextStatePredictor,
                  settings: dict[str, Any], out: Path,
                  rollouts: RolloutUncertainty | None = None) -> list[Path]:
    """The per-run figures of SPEC §4.1 that apply to this model and these subsets.

    And the rollout-uncertainty figures 15-16 when `rollouts` were sampled.
    """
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

    controls = list(settings["diagnostic_subsets"])
    if "test" in results:
        r = _pick(results["test"], fig_cfg["id_episode"])
        states_fig(r, "fig03_id_prediction.png", f"ID test episode {r.episode.id}")
        save(figures.plot_trajectory, "fig08_trajectory_id.png", r.episode.t,
             r.episode.states[:, POSITION_SLICE], r.rollout[:, POSITION_SLICE],
             title=f"Trajectory, test episode {r.episode.id}")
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
        save(figures.plot_trajectory, "fig08_trajectory_ood_wind.png", ep.t,
             ep.states[:, POSITION_SLICE], r.rollout[:, POSITION_SLICE],
             title=f"Trajectory, wind-OOD episode {ep.id}")
        if r.gate is not None:
            k = ~np.isnan(r.gate[:, 0])
            save(figures.plot_gate_heatmap, "fig13_gate_heatmap.png", ep.t[k], r.gate[k],
                 title=f"Gate, wind-OOD episode {ep.id}")
        if wind.coverage is not None:
            nominal, observed = wind.coverage
            save(figures.plot_reliability, "fig11_reliability_ood_wind.png", nominal,
                 {"ood_wind": observed})
    for s, res in results.items():  # per group, raw and calibrated (SPEC §6)
        if res.coverage is not None and res.reliability:
            save(figures.plot_reliability_groups, f"fig11_reliability_groups_{s}.png",
                 res.coverage[0], res.reliability,
                 title=f"One-step reliability per group, {s}")
    grouped = {s: {g: res.metrics[f"{s}/rmse_{g}"] for g in STATE_GROUPS}
               for s, res in results.items()}
    save(figures.plot_grouped_rmse, "fig05_grouped_rmse.png", grouped, controls=controls)
    curves = {s: np.array([h["rmse"] for h in res.horizons]) for s, res in results.items()
              if res.horizons}
    if curves:
        n = min(len(c) for c in curves.values())
        save(figures.plot_horizon_error, "fig09_horizon_error.png",
             np.arange(1, n + 1) * net.dt, {s: c[:n] for s, c in curves.items()},
             ylabel="all-state RMSE at horizon h [norm.]", controls=controls)
    if net.probabilistic and "test" in results:
        r = _pick(results["test"], fig_cfg["id_episode"])
        k = ~np.isnan(r.one_step[:, 0])
        assert r.one_step_std is not None
        coverage = settings["uncertainty"]["mpiw_coverage"]
        save(figures.plot_one_step_intervals, "fig10_one_step_intervals.png", r.episode.t[k],
             r.episode.states[k][:, shown], r.one_step[k][:, shown],
             r.one_step_std[k][:, shown], gaussian_z(coverage), names=names,
             title=f"One-step residuals with {100 * coverage:g} % intervals, test episode "
                   f"{r.episode.id}")
    if rollouts is not None:
        written += write_rollout_figures(rollouts, settings, out, net.dt)
    return written


def format_column(values: Sequence[float | None], digits: int) -> list[str]:
    """Format one table column: every real value with `digits` significant digits.

    One notation for the whole column.

    The column is written in scientific notation when any of its non-zero values would
    be in ``%g``'s (exponent < -4 or >= `digits`), else in fixed notation; trailing zeros
    are kept, so that the digits read alike down the column. Missing or non-finite
    values read "–".
    """
    finite = [float(v) for v in values if v is not None and math.isfinite(v)]
    exps = [math.floor(math.log10(abs(float(f"{v:.{digits - 1}e}")))) for v in finite if v]
    sci = any(e < -4 or e >= digits for e in exps)
    out = []
    for v in values:
        if v is None or not math.isfinite(v):
            out.append("–")
        elif sci:
            out.append(f"{v:.{digits - 1}e}")
        else:
            r = float(f"{v:.{digits - 1}e}")  # rounded first: 9.9996 -> 10.00, not 10.000
            e = math.floor(math.log10(abs(r))) if r else 0
            out.append(f"{v:.{max(0, digits - 1 - e)}f}")
    return out


def report_markdown(run_dir: Path, cfg: DictConfig, metrics: dict[str, Any],
                    subsets: Sequence[str], diagnostic: Sequence[str],
                    figure_paths: Sequence[Path], digits: int = 4) -> str:
    """``report.md``: the run's tables (SPEC §4) and its figures.

    Every header carries its unit in brackets (``[norm.]``: the normalised units of
    SPEC §4, ``[-]``: dimensionless); every real-valued column has `digits` significant
    digits in one notation (`format_column`), counts are integers.
    """
    def value(key: str) -> float | None:
        v = metrics.get(key)
        return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None

    def count_cell(v: float | None) -> str:
        return "–" if v is None or not math.isfinite(v) else f"{v:.0f}"

    def one(key: str, count: bool = False) -> str:
        return count_cell(value(key)) if count else format_column([value(key)], digits)[0]

    robustness = metrics.get("inputs/states") == "observed"  # ood_noise read with its noise
    label = {s: s + ("" if s not in diagnostic else " (robustness: observed inputs)"
                     if robustness else " (stored-noise diagnostic control)")
             for s in subsets}

    def subset_table(title: str, columns: Sequence[tuple[str, str, bool]],
                     intro: str | None = None, note: str | None = None) -> list[str]:
        """A section with one row per subset; columns are (header, key suffix, is count)."""
        cells = []
        for _, key, count in columns:
            vals = [value(f"{s}/{key}") for s in subsets]
            cells.append([count_cell(v) for v in vals] if count else format_column(vals, digits))
        rows = [f"| {label[s]} | " + " | ".join(c[i] for c in cells) + " |"
                for i, s in enumerate(subsets)]
        return ["", f"## {title}", "", *([intro, ""] if intro else []),
                "| subset | " + " | ".join(h for h, _, _ in columns) + " |",
                "|---|" + "---|" * len(columns), *rows, *(["", note] if note else [])]

    dataset = []
    if "data/root" in metrics:
        dataset = [f"Dataset: `{metrics['data/root']}` (manifest seed "
                   f"{metrics.get('data/seed', '?')})", ""]
        if not metrics.get("data/own_dataset", True):
            dataset[0] += (f"; **not the run's own dataset** (trained on `{cfg.data.root}`): "
                           "these are not the run's test results")
    if "inputs/states" in metrics:
        dataset += [f"Inputs: states={metrics['inputs/states']}, wind={metrics['inputs/wind']}"
                    f" (trained {metrics.get('inputs/trained')}; data "
                    f"{metrics.get('inputs/data')})"
                    + ("; **cross-mode result**: the model reads other inputs than it was "
                       "trained on" if metrics.get("inputs/cross_mode") else ""), ""]
    lines = [f"# Evaluation of {cfg.name} (seed {cfg.seed})", "", f"Run: `{run_dir}`", "",
             *dataset,
             f"Units in brackets: [norm.] = divided by the training state std (SPEC §4), "
             f"[-] = dimensionless. Real values have {digits} significant digits."]
    ref = subsets[0]
    lines += subset_table("One-step and rollout (Table 5)", [
        ("one-step RMSE [norm.]", "one_step_rmse", False),
        ("velocity RMSE [m/s]", "rmse_velocity_mps", False),
        ("rates RMSE [rad/s]", "rmse_rates_radps", False),
        ("attitude RMSE [rad]", "rmse_attitude_rad", False),
        ("position RMSE [m]", "rmse_position_m", False),
        ("rollout pos. RMSE [m]", "rollout_pos_rmse_m", False),
        ("reference gap [m]", "position_reference_gap_m", False),
        ("20 s RMSE [norm.]", "rollout_rmse@20s", False),
        ("diverged [episodes]", "diverged_episodes", True)],
        note="One-step columns: the one-step prediction from clean history; grouped RMSE "
             "in physical units. Rollout pos. RMSE: per-axis RMS error of the recursive "
             "rollout's position against the kinematic reference (the recorded pos_n, "
             "pos_e, pos_d). Reference gap: the RMS difference between that reference and "
             "JSBSim's own local position, i.e. how much the two position references "
             "disagree; measured against JSBSim's position instead, the rollout position "
             f"RMSE is {one(f'{ref}/rollout_pos_rmse_m_jsb')} m on {ref} "
             "(`rollout_pos_rmse_m_jsb` in metrics.json) and, when no episode diverged, "
             "differs from the column by at most the gap.")
    hs = [k.split("@")[1] for k in metrics if k.startswith(f"{ref}/rollout_rmse@")]
    if hs:
        lines += subset_table("Horizon-wise rollout RMSE over [0, h] (Table 7)",
                              [(f"h = {h[:-1]} s [norm.]", f"rollout_rmse@{h}", False)
                               for h in hs],
                              intro="All-state RMSE of the rollout over its first h seconds.")
        lines += subset_table("Rollout error at horizon h (`rollout_err@h`)",
                              [(f"h = {h[:-1]} s [norm.]", f"rollout_err@{h}", False)
                               for h in hs],
                              intro="All-state RMSE of the rollout's states exactly h seconds "
                                    "after the warm start (SPEC §4), beside the RMSE over "
                                    "[0, h] above.")
        lines += subset_table("Episodes scored at each horizon", [
            ("diverged [episodes]", "diverged_episodes", True),
            *((f"@ {h[:-1]} s [episodes]", f"rollout_episodes@{h}", True) for h in hs)],
            intro="Horizon metrics pool the episodes not diverged by h.")
    ms_hs = [k.split("@")[1] for k in metrics if k.startswith(f"{ref}/ms_rollout_rmse@")]
    if ms_hs:
        lines += subset_table("Multi-start rollouts: RMSE over [0, h] and error at h", [
            *((f"[0, {h[:-1]} s] [norm.]", f"ms_rollout_rmse@{h}", False) for h in ms_hs),
            *((f"at {h[:-1]} s [norm.]", f"ms_rollout_err@{h}", False) for h in ms_hs),
            ("starts", "ms_starts", True), ("diverged [starts]", "ms_diverged_starts", True)],
            intro="Rollouts from a start every `evaluation.multi_start.start_every_s` of "
                  "every episode, each from its own clean history, pooled over the starts "
                  "that reach h (`ms_` keys; docs/evaluation.md \"Multi-start rollouts\").")
    lines += subset_table("Rollout position error", [
        ("per-axis RMS [m]", "rollout_pos_rmse_m", False),
        ("Euclidean RMS [m]", "rollout_pos_euclid_rms_m", False),
        ("Euclidean max, episode mean [m]", "rollout_pos_euclid_max_m", False),
        ("multi-start per-axis RMS [m]", "ms_rollout_pos_rmse_m", False),
        ("multi-start Euclidean RMS [m]", "ms_rollout_pos_euclid_rms_m", False),
        ("multi-start Euclidean max, start mean [m]", "ms_rollout_pos_euclid_max_m", False)],
        note="Per-axis RMS: over n, e and d together (Table 5's column); Euclidean: the "
             "distance from the recorded position, sqrt(3) x the per-axis RMS for equal "
             "axes; max: each trajectory's largest distance, averaged over trajectories.")
    if any(k.endswith("/picp95") for k in metrics):
        lines += subset_table("One-step uncertainty (Table 8)", [
            ("NLL per element [nat]", "nll", False), ("PICP90 [-]", "picp90", False),
            ("PICP95 [-]", "picp95", False), ("MPIW95 [norm.]", "mpiw95", False),
            ("calibration error [-]", "calibration_error", False)])
    if any(k.endswith("/picp95_cal") for k in metrics):
        factors = ", ".join(f"{n} {format_column([value(f'calibration/factor/{n}')], 3)[0]}"
                            for n in STATE_NAMES)
        lines += subset_table("One-step uncertainty, calibrated (Table 8, calibrated half)", [
            ("NLL per element [nat]", "nll_cal", False), ("PICP90 [-]", "picp90_cal", False),
            ("PICP95 [-]", "picp95_cal", False), ("MPIW95 [norm.]", "mpiw95_cal", False),
            ("calibration error [-]", "calibration_error_cal", False)],
            intro=f"Sigma calibrated post hoc, method `{metrics.get('calibration/method')}`, "
                  f"fitted on {metrics.get('calibration/fitted_on')} (never on test or OOD; "
                  "docs/uncertainty.md). Factor of sigma at the MPIW level per state: "
                  f"{factors}.")
        lines += subset_table("Dynamic states u, v, w, p, q, r: raw and calibrated", [
            ("PICP95 raw [-]", "picp95/dynamic", False),
            ("PICP95 cal. [-]", "picp95_cal/dynamic", False),
            ("MPIW95 raw [norm.]", "mpiw95/dynamic", False),
            ("MPIW95 cal. [norm.]", "mpiw95_cal/dynamic", False),
            ("cal. error raw [-]", "calibration_error/dynamic", False),
            ("cal. error cal. [-]", "calibration_error_cal/dynamic", False),
            ("NLL raw [nat]", "nll/dynamic", False), ("NLL cal. [nat]", "nll_cal/dynamic", False)],
            intro="The headline group: the kinematic states are reconstructed from these.",
            note="NLL per group in physical units (per element, densities of m/s and rad/s).")
        lines += subset_table("PICP95 per group, raw and calibrated", [
            (f"{g} {kind} [-]", f"picp95{suffix}/{g}", False)
            for g in UNCERTAINTY_GROUPS for kind, suffix in (("raw", ""), ("cal.", "_cal"))])
    lines += rollout_uncertainty_lines(metrics, subsets, label, digits)
    lines += subset_table("High-maneuver segments", [
        ("segments", "maneuver_segments", True), ("samples", "maneuver_samples", True),
        ("duration [s]", "maneuver_seconds", False),
        ("fast-state RMSE mean [norm.]", "fast_state_rmse_mean", False),
        ("fast-state RMSE SD [norm.]", "fast_state_rmse_sd", False)])
    if "gate/lambda" in metrics:
        lines += subset_table("Gate", [(f"g_{n} mean [-]", f"gate_mean_{n}", False)
                                       for n in STATE_NAMES[DYNAMIC]],
                              intro=f"lambda [-]: {one('gate/lambda')} (initial "
                                    f"{one('gate/lambda_init')})")
    lines += ["", "## Cost", "", "| parameters | one-step, batch 256 [ms] | one-step, batch 1 "
              "[ms] | rollout per step [ms] | device |", "|---|---|---|---|---|",
              f"| {one('cost/params', count=True)} | {one('cost/one_step_ms_b256')} | "
              f"{one('cost/one_step_ms_b1')} | {one('cost/rollout_ms_per_step')} | "
              f"{metrics.get('cost/device', '?')} |", "", "## Figures", ""]
    lines += [f"![{p.stem}](figures/{p.name})" for p in figure_paths]
    return "\n".join(lines) + "\n"


def rollout_uncertainty_lines(metrics: dict[str, Any], subsets: Sequence[str],
                              label: dict[str, str], digits: int) -> list[str]:
    """Table 8's rollout half: per group, rollout PICP and MPIW per horizon, raw / calibrated.

    Raw / calibrated in each cell (nothing when the rollouts were not sampled).
    """
    found = [k for k in metrics if k.startswith(f"{subsets[0]}/rollout_picp") and "_cal" not in
             k and k.endswith("/dynamic")]
    if not found:
        return []
    level = found[0].split("rollout_picp")[1].split("@")[0]
    hs = [k.split("@")[1].split("/")[0] for k in found]
    def num(key: str) -> float | None:
        v = metrics.get(key)
        return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None

    lines = ["", "## Rollout uncertainty (Table 8, rollout half)", "",
             f"{level} % intervals of the rollout at horizon h from multi-start rollouts "
             f"({metrics.get('rollout/source', 'trajectory sampling')}), pooled over the "
             "starts reaching h and the group's states. Each cell: raw / calibrated "
             "(horizon-dependent scale fitted on val rollouts only; docs/uncertainty.md). "
             f"Starts scored at h = {hs[0][:-1]} s: "
             + ", ".join(f"{s} {num(f'{s}/rollout_starts@{hs[0]}') or 0:.0f}" for s in subsets)
             + "."]
    for metric, what in (("picp", "PICP"), ("mpiw", "MPIW")):
        for g in UNCERTAINTY_GROUPS:
            first = STATE_NAMES[UNCERTAINTY_GROUPS[g]][0]
            unit = "[-]" if metric == "picp" else (
                "[norm.]" if g == "dynamic" else f"[{UNITS[first]}]")
            cols = []
            for h in hs:
                raw = format_column([num(f"{s}/rollout_{metric}{level}@{h}/{g}")
                                     for s in subsets], digits)
                cal = format_column([num(f"{s}/rollout_{metric}{level}_cal@{h}/{g}")
                                     for s in subsets], digits)
                cols.append([f"{a} / {b}" for a, b in zip(raw, cal)])
            lines += ["", f"### {what}{level} {g} {unit}", "",
                      "| subset | " + " | ".join(f"h = {h[:-1]} s" for h in hs) + " |",
                      "|---|" + "---|" * len(hs),
                      *[f"| {label[s]} | " + " | ".join(c[i] for c in cols) + " |"
                        for i, s in enumerate(subsets)]]
    return lines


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
