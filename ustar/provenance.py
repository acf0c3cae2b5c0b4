"""Where a result came from: the code commit and the library versions.

Every run's ``metrics.json`` (training) and ``eval/metrics.json`` (evaluation) carries
these as flat ``code/*`` keys, so a number in a paper can be traced to the exact code
that produced it, and ``python eval.py aggregate=DIR`` lists the commits it pooled.
"""

from __future__ import annotations

import subprocess
from functools import cache
from importlib import metadata
from pathlib import Path

__all__ = ["code_provenance"]

_PACKAGES = ("ustar", "torch", "lightning", "numpy")


def _git(args: list[str], cwd: Path) -> str | None:
    """Output of a git command in `cwd`, or None where git or a repository is missing."""
    try:
        done = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True,
                              timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


@cache
def code_provenance() -> dict[str, str | bool | None]:
    """``code/git_commit`` and ``code/git_dirty`` of the ustar checkout, and package versions.

    The checkout is the one ustar is imported from (None for an installed copy, not a
    checkout); the versions are ``code/<package>``.

    ``git_dirty`` is True when tracked files differ from the commit, so a result from
    uncommitted code is never mistaken for one from the commit.
    """
    source = Path(__file__).resolve().parent
    top = _git(["rev-parse", "--show-toplevel"], source)
    # only the checkout that holds this package: a copy installed into some other
    # repository's virtual environment must not report that repository's commit
    ours = top is not None and Path(top).resolve() == source.parent
    commit = _git(["rev-parse", "HEAD"], source) if ours else None
    dirty = None
    if commit is not None:
        status = _git(["status", "--porcelain", "--untracked-files=no"], source)
        dirty = None if status is None else bool(status)
    out: dict[str, str | bool | None] = {"code/git_commit": commit, "code/git_dirty": dirty}
    for name in _PACKAGES:
        try:
            out[f"code/{name}"] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[f"code/{name}"] = None
    return out
