"""Errors of the procedures package: user mistakes (one line, exit code 2) and store faults."""

from __future__ import annotations


class ProceduresError(Exception):
    """Base class of every error the procedures package raises on purpose."""


class ProceduresInputError(ProceduresError):
    """A mistake in a procedure or bench file or a CLI argument; the message names where."""


class StoreError(ProceduresError):
    """The session store cannot be used: locked, corrupted, or from a newer schema."""


class UnknownSessionError(ProceduresInputError):
    """No session with the given id in the store."""


class SerialMismatchError(ProceduresError):
    """The probe on the bench reports a serial number other than the one asked for."""


class RunFailed(ProceduresError):
    """A run stopped on a hardware fault; the session is kept and can be resumed."""
