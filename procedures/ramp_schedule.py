"""Where a ramp's schedule is: the chamber's setpoint going up to `to_c`, held there
`hold_min` of bench time, going back to `down_to_c` (if given), then done.

The engine (procedures.engine) asks before every visit of the ramp's tour; the stage moves
on from what the chamber reports (its working setpoint, the ramp-limited setpoint it
controls to) and from bench time (the probe's own clock, so a simulated world running fast
holds as fast). Pure: no I/O, no clock of its own.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from procedures.procedure import RampSpec

#: The working setpoint is at its target when this close, deg C (the reference chamber
#: profile's int16 register counts 0.1 deg C; a float32 controller lands within this too).
REACHED_C = 0.1
#: A stage of the setpoint going up or down that has not reached its end after this many
#: times its planned time (plus OVERDUE_MARGIN_S of bench time) is a chamber that does not
#: follow its ramp: the run stops, resumable, rather than touring for ever.
OVERDUE_FACTOR = 2.0
OVERDUE_MARGIN_S = 600.0


@dataclass
class RampSchedule:
    """The stage of one run segment's ramp ("up", "hold", "down", "done", as
    procedures.events.RAMP_STAGES plus "done") and when (bench s) it began."""

    spec: RampSpec
    stage: str = "up"
    stage_from_s: float | None = None
    #: bench seconds of each stage change, for the record
    changes: list[tuple[str, float]] = field(default_factory=list)

    @property
    def target_c(self) -> float:
        """The setpoint the chamber is sent in this stage."""
        if self.stage == "down":
            assert self.spec.down_to_c is not None
            return self.spec.down_to_c
        return self.spec.to_c

    @property
    def done(self) -> bool:
        """The schedule is over."""
        return self.stage == "done"

    def planned_s(self) -> float:
        """Bench seconds the current stage should take (from the far end of its span)."""
        s = self.spec
        if self.stage == "up":
            return abs(s.to_c - s.from_c) / s.rate_c_per_min * 60.0
        if self.stage == "down":
            assert s.down_to_c is not None
            return abs(s.to_c - s.down_to_c) / s.rate_c_per_min * 60.0
        return s.hold_min * 60.0

    def advance(self, working_setpoint_c: float | None, bench_s: float) -> list[str]:
        """Move on as far as the chamber and the bench time allow; the stages entered, in
        order (empty: unchanged). `working_setpoint_c` None: not known (not moved on)."""
        if self.stage_from_s is None:
            self.stage_from_s = bench_s
        entered: list[str] = []
        while True:
            nxt = self._next(working_setpoint_c, bench_s)
            if nxt is None:
                return entered
            self.stage, self.stage_from_s = nxt, bench_s
            self.changes.append((nxt, bench_s))
            entered.append(nxt)

    def _next(self, wsp: float | None, bench_s: float) -> str | None:
        assert self.stage_from_s is not None
        if self.stage in ("up", "down"):
            if wsp is None or abs(wsp - self.target_c) > REACHED_C:
                return None
            return "hold" if self.stage == "up" else "done"
        if self.stage == "hold":
            if bench_s - self.stage_from_s < self.spec.hold_min * 60.0:
                return None
            return "done" if self.spec.down_to_c is None else "down"
        return None

    def overdue(self, bench_s: float) -> bool:
        """The setpoint has been going up or down far longer than planned."""
        if self.stage not in ("up", "down") or self.stage_from_s is None:
            return False
        return (bench_s - self.stage_from_s
                > OVERDUE_FACTOR * self.planned_s() + OVERDUE_MARGIN_S)
