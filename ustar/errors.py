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
    header = _final_exception_line(lines)
    if header is None:
        return None
    name, _, message = lines[header].partition(": ")  # no ": " when the message is empty
    if name not in names:
        return None
    return UserError("\n".join([message, *lines[header + 1:]]))


# the lines with which Python's traceback joins an exception to the one raised while handling it
_CHAIN_LINES = ("The above exception was the direct cause of the following exception:",
                "During handling of the above exception, another exception occurred:")
_TRACEBACK = "Traceback (most recent call last):"


def _final_exception_line(lines: list[str]) -> int | None:
    """The index of the final exception's ``name: message`` line in a traceback's `lines`.

    Read forward, one chained traceback at a time, so that a message which itself holds a
    traceback line is not taken for the start of another: a traceback's exception line is
    the first unindented line after its frames, and its message runs until a chain line
    followed by a new traceback.
    """
    start = next((i for i, line in enumerate(lines) if line.startswith(_TRACEBACK)), None)
    while start is not None:
        header = next((i for i in range(start + 1, len(lines))
                       if lines[i] and not lines[i][0].isspace()), None)
        if header is None:
            return None
        start = next((i + 2 for i in range(header + 1, len(lines) - 2)
                      if lines[i] in _CHAIN_LINES and lines[i + 2].startswith(_TRACEBACK)), None)
        if start is None:
            return header
    return None
