"""A small thermal procedure and a thermal session on the real simulators (turntable and
chamber over Modbus TCP, the probe on a pty), soaks sped up by a SoakClock."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from drivers.chamber import open_chamber
from drivers.probe import Probe
from drivers.turntable import Turntable
from procedures import api, simbench
from procedures.bench import sim_bench
from procedures.procedure import Procedure, parse_procedure
from procedures.store import SessionStore

SOAK_SCALE = 100.0

# Two plateaus just above the simulated room (23 deg C), so that each soak is minutes of
# bench time (seconds of wall time at 100x); 6 attitudes at the first, 3 at the second.
THERMAL_TOML = """\
[procedure]
name = "thermal-test"
title = "two close plateaus"

[settle]
dwell_s = 0.05
window = 5
timeout_s = 5.0

[acquisition]
rate_hz = 10
readings = {readings}

[soak]
band_c = 1.0
max_slope_c_per_min = 0.5
window_s = 30
timeout_s = 3600

[[attitudes]]
key = "A"
alpha = 0
theta = 45
phi = 0
reversal = ["azimuth", "zenith"]

[[attitudes]]
key = "B"
alpha = 60
theta = 90
phi = 120

[[attitudes]]
key = "V1"
alpha = 135
theta = 50
phi = 200
role = "verify"

[[plateau]]
key = "T24"
setpoint_c = 24

[[plateau]]
key = "T27"
setpoint_c = 27
attitudes = ["B", "V1", "A~zen"]
"""


def thermal_procedure_text(readings: int = 10) -> str:
    """The thermal test procedure's TOML text."""
    return THERMAL_TOML.format(readings=readings)


def thermal_procedure(readings: int = 10) -> Procedure:
    """The thermal test procedure, parsed."""
    return parse_procedure(thermal_procedure_text(readings), "thermal-test.toml")


@dataclass
class ThermalRig:
    """A store with one thermal session, connected drivers and the running simulators."""

    store: SessionStore
    session_id: int
    procedure: Procedure
    sim: Any
    turntable: Turntable
    probe: Probe
    chamber: Any
    clock: simbench.SoakClock

    def engine(self, listeners: list[Any] | tuple[Any, ...] = ()) -> Any:
        """The session's engine with the soak clock and `listeners`."""
        return api.engine_for(self.store, self.session_id, self.turntable, self.probe,
                              [self.clock, *listeners], chamber=self.chamber)


@contextlib.contextmanager
def thermal_rig(tmp_path: Path, unit: str = "SN-TH1",
                procedure: Procedure | None = None) -> Iterator[ThermalRig]:
    """Start the simulators with a chamber, connect, and record a thermal session (of the
    test procedure, or of `procedure`)."""
    bench = sim_bench(thermal=True)
    proc = procedure or thermal_procedure()
    opt = simbench.SimOptions(speed_scale=20.0, chamber=True, soak_time_scale=SOAK_SCALE)
    sim = simbench.start(unit, bench, opt, seed=1)
    tt = Turntable(sim.turntable_profile).connect()
    probe = Probe(sim.probe_profile).open()
    chamber = open_chamber(sim.chamber_profile)
    chamber.connect()
    try:
        store = SessionStore(tmp_path / "thermal.sqlite")
        sid = api.prepare_session(store, tt, probe, bench, proc, unit, sim=opt,
                                  chamber=chamber)
        yield ThermalRig(store, sid, proc, sim, tt, probe, chamber,
                         simbench.SoakClock(sim.world, SOAK_SCALE))
    finally:
        for close in (probe.close, tt.close, chamber.close, sim.stop):
            with contextlib.suppress(Exception):
                close()
