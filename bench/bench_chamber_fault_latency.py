"""Chamber fault latency: inject each chamber fault into the simulated bench while the
chamber heats and a poll loop runs under `safe_on_fault(table, chamber)`, and print how
long the driver took to raise its exception (against twice the profile's timeout), and
whether stop reached the turntable and mode off reached the chamber. Then print how long
the simulated chamber takes to bring the probe to a plateau, in simulated minutes.

    python bench/bench_chamber_fault_latency.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers.chamber import Chamber  # noqa: E402
from drivers.guard import safe_on_fault  # noqa: E402
from drivers.sim import ChamberSimConfig, TurntableSimConfig, start_simulated_bench  # noqa: E402
from drivers.turntable import Turntable  # noqa: E402

# fault -> the profile timing it must be noticed within (twice that is the limit printed)
FAULTS = {"alarm": "poll_interval_s", "sensor_break": "poll_interval_s",
          "over_temperature": "poll_interval_s", "modbus_exception": "timeout_s",
          "silence": "timeout_s", "frozen_heartbeat": "heartbeat_timeout_s"}


def _written(server, address: int, value: int, since: float) -> bool:
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        if (value,) in server.writes(address, since):
            return True
        time.sleep(0.01)
    return False


def chamber_fault(fault: str) -> tuple[str, float, float, bool, bool]:
    with start_simulated_bench(config=TurntableSimConfig(speed_scale=5.0), chamber=True,
                               time_scale=20.0) as sim, \
            Turntable(sim.turntable_profile) as table, \
            Chamber(sim.chamber_profile) as chamber:   # type: ignore[arg-type]
        cp, tp = chamber.profile, sim.turntable_profile
        table.home()
        chamber.set_ramp(5.0)
        chamber.set_setpoint(60.0)
        chamber.set_mode("auto")
        table.start_move(180, 170, 180)
        t0 = time.monotonic()
        try:
            with safe_on_fault(table, chamber):
                time.sleep(0.3)
                t0 = time.monotonic()
                sim.chamber.inject(fault)   # type: ignore[union-attr]
                while time.monotonic() - t0 < 10:
                    chamber.check()
                    time.sleep(cp.poll_interval_s)
        except Exception as exc:  # noqa: BLE001 - reported below
            dt = time.monotonic() - t0
            stop = _written(sim.server, tp.holding["command"], tp.commands["stop"], t0)
            off = _written(sim.chamber_server, cp.holding["mode"], cp.modes["off"], t0)
            return type(exc).__name__, dt, 2 * getattr(cp, FAULTS[fault]), stop, off
        return "none", 0.0, 0.0, False, False


def plateau_minutes(setpoint_c: float, ramp_c_min: float, band_c: float) -> tuple[float, float]:
    """Simulated minutes until the air is at setpoint, and until the probe is within
    `band_c` of it, from ambient."""
    cfg = ChamberSimConfig()
    with start_simulated_bench(chamber=True, time_scale=2000.0, chamber_config=cfg) as sim, \
            Chamber(sim.chamber_profile) as chamber:   # type: ignore[arg-type]
        chamber.set_ramp(ramp_c_min)
        chamber.set_setpoint(setpoint_c)
        chamber.set_mode("auto")
        air_t = None
        while True:
            st = chamber.check()
            state = sim.chamber.state()   # type: ignore[union-attr]
            if air_t is None and st.at_setpoint:
                air_t = state.t
            if abs(state.probe_c - setpoint_c) <= band_c:
                return (air_t or state.t) / 60.0, state.t / 60.0
            time.sleep(0.02)


def main() -> int:
    print(f"{'chamber fault':18s} {'exception':24s} {'latency s':>9s} {'limit s':>8s} "
          f"{'table stop':>10s} {'mode off':>8s}")
    for fault in FAULTS:
        name, dt, limit, stop, off = chamber_fault(fault)
        print(f"{fault:18s} {name:24s} {dt:9.3f} {limit:8.2f} {str(stop):>10s} {str(off):>8s}")
    print()
    print("plateau from 23 deg C ambient, ramp 5 deg C/min (simulated minutes, ~1 min resolution)")
    for sp in (65.0, 150.0):
        air, probe = plateau_minutes(sp, 5.0, 0.5)
        print(f"  {sp:5.0f} deg C: air at setpoint {air:6.1f} min, probe within 0.5 deg C "
              f"{probe:6.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
