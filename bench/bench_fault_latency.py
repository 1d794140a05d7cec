"""Fault latency: inject each fault into the simulated bench and print how long the
driver took to raise its exception, against twice the profile's timeout, whether stop
reached the turntable, and how many samples were kept.

    python bench/bench_fault_latency.py
"""

from __future__ import annotations

import dataclasses
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers.guard import stop_on_fault  # noqa: E402
from drivers.probe import Probe  # noqa: E402
from drivers.profiles import load_probe_profile, reference_profile  # noqa: E402
from drivers.sim import TurntableSimConfig, start_simulated_bench  # noqa: E402
from drivers.turntable import Turntable  # noqa: E402

TABLE_FAULTS = {"estop": "timeout_s", "following_error": "timeout_s", "limit": "timeout_s",
                "modbus_exception": "timeout_s", "silence": "timeout_s",
                "frozen_heartbeat": "heartbeat_timeout_s"}
PROBE_FAULTS = ("silence", "unplug")


def _stop_seen(sim, since: float) -> bool:
    prof = sim.turntable_profile
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        if (prof.commands["stop"],) in sim.server.writes(prof.holding["command"], since):
            return True
        time.sleep(0.01)
    return False


def table_fault(fault: str) -> tuple[str, float, float, bool, str]:
    with start_simulated_bench(config=TurntableSimConfig(speed_scale=5.0)) as sim, \
            Turntable(sim.turntable_profile) as table:
        table.home()
        out: dict[str, object] = {}

        def move() -> None:
            try:
                table.move_to(180, 170, 180, timeout=30)
            except Exception as exc:  # noqa: BLE001 - reported below
                out["exc"], out["t"] = exc, time.monotonic()

        th = threading.Thread(target=move)
        th.start()
        time.sleep(0.3)
        t0 = time.monotonic()
        sim.turntable.inject(fault)
        th.join(10)
        limit = 2 * getattr(sim.turntable_profile, TABLE_FAULTS[fault])
        return (type(out["exc"]).__name__, float(out["t"]) - t0, limit,  # type: ignore[arg-type]
                _stop_seen(sim, t0), "-")


def probe_fault(fault: str) -> tuple[str, float, float, bool, str]:
    pprof = dataclasses.replace(load_probe_profile(reference_profile("probe-ascii")),
                                baud=921600)
    with start_simulated_bench(probe_profile=pprof,
                               config=TurntableSimConfig(speed_scale=1.0)) as sim, \
            Turntable(sim.turntable_profile) as table, Probe(sim.probe_profile) as probe:
        table.home()
        probe.set_rate(500)
        probe.start()
        warm = len(probe.collect(n=50))
        table.start_move(180, 170, 180)
        t0 = time.monotonic()
        try:
            with stop_on_fault(table):
                threading.Timer(0.3, sim.probe.inject, args=(fault,)).start()
                time.sleep(0.3)
                t0 = time.monotonic()
                probe.collect(duration=10)
        except Exception as exc:  # noqa: BLE001 - reported below
            dt = time.monotonic() - t0
            kept = len(exc.samples) + probe.samples.qsize()   # type: ignore[attr-defined]
            return (type(exc).__name__, dt, 2 * pprof.silence_timeout_s, _stop_seen(sim, t0),
                    f"{kept} kept of {probe.stats.frames - warm} received after warm-up")
        return ("none", 0.0, 0.0, False, "-")


def main() -> int:
    print(f"{'fault':28s} {'exception':22s} {'latency s':>9s} {'limit s':>8s} "
          f"{'stop sent':>9s}  samples")
    for fault in TABLE_FAULTS:
        name, dt, limit, stop, kept = table_fault(fault)
        print(f"turntable {fault:18s} {name:22s} {dt:9.3f} {limit:8.2f} {str(stop):>9s}  {kept}")
    for fault in PROBE_FAULTS:
        name, dt, limit, stop, kept = probe_fault(fault)
        print(f"probe {fault:22s} {name:22s} {dt:9.3f} {limit:8.2f} {str(stop):>9s}  {kept}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
