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
    starts = [i for i, line in enumerate(lines) if line.startswith("Traceback (most recent")]
    # the final exception: the first unindented line after its traceback's frames
    header = next((i for i in range(starts[-1] + 1, len(lines))
                   if lines[i] and not lines[i][0].isspace()), None) if starts else None
    if header is None:
        return None
    name, _, message = lines[header].partition(": ")  # no ": " when the message is empty
    if name not in names:
        return None
    return UserError("\n".join([message, *lines[header + 1:]]))
