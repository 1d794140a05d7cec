"""The Modbus plumbing every register-mapped device shares (turntable, chamber): open a
pymodbus client from a profile's transport settings, and make one request with the
profile's timeout, turning silence, line errors and exception replies into the device's
own error classes."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any, Protocol

from pymodbus.client import ModbusSerialClient, ModbusTcpClient
from pymodbus.exceptions import ModbusException
from pymodbus.framer import FramerType

# pymodbus logs every timeout at ERROR; the drivers raise their own exception for those, so
# keep pymodbus quiet unless the application configures logging itself.
logging.getLogger("pymodbus").addHandler(logging.NullHandler())

Client = ModbusTcpClient | ModbusSerialClient


class LinkProfile(Protocol):
    """The transport and timing fields a device profile needs for a Modbus link."""

    @property
    def transport(self) -> str: ...
    @property
    def host(self) -> str: ...
    @property
    def port(self) -> int: ...
    @property
    def serial_port(self) -> str: ...
    @property
    def baud(self) -> int: ...
    @property
    def parity(self) -> str: ...
    @property
    def stopbits(self) -> int: ...
    @property
    def bytesize(self) -> int: ...
    @property
    def device_id(self) -> int: ...
    @property
    def timeout_s(self) -> float: ...
    @property
    def retries(self) -> int: ...


def make_client(p: LinkProfile) -> Client:
    """A (not yet connected) pymodbus client whose retries all fit the profile's timeout."""
    attempts = p.retries + 1
    per_try = p.timeout_s / attempts   # the profile's timeout covers all retries
    if p.transport == "tcp":
        return ModbusTcpClient(p.host, port=p.port, timeout=per_try, retries=p.retries,
                               reconnect_delay=0.05, reconnect_delay_max=0.5)
    return ModbusSerialClient(p.serial_port, framer=FramerType.RTU, baudrate=p.baud,
                              parity=p.parity, stopbits=p.stopbits, bytesize=p.bytesize,
                              timeout=per_try, retries=p.retries)


def where(p: LinkProfile) -> str:
    """'host:port' or the serial port, for messages."""
    return f"{p.host}:{p.port}" if p.transport == "tcp" else p.serial_port


def call(p: LinkProfile, device: str, what: str, fn: Callable[..., Any], *args: Any,
         no_response: Callable[[str], Exception],
         modbus_exception: Callable[[str, int], Exception], **kw: Any) -> Any:
    """Make one request `fn(*args, device_id=..., **kw)`; None when no reply was expected."""
    try:
        rr = fn(*args, device_id=p.device_id, **kw)
    except ModbusException as exc:
        # ModbusIOException (silence) and ConnectionException (refused, closed)
        raise no_response(f"{device}: no answer to {what} within "
                          f"{p.timeout_s:g} s ({short(exc)})") from None
    except OSError as exc:
        raise no_response(f"{device}: line error on {what} ({exc})") from None
    if rr is None:   # sent with no_response_expected
        return None
    if rr.isError():
        code = int(getattr(rr, "exception_code", 0) or 0)
        raise modbus_exception(
            f"{device}: Modbus exception {code} ({EXC_NAMES.get(code, 'unknown')}) "
            f"in reply to {what}", code)
    return rr


def short(exc: BaseException) -> str:
    """The first line of an exception's text, at most 120 characters."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return text[:120]


EXC_NAMES = {1: "illegal function", 2: "illegal data address", 3: "illegal data value",
             4: "device failure", 5: "acknowledge", 6: "device busy",
             10: "gateway path unavailable", 11: "gateway target failed to respond"}
