"""A unit's calibration history across benches, its drift, and its control charts.

Read through the `Store` Protocol only, so an SQLite file and a PostgreSQL lab database
give the same history. A unit's calibration is the latest fit revision of a session that
is not verify-only (a verify-only revision reuses another session's calibration, it is
not a new measurement of the unit). Parameters come from the stored result JSON with
their standard uncertainty; degrees and nT as in RESULT.json.

From a production script (docs/lab.md):

    from procedures.history import read_charts, read_history
    h = read_history("CS-0042", db="postgresql://lab@db/magbench")
    print([d for d in h.drifts if d.significant])
    view = read_charts("CS-0042", db="lab.sqlite")  # view.charts, view.check_standard_of
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from procedures import control_chart
from procedures.errors import ProceduresInputError
from procedures.fit_summary import FitSummary
from procedures.store import Store

#: the triads a result holds, as the history names them ("mag.offset_x")
TRIADS = (("mag", "magnetometer"), ("acc", "accelerometer"))
#: the verification errors a control chart follows (after correction, held-out set)
VERIFICATION = (("azimuth_rms_after", "rms"), ("azimuth_max_after", "max_abs"))
#: coverage factor of the expanded uncertainty of a drift
K_EXPANDED = 2.0


class UnknownUnitError(ProceduresInputError):
    """No session of this serial in the store."""


@dataclass(frozen=True)
class Parameter:
    """One calibrated parameter with its standard uncertainty (deg, nT, 1 or m/s^2)."""

    value: float
    u1: float
    unit: str

    @property
    def expanded(self) -> float:
        """U (k=2)."""
        return K_EXPANDED * self.u1


@dataclass(frozen=True)
class Calibration:
    """One calibration of the unit: which session, bench and revision, and what it found."""

    session_id: int
    uid: str
    bench_id: str
    created_at: str  # the session's, ISO UTC: when the unit was measured
    revision: int
    passed: bool | None
    #: "mag.sensitivity_x" ... "acc.offset_z" (the accelerometer's only when fitted)
    parameters: dict[str, Parameter]
    #: VERIFICATION names -> azimuth error after correction (deg), NaN when not verified
    verification: dict[str, float]

    @property
    def date(self) -> str:
        """The session's date, YYYY-MM-DD."""
        return self.created_at[:10]


@dataclass(frozen=True)
class Drift:
    """A parameter's change from one calibration to the next, U = k sqrt(u1^2 + u2^2)."""

    name: str
    from_session: int
    to_session: int
    diff: float
    expanded: float
    unit: str

    @property
    def significant(self) -> bool:
        """|diff| > U: the change is larger than the two calibrations can explain."""
        return abs(self.diff) > self.expanded


@dataclass(frozen=True)
class UnitHistory:
    """Every calibration of a unit in time order and the drifts between consecutive ones."""

    serial: str
    n_sessions: int  # every session of the unit, calibrated or not
    calibrations: tuple[Calibration, ...]
    drifts: tuple[Drift, ...]

    def parameter_names(self) -> list[str]:
        """The parameters of any calibration, in result order."""
        names: list[str] = []
        for c in self.calibrations:
            names += [n for n in c.parameters if n not in names]
        return names


@dataclass(frozen=True)
class QuantityChart:
    """A control chart of one quantity of a unit: its points are `calibrations`."""

    quantity: str
    unit: str
    calibrations: tuple[Calibration, ...]
    chart: control_chart.Chart


def _parameters(result_json: str) -> dict[str, Parameter]:
    from calibration.result import CalibrationResult

    result = CalibrationResult.from_json(result_json)
    out: dict[str, Parameter] = {}
    for short, attr in TRIADS:
        triad = getattr(result, attr)
        if triad is None:
            continue
        for name, est in triad.parameters().items():
            if est.unit == "rad":  # degrees at every boundary a person sees
                out[f"{short}.{name}"] = Parameter(math.degrees(est.value),
                                                   math.degrees(est.sigma), "deg")
            else:
                out[f"{short}.{name}"] = Parameter(est.value, est.sigma, est.unit)
    return out


def _verification(summary: FitSummary) -> dict[str, float]:
    after = summary.verification.get("after", {}).get("azimuth", {})
    out = {}
    for name, key in VERIFICATION:
        v = after.get(key)
        out[name] = float(v) if isinstance(v, int | float) else math.nan
    return out


def unit_sessions(store: Store, serial: str) -> list[int]:
    """The sessions of a unit, in store order."""
    return [sid for sid in store.session_ids() if store.session(sid).unit_serial == serial]


def unit_history(store: Store, serial: str) -> UnitHistory:
    """Every calibration of `serial` (UnknownUnitError when the store has no session of it)."""
    sids = unit_sessions(store, serial)
    if not sids:
        raise UnknownUnitError(f"unit {serial!r}: no session of this serial in the store "
                               f"{store.identity}")
    cals = []
    for sid in sids:
        fit = next((f for f in reversed(store.fits(sid))
                    if f.options.get("mode") != "verify-only"), None)
        if fit is None:
            continue
        info = store.session(sid)
        cals.append(Calibration(
            sid, info.uid, str(info.bench.get("id", info.bench_id)), info.created_at,
            fit.revision, fit.passed, _parameters(fit.result_json),
            _verification(FitSummary.from_dict(fit.summary))))
    cals.sort(key=lambda c: (c.created_at, c.session_id))
    return UnitHistory(serial, len(sids), tuple(cals), tuple(drifts(cals)))


def drifts(cals: Sequence[Calibration]) -> list[Drift]:
    """Each parameter's change between consecutive calibrations that both have it."""
    out = []
    for a, b in zip(cals, cals[1:], strict=False):
        for name, pb in b.parameters.items():
            pa = a.parameters.get(name)
            if pa is None:
                continue
            out.append(Drift(name, a.session_id, b.session_id, pb.value - pa.value,
                             K_EXPANDED * math.hypot(pa.u1, pb.u1), pb.unit))
    return out


def check_standard_benches(store: Store, serial: str) -> list[str]:
    """The benches whose stored bench file names `serial` as their check standard."""
    out: list[str] = []
    for sid in store.session_ids():
        bench = store.session(sid).bench
        if bench.get("check_standard") == serial and str(bench.get("id")) not in out:
            out.append(str(bench.get("id")))
    return out


def control_charts(history: UnitHistory) -> list[QuantityChart]:
    """A chart per calibrated parameter and per verification error of the unit
    (control_chart.TooFewPoints as a ProceduresInputError below MIN_POINTS calibrations)."""
    n = len(history.calibrations)
    if n < control_chart.MIN_POINTS:
        raise ProceduresInputError(
            f"unit {history.serial!r}: {n} calibration(s) in the store; a control chart "
            f"needs at least {control_chart.MIN_POINTS}")
    out = []
    quantities = [(name, "") for name in history.parameter_names()]
    quantities += [(name, "deg") for name, _ in VERIFICATION]
    for name, unit in quantities:
        pts = [(c, c.parameters[name].value if name in c.parameters else c.verification[name])
               for c in history.calibrations
               if name in c.parameters or math.isfinite(c.verification.get(name, math.nan))]
        if len(pts) < control_chart.MIN_POINTS:
            continue  # e.g. the accelerometer fitted only in some sessions
        unit = unit or next(c.parameters[name].unit for c, _ in pts)
        out.append(QuantityChart(name, unit, tuple(c for c, _ in pts),
                                 control_chart.chart([v for _, v in pts])))
    return out


@dataclass(frozen=True)
class UnitCharts:
    """A unit's history, its control charts and the benches that name it their check
    standard."""

    history: UnitHistory
    charts: list[QuantityChart]
    check_standard_of: list[str]


@contextmanager
def _reading(db: str | Path | Store | None) -> Iterator[Store]:
    """The store given, or the one `db` names opened read-only (never created nor
    migrated) and closed."""
    if db is not None and not isinstance(db, str | Path):
        yield db
        return
    from procedures.store.select import open_store

    store = open_store(db, create=False, read_only=True)
    try:
        yield store
    finally:
        store.close()


def read_history(serial: str, db: str | Path | Store | None = None) -> UnitHistory:
    """`unit_history` of the store `db` names (an SQLite file, a postgresql:// URL, an open
    Store; default MAGBENCH_DB, else the default file)."""
    with _reading(db) as store:
        return unit_history(store, serial)


def read_charts(serial: str, db: str | Path | Store | None = None) -> UnitCharts:
    """The unit's history and control charts (a ProceduresInputError below MIN_POINTS
    calibrations) and the benches naming it their check standard."""
    with _reading(db) as store:
        h = unit_history(store, serial)
        benches = check_standard_benches(store, serial)
    try:
        charts = control_charts(h)
    except ProceduresInputError as exc:
        if not benches:
            raise
        raise ProceduresInputError(f"{exc} (it is the check standard of bench "
                                   f"{', '.join(benches)})") from None
    return UnitCharts(h, charts, benches)
