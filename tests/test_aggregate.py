"""Seed aggregation (SPEC §4 "Seeds"): a fake multirun with known numbers.

The numbers are checked against scipy.stats directly.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import matplotlib.image
import numpy as np
import pytest
from scipy import stats

from ustar.eval import summary
from ustar.eval.aggregate import (
    CSV_COLUMNS,
    DEFAULT_METRICS,
    AggregateError,
    aggregate,
)
from ustar.runs import RunError, find_runs

SEEDS = (42, 142, 242)
# {metric: {variant: values at SEEDS}}; winners per seed are chosen to be unambiguous
DATA = {
    "test/one_step_rmse": {"E2": [0.0056, 0.0057, 0.0055], "E3": [0.0058, 0.0054, 0.0059],
                           "E5": [0.0055, 0.0056, 0.0054]},
    "test/rollout_pos_rmse_m": {"E2": [25.7, 20.0, 30.0], "E3": [20.8, 22.0, 18.0],
                                "E5": [18.8, 21.0, 19.0]},
    "test/rollout_rmse@20s": {"E2": [3.55, 2.0, 2.5], "E3": [2.64, 3.0, 2.4],
                              "E5": [3.546, 2.8, 2.6]},
    "cost/one_step_ms_b256": {"E2": [0.040, 0.041, 0.039], "E3": [0.030, 0.031, 0.033],
                              "E5": [0.0266, 0.027, 0.028]},
}
PICP_E5 = [1.0, 0.98, 0.97]  # only the probabilistic model reports coverage
BEST = {  # expected best variant per seed (lowest value)
    "test/one_step_rmse": {42: "E5", 142: "E3", 242: "E5"},
    "test/rollout_pos_rmse_m": {42: "E5", 142: "E2", 242: "E3"},
    "test/rollout_rmse@20s": {42: "E3", 142: "E2", 242: "E3"},
    "cost/one_step_ms_b256": {42: "E5", 142: "E5", 242: "E5"},
}


def write_run(folder: Path, variant: str, seed: int, metrics: dict | None) -> Path:
    """A run folder as train.py + eval.py leave it (with Hydra's .hydra copy)."""
    folder.mkdir(parents=True)
    config = f"name: {variant}\nseed: {seed}\nmodel:\n  lr: 0.001\n"
    (folder / "config.yaml").write_text(config)
    (folder / ".hydra").mkdir()
    (folder / ".hydra" / "config.yaml").write_text(config)
    (folder / "metrics.json").write_text(json.dumps({"test/one_step_rmse": 9.9}))  # training's
    if metrics is not None:
        (folder / "eval").mkdir()
        (folder / "eval" / "metrics.json").write_text(json.dumps(metrics))
    return folder


def run_metrics(variant: str, i: int) -> dict:
    m: dict = {k: DATA[k][variant][i] for k in DATA}
    m["ood_wind/one_step_rmse"] = 0.01
    m["run/name"] = variant  # non-numeric entries are allowed where nobody aggregates them
    if variant == "E5":
        m["test/picp95"] = PICP_E5[i]
    else:
        m["test/picp95"] = None
    return m


def make_multirun(root: Path) -> Path:
    for v in ("E2", "E3", "E5"):
        for i, s in enumerate(SEEDS):
            # nested like Hydra's sweep dirs; E3 one level deeper (a second sweep)
            parent = root / "2024-01-01_00-00-00" / ("extra" if v == "E3" else "")
            write_run(parent / f"experiment={v},seed={s}", v, s, run_metrics(v, i))
    write_run(root / "2024-01-01_00-00-00" / "experiment=E4,seed=42", "E4", 42, None)
    # eval.py's own outputs: its config inside a run's eval/ (not a further run) and a
    # Hydra folder at the top that is no training config at all
    (root / "2024-01-01_00-00-00" / "experiment=E2,seed=42" / "eval" / "config.yaml") \
        .write_text("name: E2\nseed: 42\nckpt_path: x.ckpt\n")
    (root / ".hydra").mkdir()
    (root / ".hydra" / "config.yaml").write_text("aggregate: .\n")
    return root


@pytest.fixture(scope="module")
def result(tmp_path_factory: pytest.TempPathFactory) -> dict:
    root = make_multirun(tmp_path_factory.mktemp("multirun"))
    return aggregate(root)


def t_interval(x: list[float]) -> tuple[float, float]:
    a = np.asarray(x)
    return stats.t.interval(0.95, df=a.size - 1, loc=a.mean(), scale=stats.sem(a))


def read_csv(path: Path) -> dict[tuple[str, str], dict[str, str]]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == CSV_COLUMNS
    return {(r["variant"], r["metric"]): r for r in rows}


def test_find_runs_any_depth_skips_hydra_copy_and_lists_unevaluated(tmp_path: Path) -> None:
    runs = find_runs(make_multirun(tmp_path))
    assert [(r.variant, r.seed) for r in runs] == [
        ("E2", 42), ("E2", 142), ("E2", 242), ("E3", 42), ("E3", 142), ("E3", 242),
        ("E4", 42), ("E5", 42), ("E5", 142), ("E5", 242)]
    e4 = next(r for r in runs if r.variant == "E4")
    assert not e4.evaluated and "eval/metrics.json" in str(e4.skipped)
    e5 = next(r for r in runs if r.variant == "E5" and r.seed == 142)
    assert e5.metrics["test/picp95"] == 0.98
    assert e5.non_numeric == ("run/name",)
    e2 = next(r for r in runs if r.variant == "E2")
    assert math.isnan(e2.metrics["test/picp95"])  # null reads as NaN
    assert e2.folder.name == "experiment=E2,seed=42"


def test_find_runs_follows_links_to_runs_once(tmp_path: Path) -> None:
    """A folder of links to runs elsewhere pools them; a link to an ancestor does not loop."""
    runs = make_multirun(tmp_path / "sweeps")
    pool = tmp_path / "pool"
    pool.mkdir()
    for s in SEEDS:
        (pool / f"seed={s}").symlink_to(runs / "2024-01-01_00-00-00" / f"experiment=E5,seed={s}")
    (pool / "loop").symlink_to(tmp_path)  # an ancestor of the pool: not followed
    (pool / "again").symlink_to(pool / "seed=42")  # a second way to one run: read once
    found = find_runs(pool)
    assert [(r.variant, r.seed) for r in found] == [("E5", s) for s in SEEDS]
    assert {r.folder.parent for r in found} == {pool}


def test_csv_matches_scipy_t_and_paired_t_intervals(result: dict) -> None:
    rows = read_csv(result["files"]["csv"])
    assert len(rows) == 3 * len(DEFAULT_METRICS)
    for metric, per_variant in DATA.items():
        for v, x in per_variant.items():
            row = rows[(v, metric)]
            lo, hi = t_interval(x)
            assert int(row["n"]) == int(row["n_runs"]) == 3
            assert float(row["mean"]) == pytest.approx(np.mean(x), rel=1e-12)
            assert float(row["sd"]) == pytest.approx(np.std(x, ddof=1), rel=1e-12)
            assert float(row["ci_low"]) == pytest.approx(lo, rel=1e-9)
            assert float(row["ci_high"]) == pytest.approx(hi, rel=1e-9)
            if v == "E5":
                assert int(row["n_pairs"]) == 0 and math.isnan(float(row["mean_diff"]))
                continue
            ref = per_variant["E5"]
            ci = stats.ttest_rel(x, ref).confidence_interval(0.95)
            assert int(row["n_pairs"]) == 3
            assert float(row["mean_diff"]) == pytest.approx(np.mean(np.subtract(x, ref)),
                                                            rel=1e-9)
            assert float(row["diff_ci_low"]) == pytest.approx(ci.low, rel=1e-9)
            assert float(row["diff_ci_high"]) == pytest.approx(ci.high, rel=1e-9)


def test_metric_present_only_for_some_runs_reports_its_n(result: dict) -> None:
    rows = read_csv(result["files"]["csv"])
    lo, hi = t_interval(PICP_E5)
    e5 = rows[("E5", "test/picp95")]
    assert (int(e5["n"]), float(e5["ci_low"]), float(e5["ci_high"])) == (
        3, pytest.approx(lo), pytest.approx(hi))
    e2 = rows[("E2", "test/picp95")]
    assert int(e2["n"]) == 0 and int(e2["n_runs"]) == 3 and math.isnan(float(e2["mean"]))
    md = result["files"]["md"].read_text()
    assert "– (n=0/3)" in md


def test_best_variant_per_seed(result: dict) -> None:
    assert result["best"] == BEST  # picp95 has no best
    md = result["files"]["md"].read_text()
    assert "| test/rollout_pos_rmse_m | E5 | E2 | E3 |" in md
    assert "| test/rollout_rmse@20s | E3 | E2 | E3 |" in md
    assert "Not ranked" in md and "test/picp95" in md


def test_markdown_tables_and_skipped_run(result: dict) -> None:
    md = result["files"]["md"].read_text()
    # Table 9: the seed-42 values, picp95 only for E5
    assert "| E2 | 0.0056 | 25.7 | 3.55 | – | 0.04 |" in md
    assert "| E5 | 0.0055 | 18.8 | 3.546 | 1 | 0.0266 |" in md
    # Table 10: mean ± sd [t interval] (n)
    x = DATA["test/rollout_pos_rmse_m"]["E5"]
    lo, hi = t_interval(x)
    cell = f"{np.mean(x):.4g} ± {np.std(x, ddof=1):.3g} [{lo:.4g}, {hi:.4g}] (n=3)"
    assert cell in md
    # paired differences against E5
    d = np.subtract(DATA["test/one_step_rmse"]["E2"], DATA["test/one_step_rmse"]["E5"])
    assert f"{d.mean():.3g} [" in md and "(3 pairs)" in md
    # the unevaluated run is listed, with its folder and reason
    skipped = md.split("## Skipped runs")[1]
    assert "| E4 | 42 | 2024-01-01_00-00-00/experiment=E4,seed=42 | no eval/metrics.json" \
        in skipped
    assert [(r.variant, r.seed) for r in result["skipped"]] == [("E4", 42)]
    assert result["representative_seed"] == 42


def test_summary_lists_the_commit_of_each_run(tmp_path: Path) -> None:
    root = make_multirun(tmp_path)
    # two runs say where their evaluation came from; one of them was uncommitted code
    for name, dirty in (("experiment=E2,seed=42", False), ("experiment=E2,seed=142", True)):
        path = root / "2024-01-01_00-00-00" / name / "eval" / "metrics.json"
        m = json.loads(path.read_text())
        m.update({"code/git_commit": "0123456789abcdef" * 2 + "01234567",
                  "code/git_dirty": dirty})
        path.write_text(json.dumps(m))
    result = aggregate(root)
    codes = {(r.variant, r.seed): r.code for r in result["runs"]}
    assert codes[("E2", 42)] == "0123456789ab" and codes[("E2", 142)] == "0123456789ab+dirty"
    assert codes[("E5", 42)] == "unrecorded"
    md = result["files"]["md"].read_text().split("## Code")[1].split("## Skipped")[0]
    assert "| `0123456789ab` | 1 | E2 |" in md
    assert "| `0123456789ab+dirty` | 1 | E2 |" in md
    assert "| unrecorded | 7 | E2, E3, E5 |" in md


def test_pngs_are_valid(result: dict) -> None:
    for key in ("fig12", "fig14"):
        path = result["files"][key]
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        image = matplotlib.image.imread(path)
        assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 300
        assert float(image[..., :3].std()) > 0.01  # something was drawn
    assert not list(result["files"]["csv"].parent.glob(".*.tmp"))  # atomic writes cleaned up


def test_duplicate_variant_seed_names_both_folders(tmp_path: Path) -> None:
    a = write_run(tmp_path / "a" / "experiment=E5,seed=42", "E5", 42, run_metrics("E5", 0))
    b = write_run(tmp_path / "b" / "x" / "seed=42", "E5", 42, run_metrics("E5", 0))
    with pytest.raises(RunError, match="two evaluated runs") as err:
        find_runs(tmp_path)
    assert str(a) in str(err.value) and str(b) in str(err.value)


def test_unevaluated_twin_is_skipped_not_duplicate(tmp_path: Path) -> None:
    write_run(tmp_path / "first", "E5", 42, None)
    done = write_run(tmp_path / "second", "E5", 42, run_metrics("E5", 0))
    runs = find_runs(tmp_path)
    assert [r.evaluated for r in runs] == [False, True]
    assert str(done) in str(runs[0].skipped)


def test_single_seed_variant_diverged_value_and_fallback_seed(tmp_path: Path) -> None:
    for i, s in enumerate(SEEDS[1:], start=1):
        for v in ("E2", "E5"):
            m = run_metrics(v, i)
            if v == "E2" and s == 242:
                m["test/rollout_rmse@20s"] = math.nan  # a diverged rollout
            write_run(tmp_path / f"{v}-{s}", v, s, m)
    write_run(tmp_path / "E1-142", "E1", 142, {"test/one_step_rmse": 0.11})
    out = tmp_path / "out"
    res = aggregate(tmp_path, out_dir=out, metrics=["test/one_step_rmse",
                                                    "test/rollout_rmse@20s"])
    assert res["representative_seed"] == 142  # no seed 42: the smallest
    assert res["repeated"] == ["E2", "E5"]
    e1 = res["summary"]["test/one_step_rmse"]["E1"]
    assert (e1.n, e1.mean) == (1, 0.11) and math.isnan(e1.sd) and math.isnan(e1.ci_low)
    e2 = res["summary"]["test/rollout_rmse@20s"]["E2"]
    assert (e2.n, e2.mean) == (1, DATA["test/rollout_rmse@20s"]["E2"][1])
    d = res["differences"]["test/rollout_rmse@20s"]["E2"]
    assert d.n == 1 and math.isnan(d.ci_low)  # one pair: no paired interval
    # E1 (deterministic, no 20 s value) cannot win it; the diverged E2 value never wins
    assert res["best"]["test/rollout_rmse@20s"] == {142: "E2", 242: "E5"}
    assert res["best"]["test/one_step_rmse"] == {142: "E5", 242: "E5"}  # E1 ranked, loses
    md = (out / "summary.md").read_text()
    assert "| E1 | 0.11 (deterministic, n=1) | – (n=0/1) |" in md
    assert "(n=1/2)" in md and "Deterministic variant(s) E1" in md
    assert sorted(p.name for p in out.iterdir()) == [
        "fig12_variant_comparison.png", "fig14_seed_intervals.png", "summary.csv",
        "summary.md"]


def test_no_reference_variant_still_aggregates(tmp_path: Path) -> None:
    for i, s in enumerate(SEEDS[:2]):
        write_run(tmp_path / f"E2-{s}", "E2", s, run_metrics("E2", i))
    res = aggregate(tmp_path, metrics="test/one_step_rmse")  # one key, not its characters
    assert [r["metric"] for r in res["rows"]] == ["test/one_step_rmse"]
    assert res["differences"]["test/one_step_rmse"] == {}
    assert "Reference variant E5 has no evaluated run" in res["files"]["md"].read_text()


def test_bad_input_errors_name_file_key_and_value(tmp_path: Path) -> None:
    with pytest.raises(RunError, match="is not a folder"):
        find_runs(tmp_path / "missing")
    write_run(tmp_path / "only", "E5", 42, None)
    with pytest.raises(AggregateError, match=r"nothing to aggregate.*1 run folder"):
        aggregate(tmp_path)
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "config.yaml").write_text("name: E2\nseed: forty-two\n")
    with pytest.raises(RunError, match=r"config.yaml: key `seed`.*'forty-two'"):
        find_runs(tmp_path)
    (bad / "config.yaml").write_text("seed: 42\n")
    with pytest.raises(RunError, match=r"key `name`.*None"):
        find_runs(tmp_path)
    (bad / "config.yaml").write_text("name: E2\nseed: 42\n")
    (bad / "eval").mkdir()
    (bad / "eval" / "metrics.json").write_text('{"test/one_step_rmse": "0.1"}')
    with pytest.raises(AggregateError, match=r"test/one_step_rmse.*not numbers"):
        aggregate(tmp_path)
    (bad / "eval" / "metrics.json").write_text('{"test/one_step_rmse": 0.1')
    with pytest.raises(RunError, match="cannot read evaluation metrics"):
        find_runs(tmp_path)
    with pytest.raises(ValueError, match="confidence"):
        aggregate(tmp_path, confidence=95)


@pytest.fixture
def drawn(monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    """The figures the aggregation saves, by file name (they are still written)."""
    figures: dict[str, Any] = {}
    real_save = summary.save_figure

    def keep(fig, path, **kw):
        figures[Path(path).name] = fig
        return real_save(fig, path, **kw)

    monkeypatch.setattr(summary, "save_figure", keep)
    return figures


def test_figure12_marks_reference_hatched_variants_and_clear_minima(
        tmp_path: Path, drawn: dict[str, Any]) -> None:
    aggregate(make_multirun(tmp_path), hatched=("E3",), star_margin=0.03)
    fig = drawn[summary.FIG12_NAME]
    # panels in order: one-step, rollout position, 20 s, runtime; bars in order E2, E3, E5
    stars = []
    for ax in fig.axes:
        bars = ax.patches
        assert [b.get_hatch() for b in bars] == [None, "//", None]
        assert bars[2].get_linewidth() == 1.5 and bars[0].get_linewidth() != 1.5
        marked = [t for t in ax.texts if t.get_text() == "\u2605"]
        stars.append(round(marked[0].xy[0]) if marked else None)
    # seed 42: one-step E5 0.0055 is only 1.8 % below E2 0.0056 -> no star; rollout E5 18.8
    # vs E3 20.8, 20 s E3 2.64 vs E5 3.546, runtime E5 0.0266 vs E3 0.030 -> starred
    assert stars == [None, 2, 1, 2]


def test_figure12_reads_at_a_glance(tmp_path: Path, drawn: dict[str, Any]) -> None:
    root = make_multirun(tmp_path)
    # E5's run config describes its network as train.py writes it (the encoder by _target_)
    net = ("model:\n  net:\n    physics: {mass_kg: 1.0}\n"
           "    encoder: {_target_: ustar.nn.encoders.GRUEncoder, hidden: 128}\n"
           "    gate: {hidden: 64}\n    uncertainty: {hidden: 128}\n")
    for s in SEEDS:
        (root / "2024-01-01_00-00-00" / f"experiment=E5,seed={s}" / "config.yaml") \
            .write_text(f"name: E5\nseed: {s}\ninit_from: null\n{net}")
    aggregate(root)
    fig = drawn[summary.FIG12_NAME]
    for ax in fig.axes:
        ticks = [t.get_text() for t in ax.get_xticklabels()]
        # E2 and E3's configs say nothing about their network: the name alone
        assert ticks == ["E2", "E3", "E5\nphys+GRU\n+gate+σ"]
        assert ax.get_yscale() == "linear" and ax.get_ylim()[0] == 0.0  # lengths compare
    assert [ax.get_ylabel() for ax in fig.axes] == ["[norm.]", "[m]", "[norm.]", "[ms]"]
    fig14 = drawn[summary.FIG14_NAME]
    assert [ax.get_ylabel() for ax in fig14.axes] == ["mean [norm.]", "mean [m]", "mean [norm.]"]


@pytest.mark.parametrize(("key", "unit"), [
    ("test/one_step_rmse", "norm."), ("test/rollout_pos_rmse_m", "m"),
    ("test/rollout_pos_rmse_m_jsb", "m"), ("test/rollout_rmse@20s", "norm."),
    ("test/picp95", "-"), ("cost/one_step_ms_b256", "ms"), ("test/rmse_q", "rad/s"),
    ("test/rmse_pos_d", "m"), ("test/deriv_rmse_velocity", "m/s²"),
    ("test/deriv_rmse_attitude", "rad/s"), ("test/mpiw95_velocity_mps", "m/s"),
    ("test/nll", "nat"), ("gate/lambda", "-")])
def test_metric_unit_from_its_key(key: str, unit: str) -> None:
    from ustar.eval.summary import metric_unit

    assert metric_unit(key) == unit


def write_per_episode(folder: Path, columns: dict[str, list[float]]) -> None:
    """eval/per_episode.csv of a run: test episodes 48, 49, ... with the given columns."""
    n = len(next(iter(columns.values())))
    lines = ["subset,episode," + ",".join(columns)]
    lines += [f"test,{48 + i}," + ",".join(repr(float(v[i])) for v in columns.values())
              for i in range(n)]
    (folder / "eval" / "per_episode.csv").write_text("\n".join(lines) + "\n")


def test_single_e1_run_and_repeated_e5_show_e1_in_every_table(tmp_path: Path) -> None:
    """Issue 15 §1: the untrained prior is a row of every comparison.

    E1 is deterministic, so its one run pairs with every E5 seed; the episode bootstrap sits
    beside the seeds.
    """
    rng = np.random.default_rng(3)
    e1_ep = rng.uniform(1.0, 2.0, 12)
    e5_ep = [rng.uniform(0.5, 1.5, 12) for _ in SEEDS]
    keys = {"test/rollout_rmse@5s": 1.0, "test/rollout_err@5s": 2.0,
            "test/rollout_episodes@5s": 12.0, "test/diverged_episodes": 0.0,
            "test/ms_rollout_rmse@5s": 1.5, "test/ms_rollout_err@5s": 2.5,
            "test/ms_rollout_starts@5s": 96.0, "test/rollout_pos_euclid_rms_m": 30.0,
            "test/rollout_pos_euclid_max_m": 60.0, "test/rollout_pos_rmse_m": 17.0}
    e1 = write_run(tmp_path / "E1", "E1", 42, {**keys, "test/one_step_rmse": 0.2,
                                                "test/rollout_rmse@20s": 2.0})
    write_per_episode(e1, {"one_step_rmse": list(e1_ep), "rollout_rmse@20s": list(e1_ep)})
    for i, s in enumerate(SEEDS):
        f = write_run(tmp_path / f"E5-{s}", "E5", s, {**keys, **run_metrics("E5", i)})
        write_per_episode(f, {"one_step_rmse": list(e5_ep[i]),
                              "rollout_rmse@20s": list(e5_ep[i])})
    res = aggregate(tmp_path, bootstrap_resamples=500, bootstrap_seed=1)
    assert res["fixed"] == ["E1"] and res["variants"] == ["E1", "E5"]
    m = "test/rollout_rmse@20s"
    e5 = DATA[m]["E5"]
    # seed-paired: E1's one value against each E5 seed
    d = res["differences"][m]["E1"]
    assert d.n == 3 and d.mean == pytest.approx(2.0 - np.mean(e5))
    lo, hi = t_interval([2.0 - x for x in e5])
    assert (d.ci_low, d.ci_high) == (pytest.approx(lo), pytest.approx(hi))
    assert res["baseline_differences"][m]["E5"].mean == pytest.approx(np.mean(e5) - 2.0)
    # the episode bootstrap: E5's seed mean of episode RMS, paired with E1 on the same draws
    b = res["bootstrap"][m]["E5"]
    assert b.episodes == 12
    assert b.estimate == pytest.approx(np.mean([np.sqrt(np.mean(x**2)) for x in e5_ep]))
    idx = np.random.default_rng(1).integers(0, 12, size=(500, 12))
    e5_draws = np.mean([np.sqrt(np.mean(x[idx] ** 2, axis=1)) for x in e5_ep], axis=0)
    e1_draws = np.sqrt(np.mean(e1_ep[idx] ** 2, axis=1))
    ref = np.quantile(e1_draws - e5_draws, [0.025, 0.975])
    bd = res["bootstrap_baseline_differences"][m]["E5"]
    assert (bd.ci_low, bd.ci_high) == (pytest.approx(-ref[1]), pytest.approx(-ref[0]))
    # E1 ranked at every seed (it wins the 20 s RMSE here)
    assert res["best"][m] == {42: "E1", 142: "E1", 242: "E1"}
    rows = read_csv(res["files"]["csv"])
    assert float(rows[("E1", m)]["base_mean_diff"]) != float(rows[("E1", m)]["base_mean_diff"])
    assert int(rows[("E5", m)]["n_episodes"]) == 12
    assert float(rows[("E5", m)]["base_diff_boot_estimate"]) == pytest.approx(bd.estimate)
    assert int(rows[("E5", m)]["base_diff_n_episodes"]) == 12
    md = res["files"]["md"].read_text()
    sections = md.split("\n## ")
    for title in ("Table 9: representative", "Table 10: mean", "Table 10, test-episode",
                  "RMSE over [0, h], whole", "Error at h (`rollout_err@h`)",
                  "RMSE over [0, h], multi-start", "Error at h (`ms_rollout_err@h`)",
                  "Rollout position error", "Paired differences against E5",
                  "Paired differences against E1"):
        section = next(s for s in sections if s.startswith(title))
        assert "| E1 |" in section or title.startswith("Paired differences against E1"), title
        assert "| E5 |" in section or title.startswith("Paired differences against E5"), title
    assert "| E1 | 2 (deterministic, n=1) |" in md.split("## Error at h (`rollout_err")[1]
    assert "episodes scored @ 5s" in md and "starts scored @ 5s" in md
    assert "Euclidean RMS [m]" in md and "per-axis RMS" in md
    assert "| test/rollout_rmse@20s | E1 | E1 | E1 |" in md
    assert "; episodes [" in md
