"""Driver errors: one base class, one subclass per failure, each with a plain message.

`ProfileError` is a user's mistake (a bad profile file); every other class is a device
fault that a run engine reacts to (stop the turntable, keep samples, allow resume).
"""

from __future__ import annotations

from typing import Any


class DriverError(Exception):
    """Any failure of a turntable, chamber or probe driver."""


class ProfileError(DriverError):
    """A device profile file is missing, malformed or has an invalid field."""

    def __init__(self, path: object, field: str, expected: str) -> None:
        self.path = str(path)
        self.field = field
        self.expected = expected
        where = f"{self.path}: {field}" if field else self.path
        super().__init__(f"{where}: {expected}")


# --- turntable -----------------------------------------------------------------------


class TurntableError(DriverError):
    """A turntable failure."""


class NoResponse(TurntableError):
    """The turntable did not answer a Modbus request (silent line, wrong id, unplugged)."""


class ModbusExceptionError(TurntableError):
    """The turntable answered a request with a Modbus exception response."""

    def __init__(self, message: str, exception_code: int) -> None:
        self.exception_code = exception_code
        super().__init__(message)


class TurntableFault(TurntableError):
    """The controller reports a fault (status fault bit) with a fault code."""

    def __init__(self, message: str, fault_code: int = 0) -> None:
        self.fault_code = fault_code
        super().__init__(message)


class EmergencyStop(TurntableFault):
    """The emergency stop is pressed or latched; release it, then reset()."""


class FollowingError(TurntableFault):
    """An axis lagged too far behind its commanded position during a move."""


class LimitReached(TurntableFault):
    """An axis hit a limit switch."""


class NotHomed(TurntableFault):
    """A move was commanded before homing."""


class HeartbeatFrozen(TurntableError):
    """The controller's heartbeat register stopped counting: the controller is hung."""


class TargetOutOfLimits(TurntableError):
    """A requested target lies outside the profile's axis limits (nothing was sent)."""


class MoveTimeout(TurntableError):
    """A move or homing did not reach position within its timeout."""


class MoveInterrupted(TurntableError):
    """A move or homing was cut short by `Turntable.interrupt()` (the table was stopped)."""


# --- thermal chamber -----------------------------------------------------------------
# Every message ends with what to do, as the turntable's do: the run engine stops the table
# and puts the heater in its safe state; the technician needs to know what to clear.


class ChamberError(DriverError):
    """A thermal chamber failure."""


class ChamberNoResponse(ChamberError):
    """The chamber controller did not answer a Modbus request (silent, wrong id, unplugged)."""


class ChamberModbusException(ChamberError):
    """The chamber controller answered a request with a Modbus exception response."""

    def __init__(self, message: str, exception_code: int) -> None:
        self.exception_code = exception_code
        super().__init__(message)


class ChamberFault(ChamberError):
    """The controller reports a fault in its status bits; `air_c` is its last air reading
    (None when the sensor is broken)."""

    def __init__(self, message: str, air_c: float | None = None) -> None:
        self.air_c = air_c
        super().__init__(message)


class ChamberAlarm(ChamberFault):
    """The controller's alarm is latched (deviation, door, an external contact)."""


class SensorBreak(ChamberFault):
    """The controller's air sensor is open or shorted: its process value is meaningless."""


class OverTemperatureTrip(ChamberFault):
    """The over-temperature protection tripped: heater off, latched until reset_alarm()."""


class ChamberHeartbeatFrozen(ChamberError):
    """The chamber controller's heartbeat register stopped counting: it is hung."""


class SetpointOutOfRange(ChamberError):
    """A setpoint or ramp limit lies outside the profile's rated range (nothing was sent)."""


# --- probe ---------------------------------------------------------------------------


class ProbeError(DriverError):
    """A probe failure; `samples` holds whatever was received before it."""

    def __init__(self, message: str, samples: list[Any] | None = None) -> None:
        self.samples: list[Any] = list(samples or [])
        super().__init__(message)


class ProbeSilent(ProbeError):
    """The probe sent nothing for longer than the profile's silence timeout."""


class ProbeDisconnected(ProbeError):
    """The serial line went away (unplugged adapter, closed pty)."""


class ProbeNoReply(ProbeError):
    """The probe did not reply to a command within the profile's timeout."""


class ProbeNak(ProbeError):
    """The probe rejected a command with $NAK."""

    def __init__(self, message: str, reason: str) -> None:
        self.reason = reason
        super().__init__(message)
