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
    """

    name: str
    argv: tuple[str, ...]
    fragment: str
    status: int = 2
    unchanged: tuple[str, ...] = ()
    setup: Callable[[dict[str, Path]], None] | None = None
    env: dict[str, str] = field(default_factory=dict)


def snapshot(path: Path) -> dict[str, str]:
    """The SHA-256 of every file below `path` (or of `path` itself); empty if there is none
    (a folder left holding only empty folders counts as absent)."""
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
         unchanged=("{tiny}", "{tmp}/logs")),
    Case("generate_with_a_manifest_entry_without_sha256",
         ("-m", "ustar.data.generate", "root={tmp}/nosha"), "episode 2 has no 'sha256' key",
         unchanged=("{tmp}/nosha",), setup=manifest_without_sha256),
]
# -- end of DATA_CASES ---------------------------------------------------------------------


# -- RUN_CASES: training, evaluation, checkpoints, the PX4 converter ------------------------
TRAIN = ("train.py", "data.root={tiny}", "budget=smoke", "eval=false", "torch_threads=1",
         "paths.log_dir={tmp}/logs")

RUN_CASES: list[Case] = [
    *[Case(f"train_{key}_{value}", (*TRAIN, f"{key}={value}"), key, unchanged=("{tmp}/logs",))
      for key, value in (("seed", "abc"), ("seed", "-1"), ("data.batch_size", "0"),
                         ("data.train_stride", "0"), ("data.num_workers", "-1"))],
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


@pytest.mark.parametrize("case", DATA_CASES + RUN_CASES, ids=lambda c: c.name)
def test_bad_input_gives_one_line_and_harms_nothing(case: Case, tiny_root: Path, tmp_path: Path,
                                                     request: pytest.FixtureRequest) -> None:
    paths = {"tiny": tiny_root, "tmp": tmp_path}
    if any("{run}" in a for a in (*case.argv, *case.unchanged)):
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
