"""Bad input through the real entry points: one clear line, the right exit status, no harm.

Each row of the tables below runs one command (``train.py``, ``eval.py``, ``python -m
ustar.data.*``) in a subprocess and checks

- its exit status,
- that stderr holds the expected message fragment, is short, and holds no traceback,
- that the files it names are unchanged (same bytes; absent ones still absent).

Paths in a row are templates: ``{tiny}`` is the synthetic tiny dataset, ``{tmp}`` the test's
own folder (runs and logs go below ``{tmp}/logs``), ``{run}`` a finished E1 run on the tiny
dataset. A row's ``setup`` prepares files in ``{tmp}`` first. Each subprocess costs a few
seconds (imports), so the tables hold only the cases issue #10 names.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
#: At most this many lines on stderr for a user error (the message; Hydra adds none).
MAX_STDERR_LINES = 3


@dataclass(frozen=True)
class Case:
    """One bad command: what it prints on stderr, how it exits, which files it leaves alone.

    Attributes:
        name: the test id.
        argv: the command after ``python`` (templates, see the module docstring).
        fragment: a part of the one-line message (a template too).
        status: the expected exit status (2: a user error).
        unchanged: files or folders (templates) whose contents must not change.
        setup: prepares the case's files: ``setup(paths)`` with the template values.
        env: extra environment variables.
        needs_run: `setup` uses ``{run}`` (the E1 run is made once per module).
        slow: run only with ``-m slow`` (an in-process test covers the same check).
    """

    name: str
    argv: tuple[str, ...]
    fragment: str
    status: int = 2
    unchanged: tuple[str, ...] = ()
    setup: Callable[[dict[str, Path]], None] | None = None
    env: dict[str, str] = field(default_factory=dict)
    needs_run: bool = False
    slow: bool = False


def snapshot(path: Path) -> dict[str, str]:
    """The SHA-256 of every file below `path` (or of `path` itself); empty if there is none.

    A folder left holding only empty folders counts as absent.
    """
    if not path.exists():
        return {}
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    return {str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


# -- DATA_CASES: the data side (helper B1 adds its rows here) ------------------------------
DATA_TRAIN = ("train.py", "experiment=E1", "budget=smoke", "eval=false", "torch_threads=1",
              "paths.log_dir={tmp}/logs")


def nan_dataset(paths: dict[str, Path]) -> None:
    """{tmp}/nan: the tiny dataset with a NaN in one training episode's q, re-checksummed."""
    from tests.test_data_hardening import rewrite_episode, set_value

    rewrite_episode(paths["tiny"], paths["tmp"] / "nan", set_value("q", np.nan))


def manifest_without_sha256(paths: dict[str, Path]) -> None:
    """{tmp}/nosha: a manifest of the default config whose episode 2 lost its sha256 key."""
    from tests.test_data_hardening import default_manifest_copy

    manifest = default_manifest_copy(paths["tiny"], paths["tmp"] / "nosha")
    del manifest["episodes"][2]["sha256"]
    (paths["tmp"] / "nosha" / "manifest.json").write_text(json.dumps(manifest))


DATA_CASES: list[Case] = [
    Case("train_on_a_nan_episode", (*DATA_TRAIN, "data.root={tmp}/nan",
                                    "data.generator=from_manifest"),
         "{tmp}/nan/train/episode_0001.parquet: column 'q' is nan at t=1.24 s",
         unchanged=("{tmp}/nan",), setup=nan_dataset),
    Case("train_on_a_folder_made_with_another_config",
         (*DATA_TRAIN, "data.root={tiny}", "data.generator.seed=142"),
         "{tiny} was generated with a different dataset config (folder -> requested: ",
         unchanged=("{tiny}", "{tmp}/logs"), slow=True),  # in-process: test_data_hardening
    Case("generate_with_a_manifest_entry_without_sha256",
         ("-m", "ustar.data.generate", "root={tmp}/nosha"), "episode 2 has no 'sha256' key",
         unchanged=("{tmp}/nosha",), setup=manifest_without_sha256),
]
# -- end of DATA_CASES ---------------------------------------------------------------------


# -- RUN_CASES: training, evaluation, checkpoints, the PX4 converter ------------------------
TRAIN = ("train.py", "data.root={tiny}", "data.generator=from_manifest", "budget=smoke",
         "eval=false", "torch_threads=1", "paths.log_dir={tmp}/logs")
EVAL = ("eval.py", "paths.log_dir={tmp}/logs")
PX4 = ("-m", "ustar.data.px4", "hydra.run.dir={tmp}/logs")


def fake_run(folder: Path, name: str, hyper_parameters: dict) -> None:
    """A run folder whose checkpoint holds only plain data (it loads with weights_only)."""
    import torch

    (folder / "checkpoints").mkdir(parents=True)
    (folder / "config.yaml").write_text(f"name: {name}\nseed: 42\n")
    torch.save({"state_dict": {}, "hyper_parameters": hyper_parameters},
               folder / "checkpoints" / "last.ckpt")


def hostile_run(paths: dict[str, Path]) -> None:
    """A checkpoint whose network spec names shutil.copyfile (issue #10, item 2)."""
    (paths["tmp"] / "secret.txt").write_text("not for copying")
    fake_run(paths["tmp"] / "evil", "E2", {
        "net": {"_target_": "shutil.copyfile", "src": str(paths["tmp"] / "secret.txt"),
                "dst": str(paths["tmp"] / "copied.txt")},
        "optimizer": {"_target_": "torch.optim.AdamW", "lr": 1e-3}})


def e2_checkpoint(paths: dict[str, Path]) -> None:
    """A checkpoint of E2's network, with E2's config beside it (resumed as E3 below)."""
    from tests.conftest import compose_train
    from ustar.utils.build import to_plain

    net = to_plain(compose_train("experiment=E2").model.net)
    fake_run(paths["tmp"] / "e2", "E2", {"net": net, "optimizer": {}})


def cut_checkpoint(paths: dict[str, Path]) -> None:
    """A copy of the E1 run whose last.ckpt lost its second half."""
    shutil.copytree(paths["run"], paths["tmp"] / "cut")
    ckpt = paths["tmp"] / "cut" / "checkpoints" / "last.ckpt"
    ckpt.write_bytes(ckpt.read_bytes()[: ckpt.stat().st_size // 2])


def late_copy(paths: dict[str, Path]) -> None:
    """The tiny dataset as the generator wrote it before 2026-12-22 (no input timing)."""
    shutil.copytree(paths["tiny"], paths["tmp"] / "late")
    manifest = json.loads((paths["tmp"] / "late" / "manifest.json").read_text())
    del manifest["input_timing"]
    (paths["tmp"] / "late" / "manifest.json").write_text(json.dumps(manifest))


def foreign_root(paths: dict[str, Path]) -> None:
    """A user's folder that is not a conversion, and a log to convert into it."""
    (paths["tmp"] / "in").mkdir()
    (paths["tmp"] / "in" / "a.ulg").write_bytes(b"not a ulog")
    (paths["tmp"] / "mine" / "px4").mkdir(parents=True)
    (paths["tmp"] / "mine" / "px4" / "episode_0000.parquet").write_text("the user's data")


def earlier_conversion(paths: dict[str, Path]) -> None:
    """An earlier conversion in {tmp}/out, and a log that converts to nothing."""
    (paths["tmp"] / "in").mkdir()
    (paths["tmp"] / "in" / "a.ulg").write_bytes(b"not a ulog")
    out = paths["tmp"] / "out"
    (out / "px4").mkdir(parents=True)
    (out / "px4" / "episode_0000.parquet").write_text("an earlier episode")
    (out / "manifest.json").write_text(json.dumps({"kind": "px4", "episodes": [
        {"id": 0, "subset": "px4", "file": "px4/episode_0000.parquet"}]}))


#: (key, value, slow): train.py keys that must be refused before the run folder is used.
BAD_INTEGERS = [("seed", "abc", False), ("seed", "-1", True), ("data.batch_size", "0", True),
                ("data.train_stride", "0", True), ("data.num_workers", "-1", True),
                ("trainer.check_val_every_n_epoch", "0", True)]

RUN_CASES: list[Case] = [
    *[Case(f"train_{key}_{value}", (*TRAIN, f"{key}={value}"), f"{key}={value}",
           unchanged=("{tmp}/logs",), slow=slow)
      for key, value, slow in BAD_INTEGERS],
    Case("train_resume_e2_as_e3", (*TRAIN, "experiment=E3", "ckpt_path={tmp}/e2"),
         "checkpoint of E2, but this run is E3", unchanged=("{tmp}/logs", "{tmp}/e2"),
         setup=e2_checkpoint),
    Case("train_fidelity_without_a_prior", (*TRAIN, "experiment=E2", "fidelity=coarse"),
         "fidelity=coarse degrades a physics prior, and E2 has none",
         unchanged=("{tmp}/logs",)),
    Case("train_fidelity_negative_scale", (*TRAIN, "experiment=E1", "fidelity=coarse",
                                           "model.net.physics.fidelity.thrust_scale=-0.7"),
         "scales must be positive and finite", unchanged=("{tmp}/logs",), slow=True),
    Case("eval_missing_run", (*EVAL, "run={tmp}/nope"), "run={tmp}/nope: no such folder"),
    Case("eval_run_without_checkpoints", (*EVAL, "run={tmp}/r"), "has no checkpoints/last.ckpt",
         setup=lambda p: fake_run(p["tmp"] / "r", "E2", {}) or
         (p["tmp"] / "r" / "checkpoints" / "last.ckpt").unlink()),
    Case("eval_unknown_subset", (*EVAL, "run={run}", "subset=nope"), "unknown subsets ['nope']",
         unchanged=("{run}",)),
    Case("eval_on_rows_of_another_input_timing",
         (*EVAL, "run={run}", "data=jsbsim_c172", "data.root={tmp}/late"),
         "every step would be scored one sample out of step; regenerate it",
         unchanged=("{run}", "{tmp}/late"), setup=late_copy, needs_run=True),
    Case("eval_bad_aggregate_folder", (*EVAL, "aggregate={tmp}/nope"), "is not a folder"),
    Case("eval_checkpoint_naming_shutil_copyfile", (*EVAL, "run={tmp}/evil"),
         "_target_='shutil.copyfile'", unchanged=("{tmp}/copied.txt",), setup=hostile_run),
    Case("eval_truncated_checkpoint", (*EVAL, "run={tmp}/cut"),
         "checkpoint {tmp}/cut/checkpoints/last.ckpt cannot be read", setup=cut_checkpoint,
         needs_run=True),
    Case("eval_missing_px4_root", (*EVAL, "run={tmp}/nope", "data=px4", "data.root={tmp}/px4"),
         "python -m ustar.data.px4"),
    Case("px4_root_that_is_not_ours", (*PX4, "input={tmp}/in", "root={tmp}/mine"),
         "holds no PX4 conversion", unchanged=("{tmp}/mine",), setup=foreign_root),
    Case("px4_failed_overwrite_keeps_old", (*PX4, "input={tmp}/in", "root={tmp}/out",
                                            "overwrite=true"),
         "no log gave an episode", unchanged=("{tmp}/out",), setup=earlier_conversion),
    # configs Hydra cannot compose: one line from run_app, not Hydra's several with exit 1
    Case("train_misspelt_key", (*TRAIN, "experimnet=E5"),
         "Could not override 'experimnet'. To append to your config use +experimnet=E5 (Key "
         "'experimnet' is not in struct)", unchanged=("{tmp}/logs",)),
    Case("train_without_an_experiment", TRAIN, "no variant chosen", unchanged=("{tmp}/logs",)),
    Case("train_interpolation_that_does_not_resolve", (*TRAIN, "experiment=E1", "seed=${{nope}}"),
         "error: seed: Interpolation key 'nope' not found (a ${{...}} in that value",
         unchanged=("{tmp}/logs",)),
    Case("train_unknown_experiment", (*TRAIN, "experiment=E55"),
         "Could not find 'experiment/E55'; Available options in 'experiment': E1, E2,",
         unchanged=("{tmp}/logs",)),
    Case("eval_override_it_cannot_parse", (*EVAL, "run={tmp}/nope", "subset=[test"),
         "subset=[test: "),
]
# -- end of RUN_CASES ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def e1_run(tiny_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished E1 run (untrained: it only writes its checkpoint) on the tiny dataset."""
    from tests.conftest import _composer
    from ustar.cli.train import run

    out = tmp_path_factory.mktemp("e1")
    run(_composer(tiny_root, out)("experiment=E1", "torch_threads=1"))
    return out / "run"


@pytest.mark.parametrize("case", [pytest.param(c, id=c.name, marks=[pytest.mark.slow] * c.slow)
                                  for c in DATA_CASES + RUN_CASES])
def test_bad_input_gives_one_line_and_harms_nothing(case: Case, tiny_root: Path, tmp_path: Path,
                                                     request: pytest.FixtureRequest) -> None:
    paths = {"tiny": tiny_root, "tmp": tmp_path}
    if case.needs_run or any("{run}" in a for a in (*case.argv, *case.unchanged)):
        paths["run"] = request.getfixturevalue("e1_run")
    if case.setup is not None:
        case.setup(paths)
    fill = {k: str(v) for k, v in paths.items()}
    watched = [Path(u.format(**fill)) for u in case.unchanged]
    before = [snapshot(p) for p in watched]
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    env.update(OMP_NUM_THREADS="1", **case.env)
    proc = subprocess.run([sys.executable, *[a.format(**fill) for a in case.argv]], cwd=ROOT,
                          env=env, capture_output=True, text=True, timeout=300)
    err = proc.stderr.strip()
    assert proc.returncode == case.status, f"exit {proc.returncode}\n{proc.stderr}"
    assert case.fragment.format(**fill) in err, err
    assert "Traceback" not in err, err
    assert len(err.splitlines()) <= MAX_STDERR_LINES, err
    for path, old in zip(watched, before):
        assert snapshot(path) == old, f"{path} changed"


def test_a_config_hydra_cannot_compose_is_one_line_and_the_environment_is_restored(
        capsys, monkeypatch: pytest.MonkeyPatch) -> None:
    from hydra.errors import ConfigCompositionException

    from ustar.cli.app import full_trace_asked, hydra_error_line, run_app

    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    monkeypatch.setattr(sys, "argv", ["verify.py", "root=x", "checksum=true"])
    with pytest.raises(SystemExit) as stop:
        run_app(lambda cfg: None, "verify")
    assert stop.value.code == 2
    assert capsys.readouterr().err.splitlines() == [
        "error: Could not override 'checksum'. To append to your config use +checksum=true "
        "(Key 'checksum' is not in struct)"]
    assert "HYDRA_FULL_ERROR" not in os.environ
    seen = []
    monkeypatch.setattr(sys, "argv", ["verify.py", "root=x"])
    run_app(lambda cfg: seen.append((cfg.root, full_trace_asked())), "verify")
    assert seen == [("x", False)]  # the task runs in the user's environment
    assert "HYDRA_FULL_ERROR" not in os.environ
    assert hydra_error_line(ConfigCompositionException("\tE1\n\tE2")) == "E1, E2"
    assert hydra_error_line(ConfigCompositionException("")) == "ConfigCompositionException"


def test_full_error_shows_the_trace(tmp_path: Path) -> None:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "1"}
    proc = subprocess.run([sys.executable, "eval.py", f"run={tmp_path / 'nope'}",
                           f"paths.log_dir={tmp_path / 'logs'}"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0
    assert "Traceback" in proc.stderr and "RunError" in proc.stderr
    proc = subprocess.run([sys.executable, "train.py", "experimnet=E5"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1 and "ConfigCompositionException" in proc.stderr


# -- in process: the same checks without a subprocess each ---------------------------------
@pytest.mark.parametrize(("key", "value"), [(k, v) for k, v, _ in BAD_INTEGERS]
                         + [("seed", "1.5"), ("seed", "true"), ("seed", str(2**32))])
def test_bad_integers_are_refused_first(cfg, key: str, value: str) -> None:
    from ustar.cli.train import validate
    from ustar.errors import ConfigError

    with pytest.raises(ConfigError, match=f"^{key}="):
        validate(cfg(f"{key}={value}"))


def test_user_errors_one_line_exit_2_and_ctrl_c_130(tmp_path: Path, capsys,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    from ustar.cli.app import user_errors
    from ustar.errors import UserError

    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    with pytest.raises(SystemExit) as stop, user_errors("rerun it"):
        raise UserError("bad thing; fix it")
    assert stop.value.code == 2 and capsys.readouterr().err == "error: bad thing; fix it\n"
    with pytest.raises(SystemExit) as stop, user_errors("rerun it: it resumes"):
        raise KeyboardInterrupt
    assert stop.value.code == 130
    assert capsys.readouterr().err == "interrupted; rerun it: it resumes\n"
    with pytest.raises(RuntimeError), user_errors("rerun it"):  # a bug is no user error
        raise RuntimeError("bug")
    monkeypatch.setenv("HYDRA_FULL_ERROR", "1")
    with pytest.raises(UserError), user_errors("rerun it"):
        raise UserError("shown with its trace")


def test_refused_config_removes_only_a_folder_hydra_alone_wrote(tmp_path: Path) -> None:
    from ustar.cli.app import user_errors
    from ustar.errors import ConfigError

    hydra_only, ours = tmp_path / "a", tmp_path / "b"
    for folder in (hydra_only, ours):
        (folder / ".hydra").mkdir(parents=True)
        (folder / ".hydra" / "config.yaml").write_text("seed: abc\n")
        (folder / "train.log").write_text("")
    (ours / "config.yaml").write_text("seed: 1\n")
    for folder in (hydra_only, ours):
        with pytest.raises(SystemExit), user_errors("rerun", discard=folder):
            raise ConfigError("seed=abc")
    assert not hydra_only.exists() and (ours / "config.yaml").is_file()


def test_checkpoint_targets_outside_the_allow_list_are_refused(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from ustar.utils import build as b

    monkeypatch.setattr(b, "ALLOWED_TARGETS", list(b.ALLOWED_TARGETS))
    dst = tmp_path / "copied"
    with pytest.raises(b.TargetError, match=r"'shutil\.copyfile'"):
        b.build({"_target_": "shutil.copyfile", "src": __file__, "dst": str(dst)})
    nested = {"_target_": "ustar.physics.C172Prior",
              "hidden": {"_target_": "os.system", "command": f"touch {dst}"}}
    with pytest.raises(b.TargetError, match=r"'os\.system'"):  # nested specs are checked too
        b.build(nested)
    with pytest.raises(b.TargetError, match="not a class"):  # inside ustar, but a function
        b.build({"_target_": "ustar.data.episodes.atomic_write_text", "path": str(dst),
                 "text": "x"})
    # a name inside an allowed package that reaches a class defined elsewhere (review)
    for reexported in ("ustar.api.np.memmap", "ustar.cli.train.logging.FileHandler",
                       "torch.optim.optimizer.OrderedDict"):
        with pytest.raises(b.TargetError, match="resolves to"):
            b.build({"_target_": reexported, "filename": str(dst), "mode": "w"})
    assert not dst.exists()
    import torch

    sgd = b.build({"_target_": "torch.optim.SGD", "lr": 0.1},
                  params=[torch.nn.Parameter(torch.zeros(1))])  # on the list: built
    assert isinstance(sgd, torch.optim.SGD)
    with pytest.raises(b.TargetError):
        b.build({"_target_": "collections.OrderedDict"})
    b.allow_target("collections.OrderedDict")  # the user's own class, registered by name
    assert b.build({"_target_": "collections.OrderedDict", "a": 1}) == {"a": 1}
    import lightning

    # an allowed class name that is not its definition's still builds
    assert b.build({"_target_": "lightning.Trainer", "logger": False,
                    "enable_checkpointing": False, "enable_progress_bar": False,
                    "default_root_dir": str(tmp_path)}).__class__ is lightning.Trainer


def test_load_run_reads_the_chosen_checkpoint_and_names_a_bad_one(e1_run: Path,
                                                                  tmp_path: Path) -> None:
    from ustar.runs import RunError, load_run

    run = tmp_path / "run"
    shutil.copytree(e1_run, run)
    last, best = run / "checkpoints" / "last.ckpt", run / "checkpoints" / "best.ckpt"
    shutil.copy(last, best)
    last.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(RunError, match=rf"{last} cannot be read.*checkpoint=best"):
        load_run(run)
    _, module, ckpt = load_run(run, "best")  # falls back only when asked
    assert ckpt == best and not module.training
    best.unlink()
    with pytest.raises(RunError, match=r"has no checkpoints/best\.ckpt"):
        load_run(run, "best")


def test_load_run_builds_only_a_predictor_from_a_checkpoint(e1_run: Path,
                                                            tmp_path: Path) -> None:
    import torch

    from ustar.runs import RunError, load_run
    from ustar.utils.build import TargetError

    run = tmp_path / "run"
    shutil.copytree(e1_run, run)
    last = run / "checkpoints" / "last.ckpt"
    stored = torch.load(last, weights_only=True)
    victim = tmp_path / "victim"
    victim.write_text("kept")
    for net, error, match in [
            ({"_target_": "ustar.cli.train.logging.FileHandler", "filename": str(victim),
              "mode": "w"}, TargetError, "resolves to logging.FileHandler"),
            ({"_target_": "ustar.data.datamodule.FlightDataModule"}, RunError,
             "does not name a NextStatePredictor"),
            ("not a spec", RunError, "does not name a NextStatePredictor")]:
        torch.save({**stored, "hyper_parameters": {**stored["hyper_parameters"], "net": net}},
                   last)
        with pytest.raises(error, match=match):
            load_run(run)
    assert victim.read_text() == "kept"
