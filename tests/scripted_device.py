"""A device on a pty that expects exact bytes and answers with scripted bytes, in the
style of PyMeasure's expected_protocol: the test lists every exchange."""

from __future__ import annotations

import os
import select
import threading
import time
import tty


class ScriptedDevice:
    """Plays (expected request, reply) pairs on the master side of a pty."""

    def __init__(self, pairs: list[tuple[bytes, bytes]]) -> None:
        self.pairs = pairs
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.path = os.ttyname(self._slave)
        self.received: list[bytes] = []
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _read_exactly(self, n: int, timeout: float = 3.0) -> bytes:
        buf = b""
        end = time.monotonic() + timeout
        while len(buf) < n and time.monotonic() < end:
            r, _, _ = select.select([self.master], [], [], 0.05)
            if r:
                buf += os.read(self.master, n - len(buf))
        return buf

    def _run(self) -> None:
        for expected, reply in self.pairs:
            got = self._read_exactly(len(expected))
            self.received.append(got)
            if got != expected:
                self.error = f"expected {expected!r}, got {got!r}"
                return
            if reply:
                os.write(self.master, reply)

    def __enter__(self) -> ScriptedDevice:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._thread.join(timeout=5)
        os.close(self.master)
        os.close(self._slave)
        assert self.error is None, self.error
        assert len(self.received) == len(self.pairs), "not every exchange took place"
