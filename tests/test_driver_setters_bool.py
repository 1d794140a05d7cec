"""A bool is not a number to a driver: every public numeric setter of the probe, the
reference, the chamber and the turntable refuses True/False (Python's bool is an int) with
the error it raises for a value out of range, one line naming the parameter, and sends
nothing. Against the simulators over real ptys and Modbus TCP."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import pytest

from drivers.chamber import Chamber
from drivers.errors import DriverError, ProbeNak, SetpointOutOfRange, TargetOutOfLimits
from drivers.probe import Probe
from drivers.refmag import Refmag, RefmagNak
from drivers.sim import SimulatedBench, TurntableSimConfig, start_simulated_bench
from drivers.sim.refmag_sim import RefmagSimConfig
from drivers.turntable import Turntable


@dataclass
class Drivers:
    bench: SimulatedBench
    probe: Probe
    refmag: Refmag
    chamber: Chamber
    table: Turntable


@pytest.fixture(scope="module")
def drivers() -> Iterator[Drivers]:
    with start_simulated_bench(config=TurntableSimConfig(speed_scale=20.0), chamber=True,
                               reference=RefmagSimConfig()) as b:
        assert b.chamber_profile is not None and b.refmag_profile is not None
        with Probe(b.probe_profile) as p, Refmag(b.refmag_profile) as r, \
                Chamber(b.chamber_profile) as c, Turntable(b.turntable_profile) as t:
            yield Drivers(b, p, r, c, t)


def _sent_to_table(d: Drivers, since: float) -> list[Any]:
    prof = d.bench.turntable_profile
    return [w for k in ("speed", "target_alpha", "target_theta", "target_phi", "command")
            for w in d.bench.server.writes(prof.holding[k], since)]


def _sent_to_chamber(d: Drivers, since: float) -> list[Any]:
    prof, server = d.bench.chamber_profile, d.bench.chamber_server
    assert prof is not None and server is not None
    return [w for k in ("setpoint", "ramp_rate") for w in server.writes(prof.holding[k], since)]


Setter = Callable[[Drivers, Any], None]
SETTERS: list[tuple[str, Setter, type[DriverError], str]] = [
    ("probe.set_rate", lambda d, v: d.probe.set_rate(v), ProbeNak, "probe: rate"),
    ("refmag.set_rate", lambda d, v: d.refmag.set_rate(v), RefmagNak, "refmag: rate"),
    ("chamber.set_setpoint", lambda d, v: d.chamber.set_setpoint(v), SetpointOutOfRange,
     "chamber: setpoint"),
    ("chamber.set_ramp", lambda d, v: d.chamber.set_ramp(v), SetpointOutOfRange,
     "chamber: ramp limit"),
    ("turntable.set_speed", lambda d, v: d.table.set_speed(v), TargetOutOfLimits,
     "turntable: speed"),
    ("turntable.speed_deg_s", lambda d, v: setattr(d.table, "speed_deg_s", v),
     TargetOutOfLimits, "turntable: speed"),
    ("turntable.move_to alpha", lambda d, v: d.table.move_to(v, 90.0, 0.0),
     TargetOutOfLimits, "turntable: alpha="),
    ("turntable.move_to theta", lambda d, v: d.table.move_to(10.0, v, 0.0),
     TargetOutOfLimits, "turntable: theta="),
    ("turntable.start_move phi", lambda d, v: d.table.start_move(10.0, 90.0, v),
     TargetOutOfLimits, "turntable: phi="),
    ("turntable.check_target", lambda d, v: d.table.check_target(v, v, v),
     TargetOutOfLimits, "turntable: alpha="),
]


@pytest.mark.parametrize("value", [True, False])
@pytest.mark.parametrize(("name", "setter", "error", "names"), SETTERS,
                         ids=[s[0] for s in SETTERS])
def test_a_bool_is_refused_naming_the_parameter_and_nothing_is_sent(
        drivers, name, setter, error, names, value):
    d = drivers
    rates = (d.bench.probe.rate_hz, d.bench.refmag.rate_hz)   # type: ignore[union-attr]
    since = time.monotonic()
    with pytest.raises(error) as err:
        setter(d, value)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(names) and repr(value) in msg, msg
    assert "bool" in msg or "number" in msg, msg
    time.sleep(0.05)   # a write that did go out reaches the server's log
    assert _sent_to_table(d, since) == [] and _sent_to_chamber(d, since) == []
    assert (d.bench.probe.rate_hz, d.bench.refmag.rate_hz) == rates  # type: ignore[union-attr]


@pytest.mark.parametrize(("name", "setter", "good"), [
    ("probe.set_rate", lambda d, v: d.probe.set_rate(v), 1),
    ("refmag.set_rate", lambda d, v: d.refmag.set_rate(v), 1),
    ("chamber.set_ramp", lambda d, v: d.chamber.set_ramp(v), 1),
    ("chamber.set_setpoint", lambda d, v: d.chamber.set_setpoint(v), 0),
    ("turntable.set_speed", lambda d, v: d.table.set_speed(v), 1),
])
def test_the_numbers_a_bool_equals_are_still_taken(drivers, name, setter, good):
    setter(drivers, good)
