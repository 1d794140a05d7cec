"""The ASCII devices' shared serial line reader, against a real socket (pyserial's
socket:// URL): what it reads reaches the driver, a quiet stream is reported, a line that
goes away is reported, reopened and its stream restarted with the driver's exact bytes."""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass

import pytest

from drivers.framing import ascii_frame
from drivers.serial_reader import LineClosed, LineHooks, SerialLineReader


@dataclass(frozen=True)
class Settings:
    baud: int = 115200
    bytesize: int = 8
    parity: str = "N"
    stopbits: int = 1
    timeout_s: float = 1.0
    reconnect_interval_s: float = 0.05


class Driver:
    """What a driver does with the hooks: remember everything, in order."""

    def __init__(self) -> None:
        self.chunks: list[bytes] = []
        self.silences: list[tuple[float, float]] = []
        self.losses: list[str] = []
        self.reopens = 0
        self.line: SerialLineReader | None = None

    def hooks(self, limit_s: float = 0.3) -> LineHooks:
        def silent(quiet: float, limit: float) -> None:
            self.silences.append((quiet, limit))
            assert self.line is not None
            self.line.quiet.heard(time.monotonic())  # one report per spell, as refmag does

        return LineHooks(chunk=lambda c, t: self.chunks.append(c), silent=silent,
                         lost=self.losses.append,
                         reopened=lambda: setattr(self, "reopens", self.reopens + 1),
                         restart=lambda: ["CMD,RATE,10", "CMD,START"],
                         silence_limit_s=lambda: limit_s)


def _wait(cond, timeout: float = 5.0) -> bool:  # type: ignore[no-untyped-def]
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return False


@pytest.fixture
def server():  # type: ignore[no-untyped-def]
    srv = socket.socket()
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind(("127.0.0.1", 0))
    srv.listen(2)
    srv.settimeout(5.0)
    yield srv
    srv.close()


def _reader(server: socket.socket, driver: Driver, **kw: object) -> SerialLineReader:
    port = f"socket://127.0.0.1:{server.getsockname()[1]}"
    line = SerialLineReader(port, Settings(), "test", driver.hooks(), heard_on_bytes=True,
                            **kw)  # type: ignore[arg-type]
    driver.line = line
    return line


def test_bytes_reach_the_driver_and_a_lost_line_is_reopened_and_restarted(server) -> None:  # type: ignore[no-untyped-def]
    driver = Driver()
    line = _reader(server, driver)
    line.open()
    try:
        conn, _ = server.accept()
        assert line.thread is not None and line.thread.name == "test-reader"
        conn.sendall(b"$ACK,START*00\r\n")
        assert _wait(lambda: b"".join(driver.chunks) == b"$ACK,START*00\r\n")
        line.write(b"hello")
        conn.settimeout(5.0)
        assert conn.recv(100) == b"hello"
        line.streaming = True
        conn.close()   # the device goes away
        assert _wait(lambda: driver.losses and driver.reopens == 1), (driver.losses, driver.reopens)
        conn2, _ = server.accept()
        conn2.settimeout(5.0)
        want = ascii_frame("CMD,RATE,10") + ascii_frame("CMD,START")
        got = b""
        while len(got) < len(want):
            got += conn2.recv(100)
        assert got == want   # the stream restarted with exactly the driver's commands
        conn2.close()
    finally:
        line.close()
    assert line.thread is None
    with pytest.raises(LineClosed):
        line.write(b"x")


def test_a_quiet_stream_is_reported_only_while_streaming(server) -> None:  # type: ignore[no-untyped-def]
    driver = Driver()
    line = _reader(server, driver)
    line.open()
    try:
        conn, _ = server.accept()
        time.sleep(0.5)   # not streaming: quiet is no fault
        assert driver.silences == []
        line.streaming = True
        line.quiet.heard(time.monotonic())
        assert _wait(lambda: len(driver.silences) >= 1)
        quiet, limit = driver.silences[0]
        assert limit == 0.3 and quiet > limit
        # bytes keep a stream alive
        line.streaming = False
        driver.silences.clear()
        line.streaming = True
        line.quiet.heard(time.monotonic())
        for _ in range(10):
            conn.sendall(b"x")
            time.sleep(0.1)
        assert driver.silences == []
        conn.close()
    finally:
        line.close()
