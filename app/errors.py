"""Which exceptions are a user's mistake or a device's fault (one line, exit code 2)
rather than a bug (traceback)."""

from __future__ import annotations

from calibration.errors import CalibrationError
from drivers.errors import DriverError
from procedures.errors import ProceduresError
from reports.errors import ReportError


class UserError(Exception):
    """A mistake in what the user asked for, with a one-line message."""


# Each package's base error class is added here as the package grows one.
USER_ERRORS: tuple[type[BaseException], ...] = (
    UserError,
    CalibrationError,
    DriverError,
    ProceduresError,
    ReportError,
)
