"""A simulated reference magnetometer on a pseudo-terminal: answers $CMD,ID / RATE / START /
STOP and streams `$REF,<seq>,<utc_ms>,<bx>,<by>,<bz>,<temp_c>*HH` frames on the World clock.

Its field is a steady main field plus the variation (drivers/sim/field_variation.py) plus
Gaussian sensor noise, reported in its own axes (`axes_ned`: where its x, y, z point, as
NED unit vectors). On a shared `World` the variation is the world's, so the simulated
probe on that world sees the same field at the same world time; on a world of its own it
is the config's. Its clock is the host's UTC plus a steady `clock_offset_s`
(a reference disciplined by GPS while the host's clock is off, or the other way round).
The line is paced at the profile's baud rate (8N1: 10 bits a byte), as the probe's.
"""

from __future__ import annotations

import contextlib
import errno
import os
import random
import select
import shutil
import tempfile
import threading
import time
import weakref
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drivers.framing import StreamParser, ascii_frame
from drivers.profiles import RefmagProfile, load_refmag_profile, reference_profile
from drivers.refmag import RATE_RANGE
from drivers.sim.field_variation import FieldVariation
from drivers.sim.pty_pair import open_pty
from drivers.sim.world import World

REFMAG_FAULTS = ("silence", "garbage", "bad_checksum")
MAX_CLOCK_OFFSET_S = 5.0
Vec3 = tuple[float, float, float]
NED_AXES_NED: tuple[Vec3, Vec3, Vec3] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


@dataclass(frozen=True)
class RefmagSimConfig:
    """What the simulated reference measures and how: main field nT (north, east, down),
    its variation (used when the simulator has a world of its own; on a shared world the
    world's), sensor noise (nT rms per axis), temperature, clock offset from the host
    (s, reference minus host, |offset| <= 5), identity, and its axes: `axes_ned[i]` is
    the unit vector, in NED, its axis i points along (a right-handed set)."""

    main_ned_nt: tuple[float, float, float] = (20000.0, 0.0, 45000.0)
    variation: FieldVariation | None = field(default_factory=FieldVariation)
    sensor_noise_nt: float = 0.05
    temp_c: float = 21.0
    clock_offset_s: float = 0.0
    model: str = "FG-REF"
    serial: str = "SIMREF01"
    firmware: str = "2.0.1"
    axes_ned: tuple[Vec3, Vec3, Vec3] = NED_AXES_NED

    def __post_init__(self) -> None:
        if not abs(self.clock_offset_s) <= MAX_CLOCK_OFFSET_S:
            raise ValueError(f"clock_offset_s {self.clock_offset_s!r} outside "
                             f"+-{MAX_CLOCK_OFFSET_S:g} s")
        m = np.asarray(self.axes_ned, dtype=float)
        if m.shape != (3, 3) or not np.allclose(m @ m.T, np.eye(3), atol=1e-9) \
                or np.linalg.det(m) <= 0:
            raise ValueError(f"axes_ned {self.axes_ned!r}: expected 3 orthonormal vectors, "
                             "a right-handed set")


class RefmagSimulator:
    """The reference's end of a pty, reachable at a stable link path."""

    def __init__(self, config: RefmagSimConfig | None = None,
                 profile: RefmagProfile | None = None, world: World | None = None,
                 seed: int = 0, link_dir: str | None = None) -> None:
        self.profile = profile or load_refmag_profile(reference_profile("refmag"))
        self.config = config or RefmagSimConfig()
        self.world = world if world is not None else World(variation=self.config.variation)
        self._to_own = np.asarray(self.config.axes_ned, dtype=float)   # NED -> its axes
        # Host UTC (s) at world time 0: the reference's clock is this + t + offset.
        self.utc_at_world_zero = time.time() - self.world.now()
        self.rng = random.Random(seed)
        self.rate_hz = self.profile.rate_hz
        self.faults: dict[str, float] = {}
        self.frames_sent = 0
        self.frames_corrupted = 0
        self.commands: list[str] = []
        self._own_dir = link_dir is None
        self._dir = Path(link_dir or tempfile.mkdtemp(prefix="magbench-refmag-"))
        self.path = str(self._dir / "refmag")
        if self._own_dir:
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
        self._parser = StreamParser(max_line=self.profile.max_line)
        self._thread: threading.Thread | None = None
        self._bucket_t = time.monotonic()
        self._bucket = 0.0

    # --- what it measures ------------------------------------------------------------
    def true_field_ned(self, t: float) -> tuple[float, float, float]:
        """The noise-free field at world time t, nT (main field + variation), NED."""
        v = self.world.field_variation_ned(t)
        m = self.config.main_ned_nt
        return (m[0] + float(v[0]), m[1] + float(v[1]), m[2] + float(v[2]))

    def true_field(self, t: float) -> tuple[float, float, float]:
        """The noise-free field at world time t in the reference's own axes, nT (what its
        frames carry, before noise)."""
        b = self._to_own @ np.asarray(self.true_field_ned(t))
        return (float(b[0]), float(b[1]), float(b[2]))

    def utc_ms(self, t: float) -> int:
        """The reference's own clock at world time t, UTC ms."""
        return int((self.utc_at_world_zero + t + self.config.clock_offset_s) * 1000.0)

    # --- life cycle ----------------------------------------------------------------
    def start(self) -> RefmagSimulator:
        """Create the pty and start answering."""
        master, slave, slave_path = open_pty()
        os.set_blocking(master, False)
        tmp = self.path + ".new"
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        os.symlink(slave_path, tmp)
        os.replace(tmp, self.path)
        self._master, self._slave = master, slave
        self._running = True
        self._thread = threading.Thread(target=self._run, name="refmag-sim", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread, close the pty and remove the link."""
        self._running = False
        os.write(self._wake_w, b"x")
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        with self._lock:
            for fd in (self._master, self._slave, self._wake_r, self._wake_w):
                if fd >= 0:
                    with contextlib.suppress(OSError):
                        os.close(fd)
            self._master = self._slave = -1
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
        if self._own_dir:
            self._cleanup()

    def __enter__(self) -> RefmagSimulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- faults --------------------------------------------------------------------
    def inject(self, fault: str, rate: float = 1.0) -> None:
        """Start a fault: silence (stop streaming and answering), garbage (random bytes
        instead of frames), bad_checksum (a flipped bit); `rate`: the share of frames hit."""
        if fault not in REFMAG_FAULTS:
            raise ValueError(f"unknown fault {fault!r}; expected one of {REFMAG_FAULTS}")
        self.faults[fault] = rate

    def clear(self, fault: str) -> None:
        """End a fault."""
        self.faults.pop(fault, None)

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
            try:
                ready, _, _ = select.select([self._wake_r, master], [], [], wait)
            except (OSError, ValueError):
                continue
            if self._wake_r in ready:
                with contextlib.suppress(OSError):
                    os.read(self._wake_r, 64)
            with self._lock:
                if master != self._master or master < 0:
                    continue
                if master in ready:
                    self._read_commands(master)
                if self._streaming:
                    self._emit_due()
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
        lo, hi = RATE_RANGE
        if cmd == "ID" and len(parts) == 2:
            c = self.config
            self._reply(f"ID,{c.model},{c.serial},{c.firmware}")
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

    def _emit_due(self) -> None:
        n_due = int((self.world.now() - self._stream_t0) * self.rate_hz) + 1 - self._due
        if n_due > self.rate_hz:   # the thread was starved: skip, do not burst
            self._seq = (self._seq + n_due - self.rate_hz) & 0xFFFFFFFF
            self._due += n_due - self.rate_hz
            n_due = self.rate_hz
        faults, noise = self.faults, self.config.sensor_noise_nt
        for _ in range(max(0, n_due)):
            t = self._stream_t0 + self._due / self.rate_hz
            self._due += 1
            seq = self._seq
            self._seq = (self._seq + 1) & 0xFFFFFFFF
            if "silence" in faults:
                continue
            b = [x + self.rng.gauss(0.0, noise) for x in self.true_field(t)]
            frame = ascii_frame(f"REF,{seq},{self.utc_ms(t)},{b[0]:.2f},{b[1]:.2f},"
                                f"{b[2]:.2f},{self.config.temp_c:.2f}")
            if "bad_checksum" in faults and self.rng.random() < faults["bad_checksum"]:
                frame = frame[:5] + bytes([frame[5] ^ 0x01]) + frame[6:]   # a digit of seq
                self.frames_corrupted += 1
            if "garbage" in faults and self.rng.random() < faults["garbage"]:
                # noise instead of the frame, as on a line at the wrong baud rate
                frame = bytes(self.rng.getrandbits(8) for _ in range(self.rng.randint(10, 80)))
            if len(self._out) > 16384:      # UART buffer full: this frame is lost
                continue
            self._out += frame
            self.frames_sent += 1

    def _flush(self) -> None:
        if not self._out or self._master < 0:
            return
        now = time.monotonic()
        self._bucket = min(self._bucket + (now - self._bucket_t) * self.profile.baud / 10.0,
                           4096.0)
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
