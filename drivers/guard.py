"""`stop_on_fault(turntable)`: whatever fails inside (probe or table), tell the table to
stop before the error goes on, so no fault leaves the table moving.
`safe_on_fault(turntable, chamber)`: the same, and the chamber's heater to its safe state."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from drivers.chamber import ChamberDriver
from drivers.errors import ChamberNoResponse, DriverError, NoResponse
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


@contextlib.contextmanager
def safe_on_fault(turntable: Turntable | None, chamber: ChamberDriver | None
                  ) -> Iterator[None]:
    """If the body raises: stop the table, then heater off (each best effort; a device that
    went silent gets its command without a wait for the reply), then re-raise."""
    try:
        yield
    except BaseException as exc:
        if turntable is not None:
            with contextlib.suppress(DriverError):
                turntable.stop(wait=not isinstance(exc, NoResponse))
        if chamber is not None:
            with contextlib.suppress(DriverError):
                chamber.safe(wait=not isinstance(exc, ChamberNoResponse))
        raise
