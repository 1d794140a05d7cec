"""Errors raised by the calibration core."""

from __future__ import annotations

import json
from typing import Any


class CalibrationError(Exception):
    """Base class of every error the calibration core raises on purpose."""


class CalibrationInputError(CalibrationError):
    """A user mistake (bad readings file, impossible request); one-line message."""


class NotIdentifiableError(CalibrationInputError):
    """The attitude set cannot separate the parameters asked for."""

    def __init__(self, message: str, parameters: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.parameters = parameters


def parse_json(text: str, where: str) -> Any:
    """JSON text parsed, or a one-line error naming ``where`` and the line."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise CalibrationInputError(f"{where}: line {exc.lineno}: not JSON ({exc.msg})") from None
