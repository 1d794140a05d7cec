"""Which exceptions are a user's mistake or a device's fault (one line, exit code 2)
rather than a bug (traceback)."""

from __future__ import annotations


class UserError(Exception):
    """A mistake in what the user asked for, with a one-line message."""


# Each package's base error class is added here as the package grows one.
from reports.errors import ReportError  # noqa: E402

USER_ERRORS: tuple[type[BaseException], ...] = (UserError, ReportError)
