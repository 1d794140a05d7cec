"""How long a serial line has been quiet, counting only time the reader was awake.

A reader thread polls its line every few tens of milliseconds. When the whole process is
paused (a loaded machine's scheduler, a long collection on another thread holding the
interpreter) the reader sees a long gap between two polls; the device may have sent all
along and its bytes wait in the OS buffer. Such a gap is our pause, not the device's
silence, so each poll adds at most `max_gap_s` to the quiet time.
"""

from __future__ import annotations

#: the most one poll of the reader may add to the quiet time: five 20 ms read timeouts
MAX_GAP_S = 0.1


class QuietTimer:
    """Quiet time of a line: reset when it is heard, advanced at each poll."""

    def __init__(self, now: float, max_gap_s: float = MAX_GAP_S) -> None:
        if not max_gap_s > 0:
            raise ValueError("max_gap_s must be positive")
        self.max_gap_s = max_gap_s
        self._prev = now
        self._quiet = 0.0

    def heard(self, now: float) -> None:
        """The line delivered what it should (a byte, a valid frame)."""
        self._prev = now
        self._quiet = 0.0

    def poll(self, now: float) -> float:
        """The reader looked at the line and found nothing: the quiet time so far, s."""
        self._quiet += min(max(0.0, now - self._prev), self.max_gap_s)
        self._prev = now
        return self._quiet

    @property
    def quiet_s(self) -> float:
        return self._quiet
