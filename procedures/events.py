"""What a run tells its listeners: one frozen dataclass per kind of event.

Listeners (the CLI's progress bar and event log, the GUI's Qt bridge) dispatch on the
type (`isinstance` / `match`), never on a string. Every event keeps the `kind` and the
plain data (`to_dict()`: degrees, nT, m/s^2, s) that the JSON-lines event log and the
store's events table have always held, so old logs and stores read the same.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

if TYPE_CHECKING:
    from procedures.fit_summary import FitSummary


@dataclass(frozen=True, kw_only=True)
class Event:
    """The base of every event: its kind (a class constant) and when it happened."""

    kind: ClassVar[str] = "event"
    time: float = field(default_factory=time.time, compare=False)

    def to_dict(self) -> dict[str, Any]:
        """The event's data as stored and logged (without `kind` and `time`)."""
        d = asdict(self)
        d.pop("time")
        return d


@dataclass(frozen=True)
class SessionStarted(Event):
    """A run of a session is about to start (`resumed_at`: the plan index, if resumed)."""

    kind: ClassVar[str] = "session"
    id: int
    uid: str
    unit: str
    procedure: str
    attitudes: int
    resumed_at: int | None = None

    def to_dict(self) -> dict[str, Any]:
        d = super().to_dict()
        if self.resumed_at is None:
            del d["resumed_at"]
        return d


@dataclass(frozen=True)
class RunStarted(Event):
    """The engine starts: attitudes already done of the plan's total, the next index."""

    kind: ClassVar[str] = "start"
    resumed: bool
    done: int
    total: int
    next: int | None


@dataclass(frozen=True)
class Progress(Event):
    """Attitudes done of the total, and the estimated seconds left."""

    kind: ClassVar[str] = "progress"
    done: int
    total: int
    eta_s: float


@dataclass(frozen=True)
class AttitudeStarted(Event):
    """The table is commanded to a planned attitude (a new attempt)."""

    kind: ClassVar[str] = "attitude"
    idx: int
    key: str
    role: str
    commanded: list[float]
    attempt: int
    estimated_move_s: float | None


@dataclass(frozen=True)
class Moved(Event):
    """The table reached the attitude (the actual angles, degrees)."""

    kind: ClassVar[str] = "moved"
    idx: int
    actual: list[float]


@dataclass(frozen=True)
class SettleDwell(Event):
    """Settling: the fixed dwell after in-position."""

    kind: ClassVar[str] = "settle"
    state: ClassVar[str] = "dwell"
    dwell_s: float

    def to_dict(self) -> dict[str, Any]:
        return {"state": self.state, "dwell_s": self.dwell_s}


@dataclass(frozen=True)
class Settled(Event):
    """Settling: one stability check over the last window of readings."""

    kind: ClassVar[str] = "settle"
    stable: bool
    mag_spread_nt: float
    acc_spread_ms2: float

    @property
    def state(self) -> str:
        """"stable" or "waiting", as logged."""
        return "stable" if self.stable else "waiting"

    def to_dict(self) -> dict[str, Any]:
        return {"state": self.state, "mag_spread_nt": self.mag_spread_nt,
                "acc_spread_ms2": self.acc_spread_ms2}


@dataclass(frozen=True)
class SettleTimeout(Event):
    """An attitude did not settle within the timeout (recorded as not stable)."""

    kind: ClassVar[str] = "settle_timeout"
    dwell_s: float
    stable: bool
    settle_s: float
    window: int
    mag_spread_nt: float | None
    acc_spread_ms2: float | None


@dataclass(frozen=True)
class SoakStarted(Event):
    """The chamber is set to a plateau's setpoint; the probe is soaking (a new attempt at the
    plateau's first attitude still to do)."""

    kind: ClassVar[str] = "soak_start"
    plateau: int
    key: str
    setpoint_c: float
    attempt: int
    band_c: float
    max_slope_c_per_min: float
    window_s: float
    timeout_s: float


@dataclass(frozen=True)
class Soaking(Event):
    """Soaking: the probe's temperature and its slope over the window so far."""

    kind: ClassVar[str] = "soak"
    plateau: int
    probe_c: float
    slope_c_per_min: float | None
    elapsed_s: float


@dataclass(frozen=True)
class SoakOutcome(Event):
    """How a soak ended (`soak_s`: bench seconds from the setpoint to the end; the probe
    temperatures of the last window: first, last, min, max, mean)."""

    kind: ClassVar[str] = "soak_end"
    plateau: int
    key: str
    setpoint_c: float
    soaked: bool
    soak_s: float
    readings: int
    slope_c_per_min: float | None
    first_c: float | None
    last_c: float | None
    min_c: float | None
    max_c: float | None
    mean_c: float | None


@dataclass(frozen=True)
class Soaked(SoakOutcome):
    """The probe is at the plateau: inside the band, its slope under the limit over the
    window."""

    kind: ClassVar[str] = "soaked"


@dataclass(frozen=True)
class SoakTimeout(SoakOutcome):
    """A plateau did not soak within its timeout (recorded as not soaked; the run goes on)."""

    kind: ClassVar[str] = "soak_timeout"


@dataclass(frozen=True)
class ChamberPolled(Event):
    """One poll of the chamber while a run uses it (soaks and the attitudes after): air
    and working setpoint deg C (`air_c` None: broken sensor), heater output % (negative
    while cooling) and the controller's status bits. For listeners only (a plot of the
    air against the probe's temperature), not stored: it comes every CHAMBER_POLL_S."""

    kind: ClassVar[str] = "chamber"
    air_c: float | None
    working_setpoint_c: float
    heater_pct: float
    at_setpoint: bool
    ramping: bool
    alarm: bool
    sensor_break: bool
    over_temperature: bool

    @classmethod
    def of(cls, status: Any) -> ChamberPolled:
        """The event of a `drivers.types.ChamberStatus`."""
        return cls(air_c=status.air_c, working_setpoint_c=float(status.working_setpoint_c),
                   heater_pct=float(status.heater_pct), at_setpoint=bool(status.at_setpoint),
                   ramping=bool(status.ramping), alarm=bool(status.alarm),
                   sensor_break=bool(status.sensor_break),
                   over_temperature=bool(status.over_temperature))


@dataclass(frozen=True)
class Acquiring(Event):
    """The acquisition of an attitude's readings starts."""

    kind: ClassVar[str] = "acquire"
    readings: int | None
    seconds: float | None


@dataclass(frozen=True)
class Recorded(Event):
    """An attitude is complete in the store."""

    kind: ClassVar[str] = "recorded"
    idx: int
    key: str
    readings: int
    actual: list[float]
    settle: dict[str, Any]


@dataclass(frozen=True)
class Reading(Event):
    """One committed reading (published by the recorder thread)."""

    kind: ClassVar[str] = "reading"
    id: int
    attempt: int
    phase: str
    seq: int
    t_ms: int
    host_time: float
    mag: list[float]
    acc: list[float]
    temp_c: float


@dataclass(frozen=True)
class Paused(Event):
    """Paused before plan entry `before`."""

    kind: ClassVar[str] = "pause"
    before: int


@dataclass(frozen=True)
class Resumed(Event):
    """Continuing before plan entry `before`."""

    kind: ClassVar[str] = "resume"
    before: int


@dataclass(frozen=True)
class RunAborted(Event):
    """The operator aborted (table stopped, data kept) after `done` attitudes."""

    kind: ClassVar[str] = "abort"
    done: int


@dataclass(frozen=True)
class Fault(Event):
    """A hardware or store fault stopped the run (table stopped, session resumable)."""

    kind: ClassVar[str] = "fault"
    error: str
    type: str


@dataclass(frozen=True)
class RunStopped(Event):
    """The engine stopped: completed, aborted or failed (with the error)."""

    kind: ClassVar[str] = "stop"
    status: str
    done: int
    total: int
    error: str | None = None

    def to_dict(self) -> dict[str, Any]:
        d = super().to_dict()
        if self.error is None:
            del d["error"]
        return d


@dataclass(frozen=True)
class FitDone(Event):
    """The recorded session was fitted and verified: a new revision."""

    kind: ClassVar[str] = "fit"
    revision: int
    passed: bool | None
    summary: FitSummary

    def to_dict(self) -> dict[str, Any]:
        return {"revision": self.revision, "passed": self.passed,
                "summary": self.summary.to_dict()}


@dataclass(frozen=True)
class FitFailed(Event):
    """Every attitude is recorded but the fit refused the data (why, in one line)."""

    kind: ClassVar[str] = "fit_failed"
    error: str
    type: str


@dataclass(frozen=True)
class ReferenceConnected(Event):
    """The reference magnetometer answered at the start of a run segment: who it is, on
    which port, its axes (local directions of its x, y, z) and whether it is optional."""

    kind: ClassVar[str] = "reference"
    model: str
    serial: str
    firmware: str
    port: str
    axes: list[str]
    optional: bool


@dataclass(frozen=True)
class ReferenceReading(Event):
    """The field the reference sees, for listeners (the live plot), at most a few per
    second: host time (s), the variation since the segment's first frame in NED (nT), the
    field's rate of change (nT/s) and whether it exceeds the bench's limit. Not stored
    (the frames themselves are, in their own table)."""

    kind: ClassVar[str] = "reference_reading"
    host_time: float
    variation_nt: list[float]
    rate_nt_per_s: float
    disturbed: bool


@dataclass(frozen=True)
class FieldDisturbed(Event):
    """A spell when the field changed faster than the bench's limit: host times (s) of its
    start and end (None: still disturbed when the segment stopped), the largest rate
    (nT/s) and the limit."""

    kind: ClassVar[str] = "disturbed"
    start_host_time: float
    end_host_time: float | None
    max_rate_nt_per_s: float
    limit_nt_per_s: float


@dataclass(frozen=True)
class ReferenceLost(Event):
    """An optional reference stopped (why): the run goes on without it; the analysis then
    floats the field where it has no reference frames."""

    kind: ClassVar[str] = "reference_lost"
    error: str


@dataclass(frozen=True)
class Notice(Event):
    """Something the operator should know that is not a fault (e.g. a resumed run uses the
    device profile stored with the session because the file on disk has changed)."""

    kind: ClassVar[str] = "notice"
    message: str = ""


@dataclass(frozen=True)
class UncertaintyPredicted(Event):
    """After a recorded fit attitude, the incremental refit's predicted expanded uncertainty
    (k=2, deg) of azimuth, zenith and toolface at the held-out attitudes (None: not yet
    identifiable, `reason` says why; or no accelerometer), the seconds since the run
    segment started and the rule's targets by quantity ("az", "zen", "tf"; deg)
    (procedures.adaptive)."""

    kind: ClassVar[str] = "uncertainty"
    after_attitudes: int
    u_az_deg: float | None
    u_zen_deg: float | None
    u_tf_deg: float | None
    elapsed_s: float
    reason: str = ""
    targets: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class TargetReached(Event):
    """The stop rule's targets are met and the held-out attitudes pass: acquisition stops
    and the plan entries in `skipped` (indices) are not run; the session is complete."""

    kind: ClassVar[str] = "target_reached"
    after_attitudes: int
    u_az_deg: float | None
    u_zen_deg: float | None
    u_tf_deg: float | None
    targets: dict[str, float]
    skipped: list[int]
    reason: str


@dataclass(frozen=True)
class TargetNotReached(Event):
    """The whole plan ran without the stop rule being met (why, in `reason`)."""

    kind: ClassVar[str] = "target_not_reached"
    after_attitudes: int
    u_az_deg: float | None
    u_zen_deg: float | None
    u_tf_deg: float | None
    targets: dict[str, float]
    reason: str


#: the stages of a ramp's schedule (RampStarted.stage, RampStage.stage): the setpoint
#: going to to_c, held there, going to down_to_c
RAMP_STAGES = ("up", "hold", "down")


@dataclass(frozen=True)
class RampStarted(Event):
    """The chamber's ramp limit and setpoint are written and the table starts touring the
    ramp's attitudes (`stage`: where the schedule starts, "up" unless a resumed run
    continues a ramp in its hold or on the way down; `rate_hz`: the probe's rate)."""

    kind: ClassVar[str] = "ramp_start"
    plateau: int
    key: str
    from_c: float
    to_c: float
    rate_c_per_min: float
    hold_min: float
    down_to_c: float | None
    readings: int
    rate_hz: float
    stage: str
    resumed: bool
    #: the controller's ramp limit before the session's ramp wrote its own (deg C/min, 0:
    #: none; None: not read): written back when the ramp is over or the run stops
    limit_before_c_per_min: float | None = None


@dataclass(frozen=True)
class RampStage(Event):
    """The ramp's schedule moved on: the working setpoint reached to_c ("hold") or the hold
    is over and the setpoint goes to down_to_c ("down"); `bench_s`: bench seconds since
    this segment's RampStarted; `visits`: visits recorded in this segment so far."""

    kind: ClassVar[str] = "ramp_stage"
    plateau: int
    stage: str
    working_setpoint_c: float | None
    bench_s: float
    visits: int


@dataclass(frozen=True)
class RampDone(Event):
    """The ramp's schedule is over (this segment's visits and bench seconds; the probe's
    temperatures over the ramp's visits in this segment)."""

    kind: ClassVar[str] = "ramp_done"
    plateau: int
    key: str
    visits: int
    bench_s: float
    min_c: float | None
    max_c: float | None


#: the events a session's record keeps in the store's events table (the engine writes the
#: run's own and the stop rule's, procedures.adaptive; procedures.api a failed fit); the
#: rest are for listeners only
STORED: tuple[type[Event], ...] = (Notice, RunStarted, Paused, Resumed, SettleTimeout, RunAborted,
                                   Fault, RunStopped, FitFailed, SoakStarted, Soaked,
                                   SoakTimeout, ReferenceConnected, FieldDisturbed,
                                   ReferenceLost, UncertaintyPredicted, TargetReached,
                                   TargetNotReached, RampStarted, RampStage, RampDone)
