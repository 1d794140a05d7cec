"""Plain-words messages, with the action to take, for every error a technician can meet.

One table from exception class name to message, looked up along the class hierarchy so a
subclass added later still gets its parent's advice. Names, not imported classes: the
GUI must be able to explain an error from any package without importing them all.
"""

from __future__ import annotations

# class name -> (what happened, what to do)
_ADVICE: dict[str, tuple[str, str]] = {
    # turntable (drivers.errors)
    "EmergencyStop": (
        "Turntable emergency stop is active",
        "release it, then press Reset",
    ),
    "FollowingError": (
        "A turntable axis could not follow its move (following error)",
        "check that nothing blocks the table or the probe cable, then press Reset and Resume",
    ),
    "LimitReached": (
        "A turntable axis reached a limit switch",
        "move the axis off the limit by hand or with the table's panel, then press Reset",
    ),
    "NotHomed": (
        "The turntable is not homed",
        "press Home, wait for the homed light, then start again",
    ),
    "TurntableFault": (
        "The turntable reports a fault",
        "read the fault code on the turntable's panel, clear the cause, then press Reset",
    ),
    "HeartbeatFrozen": (
        "The turntable controller stopped responding (its heartbeat is frozen)",
        "power-cycle the turntable controller, then Connect again and Resume",
    ),
    "NoResponse": (
        "The turntable does not answer",
        "check its power and the network or serial cable, then Connect again",
    ),
    "ModbusExceptionError": (
        "The turntable rejected a command",
        "check that the turntable profile matches this controller",
    ),
    "TargetOutOfLimits": (
        "An attitude of the procedure is outside the turntable's limits",
        "use a procedure that fits this turntable, or correct the turntable profile",
    ),
    "MoveTimeout": (
        "The turntable did not reach its position in time",
        "check the table moves freely and the speed setting, then Resume",
    ),
    "TurntableError": ("The turntable failed", "check the turntable, then Connect again"),
    # probe
    "ProbeSilent": (
        "The probe stopped sending readings",
        "check the probe's power and cable, then Resume",
    ),
    "ProbeDisconnected": (
        "The probe's serial line was disconnected",
        "plug the probe cable back in, then Connect again and Resume",
    ),
    "ProbeNoReply": (
        "The probe does not reply to commands",
        "check the probe's power, cable and the port in the probe profile",
    ),
    "ProbeNak": (
        "The probe rejected a command",
        "check that the probe profile matches this probe's firmware",
    ),
    "ProbeError": ("The probe failed", "check the probe and its cable, then Resume"),
    # reference magnetometer (drivers.refmag)
    "RefmagSilent": (
        "The reference magnetometer stopped sending readings",
        "check the reference's power and cable, then Resume",
    ),
    "RefmagGarbage": (
        "The reference magnetometer's line carries bytes that are no frames",
        "check the baud rate in the reference profile and the cable's shielding, then Resume",
    ),
    "RefmagChecksum": (
        "The reference magnetometer's frames all fail their checksum",
        "check the reference's cable and the line settings in its profile, then Resume",
    ),
    "RefmagOutOfRange": (
        "The reference magnetometer's readings are out of range",
        "check the reference's sensor and that its clock is set, then Resume",
    ),
    "RefmagDisconnected": (
        "The reference magnetometer's serial line was disconnected",
        "plug the reference's cable back in, then Resume",
    ),
    "RefmagNoReply": (
        "The reference magnetometer does not reply to commands",
        "check its power, cable and the port in the bench file's [reference], then Connect",
    ),
    "RefmagNak": (
        "The reference magnetometer rejected a command",
        "check that the reference profile matches this reference's firmware",
    ),
    "RefmagError": (
        "The reference magnetometer failed",
        "check the reference and its cable, then Resume",
    ),
    "ProfileError": ("A device profile is wrong", "correct the file named above, then Connect"),
    "DriverError": ("A device failed", "check the devices, then Connect again"),
    # store and procedures
    "StoreError": (
        "The session database cannot be used",
        "close any other magbench using it, or choose another database file (File menu)",
    ),
    "UnknownSessionError": (
        "That session is not in this database",
        "pick a session from the Sessions list, or open the right database file",
    ),
    "SerialMismatchError": (
        "The probe on the bench is not the unit entered",
        "check the serial number on the probe's label and enter it again",
    ),
    "RunFailed": (
        "The run stopped on a device fault; everything recorded is kept",
        "clear the fault, then press Resume",
    ),
    "ProceduresInputError": ("A procedure or bench file is not valid", "correct it and retry"),
    "InputError": ("The input is not valid", "correct it and try again"),
    # serial ports, sockets
    "SerialException": (
        "The serial port could not be opened",
        "check the probe cable and the port in the probe profile",
    ),
    "ConnectionRefusedError": (
        "Nothing answers at the turntable's address",
        "check the turntable is on and the address in the turntable profile",
    ),
    "TimeoutError": ("A device did not answer in time", "check the devices, then try again"),
    "OSError": ("The system reported an error", "check the cables and files, then try again"),
}

_FALLBACK = (
    "Something unexpected went wrong",
    "note what you were doing and tell the lab's software contact; the data recorded so "
    "far is kept",
)


def explain(exc: BaseException) -> tuple[str, str]:
    """(title, action) in plain words for `exc`: its own message is kept as the detail."""
    for cls in type(exc).__mro__:
        if cls.__name__ in _ADVICE:
            return _ADVICE[cls.__name__]
    return (
        "Something unexpected went wrong",
        "note what you were doing and tell the lab's "
        "software contact; the data recorded so far is kept",
    )


def explain_name(type_name: str) -> tuple[str, str]:
    """(title, action) for an exception known only by its class name (engine fault events).

    Names are matched exactly first; unknown names fall back on a family by suffix.
    """
    if type_name in _ADVICE:
        return _ADVICE[type_name]
    for suffix, family in (
        ("Turntable", "TurntableError"),
        ("Probe", "ProbeError"),
        ("Refmag", "RefmagError"),
    ):
        if type_name.startswith(suffix):
            return _ADVICE[family]
    return _FALLBACK


def user_message_for(type_name: str, detail: str) -> str:
    """Like `user_message`, from an exception's class name and message."""
    return _compose(explain_name(type_name), detail)


def user_message(exc: BaseException) -> str:
    """One paragraph for a dialog or the status bar: what happened, the detail, what to do."""
    return _compose(explain(exc), str(exc))


def _compose(advice: tuple[str, str], detail: str) -> str:
    title, action = advice
    detail = detail.strip()
    text = f"{title}: {action}."
    if detail and detail.lower() not in title.lower():
        text += f"\n({detail})"
    return text
