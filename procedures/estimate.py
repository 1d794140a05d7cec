"""How long a procedure takes: one estimate for `magbench procedures` and the engine's ETA."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from procedures.bench import DEFAULT_PROBE_LAG_S, DEFAULT_RAMP_C_PER_MIN, Kinematics
from procedures.events import RAMP_STAGES
from procedures.ordering import optimise, tour_time
from procedures.procedure import (
    Acquisition,
    Plateau,
    Procedure,
    RampSpec,
    SettleRule,
    SoakRule,
)
from procedures.ramp_schedule import RampSchedule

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


@dataclass(frozen=True)
class PlateauLeft:
    """A plateau of the plan still to run: its soak rule and setpoint (a ramp's: from_c),
    whether its soak is still to come, and where it leaves the chamber (None: at its
    setpoint; a ramp: at its end)."""

    rule: SoakRule
    setpoint_c: float
    soak: bool = True
    end_c: float | None = None


def soaks_left_s(from_c: float, plateaus: Sequence[PlateauLeft],
                 ramp_c_per_min: float = DEFAULT_RAMP_C_PER_MIN,
                 probe_lag_s: float = DEFAULT_PROBE_LAG_S) -> float:
    """Seconds of the soaks still to come over `plateaus` in their order, the chamber
    starting at `from_c` (each soak from where the plateau before it left the chamber)."""
    total, here = 0.0, from_c
    for p in plateaus:
        if p.soak:
            total += soak_s(here, p.rule, p.setpoint_c, ramp_c_per_min, probe_lag_s)
        here = p.setpoint_c if p.end_c is None else p.end_c
    return total


def soaks_s(plateaus: Sequence[Plateau], ramp_c_per_min: float = DEFAULT_RAMP_C_PER_MIN,
            probe_lag_s: float = DEFAULT_PROBE_LAG_S) -> float:
    """Seconds of soak over a procedure's plateaus in their order, from the room; a ramp's
    plateau costs its soak at from_c and its schedule (`RampSpec.schedule_s`: up, hold,
    down) and leaves the chamber at its end."""
    left = [PlateauLeft(p.soak, p.setpoint_c, end_c=None if p.ramp is None else p.ramp.end_c)
            for p in plateaus]
    return (soaks_left_s(ROOM_C, left, ramp_c_per_min, probe_lag_s)
            + sum(p.ramp.schedule_s() for p in plateaus if p.ramp is not None))


@dataclass(frozen=True)
class RampLeft:
    """An unfinished ramp: the stage its schedule is in (or will start in), the bench
    seconds spent in that stage so far, and how many of its entries are not yet visited
    at `visit_s` wall seconds a visit (the tour goes on until each one is, schedule over
    or not)."""

    spec: RampSpec
    stage: str = "up"
    in_stage_s: float = 0.0
    unvisited: int = 0
    visit_s: float = 0.0

    def schedule_left_s(self) -> float:
        """Bench seconds of the schedule still to run: what is left of this stage (never
        below 0: a chamber late to its target), then the stages after it."""
        if self.stage not in RAMP_STAGES:
            return 0.0
        stages = RAMP_STAGES if self.spec.down_to_c is not None else RAMP_STAGES[:2]
        later = stages[stages.index(self.stage) + 1:]
        now = max(0.0, RampSchedule(self.spec, self.stage).planned_s() - self.in_stage_s)
        return now + sum(RampSchedule(self.spec, s).planned_s() for s in later)


def remaining_s(attitudes: int, per_attitude: float, from_c: float = ROOM_C,
                plateaus: Sequence[PlateauLeft] = (), ramp: RampLeft | None = None, *,
                ramp_c_per_min: float = DEFAULT_RAMP_C_PER_MIN,
                probe_lag_s: float = DEFAULT_PROBE_LAG_S,
                soak_scale: float = 1.0, ramp_scale: float = 1.0) -> float:
    """Wall seconds a run has left: its `attitudes` still to do (a ramp's tour not among
    them) at `per_attitude` wall seconds, the soaks of `plateaus` still to come (from
    `from_c`) and what is left of `ramp` (its schedule, or its unvisited entries if they
    take longer). Soaks and ramps run in bench seconds, `soak_scale` and `ramp_scale`
    bench seconds per wall second (1 on a real bench; a simulated world runs faster)."""
    total = attitudes * per_attitude
    total += soaks_left_s(from_c, plateaus, ramp_c_per_min, probe_lag_s) / soak_scale
    if ramp is not None:
        total += max(ramp.schedule_left_s() / ramp_scale, ramp.unvisited * ramp.visit_s)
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
