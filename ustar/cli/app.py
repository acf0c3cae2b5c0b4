"""What every entry point shares: how a user's mistake and a Ctrl-C are reported.

Every Hydra app starts through `run_app` and runs its work inside `user_errors`: a
`ustar.errors.UserError` (ConfigError, RunError, DatasetError, ConversionError, ...) prints
as one line ``error: <message>`` on stderr and exits with status 2, as does a config Hydra
cannot compose (a misspelt key, an unknown option, an override it cannot parse); Ctrl-C
prints one line saying how the work resumes and exits with 130 (128 + SIGINT).
``HYDRA_FULL_ERROR=1`` lets all of them through with their traces.
"""

from __future__ import annotations

import functools
import os
import shutil
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import hydra
from hydra.errors import ConfigCompositionException, OverrideParseException, SearchPathException
from omegaconf.errors import InterpolationResolutionError

from ustar.data.episodes import hydra_string
from ustar.data.generate import CONF_DIR
from ustar.errors import UserError

#: Exit status for a user error (bad config, path or file).
USER_ERROR_STATUS = 2
#: Exit status after Ctrl-C (the shell's 128 + SIGINT).
INTERRUPTED_STATUS = 130
#: What Hydra writes into a job's folder before the app runs: its config copies and the log.
HYDRA_DIR = ".hydra"
#: Hydra's errors for a config it cannot compose: the user's.
HYDRA_CONFIG_ERRORS = (ConfigCompositionException, OverrideParseException, SearchPathException)
FULL_ERROR = "HYDRA_FULL_ERROR"


def full_trace_asked() -> bool:
    """Whether the user set ``HYDRA_FULL_ERROR=1``: every error then shows its trace."""
    return os.environ.get(FULL_ERROR) == "1"


def run_app(task: Callable[[Any], Any], config_name: str) -> Any:
    """Run `task` as the Hydra app of ``conf/<config_name>.yaml``; its value is returned.

    Hydra reports a config it cannot compose (``foo=1``, ``experiment=E55``, ``seed=[1``) in
    several lines and exits 1, unless ``HYDRA_FULL_ERROR=1``, when it raises. This sets that
    while Hydra composes, to report such an error as one line with exit status 2, and puts
    the user's value back while `task` runs: its errors, and the processes it starts, see the
    environment the user set (a task's error that is not a user error gets Hydra's report).
    """
    app = hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name=config_name)
    if full_trace_asked():
        return app(task)()
    users = os.environ.get(FULL_ERROR)

    def set_users_value(value: str | None) -> None:
        if value is None:
            os.environ.pop(FULL_ERROR, None)
        else:
            os.environ[FULL_ERROR] = value

    @functools.wraps(task)  # Hydra names the job after the task's module
    def as_the_user_set_it(cfg: Any) -> Any:
        set_users_value(users)
        result = task(cfg)
        os.environ[FULL_ERROR] = "1"  # a multirun composes its next job after this one
        return result

    os.environ[FULL_ERROR] = "1"
    try:
        return app(as_the_user_set_it)()
    except HYDRA_CONFIG_ERRORS as err:
        print(f"error: {hydra_error_line(err)}", file=sys.stderr)
        sys.exit(USER_ERROR_STATUS)
    finally:
        set_users_value(users)


def hydra_error_line(err: Exception) -> str:
    """One line from Hydra's several: the message, the options it lists, the cause's first line."""
    text = str(err).split("Config search path:")[0]  # the search path is Hydra's internals
    message, listing = "", False
    for line in text.splitlines():
        item, option = line.strip(), line.startswith("\t")  # options: one per indented line
        if not item:
            continue
        if not message:
            gap = ""
        elif option:
            gap = ", " if listing else " "
        else:  # a sentence goes on; a new line is a new clause
            gap = " " if message.endswith((".", ":")) else "; "
        message, listing = message + gap + item, option
    message = message or type(err).__name__
    if isinstance(err, OverrideParseException):
        message = f"{err.override}: {message}"
    cause = str(err.__cause__ or "").strip().splitlines()
    return f"{message} ({cause[0]})" if cause else message


def command() -> str:
    """How this app was started, for the hints it prints.

    ``python train.py`` (a script) or ``ustar-train`` (a console script).
    """
    prog = Path(sys.argv[0]).name
    return f"python {prog}" if prog.endswith(".py") else prog


def quote_path_arguments(argv: list[str], keys: tuple[str, ...]) -> list[str]:
    """`argv` with each ``KEY=VALUE`` of `keys` whose value is a path quoted for Hydra.

    Hydra multirun job folders hold ``=`` and ``,`` (``budget=quick,experiment=E5,seed=42``),
    which Hydra's override parser reads as a sweep or a syntax error; such a value is quoted
    (``run='...'``) when it names an existing path or holds ``=``. Values already quoted, and
    plain ones (``run=A,B`` under ``-m`` sweeps over folders), are left as they are.
    """
    out = []
    for arg in argv:
        key, eq, value = arg.partition("=")
        if (eq and key.lstrip("+~") in keys and value and value[0] not in "'\""
                and ("=" in value or Path(value).expanduser().exists())):
            arg = f"{key}={hydra_string(value)}"
        out.append(arg)
    return out


def hydra_output_dir() -> Path:
    """The folder Hydra made for this job (``hydra.runtime.output_dir``)."""
    from hydra.core.hydra_config import HydraConfig

    return Path(HydraConfig.get().runtime.output_dir)


def discard_if_untouched(folder: Path) -> None:
    """Remove `folder` if it holds only what Hydra wrote there (``.hydra/``, ``*.log``).

    A config refused before any work then leaves no junk run folder behind; a folder that
    holds anything of ours (``config.yaml``, checkpoints) or of the user's stays.
    """
    if not folder.is_dir():
        return
    entries = list(folder.iterdir())
    if all(p.name == HYDRA_DIR or (p.is_file() and p.suffix == ".log") for p in entries):
        shutil.rmtree(folder, ignore_errors=True)


@contextmanager
def user_errors(resumes: str, also: tuple[type[Exception], ...] = (),
                discard: Path | None = None) -> Iterator[None]:
    """Run an entry point's work, reporting user errors and Ctrl-C as one line each.

    Args:
        resumes: how interrupted work continues, for the Ctrl-C line
            (``"rerun the same command: finished episodes are kept"``).
        also: further exception types that are the user's at this entry point (the
            generator's ValueErrors name a config key and its allowed range).
        discard: the job's folder, removed on a user error if Hydra alone wrote into it
            (`discard_if_untouched`).
    """
    full_trace = full_trace_asked()
    try:
        yield
    except (UserError, InterpolationResolutionError, *also) as err:
        if discard is not None:
            discard_if_untouched(discard)
        if full_trace:
            raise
        if isinstance(err, InterpolationResolutionError):  # read lazily, after composition
            what = str(err.msg).strip().splitlines()[0] if str(err.msg).strip() else "unresolved"
            err = UserError(f"{err.full_key}: {what} (a ${{...}} in that value, from an "
                            "override or the config, does not resolve)")
        print(f"error: {err}", file=sys.stderr)
        sys.exit(USER_ERROR_STATUS)
    except KeyboardInterrupt:
        if full_trace:
            raise
        print(f"interrupted; {resumes}", file=sys.stderr)
        sys.exit(INTERRUPTED_STATUS)
