"""How long a procedure takes: one estimate for `magbench procedures` and the engine's ETA."""

from __future__ import annotations

import math
from collections.abc import Sequence

from procedures.bench import DEFAULT_PROBE_LAG_S, DEFAULT_RAMP_C_PER_MIN, Kinematics
from procedures.ordering import optimise, tour_time
from procedures.procedure import Acquisition, Plateau, Procedure, SettleRule, SoakRule

#: Where a thermal run starts from: the room (deg C).
ROOM_C = 25.0


def per_attitude_s(settle: SettleRule, acquisition: Acquisition) -> float:
    """Seconds at one attitude, not counting the move: dwell, one stability window, the
    acquisition (a settle that never becomes stable takes longer, up to its timeout)."""
    return settle.dwell_s + settle.window / acquisition.rate_hz + acquisition.duration_s()


def soak_s(from_c: float, rule: SoakRule, setpoint_c: float,
           ramp_c_per_min: float = DEFAULT_RAMP_C_PER_MIN,
           probe_lag_s: float = DEFAULT_PROBE_LAG_S) -> float:
    """Seconds to soak at a plateau reached from `from_c`: the ramp, then the probe core's
    first-order lag until it is inside the band, then the window (at most the timeout)."""
    step = abs(setpoint_c - from_c)
    ramp = step / ramp_c_per_min * 60.0
    lag = probe_lag_s * math.log(step / rule.band_c) if step > rule.band_c else 0.0
    return min(ramp + lag + rule.window_s, rule.timeout_s)


def soaks_s(plateaus: Sequence[Plateau], ramp_c_per_min: float = DEFAULT_RAMP_C_PER_MIN,
            probe_lag_s: float = DEFAULT_PROBE_LAG_S) -> float:
    """Seconds of soak over a procedure's plateaus in their order, from the room; a ramp's
    plateau costs its soak at from_c and its schedule (`RampSpec.schedule_s`: up, hold,
    down) and leaves the chamber at its end."""
    total, here = 0.0, ROOM_C
    for p in plateaus:
        total += soak_s(here, p.soak, p.setpoint_c, ramp_c_per_min, probe_lag_s)
        here = p.setpoint_c
        if p.ramp is not None:
            total += p.ramp.schedule_s()
            here = p.ramp.end_c
    return total


def estimate_s(proc: Procedure, kin: Kinematics, chamber: dict[str, float] | None = None
               ) -> tuple[float, float]:
    """(total seconds, move seconds) of a procedure in its run order from (0, 0, 0); with
    plateaus the total includes the soaks (`chamber`: a bench's [chamber] ramp and lag)."""
    start = (0.0, 0.0, 0.0)
    # a ramp's tour runs while the chamber ramps: its time is the schedule's (soaks_s)
    groups = ([[a.angles for a in proc.attitudes]] if not proc.plateaus else
              [[i.attitude.angles for i in proc.plan_items() if i.plateau is p]
               for p in proc.plateaus if p.ramp is None])
    moves, n = 0.0, 0
    for pts in groups:
        if proc.ordering == "optimised":
            pts = [pts[i] for i in optimise(start, pts, kin)]
        moves += tour_time(start, pts, kin)
        n += len(pts)
        start = pts[-1]
    total = moves + per_attitude_s(proc.settle, proc.acquisition) * n
    if proc.plateaus:
        c = chamber or {}
        total += soaks_s(proc.plateaus, c.get("ramp_c_per_min", DEFAULT_RAMP_C_PER_MIN),
                         c.get("probe_lag_s", DEFAULT_PROBE_LAG_S))
    return total, moves
