"""Simulators that speak the reference wire protocols: the turntable and the thermal
chamber as real pymodbus servers (TCP on loopback or RTU over a pty pair) and the probe on
a pty, and the reference magnetometer on a pty, sharing one `World` so the probe sees the
turntable's actual attitude, the chamber's effect on its temperature and the same field
variation as the reference at the same world time.

`start_simulated_bench(source)` starts them in this process (threads) and returns where
they listen; use it as a context manager, or call `stop()`. The chamber starts only when
asked (`chamber=True` or a chamber profile), the reference only when given its config
(`reference=RefmagSimConfig(...)`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from drivers.profiles import (
    ChamberProfile,
    ProbeProfile,
    RefmagProfile,
    TurntableProfile,
    load_chamber_profile,
    load_probe_profile,
    load_refmag_profile,
    load_turntable_profile,
    reference_profile,
)
from drivers.sim.chamber_sim import (
    CHAMBER_FAULTS,
    ChamberSimConfig,
    ChamberSimulator,
    ThermalState,
)
from drivers.sim.field_variation import FieldVariation, Step, Storm
from drivers.sim.modbus_server import ModbusSimServer, ModbusTurntableServer
from drivers.sim.probe_sim import (
    ProbeIdentityData,
    ProbeSimulator,
    Source,
    ThermalSource,
    ideal_source,
)
from drivers.sim.refmag_sim import REFMAG_FAULTS, RefmagSimConfig, RefmagSimulator
from drivers.sim.turntable_sim import TurntableSimConfig, TurntableSimulator
from drivers.sim.world import World

__all__ = [
    "CHAMBER_FAULTS",
    "REFMAG_FAULTS",
    "ChamberSimConfig",
    "ChamberSimulator",
    "FieldVariation",
    "ModbusSimServer",
    "ModbusTurntableServer",
    "ProbeIdentityData",
    "ProbeSimulator",
    "RefmagSimConfig",
    "RefmagSimulator",
    "SimulatedBench",
    "Step",
    "Storm",
    "ThermalSource",
    "ThermalState",
    "TurntableSimConfig",
    "TurntableSimulator",
    "World",
    "ideal_source",
    "start_simulated_bench",
]


@dataclass
class SimulatedBench:
    """Running simulators and the profiles a driver uses to reach them (the chamber's
    three fields are None when no chamber was asked for)."""

    world: World
    turntable: TurntableSimulator
    server: ModbusTurntableServer
    probe: ProbeSimulator
    turntable_profile: TurntableProfile   # points at the running server
    probe_profile: ProbeProfile           # points at the probe's pty link
    chamber: ChamberSimulator | None = None
    chamber_server: ModbusSimServer | None = None
    chamber_profile: ChamberProfile | None = None   # points at the chamber's server
    refmag: RefmagSimulator | None = None
    refmag_profile: RefmagProfile | None = None     # points at the reference's pty link

    @property
    def modbus_address(self) -> str:
        """'host:port' (tcp) or the client's pty path (rtu)."""
        return self.server.address

    @property
    def chamber_address(self) -> str:
        """The chamber's 'host:port' (tcp) or pty path (rtu); '' without a chamber."""
        return self.chamber_server.address if self.chamber_server is not None else ""

    @property
    def refmag_path(self) -> str:
        """Path of the reference magnetometer's pty link; '' without a reference."""
        return self.refmag.path if self.refmag is not None else ""

    @property
    def probe_path(self) -> str:
        """Stable path of the probe's pty (a link that survives a simulated replug)."""
        return self.probe.path

    def stop(self) -> None:
        """Stop every simulator, their threads, loops and ptys."""
        self.probe.stop()
        self.server.stop()
        if self.refmag is not None:
            self.refmag.stop()
        if self.chamber_server is not None:
            self.chamber_server.stop()

    def __enter__(self) -> SimulatedBench:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_simulated_bench(source: Source | ThermalSource | None = None, *, seed: int = 0,
                          turntable_profile: TurntableProfile | str | Path | None = None,
                          probe_profile: ProbeProfile | str | Path | None = None,
                          transport: str | None = None, host: str = "127.0.0.1",
                          port: int = 0, time_scale: float = 1.0,
                          config: TurntableSimConfig | None = None,
                          faults: dict[str, float] | None = None,
                          identity: ProbeIdentityData | None = None,
                          chamber: bool | ChamberProfile | str | Path = False,
                          chamber_config: ChamberSimConfig | None = None,
                          chamber_transport: str | None = None, chamber_port: int = 0,
                          chamber_faults: tuple[str, ...] = (),
                          variation: FieldVariation | None = None,
                          reference: RefmagSimConfig | None = None,
                          refmag_profile: RefmagProfile | str | Path | None = None,
                          refmag_faults: dict[str, float] | None = None) -> SimulatedBench:
    """Start the turntable and probe simulators in this process (port 0: any free port),
    the thermal chamber too when `chamber` is True or a chamber profile, and the
    reference magnetometer when `reference` is given.

    `faults` maps probe or turntable fault names to a rate (probe) or anything (table)
    to inject from the start; `chamber_faults` names chamber faults to inject,
    `refmag_faults` the reference's (name to rate). `variation` is the world's field
    variation: the reference measures it (its config's own variation is not used), and
    the probe's `source` should read the same object (`bench.world.variation`).
    """
    if refmag_faults and reference is None:
        raise ValueError("refmag_faults given without a reference")
    for name in refmag_faults or {}:
        if name not in REFMAG_FAULTS:
            raise ValueError(f"unknown reference fault {name!r}; expected one of "
                             + ", ".join(REFMAG_FAULTS))
    if chamber_faults and chamber is False:
        raise ValueError("chamber_faults given without a chamber")
    for name in chamber_faults:
        if name not in CHAMBER_FAULTS:
            raise ValueError(f"unknown chamber fault {name!r}; expected one of "
                             + ", ".join(CHAMBER_FAULTS))
    tprof = _turntable(turntable_profile)
    pprof = _probe(probe_profile)
    rprof = _refmag(refmag_profile) if reference is not None else None   # before any start
    world = World(time_scale=time_scale, variation=variation)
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
    if chamber is not False:
        try:
            _start_chamber(bench, chamber, chamber_config, chamber_transport, host,
                           chamber_port, seed)
        except BaseException:
            bench.stop()
            raise
        assert bench.chamber is not None
        for name in chamber_faults:
            bench.chamber.inject(name)
    if reference is not None:
        assert rprof is not None
        try:
            bench.refmag = RefmagSimulator(reference, rprof, world, seed=seed).start()
        except BaseException:
            bench.stop()
            raise
        bench.refmag_profile = dataclasses.replace(rprof, port=bench.refmag.path)
        for name, rate in (refmag_faults or {}).items():
            bench.refmag.inject(name, rate)
    for name, rate in (faults or {}).items():
        if name in ("garbage", "bad_checksum", "drop", "silence", "unplug"):
            probe.inject(name, rate)
        else:
            table.inject(name)
    return bench


def _start_chamber(bench: SimulatedBench, chamber: bool | ChamberProfile | str | Path,
                   config: ChamberSimConfig | None, transport: str | None, host: str,
                   port: int, seed: int) -> None:
    """Start the chamber simulator and its server on the bench's world (port 0: any free)."""
    if isinstance(chamber, ChamberProfile):
        cprof = chamber
    elif isinstance(chamber, bool):
        cprof = load_chamber_profile(reference_profile("chamber-tcp"))
    else:
        cprof = load_chamber_profile(chamber)
    sim = ChamberSimulator(cprof, bench.world, config, seed=seed)
    baud = cprof.baud or 19200
    server = ModbusSimServer(sim, transport=transport or cprof.transport, host=host,
                             port=port, baud=baud, name="chamber").start()
    if server.transport == "tcp":
        cprof = dataclasses.replace(cprof, transport="tcp", host=host, port=server.port)
    else:
        cprof = dataclasses.replace(cprof, transport="rtu", serial_port=server.serial_path,
                                    baud=baud)
    bench.chamber, bench.chamber_server, bench.chamber_profile = sim, server, cprof


def _turntable(p: TurntableProfile | str | Path | None) -> TurntableProfile:
    if isinstance(p, TurntableProfile):
        return p
    return load_turntable_profile(p or reference_profile("turntable-tcp"))


def _refmag(p: RefmagProfile | str | Path | None) -> RefmagProfile:
    if isinstance(p, RefmagProfile):
        return p
    return load_refmag_profile(p or reference_profile("refmag"))


def _probe(p: ProbeProfile | str | Path | None) -> ProbeProfile:
    if isinstance(p, ProbeProfile):
        return p
    return load_probe_profile(p or reference_profile("probe-ascii"))
