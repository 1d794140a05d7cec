"""The probe driver: a serial line (device path or any pyserial URL) carrying the frames
a `ProbeProfile` describes. A reader thread parses chunks into `Sample`s, counts
checksum errors and lost frames, and reopens a line that went silent or away (the line
itself, its thread and its reopening: `drivers.serial_reader`, shared with the reference).

Faults found by the reader thread are raised in the caller's thread by `check()` and
`collect()`; samples already received stay in `samples` (or in the exception's
`samples`), never dropped.
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from collections.abc import Callable

import serial

from drivers.errors import (
    ProbeDisconnected,
    ProbeError,
    ProbeNak,
    ProbeNoReply,
    ProbeSilent,
)
from drivers.framing import ParsedData, ParseResult, StreamParser, ascii_frame
from drivers.identifiers import RULE, identifier_problem
from drivers.numeric import is_whole
from drivers.profiles import ProbeProfile
from drivers.serial_reader import LineClosed, LineHooks, SerialLineReader
from drivers.types import ProbeIdentity, ProbeStats, Sample

SEQ_MOD = 1 << 32
RATE_RANGE = (1, 1000)   # $CMD,RATE,<hz>: what the protocol allows
# Longest a command waits for its reply behind frames of a stream nobody here started (a
# client killed mid-stream left the probe streaming): the frames must drain first.
STALE_STREAM_MAX_S = 10.0


class Probe:
    """An inclinometer probe on a serial line, described by a profile."""

    def __init__(self, profile: ProbeProfile, port: str | None = None) -> None:
        self.profile = profile
        self.port = port or profile.port
        self.samples: queue.Queue[Sample] = queue.Queue()
        self.callbacks: list[Callable[[Sample], None]] = []
        # Called from the reader thread when it notices a fault (the same exception that
        # check() will raise), so a consumer reading `samples` directly hears at once.
        self.fault_callbacks: list[Callable[[ProbeError], None]] = []
        self.stats = ProbeStats()
        self.rate_hz = profile.rate_hz
        self._parser = StreamParser(binary=profile.framing == "binary",
                                    max_line=profile.max_line)
        self._replies: queue.Queue[str] = queue.Queue()
        self._fault: ProbeError | None = None
        self._fault_lock = threading.Lock()
        # no byte at all while streaming: silent (any byte ends a quiet spell)
        self._line = SerialLineReader(
            self.port, profile, "probe",
            LineHooks(chunk=self._chunk, silent=self._silent, lost=self._lost,
                      reopened=self._reopened, restart=self._restart,
                      silence_limit_s=self.silence_limit_s),
            heard_on_bytes=True, gather_s=0.002)   # let a few frames gather: fewer reads
        self._last_data_rx = 0.0   # when the reader last parsed a data frame
        idx = {name: i for i, name in enumerate(profile.fields)}
        self._order = [idx[k] for k in ("mx", "my", "mz", "ax", "ay", "az", "temp_c")]

    # --- connection ----------------------------------------------------------------
    @property
    def _thread(self) -> threading.Thread | None:
        return self._line.thread   # bench/bench_probe_throughput.py reads its CPU time

    def open(self) -> Probe:
        """Open the line and start the reader thread."""
        try:
            self._line.open()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise ProbeDisconnected(f"probe: cannot open {self.port} ({exc})") from None
        return self

    def close(self) -> None:
        """Stop the reader thread and close the line (samples stay in `samples`)."""
        self._line.close()

    def __enter__(self) -> Probe:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- commands ------------------------------------------------------------------
    def _send(self, body: str) -> None:
        try:
            self._line.write(ascii_frame(body))
        except LineClosed:
            raise ProbeDisconnected(f"probe: line {self.port} is not open") from None
        except (serial.SerialException, OSError) as exc:
            raise ProbeDisconnected(f"probe: cannot write to {self.port} ({exc})") from None

    def command(self, body: str, expect: str) -> str:
        """Send `$body*HH` and return the reply starting with `expect`, or raise."""
        self.check()
        while True:   # forget replies nobody waited for
            try:
                self._replies.get_nowait()
            except queue.Empty:
                break
        self._send(body)
        sent = time.monotonic()
        deadline = sent + self.profile.timeout_s
        stale_stop_sent = False
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise ProbeNoReply(f"probe: no reply to ${body} within "
                                   f"{self.profile.timeout_s:g} s on {self.port}")
            try:
                reply = self._replies.get(timeout=min(left, 0.05))
            except queue.Empty:
                self.check()
                if not self._line.streaming and self._last_data_rx > sent:
                    # Frames of a stream nobody here started: our reply is queued behind
                    # them. Stop that stream, and wait while its frames keep draining.
                    if not stale_stop_sent:
                        self._send("CMD,STOP")
                        stale_stop_sent = True
                    deadline = min(sent + STALE_STREAM_MAX_S,
                                   max(deadline, self._last_data_rx + self.profile.timeout_s))
                continue
            if reply.startswith("NAK"):
                reason = reply.partition(",")[2]
                raise ProbeNak(f"probe: ${body} rejected: {reason or 'no reason given'}",
                               reason)
            if reply.startswith(expect):
                return reply

    def identify(self) -> ProbeIdentity:
        """Ask the probe who it is ($CMD,ID)."""
        reply = self.command("CMD,ID", "ID,")
        parts = reply.split(",")
        if len(parts) != 4:
            raise ProbeNak(f"probe: malformed ID reply {reply!r}", "malformed reply")
        for name, value in zip(("model", "serial", "firmware"), parts[1:], strict=True):
            problem = identifier_problem(value)  # it goes into files: no line breaks, no commas
            if problem is not None:
                raise ProbeNak(f"probe: ID reply {reply!r}: {name} {value!r} is not an "
                               f"identifier ({problem}); expected {RULE}", "malformed reply")
        return ProbeIdentity(model=parts[1], serial=parts[2], firmware=parts[3])

    def set_rate(self, hz: int) -> None:
        """Set the data rate, frames per second (1 to 1000)."""
        lo, hi = RATE_RANGE
        if not is_whole(hz):
            raise ProbeNak(f"probe: rate {hz!r} is not a whole number of Hz (expected "
                           f"{lo}..{hi})", "rate not a number")
        if not lo <= hz <= hi:
            raise ProbeNak(f"probe: rate {hz!r} outside {lo}..{hi} Hz", "rate out of range")
        self.command(f"CMD,RATE,{hz}", f"ACK,RATE,{hz}")
        self.rate_hz = hz

    def start(self) -> None:
        """Start the data stream."""
        self.command("CMD,START", "ACK,START")
        self._line.quiet.heard(time.monotonic())
        self._line.streaming = True

    def stop(self) -> None:
        """Stop the data stream."""
        self._line.streaming = False
        self.command("CMD,STOP", "ACK,STOP")

    # --- faults --------------------------------------------------------------------
    def _set_fault(self, fault: ProbeError) -> None:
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
                timeout: float | None = None) -> list[Sample]:
        """Take `n` samples, or all that arrive within `duration` s; raise on a fault with
        the samples taken so far in the exception's `samples`."""
        if n is None and duration is None:
            raise ValueError("collect: give n or duration")
        out: list[Sample] = []
        t0 = time.monotonic()
        stop_at = t0 + duration if duration is not None else None
        limit = t0 + (timeout if timeout is not None else
                      (duration or 0) + max(1.0, 2 * self.profile.silence_timeout_s)
                      + (n or 0) / max(self.rate_hz, 1))
        while True:
            now = time.monotonic()
            if (n is not None and len(out) >= n) or (stop_at is not None and now >= stop_at):
                return out
            try:
                self.check()
            except ProbeError as exc:
                exc.samples = out + exc.samples
                raise
            if now > limit:
                raise ProbeSilent(f"probe: only {len(out)} samples in {now - t0:.2f} s",
                                  out)
            wait = 0.05 if stop_at is None else max(0.0, min(0.05, stop_at - now))
            try:
                out.append(self.samples.get(timeout=wait))
            except queue.Empty:
                pass

    # --- the reader thread (its hooks) ----------------------------------------------
    def _chunk(self, chunk: bytes, host_time: float) -> None:
        self.stats.bytes_read += len(chunk)
        self._handle(self._parser.feed(chunk), host_time)

    def _silent(self, quiet: float, limit: float) -> None:
        """A silent line: the fault, and the line closed for the reader to reopen."""
        self._set_fault(ProbeSilent(
            f"probe: no data on {self.port} for {quiet:.2f} s (limit {limit:g} s)"))
        self._line.close_port()
        self._parser.reset()

    def _lost(self, why: str) -> None:
        self._set_fault(ProbeDisconnected(f"probe: line {self.port} lost ({why})"))
        self._parser.reset()

    def _reopened(self) -> None:
        self.stats.reconnects += 1

    def _restart(self) -> list[str]:
        return [f"CMD,RATE,{self.rate_hz}", "CMD,START"]

    def silence_limit_s(self) -> float:
        """How long a stream may go without a byte before the probe is silent: the profile's
        timeout, or two frame periods at a rate too low for it (1 Hz while soaking)."""
        return max(self.profile.silence_timeout_s, 2.0 / max(self.rate_hz, 1))

    def _handle(self, res: ParseResult, host_time: float) -> None:
        st = self.stats
        st.checksum_errors += res.checksum_errors
        st.garbage_bytes += res.garbage_bytes
        st.bad_values += res.bad_values
        for msg in res.messages:
            self._replies.put(msg)
        if not res.data:
            return
        self._last_data_rx = time.monotonic()
        pmag, pacc = self.profile.mag_factor, self.profile.acc_factor
        o = self._order
        put = self.samples.put
        for d in res.data:
            self._count_seq(d)
            v = d.values
            s = Sample(host_time, d.seq, d.t_ms,
                       (v[o[0]] * pmag, v[o[1]] * pmag, v[o[2]] * pmag),
                       (v[o[3]] * pacc, v[o[4]] * pacc, v[o[5]] * pacc), v[o[6]])
            put(s)
            for cb in self.callbacks:
                cb(s)
        st.frames += len(res.data)

    def _count_seq(self, d: ParsedData) -> None:
        st = self.stats
        if st.last_seq is not None:
            gap = (d.seq - st.last_seq - 1) % SEQ_MOD
            if gap < SEQ_MOD // 2:           # a jump backwards is a probe restart, not loss
                st.lost_frames += gap
        st.last_seq = d.seq
