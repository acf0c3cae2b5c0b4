"""The one error type of the PX4 converter."""

from __future__ import annotations

from ustar.errors import UserError


class ConversionError(UserError):
    """A log cannot be converted; the message names the file, what is wrong and the fix."""
