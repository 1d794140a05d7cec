"""The device end of a simulated ASCII serial line: a pty behind a stable link path, a
thread that answers `$CMD,...` commands and streams frames on the World clock, and a line
paced at the profile's baud rate (8N1: 10 bits a byte), so a frame rate the line cannot
carry backs up and overruns as a real UART would.

The probe and the reference magnetometer simulators share it; each says what its frames
are (`_emit_due`) and who it is (`_identity`).
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import shutil
import tempfile
import threading
import time
import weakref
from pathlib import Path
from typing import Self

from drivers.framing import StreamParser, ascii_frame
from drivers.sim.pty_pair import open_pty
from drivers.sim.world import World

#: bytes queued for the line beyond which a new frame is lost (a full UART buffer)
OUT_BUFFER_BYTES = 16384
#: most bytes the line's token bucket may save up (a burst after a stall)
BUCKET_BYTES = 4096.0


class PtyLineServer:
    """A simulated device on a pty: command replies, a paced stream, faults by name."""

    #: the RATE command's range (Hz): each device's driver says what its protocol allows
    rate_range: tuple[int, int]

    def __init__(self, world: World, baud: int, max_line: int, rate_hz: int, *,
                 name: str, link_dir: str | None = None) -> None:
        self.world = world
        self.baud = baud
        self.rate_hz = rate_hz
        self.name = name
        self.faults: dict[str, float] = {}
        self.error: BaseException | None = None   # what stopped the stream, if anything
        self.frames_sent = 0
        self.bytes_sent = 0
        self.commands: list[str] = []
        self._own_dir = link_dir is None
        self._dir = Path(link_dir or tempfile.mkdtemp(prefix=f"magbench-{name}-"))
        self.path = str(self._dir / name)
        if self._own_dir:   # removed by stop(), or at exit if nobody called it
            self._cleanup = weakref.finalize(self, shutil.rmtree, str(self._dir), True)
        self._lock = threading.Lock()
        self._master = -1
        self._slave = -1
        self._wake_r, self._wake_w = os.pipe()
        self._running = False
        self._streaming = False
        self._seq = 0
        self._stream_t0 = 0.0
        self._due = 0
        self._out = bytearray()
        self._parser = StreamParser(binary=False, max_line=max_line)
        self._thread: threading.Thread | None = None
        self._bucket_t = time.monotonic()
        self._bucket = 0.0

    # --- what a device says ------------------------------------------------------------
    def _identity(self) -> str:
        """The body of the reply to $CMD,ID (e.g. 'ID,MB-3,SIM0001,1.2.0')."""
        raise NotImplementedError

    def _emit_due(self) -> None:
        """Queue the frames due by now on the world clock (called under the lock)."""
        raise NotImplementedError

    # --- life cycle ----------------------------------------------------------------
    def start(self) -> Self:
        """Create the pty and start answering."""
        self._plug()
        self._running = True
        self._thread = threading.Thread(target=self._run, name=f"{self.name}-sim",
                                        daemon=True)
        self._thread.start()
        return self

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stop(self) -> None:
        """Stop the thread, close the pty and remove the link."""
        self._running = False
        with contextlib.suppress(OSError):
            os.write(self._wake_w, b"x")
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        self._unplug()
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)
        if self._own_dir:
            self._cleanup()

    def _plug(self) -> None:
        master, slave, slave_path = open_pty()
        os.set_blocking(master, False)
        tmp = self.path + ".new"
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        os.symlink(slave_path, tmp)
        os.replace(tmp, self.path)
        with self._lock:
            self._master, self._slave = master, slave
            self._out.clear()
            self._parser.reset()

    def _unplug(self) -> None:
        with self._lock:
            for fd in (self._master, self._slave):
                if fd >= 0:
                    with contextlib.suppress(OSError):
                        os.close(fd)
            self._master = self._slave = -1
            self._streaming = False
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)

    # --- the loop ------------------------------------------------------------------
    def _run(self) -> None:
        while self._running:
            master = self._master
            wait = 0.05
            if self._streaming:
                next_t = self._stream_t0 + self._due / self.rate_hz
                wait = max(0.0, min(wait, self.world.real_delay(next_t - self.world.now())))
            if self._out:
                wait = min(wait, 0.002)
            rlist = [self._wake_r] + ([master] if master >= 0 else [])
            try:
                ready, _, _ = select.select(rlist, [], [], wait)
            except (OSError, ValueError):
                continue
            if self._wake_r in ready:
                with contextlib.suppress(OSError):
                    os.read(self._wake_r, 64)
            with self._lock:   # an unplug from another thread closes fds under this lock
                if master != self._master:
                    continue
                if master >= 0 and master in ready:
                    self._read_commands(master)
                if self._streaming:
                    try:
                        self._emit_due()
                    except Exception as exc:  # a broken source stops the stream, visibly
                        self.error = exc
                        self._streaming = False
                self._flush()

    def _read_commands(self, master: int) -> None:
        try:
            data = os.read(master, 4096)
        except OSError:
            return
        res = self._parser.feed(data)
        for _ in range(res.checksum_errors):
            self._reply("NAK,CHECKSUM")
        if res.garbage_bytes:
            self._reply("NAK,SYNTAX")
        for msg in res.messages:
            self._command(msg)

    def _reply(self, body: str) -> None:
        if "silence" not in self.faults:
            self._out += ascii_frame(body)

    def _command(self, msg: str) -> None:
        self.commands.append(msg)
        parts = msg.split(",")
        if parts[0] != "CMD" or len(parts) < 2:
            self._reply("NAK,UNKNOWN")
            return
        cmd = parts[1]
        lo, hi = self.rate_range
        if cmd == "ID" and len(parts) == 2:
            self._reply(self._identity())
        elif cmd == "RATE" and len(parts) == 3 and parts[2].isascii() \
                and parts[2].isdigit() and lo <= int(parts[2]) <= hi:
            self.rate_hz = int(parts[2])
            if self._streaming:
                self._restart_clock()
            self._reply(f"ACK,RATE,{self.rate_hz}")
        elif cmd == "RATE":
            self._reply("NAK,RATE")
        elif cmd == "START" and len(parts) == 2:
            self._reply("ACK,START")
            self._streaming = True
            self._restart_clock()
        elif cmd == "STOP" and len(parts) == 2:
            self._streaming = False
            self._reply("ACK,STOP")
        else:
            self._reply("NAK,UNKNOWN")

    def _restart_clock(self) -> None:
        self._stream_t0 = self.world.now()
        self._due = 0

    def _queue(self, frame: bytes) -> bool:
        """Queue a frame for the line; False when the line's buffer is full (it is lost)."""
        if len(self._out) > OUT_BUFFER_BYTES:
            return False
        self._out += frame
        self.frames_sent += 1
        return True

    def _flush(self) -> None:
        if not self._out or self._master < 0:
            return
        now = time.monotonic()
        self._bucket = min(self._bucket + (now - self._bucket_t) * self.baud / 10.0,
                           BUCKET_BYTES)
        self._bucket_t = now
        n = min(len(self._out), int(self._bucket))
        if n <= 0:
            return
        try:
            written = os.write(self._master, self._out[:n])
        except BlockingIOError:
            return
        except OSError as exc:
            if exc.errno in (errno.EIO, errno.EBADF):
                return
            raise
        del self._out[:written]
        self._bucket -= written
        self.bytes_sent += written
