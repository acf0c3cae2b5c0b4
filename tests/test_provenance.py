"""Run provenance: the commit and versions every metrics.json carries."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from ustar import provenance
from ustar.provenance import code_provenance

ROOT = Path(__file__).resolve().parents[1]
needs_git = pytest.mark.skipif(shutil.which("git") is None, reason="git not installed")


@needs_git
def test_commit_is_the_checkouts_head() -> None:
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True)
    top = subprocess.run(["git", "rev-parse", "--show-toplevel"], cwd=ROOT,
                         capture_output=True, text=True)
    info = code_provenance()
    if head.returncode != 0 or Path(top.stdout.strip()).resolve() != ROOT:
        # not a checkout of ustar itself: no commit recorded
        assert info["code/git_commit"] is None and info["code/git_dirty"] is None
    else:
        assert info["code/git_commit"] == head.stdout.strip()
        assert isinstance(info["code/git_dirty"], bool)
    import torch

    assert str(info["code/torch"]).split("+")[0] == torch.__version__.split("+")[0]
    assert set(info) == {"code/git_commit", "code/git_dirty", "code/ustar", "code/torch",
                         "code/lightning", "code/numpy"}


@needs_git
def test_git_helper_reads_a_repository_and_tolerates_none(tmp_path: Path) -> None:
    assert provenance._git(["rev-parse", "HEAD"], tmp_path) is None  # not a repository
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t", "-c", "commit.gpgsign=false"]
    subprocess.run([*git, "init", "-q"], cwd=tmp_path, check=True)
    (tmp_path / "a.txt").write_text("1")
    subprocess.run([*git, "add", "a.txt"], cwd=tmp_path, check=True)
    subprocess.run([*git, "commit", "-qm", "x"], cwd=tmp_path, check=True)
    commit = provenance._git(["rev-parse", "HEAD"], tmp_path)
    assert commit is not None and len(commit) == 40
    status = ["status", "--porcelain", "--untracked-files=no"]
    assert provenance._git(status, tmp_path) == ""  # clean
    (tmp_path / "a.txt").write_text("2")
    assert provenance._git(status, tmp_path)  # a tracked change: dirty


@needs_git
def test_a_copy_inside_another_repository_records_no_commit(tmp_path: Path) -> None:
    # as if installed (not editable) into a venv that lives inside some other project
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t", "-c", "commit.gpgsign=false"]
    subprocess.run([*git, "init", "-q"], cwd=tmp_path, check=True)
    site = tmp_path / ".venv" / "site-packages" / "ustar"
    site.mkdir(parents=True)
    shutil.copy(ROOT / "ustar" / "provenance.py", site / "provenance.py")
    (tmp_path / "x.txt").write_text("x")
    subprocess.run([*git, "add", "x.txt"], cwd=tmp_path, check=True)
    subprocess.run([*git, "commit", "-qm", "x"], cwd=tmp_path, check=True)
    code = ("import importlib.util, json, sys; "
            f"spec = importlib.util.spec_from_file_location('p', {str(site / 'provenance.py')!r}); "
            "m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m); "
            "print(json.dumps(m.code_provenance()))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    info = json.loads(out.stdout)
    assert info["code/git_commit"] is None and info["code/git_dirty"] is None
