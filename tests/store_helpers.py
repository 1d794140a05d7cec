"""Helpers for tests of the engine and the store commands: a small fast procedure and a
session on the real simulators (Modbus over loopback TCP, the probe on a pty)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from drivers.probe import Probe
from drivers.turntable import Turntable
from procedures import simbench
from procedures.bench import sim_bench
from procedures.ordering import optimise
from procedures.procedure import Procedure, parse_procedure
from procedures.store import SessionStore

# 12 fit attitudes (3 x 4-way reversal) and 2 held out, little dwell and few readings.
FAST_TOML = """\
[procedure]
name = "fast-test"
title = "fast test procedure"

[settle]
dwell_s = 0.05
window = 5
timeout_s = 5.0

[acquisition]
rate_hz = 100
readings = {readings}

[ordering]
mode = "{ordering}"

[[attitudes]]
alpha = 0
theta = 45
phi = 0
reversal = ["azimuth", "zenith"]

[[attitudes]]
alpha = 60
theta = 90
phi = 120
reversal = ["azimuth", "zenith"]

[[attitudes]]
alpha = 120
theta = 60
phi = 240
reversal = ["azimuth", "zenith"]

[[attitudes]]
key = "V1"
alpha = 135
theta = 50
phi = 200
role = "verify"

[[attitudes]]
key = "V2"
alpha = 290
theta = 110
phi = 300
role = "verify"
"""


def fast_procedure_text(readings: int = 10, ordering: str = "optimised") -> str:
    """The fast procedure's TOML text."""
    return FAST_TOML.format(readings=readings, ordering=ordering)


def fast_procedure(readings: int = 10) -> Procedure:
    """The fast procedure, parsed."""
    return parse_procedure(fast_procedure_text(readings), "fast-test.toml")


@dataclass
class Rig:
    """A store with one session, and connected drivers to running simulators."""

    store: SessionStore
    session_id: int
    procedure: Procedure
    sim: Any
    turntable: Turntable
    probe: Probe


@contextlib.contextmanager
def rig(tmp_path: Path, unit: str = "SN-T1", readings: int = 10) -> Iterator[Rig]:
    """Start the simulators, connect, home, and create a session for the fast procedure."""
    bench = sim_bench()
    proc = fast_procedure(readings)
    # A fast table (20x its profile) keeps the tests short; the moves are not under test.
    sim = simbench.start(unit, bench, simbench.SimOptions(speed_scale=20.0), seed=1)
    tt = Turntable(sim.turntable_profile).connect()
    probe = Probe(sim.probe_profile).open()
    try:
        ident = probe.identify()
        probe.set_rate(100)
        tt.home()
        store = SessionStore(tmp_path / "rig.sqlite")
        pts = [a.angles for a in proc.attitudes]
        ordered = [proc.attitudes[i] for i in optimise(tt.attitude().as_tuple(), pts,
                                                        bench.kinematics)]
        sid = store.create_session(
            operator="test", unit_serial=unit, probe_model=ident.model,
            probe_serial=ident.serial, probe_firmware=ident.firmware, bench_id=bench.id,
            bench=bench.to_dict(), procedure_name=proc.name, procedure_text=proc.text,
            plan=[(a.key, a.role, *a.angles) for a in ordered], simulated=True,
        )
        yield Rig(store, sid, proc, sim, tt, probe)
    finally:
        probe.close()
        tt.close()
        sim.stop()
