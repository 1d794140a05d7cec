"""Errors raised while building, writing or checking a certificate."""

from __future__ import annotations


class ReportError(Exception):
    """Base class of every error the reports package raises."""


class ReportInputError(ReportError):
    """A user mistake (missing metadata, bad file, bad template), with a one-line message."""


class TemplateError(ReportInputError):
    """The certificate template does not compile; the message names the template file."""


class SchemaError(ReportInputError):
    """A certificate JSON does not follow its schema; the message names the file and field."""


class RegisterError(ReportError):
    """The certificate-number register cannot be opened or would reuse a number."""
