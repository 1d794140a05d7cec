"""`stop_on_fault(turntable)`: whatever fails inside (probe or table), tell the table to
stop before the error goes on, so no fault leaves the table moving."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from drivers.errors import DriverError, NoResponse
from drivers.turntable import Turntable


@contextlib.contextmanager
def stop_on_fault(turntable: Turntable) -> Iterator[None]:
    """Send stop to `turntable` (best effort) if the body raises, then re-raise."""
    try:
        yield
    except BaseException as exc:
        with contextlib.suppress(DriverError):
            turntable.stop(wait=not isinstance(exc, NoResponse))
        raise
