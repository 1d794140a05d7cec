"""A simulated inclinometer probe on a pseudo-terminal: answers $CMD,ID / RATE / START /
STOP and streams frames computed by an injected source at the world's actual attitude.

The line is paced at the profile's baud rate (8N1: 10 bits a byte), so a frame rate the
line cannot carry backs up and then overruns, as a real UART would.
"""

from __future__ import annotations

import contextlib
import errno
import inspect
import os
import random
import select
import shutil
import tempfile
import threading
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from drivers.framing import StreamParser, ascii_frame, binary_frame
from drivers.profiles import ProbeProfile, load_probe_profile, reference_profile
from drivers.sim.pty_pair import open_pty
from drivers.sim.world import World

Vec3 = tuple[float, float, float]
# source(alpha_deg, theta_deg, phi_deg, t_s) -> (mag3 nT, acc3 m/s^2, temp_c); mag3 and acc3
# may be any indexable of three floats (a tuple, a numpy array).
Source = Callable[[float, float, float, float], tuple[Any, Any, float]]
# A source with a parameter named `probe_temp_c` is given the probe's true temperature
# (deg C, from the world's chamber) whenever a chamber simulator is attached to the world;
# any other source keeps reporting its own temperature.


class ThermalSource(Protocol):
    """source(alpha_deg, theta_deg, phi_deg, t_s, probe_temp_c=...) -> (mag3, acc3, temp_c)."""

    def __call__(self, alpha_deg: float, theta_deg: float, phi_deg: float, t: float, /, *,
                 probe_temp_c: float) -> tuple[Any, Any, float]: ...


PROBE_FAULTS = ("garbage", "bad_checksum", "drop", "silence", "unplug")

# Decimal places per field in ASCII frames: 0.1 nT, 1e-5 m/s^2, 0.01 degC.
DECIMALS = {"mx": 1, "my": 1, "mz": 1, "ax": 5, "ay": 5, "az": 5, "temp_c": 2}


@dataclass(frozen=True)
class ProbeIdentityData:
    """What the simulated probe answers to $CMD,ID."""

    model: str = "MB-3"
    serial: str = "SIM0001"
    firmware: str = "1.2.0"


def ideal_source(total_nt: float = 50000.0, dip_deg: float = 65.0,
                 g: float = 9.80665, temp_c: float = 25.0) -> Source:
    """A perfect triad pair: case-frame field and gravity, no errors (for tests and demos)."""
    import math

    def source(alpha_deg: float, theta_deg: float, phi_deg: float, t: float,
               probe_temp_c: float | None = None) -> tuple[Vec3, Vec3, float]:
        a, th, ph, d = (math.radians(x) for x in (alpha_deg, theta_deg, phi_deg, dip_deg))
        b0 = (total_nt * math.cos(d), 0.0, total_nt * math.sin(d))
        # v3 = Cz(phi) Cy(theta) Cz(alpha) v0 (docs/protocols.md frames, passive rotations)
        x = math.cos(a) * b0[0] + math.sin(a) * b0[1]
        y = -math.sin(a) * b0[0] + math.cos(a) * b0[1]
        z = b0[2]
        x, z = math.cos(th) * x - math.sin(th) * z, math.sin(th) * x + math.cos(th) * z
        x, y = math.cos(ph) * x + math.sin(ph) * y, -math.sin(ph) * x + math.cos(ph) * y
        gx = -g * math.sin(th) * math.cos(ph)
        gy = g * math.sin(th) * math.sin(ph)
        gz = g * math.cos(th)
        return (x, y, z), (gx, gy, gz), temp_c if probe_temp_c is None else probe_temp_c

    return source


class ProbeSimulator:
    """The probe end of a pty, reachable at a stable link path that survives a replug."""

    def __init__(self, source: Source | ThermalSource | None = None,
                 profile: ProbeProfile | None = None,
                 world: World | None = None, identity: ProbeIdentityData | None = None,
                 seed: int = 0, link_dir: str | None = None) -> None:
        if profile is None:
            profile = load_probe_profile(reference_profile("probe-ascii"))
        self.profile = profile
        self.source: Source | ThermalSource = source or ideal_source()
        self._thermal_for: tuple[object, bool] = (None, False)   # (source, takes temp)
        self.error: BaseException | None = None   # what stopped the stream, if anything
        self.world = world or World()
        self.identity = identity or ProbeIdentityData()
        self.rng = random.Random(seed)
        self.rate_hz = profile.rate_hz
        self.faults: dict[str, float] = {}
        self.frames_sent = 0
        self.frames_overrun = 0
        self.frames_dropped = 0      # by the injected "drop" fault
        self.frames_corrupted = 0    # by the injected "bad_checksum" fault
        self.bytes_sent = 0
        self.commands: list[str] = []
        self._own_dir = link_dir is None
        self._dir = Path(link_dir or tempfile.mkdtemp(prefix="magbench-probe-"))
        self.path = str(self._dir / "probe")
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
        self._parser = StreamParser(binary=False, max_line=profile.max_line)
        self._thread: threading.Thread | None = None
        self._bucket_t = time.monotonic()
        self._bucket = 0.0

    # --- life cycle ----------------------------------------------------------------
    def start(self) -> ProbeSimulator:
        """Create the pty and start answering."""
        self._plug()
        self._running = True
        self._thread = threading.Thread(target=self._run, name="probe-sim", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread, close the pty and remove the link."""
        self._running = False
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

    def __enter__(self) -> ProbeSimulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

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

    # --- faults --------------------------------------------------------------------
    def inject(self, fault: str, rate: float = 1.0) -> None:
        """Start a fault: garbage (bytes between frames), bad_checksum, drop (frames),
        silence (send nothing), unplug (close the pty). `rate` is the share of frames hit."""
        if fault not in PROBE_FAULTS:
            raise ValueError(f"unknown fault {fault!r}; expected one of {PROBE_FAULTS}")
        self.faults[fault] = rate
        if fault == "unplug":
            self._unplug()

    def clear(self, fault: str) -> None:
        """End a fault (replug the line after an unplug: same link path, new pty)."""
        self.faults.pop(fault, None)
        if fault == "unplug" and self._master < 0 and self._running:
            self._plug()
            os.write(self._wake_w, b"x")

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

    def _sample(self, t: float) -> tuple[Any, Any, float]:
        """The source's reading at world time t, given the probe's temperature if the world
        has a chamber and the source asks for it."""
        fn: Callable[..., tuple[Any, Any, float]] = self.source
        if self._thermal_for[0] is not fn:
            self._thermal_for = (fn, _takes_temperature(fn))
        temp = self.world.probe_temp_c(t) if self._thermal_for[1] else None
        if temp is None:
            return fn(*self.world.attitude(t), t)
        return fn(*self.world.attitude(t), t, probe_temp_c=temp)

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
        if "silence" in self.faults:
            return
        self._out += ascii_frame(body)

    def _command(self, msg: str) -> None:
        self.commands.append(msg)
        parts = msg.split(",")
        if parts[0] != "CMD" or len(parts) < 2:
            self._reply("NAK,UNKNOWN")
            return
        cmd = parts[1]
        if cmd == "ID" and len(parts) == 2:
            i = self.identity
            self._reply(f"ID,{i.model},{i.serial},{i.firmware}")
        elif cmd == "RATE" and len(parts) == 3 and parts[2].isdigit() \
                and 1 <= int(parts[2]) <= 1000:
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

    def _emit_due(self) -> None:
        now = self.world.now()
        n_due = int((now - self._stream_t0) * self.rate_hz) + 1 - self._due
        if n_due <= 0:
            return
        if n_due > self.rate_hz:          # the thread was starved: skip, do not burst
            self.frames_overrun += n_due - self.rate_hz
            self._seq += n_due - self.rate_hz
            self._due += n_due - self.rate_hz
            n_due = self.rate_hz
        p = self.profile
        mag_k, acc_k = 1.0 / p.mag_factor, 1.0 / p.acc_factor
        faults = self.faults
        for _ in range(n_due):
            t = self._stream_t0 + self._due / self.rate_hz
            self._due += 1
            seq = self._seq
            self._seq = (self._seq + 1) & 0xFFFFFFFF
            if "silence" in faults:
                continue
            if "drop" in faults and self.rng.random() < faults["drop"]:
                self.frames_dropped += 1
                continue
            mag, acc, temp = self._sample(t)
            named = {"mx": mag[0] * mag_k, "my": mag[1] * mag_k, "mz": mag[2] * mag_k,
                     "ax": acc[0] * acc_k, "ay": acc[1] * acc_k, "az": acc[2] * acc_k,
                     "temp_c": temp}
            t_ms = int(t * 1000.0)
            if p.framing == "ascii":
                body = f"MAG,{seq},{t_ms}," + ",".join(
                    f"{named[f]:.{DECIMALS[f]}f}" for f in p.fields)
                frame = ascii_frame(body)
            else:
                frame = binary_frame(seq, t_ms, [named[f] for f in p.fields])
            if "bad_checksum" in faults and self.rng.random() < faults["bad_checksum"]:
                # flip one bit of the seq field: a digit stays a digit (ASCII), and the
                # checksum or CRC no longer matches
                frame = frame[:5] + bytes([frame[5] ^ 0x01]) + frame[6:]
                self.frames_corrupted += 1
            if "garbage" in faults and self.rng.random() < faults["garbage"]:
                frame = bytes(self.rng.getrandbits(8) for _ in range(self.rng.randint(1, 40))) \
                    + frame
            if len(self._out) > 16384:      # UART buffer full: this frame is lost
                self.frames_overrun += 1
                continue
            self._out += frame
            self.frames_sent += 1

    def _flush(self) -> None:
        if not self._out or self._master < 0:
            return
        now = time.monotonic()
        bytes_per_s = self.profile.baud / 10.0
        self._bucket = min(self._bucket + (now - self._bucket_t) * bytes_per_s, 4096.0)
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


def _takes_temperature(fn: Callable[..., Any]) -> bool:
    """Whether `fn` has a parameter named probe_temp_c (by name, so that a source whose
    fifth parameter means something else is never handed a temperature)."""
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False
    p = params.get("probe_temp_c")
    return p is not None and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
