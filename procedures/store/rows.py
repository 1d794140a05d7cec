"""The typed rows the session store returns (every backend returns these, nothing else)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class PlanEntry:
    """One planned attitude of a session, in run order (angles in degrees)."""

    idx: int
    key: str
    role: str
    alpha_deg: float
    theta_deg: float
    phi_deg: float
    #: the index of its PlateauRow; None: run at room temperature (every older session)
    plateau: int | None = None


@dataclass(frozen=True)
class PlateauRow:
    """A temperature plateau of a session: the setpoint (deg C), its role and its soak rule
    (band_c, max_slope_c_per_min, window_s, timeout_s)."""

    idx: int
    key: str
    role: str
    setpoint_c: float
    soak: dict[str, float]


@dataclass(frozen=True)
class ReadingRow:
    """One raw probe reading as stored."""

    host_time: float
    seq: int
    t_ms: int
    mag: tuple[float, float, float]
    acc: tuple[float, float, float]
    temp_c: float


@dataclass(frozen=True)
class AttemptDone:
    """The record that completes one attempt at an attitude."""

    attempt_id: int
    plan_idx: int
    actual: tuple[float, float, float]
    settle: dict[str, Any]
    first_reading_id: int
    last_reading_id: int
    n_readings: int


@dataclass(frozen=True)
class FitRevision:
    """One stored fit of a session (revisions count up from 1, never overwritten)."""

    revision: int
    created_at: str
    options: dict[str, Any]
    result_json: str
    verification_json: str | None
    passed: bool | None
    summary: dict[str, Any]


@dataclass(frozen=True)
class SessionInfo:
    """A session's identity and metadata (the row in `sessions`)."""

    id: int
    uid: str
    created_at: str
    operator: str
    unit_serial: str
    probe_model: str
    probe_serial: str
    probe_firmware: str
    bench_id: str
    bench: dict[str, Any]
    procedure_name: str
    procedure_text: str
    procedure_sha256: str
    simulated: bool
    sim: dict[str, Any] | None
    software_version: str


@dataclass(frozen=True)
class SessionSummary:
    """What `magbench sessions` lists for one session."""

    info: SessionInfo
    status: str
    n_planned: int
    n_done: int
    n_readings: int
    last_fit_revision: int | None
    last_fit_passed: bool | None
    extra: dict[str, Any] = field(default_factory=dict)



@dataclass(frozen=True)
class AttemptRecord:
    """One attempt at an attitude as stored; the `done` fields are None while incomplete."""

    attempt_id: int
    plan_idx: int
    started_at: float
    actual: tuple[float, float, float] | None
    first_reading_id: int | None
    last_reading_id: int | None
    n_readings: int | None


@dataclass(frozen=True)
class StoredReading:
    """One stored reading with its store id, attempt and phase (move, settle, acquire, idle)."""

    id: int
    attempt_id: int
    phase: str
    reading: ReadingRow


@dataclass(frozen=True)
class RawData:
    """Everything the raw-data digest covers: identity, plan, every attempt and reading,
    and the reference magnetometer's frames."""

    session: SessionInfo
    plan: list[PlanEntry]
    attempts: list[AttemptRecord]
    readings: list[StoredReading]
    #: a session's plateaus (empty: a room-temperature session, digested as it always was)
    plateaus: list[PlateauRow] = field(default_factory=list)
    #: its reference-magnetometer frames in arrival order (empty: a session without a
    #: reference, digested as it always was)
    reference: list[ReferenceRow] = field(default_factory=list)


@dataclass(frozen=True)
class SessionFile:
    """A file a session was run with (a device profile), stored as text at `run`.

    `kind` says what it is (``turntable-profile``, ``probe-profile``), `source` the
    resolved path it was read from, `sha256` the hex digest of `text` as UTF-8.
    """

    kind: str
    source: str
    sha256: str
    text: str


def profile_kind(device: str) -> str:
    """The `SessionFile.kind` a device's profile is stored under ("probe" ->
    "probe-profile")."""
    return f"{device}-profile"


#: the kind the reference magnetometer's profile is stored under (written by `run`,
#: read by a resume, `magbench check` and the certificate)
REFERENCE_PROFILE_KIND = profile_kind("refmag")


@dataclass(frozen=True)
class ReferenceRow:
    """One raw reference-magnetometer frame as stored: host arrival time (s, time.time()),
    the reference's frame seq and own clock (UTC ms), field nT in its own axes (as sent,
    before any rotation), its sensor temperature (deg C)."""

    host_time: float
    seq: int
    utc_ms: int
    field_nt: tuple[float, float, float]
    temp_c: float


@dataclass(frozen=True)
class ReferenceStatusRow:
    """The reference line's health and clock at host time `at` (s): the clock offset (host
    minus reference, s; None until enough frames) with the median latency above it, and the
    reader's counters since the line was opened."""

    at: float
    offset_s: float | None
    median_latency_s: float | None
    frames: int
    checksum_errors: int
    garbage_bytes: int
    malformed: int
    out_of_range: int
    lost_frames: int
    reconnects: int
