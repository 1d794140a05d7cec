"""The serial line of an ASCII streaming device (the probe, the reference magnetometer):
open it, read it in a thread, reopen it when it goes away, and time its quiet spells.

What the bytes mean, and which fault a quiet or lost line is, stays with each driver: the
reader hands every chunk read to the driver's `LineHooks.chunk`, tells it when the line
failed (`lost`, then the reader closes the port) or stayed quiet past its limit while streaming
(`silent`), and counts on it for nothing else. After a reopen it repeats the commands
the driver gives (`restart`) if a stream was on, so the device streams again.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import serial

from drivers.framing import ascii_frame
from drivers.silence import QuietTimer

#: a read returns after this long with what it has (s): the reader's poll period
READ_TIMEOUT_S = 0.02


class LineSettings(Protocol):
    """What a device profile says about its line (ProbeProfile, RefmagProfile)."""

    @property
    def baud(self) -> int: ...
    @property
    def bytesize(self) -> int: ...
    @property
    def parity(self) -> str: ...
    @property
    def stopbits(self) -> int: ...
    @property
    def timeout_s(self) -> float: ...
    @property
    def reconnect_interval_s(self) -> float: ...


class LineClosed(Exception):
    """A write to a line that is not open (closed, or lost and not yet reopened)."""


@dataclass(frozen=True)
class LineHooks:
    """The driver's side of the reader, called from the reader thread."""

    chunk: Callable[[bytes, float], None]  # bytes read, their host time (time.time())
    silent: Callable[[float, float], None]  # quiet s, limit s (streaming only)
    lost: Callable[[str], None]  # the line failed (why, from pyserial); then it is closed
    reopened: Callable[[], None]  # the line was opened again after a loss
    restart: Callable[[], Sequence[str]]  # frame bodies restarting a stream after a reopen
    silence_limit_s: Callable[[], float]  # the longest quiet spell while streaming


class SerialLineReader:
    """A device's serial line (device path or pyserial URL) and its reader thread.

    `heard_on_bytes`: any byte ends a quiet spell (the probe); otherwise only the driver's
    `quiet.heard()` does, for a valid frame (the reference). `gather_s`: after a short
    read, wait this long so a few frames arrive together (fewer, bigger reads).
    """

    def __init__(self, port: str, settings: LineSettings, name: str, hooks: LineHooks, *,
                 heard_on_bytes: bool, gather_s: float = 0.0) -> None:
        self.port = port
        self.settings = settings
        self.name = name
        self.hooks = hooks
        self.heard_on_bytes = heard_on_bytes
        self.gather_s = gather_s
        self.streaming = False  # the driver's stream is on: quiet spells count, reopen restarts
        self.quiet = QuietTimer(time.monotonic())
        self._ser: serial.SerialBase | None = None
        self._write_lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._running = False

    @property
    def thread(self) -> threading.Thread | None:
        """The reader thread while open (benchmarks read its CPU time)."""
        return self._thread

    def _open_port(self) -> serial.SerialBase:
        p = self.settings
        return serial.serial_for_url(self.port, baudrate=p.baud, bytesize=p.bytesize,
                                     parity=p.parity, stopbits=p.stopbits,
                                     timeout=READ_TIMEOUT_S, write_timeout=p.timeout_s,
                                     exclusive=True)

    def open(self) -> None:
        """Open the line (pyserial's errors: SerialException, OSError, ValueError) and start
        the reader thread."""
        self._ser = self._open_port()
        with contextlib.suppress(serial.SerialException, OSError):
            self._ser.reset_input_buffer()   # bytes a previous client left unread
        self._running = True
        self.quiet.heard(time.monotonic())
        self._thread = threading.Thread(target=self._read_loop, name=f"{self.name}-reader",
                                        daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop the reader thread and close the line."""
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2)
            self._thread = None
        self.close_port()

    def close_port(self) -> None:
        """Close the port; the reader reopens it while running."""
        ser, self._ser = self._ser, None
        if ser is not None:
            with contextlib.suppress(Exception):
                ser.close()

    def write(self, data: bytes) -> None:
        """Write `data` (LineClosed when the line is not open; pyserial's SerialException or
        OSError when the write fails)."""
        ser = self._ser
        if ser is None:
            raise LineClosed(self.port)
        with self._write_lock:
            ser.write(data)

    # --- the reader thread -----------------------------------------------------------
    def _read_loop(self) -> None:
        hooks = self.hooks
        while self._running:
            ser = self._ser
            if ser is None:
                self._reopen()
                continue
            try:
                waiting = ser.in_waiting
                chunk = ser.read(waiting if waiting > 0 else 1)
            except (serial.SerialException, OSError, TypeError) as exc:
                hooks.lost(str(exc))
                self.close_port()
                continue
            if chunk:
                if self.heard_on_bytes:
                    self.quiet.heard(time.monotonic())
                hooks.chunk(chunk, time.time())
                if self.gather_s and len(chunk) < 256:
                    time.sleep(self.gather_s)
            now = time.monotonic()
            if (self.streaming
                    and (quiet := self.quiet.poll(now)) > (limit := hooks.silence_limit_s())):
                hooks.silent(quiet, limit)

    def _reopen(self) -> None:
        """Reopen the line every reconnect interval; restart the stream if it was on."""
        time.sleep(self.settings.reconnect_interval_s)
        if not self._running:
            return
        try:
            ser = self._open_port()
        except (serial.SerialException, OSError, ValueError):
            return
        self._ser = ser
        self.quiet.heard(time.monotonic())
        self.hooks.reopened()
        if self.streaming:
            with contextlib.suppress(LineClosed, serial.SerialException, OSError):
                for body in self.hooks.restart():
                    self.write(ascii_frame(body))
