"""The one base class of errors a user fixes (a config, a path, a file), not a bug.

Entry points print such an error's message as one line and exit with status 2, without a
traceback; the message says what is wrong and how to fix it.
"""

from __future__ import annotations


class UserError(ValueError):
    """A problem in what the user gave (config, paths, files); the message says the fix."""


class ConfigError(UserError):
    """A config that cannot run (a value out of range, keys that contradict each other).

    Raised before any data or training work.
    """


def user_error_in(trace: str) -> UserError | None:
    """The user error that a spawned process's traceback `trace` ends with, or None.

    A DDP rank (``trainer=ddp``, spawned) hands its exception to the launching process only
    as the text of its traceback. If that names a `UserError` (one of this package's
    subclasses, matched by name), the message is returned as a `UserError`, so that the
    entry point prints it as one line and exits with 2, as it does for one process.
    """
    names = set()
    classes: list[type] = [UserError]
    while classes:
        cls = classes.pop()
        names.add(f"{cls.__module__}.{cls.__qualname__}")
        classes.extend(cls.__subclasses__())
    lines = trace.rstrip().splitlines()
    for i in range(len(lines) - 1, -1, -1):
        name, sep, message = lines[i].partition(": ")
        if sep and name in names:
            return UserError("\n".join([message, *lines[i + 1:]]))
    return None
