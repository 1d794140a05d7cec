"""Simulators that speak the reference wire protocols: the turntable as a real pymodbus
server (TCP on loopback or RTU over a pty pair) and the probe on a pty, sharing one
`World` so the probe sees the turntable's actual attitude.

`start_simulated_bench(source)` starts both in this process (threads) and returns where
they listen; use it as a context manager, or call `stop()`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from drivers.profiles import (
    ProbeProfile,
    TurntableProfile,
    load_probe_profile,
    load_turntable_profile,
    reference_profile,
)
from drivers.sim.modbus_server import ModbusTurntableServer
from drivers.sim.probe_sim import ProbeIdentityData, ProbeSimulator, Source, ideal_source
from drivers.sim.turntable_sim import TurntableSimConfig, TurntableSimulator
from drivers.sim.world import World

__all__ = [
    "ModbusTurntableServer",
    "ProbeIdentityData",
    "ProbeSimulator",
    "SimulatedBench",
    "TurntableSimConfig",
    "TurntableSimulator",
    "World",
    "ideal_source",
    "start_simulated_bench",
]


@dataclass
class SimulatedBench:
    """A running pair of simulators and the profiles a driver uses to reach them."""

    world: World
    turntable: TurntableSimulator
    server: ModbusTurntableServer
    probe: ProbeSimulator
    turntable_profile: TurntableProfile   # points at the running server
    probe_profile: ProbeProfile           # points at the probe's pty link

    @property
    def modbus_address(self) -> str:
        """'host:port' (tcp) or the client's pty path (rtu)."""
        return self.server.address

    @property
    def probe_path(self) -> str:
        """Stable path of the probe's pty (a link that survives a simulated replug)."""
        return self.probe.path

    def stop(self) -> None:
        """Stop both simulators, their threads, loops and ptys."""
        self.probe.stop()
        self.server.stop()

    def __enter__(self) -> SimulatedBench:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_simulated_bench(source: Source | None = None, *, seed: int = 0,
                          turntable_profile: TurntableProfile | str | Path | None = None,
                          probe_profile: ProbeProfile | str | Path | None = None,
                          transport: str | None = None, host: str = "127.0.0.1",
                          port: int = 0, time_scale: float = 1.0,
                          config: TurntableSimConfig | None = None,
                          faults: dict[str, float] | None = None,
                          identity: ProbeIdentityData | None = None) -> SimulatedBench:
    """Start the turntable and probe simulators in this process (port 0: any free port).

    `faults` maps probe or turntable fault names to a rate (probe) or anything (table)
    to inject from the start.
    """
    tprof = _turntable(turntable_profile)
    pprof = _probe(probe_profile)
    world = World(time_scale=time_scale)
    table = TurntableSimulator(tprof, world, config)
    server = ModbusTurntableServer(table, transport=transport or tprof.transport,
                                   host=host, port=port, baud=tprof.baud or 115200).start()
    probe = ProbeSimulator(source or ideal_source(), pprof, world, identity=identity,
                           seed=seed)
    try:
        probe.start()
    except BaseException:
        server.stop()
        raise
    if server.transport == "tcp":
        tprof = dataclasses.replace(tprof, transport="tcp", host=host, port=server.port)
    else:
        tprof = dataclasses.replace(tprof, transport="rtu", serial_port=server.serial_path,
                                    baud=tprof.baud or 115200)
    pprof = dataclasses.replace(pprof, port=probe.path)
    bench = SimulatedBench(world, table, server, probe, tprof, pprof)
    for name, rate in (faults or {}).items():
        if name in ("garbage", "bad_checksum", "drop", "silence", "unplug"):
            probe.inject(name, rate)
        else:
            table.inject(name)
    return bench


def _turntable(p: TurntableProfile | str | Path | None) -> TurntableProfile:
    if isinstance(p, TurntableProfile):
        return p
    return load_turntable_profile(p or reference_profile("turntable-tcp"))


def _probe(p: ProbeProfile | str | Path | None) -> ProbeProfile:
    if isinstance(p, ProbeProfile):
        return p
    return load_probe_profile(p or reference_profile("probe-ascii"))
