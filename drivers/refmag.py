"""The reference magnetometer driver: a fixed fluxgate near the bench on a serial line
(device path or any pyserial URL) streaming `$REF,<seq>,<utc_ms>,<bx>,<by>,<bz>,<temp_c>*HH`
frames (XOR checksum, CR LF), as a `RefmagProfile` describes.

A reader thread parses chunks into `RefSample`s (field in nT in the reference's own axes,
north/east/down; its own UTC clock), counts checksum errors, garbage, out-of-range frames
and lost frames, and reopens a line that went away (the line, its thread and its
reopening: `drivers.serial_reader`, shared with the probe). Every number of a frame is
checked where it enters: a frame whose seq, clock, field or temperature is outside its
range is counted and dropped, never handed on.

While streaming, no valid frame for the profile's silence timeout is a fault, typed by
what came instead: nothing (`RefmagSilent`), frames with bad checksums (`RefmagChecksum`),
frames out of range (`RefmagOutOfRange`), bytes that are no frame (`RefmagGarbage`). As
with the probe, faults are raised in the caller's thread by `check()` and `collect()`, and
samples already received are never dropped.
"""

from __future__ import annotations

import contextlib
import math
import queue
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import serial

from drivers.errors import DriverError
from drivers.framing import StreamParser, ascii_frame
from drivers.identifiers import RULE, identifier_problem
from drivers.numeric import is_whole
from drivers.profiles import RefmagProfile
from drivers.serial_reader import LineClosed, LineHooks, SerialLineReader

SEQ_MOD = 1 << 32
# A reference clock outside 2000-01-01 .. 2100-01-01 UTC is not a clock that was set.
MIN_UTC_MS = 946_684_800_000
MAX_UTC_MS = 4_102_444_800_000
RATE_RANGE = (1, 100)   # $CMD,RATE,<hz>: what the protocol allows
# A decimal number as a reference writes it; float() would also take '1_000', ' 1', 'nan'.
NUMBER = re.compile(r"-?[0-9]+(\.[0-9]+)?([eE][-+]?[0-9]+)?")


# --- faults --------------------------------------------------------------------------


class RefmagError(DriverError):
    """A reference magnetometer failure; `samples` holds whatever was received before it."""

    def __init__(self, message: str, samples: list[RefSample] | None = None) -> None:
        self.samples: list[RefSample] = list(samples or [])
        super().__init__(message)


class RefmagSilent(RefmagError):
    """The reference sent nothing for longer than the profile's silence timeout."""


class RefmagGarbage(RefmagError):
    """The reference sent bytes, but no frame, for longer than the silence timeout."""


class RefmagChecksum(RefmagError):
    """The reference's frames all failed their checksum for longer than the silence timeout."""


class RefmagOutOfRange(RefmagError):
    """The reference's frames were all out of range (field, temperature, clock) for longer
    than the silence timeout."""


class RefmagDisconnected(RefmagError):
    """The serial line went away (unplugged adapter, closed pty)."""


class RefmagNoReply(RefmagError):
    """The reference did not reply to a command within the profile's timeout."""


class RefmagNak(RefmagError):
    """The reference rejected a command with $NAK (or gave a malformed reply)."""

    def __init__(self, message: str, reason: str) -> None:
        self.reason = reason
        super().__init__(message)


# --- values --------------------------------------------------------------------------


@dataclass(frozen=True)
class RefSample:
    """One reference frame: host arrival time (s, time.time()), seq, the reference's own
    clock (UTC ms), field nT in its own axes (north, east, down), sensor temperature."""

    host_time: float
    seq: int
    utc_ms: int
    field_nt: tuple[float, float, float]
    temp_c: float


@dataclass(frozen=True)
class RefIdentity:
    """What the reference says it is in reply to $CMD,ID."""

    model: str
    serial: str
    firmware: str


@dataclass
class RefStats:
    """Counters kept by the reader thread."""

    frames: int = 0
    checksum_errors: int = 0
    garbage_bytes: int = 0
    malformed: int = 0      # intact (checksum good) REF frames that do not parse
    out_of_range: int = 0   # intact frames with a number outside its range
    lost_frames: int = 0    # seq gaps (frames dropped here count too)
    reconnects: int = 0
    bytes_read: int = 0
    garbage_chunks: int = 0  # reads that held garbage (to weigh garbage against frames)
    last_seq: int | None = None


def parse_ref_body(body: str, profile: RefmagProfile
                   ) -> tuple[int, int, tuple[float, float, float], float] | str:
    """Check a frame body `REF,seq,utc_ms,bx,by,bz,temp_c` (checksum already good).

    Returns (seq, utc_ms, field, temp_c), or 'malformed' / 'out_of_range'."""
    parts = body.split(",")
    if len(parts) != 7 or parts[0] != "REF":
        return "malformed"
    seq_s, utc_s = parts[1], parts[2]
    if not (seq_s.isdigit() and utc_s.isdigit() and seq_s.isascii() and utc_s.isascii()):
        return "malformed"
    if len(seq_s) > 10 or len(utc_s) > 13:   # before int(): no huge numbers parsed
        return "out_of_range"
    if not all(NUMBER.fullmatch(x) for x in parts[3:]):
        return "malformed"
    values = [float(x) for x in parts[3:]]
    seq, utc_ms = int(seq_s), int(utc_s)
    bx, by, bz, temp = values
    lim = profile.max_field_nt
    if not (seq < SEQ_MOD and MIN_UTC_MS <= utc_ms <= MAX_UTC_MS
            and all(math.isfinite(v) for v in values)
            and abs(bx) <= lim and abs(by) <= lim and abs(bz) <= lim
            and profile.min_temp_c <= temp <= profile.max_temp_c):
        return "out_of_range"
    return seq, utc_ms, (bx, by, bz), temp


class Refmag:
    """A reference magnetometer on a serial line, described by a profile."""

    def __init__(self, profile: RefmagProfile, port: str | None = None) -> None:
        self.profile = profile
        self.port = port or profile.port
        self.samples: queue.Queue[RefSample] = queue.Queue()
        self.callbacks: list[Callable[[RefSample], None]] = []
        self.fault_callbacks: list[Callable[[RefmagError], None]] = []
        self.stats = RefStats()
        self.rate_hz = profile.rate_hz
        self._parser = StreamParser(max_line=profile.max_line)
        self._replies: queue.Queue[str] = queue.Queue()
        self._fault: RefmagError | None = None
        self._fault_lock = threading.Lock()
        # quiet: since the last valid frame (or start), whatever bytes came instead
        self._line = SerialLineReader(
            self.port, profile, "refmag",
            LineHooks(chunk=self._handle, silent=self._silent, lost=self._lost,
                      reopened=self._reopened, restart=self._restart,
                      silence_limit_s=self.silence_limit_s),
            heard_on_bytes=False)
        self._since_good = RefStats()        # what came instead of a valid frame

    # --- connection ----------------------------------------------------------------
    def open(self) -> Refmag:
        """Open the line and start the reader thread."""
        try:
            self._line.open()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise RefmagDisconnected(f"refmag: cannot open {self.port} ({exc})") from None
        return self

    def close(self) -> None:
        """Stop the reader thread and close the line (samples stay in `samples`)."""
        self._line.close()

    def __enter__(self) -> Refmag:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- commands ------------------------------------------------------------------
    def _send(self, body: str) -> None:
        try:
            self._line.write(ascii_frame(body))
        except LineClosed:
            raise RefmagDisconnected(f"refmag: line {self.port} is not open") from None
        except (serial.SerialException, OSError) as exc:
            raise RefmagDisconnected(f"refmag: cannot write to {self.port} ({exc})") from None

    def command(self, body: str, expect: str) -> str:
        """Send `$body*HH` and return the reply starting with `expect`, or raise."""
        self.check()
        while True:   # forget replies nobody waited for
            try:
                self._replies.get_nowait()
            except queue.Empty:
                break
        self._send(body)
        deadline = time.monotonic() + self.profile.timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise RefmagNoReply(f"refmag: no reply to ${body} within "
                                    f"{self.profile.timeout_s:g} s on {self.port}")
            try:
                reply = self._replies.get(timeout=min(left, 0.05))
            except queue.Empty:
                self.check()
                continue
            if reply.startswith("NAK"):
                reason = reply.partition(",")[2]
                raise RefmagNak(f"refmag: ${body} rejected: {reason or 'no reason given'}",
                                reason)
            if reply.startswith(expect):
                return reply

    def identify(self) -> RefIdentity:
        """Ask the reference who it is ($CMD,ID)."""
        reply = self.command("CMD,ID", "ID,")
        parts = reply.split(",")
        if len(parts) != 4:
            raise RefmagNak(f"refmag: malformed ID reply {reply!r}", "malformed reply")
        for name, value in zip(("model", "serial", "firmware"), parts[1:], strict=True):
            problem = identifier_problem(value)
            if problem is not None:
                raise RefmagNak(f"refmag: ID reply {reply!r}: {name} {value!r} is not an "
                                f"identifier ({problem}); expected {RULE}", "malformed reply")
        return RefIdentity(model=parts[1], serial=parts[2], firmware=parts[3])

    def set_rate(self, hz: int) -> None:
        """Set the data rate, frames per second (1 to 100)."""
        lo, hi = RATE_RANGE
        if not is_whole(hz):
            raise RefmagNak(f"refmag: rate {hz!r} is not a whole number of Hz (expected "
                            f"{lo}..{hi})", "rate not a number")
        if not lo <= hz <= hi:
            raise RefmagNak(f"refmag: rate {hz!r} outside {lo}..{hi} Hz", "rate out of range")
        self.command(f"CMD,RATE,{hz}", f"ACK,RATE,{hz}")
        self.rate_hz = hz

    def start(self) -> None:
        """Start the data stream."""
        self._since_good = RefStats()   # before: frames may come with the ACK
        self._line.quiet.heard(time.monotonic())
        self.command("CMD,START", "ACK,START")
        self._line.streaming = True

    def stop(self) -> None:
        """Stop the data stream."""
        self._line.streaming = False
        self.command("CMD,STOP", "ACK,STOP")

    # --- faults --------------------------------------------------------------------
    def _set_fault(self, fault: RefmagError) -> None:
        with self._fault_lock:
            if self._fault is None:
                self._fault = fault
        for cb in self.fault_callbacks:
            with contextlib.suppress(Exception):   # a consumer's bug must not kill the reader
                cb(fault)

    def check(self) -> None:
        """Raise (once) the fault the reader thread noticed, if any."""
        with self._fault_lock:
            fault, self._fault = self._fault, None
        if fault is not None:
            raise fault

    def collect(self, n: int | None = None, duration: float | None = None,
                timeout: float | None = None) -> list[RefSample]:
        """Take `n` samples, or all that arrive within `duration` s; raise on a fault with
        the samples taken so far in the exception's `samples`."""
        if n is None and duration is None:
            raise ValueError("collect: give n or duration")
        out: list[RefSample] = []
        t0 = time.monotonic()
        stop_at = t0 + duration if duration is not None else None
        limit = t0 + (timeout if timeout is not None else
                      (duration or 0) + max(1.0, 2 * self.silence_limit_s())
                      + (n or 0) / max(self.rate_hz, 1))
        while True:
            now = time.monotonic()
            if (n is not None and len(out) >= n) or (stop_at is not None and now >= stop_at):
                return out
            try:
                self.check()
            except RefmagError as exc:
                exc.samples = out + exc.samples
                raise
            if now > limit:
                raise RefmagSilent(f"refmag: only {len(out)} samples in {now - t0:.2f} s",
                                   out)
            wait = 0.05 if stop_at is None else max(0.0, min(0.05, stop_at - now))
            try:
                out.append(self.samples.get(timeout=wait))
            except queue.Empty:
                pass

    def silence_limit_s(self) -> float:
        """How long a stream may go without a valid frame: the profile's timeout, or two
        frame periods at a rate too low for it."""
        return max(self.profile.silence_timeout_s, 2.0 / max(self.rate_hz, 1))

    # --- the reader thread (its hooks) ----------------------------------------------
    def _silent(self, quiet: float, limit: float) -> None:
        self._set_fault(self._no_frames_fault(quiet, limit))
        self._since_good = RefStats()
        self._line.quiet.heard(time.monotonic())   # one fault per silent spell, not per read

    def _lost(self, why: str) -> None:
        self._set_fault(RefmagDisconnected(f"refmag: line {self.port} lost ({why})"))
        self._parser.reset()

    def _reopened(self) -> None:
        self.stats.reconnects += 1

    def _restart(self) -> list[str]:
        return [f"CMD,RATE,{self.rate_hz}", "CMD,START"]

    def _no_frames_fault(self, quiet_s: float, limit: float) -> RefmagError:
        """The fault for a stream without a valid frame: typed by what came instead."""
        s = self._since_good
        what = f"no valid frame on {self.port} for {quiet_s:.2f} s (limit {limit:g} s)"
        # What came most often names the fault: a spell of garbage may hold a stray frame
        # that fails its checksum, and the other way round.
        causes = [(s.out_of_range, 2), (s.checksum_errors, 1), (s.malformed + s.garbage_chunks, 0)]
        count, kind = max(causes)
        if count and kind == 2:
            return RefmagOutOfRange(f"refmag: {what}: {s.out_of_range} frames out of range")
        if count and kind == 1:
            return RefmagChecksum(f"refmag: {what}: {s.checksum_errors} bad checksums")
        if count:
            return RefmagGarbage(f"refmag: {what}: {s.garbage_bytes} bytes of garbage, "
                                 f"{s.malformed} malformed frames")
        return RefmagSilent(f"refmag: {what}: nothing received")

    def _handle(self, chunk: bytes, host_time: float) -> None:
        self.stats.bytes_read += len(chunk)
        res = self._parser.feed(chunk)
        st, since = self.stats, self._since_good
        for counts in (st, since):
            counts.checksum_errors += res.checksum_errors
            counts.garbage_bytes += res.garbage_bytes
            counts.garbage_chunks += res.garbage_bytes > 0
        for msg in res.messages:
            if not msg.startswith("REF"):
                self._replies.put(msg)
                continue
            parsed = parse_ref_body(msg, self.profile)
            if isinstance(parsed, str):
                if parsed == "malformed":
                    st.malformed += 1
                    since.malformed += 1
                else:
                    st.out_of_range += 1
                    since.out_of_range += 1
                continue
            seq, utc_ms, field_nt, temp = parsed
            self._count_seq(seq)
            s = RefSample(host_time, seq, utc_ms, field_nt, temp)
            st.frames += 1
            self._since_good = since = RefStats()
            self._line.quiet.heard(time.monotonic())
            self.samples.put(s)
            for cb in self.callbacks:
                cb(s)

    def _count_seq(self, seq: int) -> None:
        st = self.stats
        if st.last_seq is not None:
            gap = (seq - st.last_seq - 1) % SEQ_MOD
            if gap < SEQ_MOD // 2:           # a jump backwards is a restart, not loss
                st.lost_frames += gap
        st.last_seq = seq
