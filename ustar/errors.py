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
