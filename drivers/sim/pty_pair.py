"""Pseudo-terminals for the simulators: a single pty whose master the simulator drives,
and a null-modem pair of ptys (two slave paths wired together) for Modbus RTU."""

from __future__ import annotations

import contextlib
import os
import select
import threading
import tty


def open_pty() -> tuple[int, int, str]:
    """A raw pty: (master fd, slave fd, slave path)."""
    master, slave = os.openpty()
    tty.setraw(slave)
    return master, slave, os.ttyname(slave)


class NullModem:
    """Two ptys whose slaves are wired together by a copying thread, like
    `socat PTY PTY`: open `path_a` on one side and `path_b` on the other."""

    def __init__(self) -> None:
        self._ma, self._sa, self.path_a = open_pty()
        self._mb, self._sb, self.path_b = open_pty()
        self._wake_r, self._wake_w = os.pipe()
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="null-modem", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        peer = {self._ma: self._mb, self._mb: self._ma}
        while not self._stop:
            ready, _, _ = select.select([self._ma, self._mb, self._wake_r], [], [], 0.5)
            for fd in ready:
                if fd == self._wake_r:
                    return
                try:
                    data = os.read(fd, 65536)
                except OSError:
                    continue
                if data:
                    os.write(peer[fd], data)

    def close(self) -> None:
        """Stop copying and close every descriptor."""
        self._stop = True
        os.write(self._wake_w, b"x")
        self._thread.join(timeout=2)
        for fd in (self._ma, self._sa, self._mb, self._sb, self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)
