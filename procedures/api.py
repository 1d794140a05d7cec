"""The Python API for production scripts (and what the CLI calls).

    from procedures.api import run_calibration
    for sn in ("A1001", "A1002"):
        out = run_calibration("standard-36", sn, bench="bench.toml", db="lab.sqlite")
        print(sn, out.session_id, "PASS" if out.passed else "FAIL")

Every function opens the store before it touches a device, so a locked or corrupted
store stops the run before anything moves, and checks the probe's serial before it
records anything.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from drivers.identifiers import check_identifier
from procedures import preflight
from procedures.analysis import FitReport, analyse, software_version
from procedures.bench import DEFAULT_PROBE_LAG_S, DEFAULT_RAMP_C_PER_MIN, Bench, load_bench
from procedures.engine import Engine, Listener, RunOutcome, TimeScale
from procedures.errors import (
    ProceduresInputError,
    RunFailed,
    SerialMismatchError,
    StoreError,
)
from procedures.events import (
    FitDone,
    FitFailed,
    Notice,
    ReferenceConnected,
    SessionStarted,
)
from procedures.fit_summary import FitSummary
from procedures.ordering import optimise
from procedures.procedure import PlanItem, Procedure, load_procedure, parse_procedure
from procedures.simbench import (
    SimOptions,
    SoakClock,
    default_bench,
    ramp_time_scale,
    unit_truth,
)
from procedures.store import PlateauRow, SessionFile, Store, derived
from procedures.store import select as store_select
from procedures.store.rows import REFERENCE_PROFILE_KIND, profile_kind


@dataclass(frozen=True)
class CalibrationOutcome:
    """How a run ended; `exit_code` is the CLI's: 0 pass, 1 out of tolerance, 2 error."""

    session_id: int
    uid: str
    status: str
    done: int
    total: int
    passed: bool | None = None
    revision: int | None = None
    summary: FitSummary | None = None
    error: str | None = None
    #: a simulated thermal run: the bench seconds its simulated world stood for
    simulated_bench_s: float | None = None

    @property
    def exit_code(self) -> int:
        """0 completed and passed, 1 completed and out of tolerance, 2 anything else."""
        if self.status == "completed" and self.passed is not None:
            return 0 if self.passed else 1
        return 2


def open_store(db: str | Path | None = None, create: bool = True,
               read_only: bool = False) -> Store:
    """The session store `db` names: an SQLite file, or a PostgreSQL database by its
    ``postgresql://`` URL (default: MAGBENCH_DB, else one file in the user's data
    directory); `read_only`: see `procedures.store.select.open_store`."""
    return store_select.open_store(db, create=create, read_only=read_only)


def _as_store(db: str | Path | Store | None, create: bool) -> Store:
    """An open store as given, or the one `db` names."""
    return db if db is not None and not isinstance(db, str | Path) else open_store(db, create)


def session_lock(store: Store, session_id: int) -> AbstractContextManager[None]:
    """One process records a session at a time, however it reached the store (the
    store locks on its own identity: for a file, its resolved path)."""
    return store.lock_session(session_id)


@dataclass
class _Devices:
    """A bench's connected turntable and probe (and the simulators behind them, if any)."""

    turntable: Any
    probe: Any
    sim: Any = None  # drivers.sim.SimulatedBench when simulated
    files: list[SessionFile] = dataclasses.field(default_factory=list)  # profiles used
    notices: list[str] = dataclasses.field(default_factory=list)  # e.g. a profile changed
    chamber: Any = None  # a connected drivers.chamber driver when the run needs one
    reference: Any = None  # an open drivers.refmag.Refmag when the bench has [reference]

    def description(self) -> str:
        """Where the drivers are connected, in one line (for a status bar or a log)."""
        if self.sim is not None:
            return (f"simulators: turntable {self.sim.modbus_address}, "
                    f"probe {self.sim.probe_path}")
        tprof = self.turntable.profile
        where = (f"turntable {tprof.host}:{tprof.port}" if tprof.transport == "tcp"
                 else f"turntable {tprof.serial_port}")
        return f"{where}, probe {self.probe.port}"

    def close(self) -> None:
        for f in (getattr(self.probe, "close", None), getattr(self.turntable, "close", None),
                  getattr(self.chamber, "close", None), getattr(self.reference, "close", None),
                  getattr(self.sim, "stop", None)):
            if f is not None:
                with contextlib.suppress(Exception):
                    f()


def profile_path(value: str, bench: Bench, kind: str) -> Path:
    """A bench file's device profile: next to the bench file, as given, or a reference one."""
    from drivers.profiles import reference_profile

    p = Path(value)
    if not p.is_absolute() and bench.source and not bench.source.startswith("<"):
        cand = Path(bench.source).parent / p
        if cand.exists():
            return cand
    if p.exists():
        return p
    try:
        return Path(reference_profile(value))
    except Exception:
        raise ProceduresInputError(
            f"{bench.source}: {kind}.profile: no profile file or reference profile {value!r}"
        ) from None


#: the reference profile a bench file's [turntable], [probe] or [chamber] defaults to
DEFAULT_PROFILES = {"turntable": "turntable-tcp", "probe": "probe-ascii",
                    "chamber": "chamber-tcp"}


def profile_file(bench: Bench, kind: str) -> SessionFile:
    """The bench's `kind` ("turntable", "probe", "chamber") profile as found now: resolved
    path, text and SHA-256, as `run` stores it with the session."""
    default = DEFAULT_PROFILES[kind]
    path = profile_path(str(getattr(bench, kind).get("profile", default)), bench, kind)
    return _session_file(path, kind, kind)


def reference_profile_file(bench: Bench) -> SessionFile:
    """The bench's reference magnetometer profile ([reference] profile) as found now, as
    `run` stores it with the session (kind REFERENCE_PROFILE_KIND)."""
    assert bench.reference is not None
    path = profile_path(bench.reference.profile, bench, "reference")
    return _session_file(path, "refmag", "reference")


def _session_file(path: Path, kind: str, what: str) -> SessionFile:
    """The profile at `path` as a `{kind}-profile` SessionFile (a `what` profile)."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ProceduresInputError(f"{path}: cannot read the {what} profile ({exc})") from None
    return SessionFile(profile_kind(kind), str(path.resolve()), _sha256(text), text)


def stored_profile(files: Sequence[SessionFile], kind: str) -> tuple[SessionFile | None, str]:
    """The `kind` profile a session was run with, and a line saying how the file on disk
    at its recorded path differs (changed or gone; "" if the same); (None, "") if not stored."""
    f = next((x for x in files if x.kind == profile_kind(kind)), None)
    if f is None:
        return None, ""
    try:
        now = _sha256(Path(f.source).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError):
        now = None
    if now == f.sha256:  # nothing worth a word: the stored copy is what is on disk
        return f, ""
    disk = ("is gone from disk" if now is None
            else f"has changed on disk since the run (sha256 {now[:12]}, stored {f.sha256[:12]})")
    return f, (f"{kind} profile {f.source} {disk}; using the copy stored with the session")


def _sha256(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def device_files(bench: Bench, stored: Sequence[SessionFile] | None = None,
                 thermal: bool = False) -> tuple[list[SessionFile], list[str]]:
    """The turntable and probe (and, for a `thermal` run, chamber) profile files to use:
    those stored with a session (resume) where there are, else as found now; and a notice
    per stored file saying how the copy on disk compares."""
    files: list[SessionFile] = []
    notices: list[str] = []
    kinds = ["turntable", "probe", "chamber"] if thermal else ["turntable", "probe"]
    if bench.reference is not None:
        kinds.append("refmag")
    for kind in kinds:
        f, notice = stored_profile(stored or (), kind)
        if f is None:
            f = reference_profile_file(bench) if kind == "refmag" else profile_file(bench, kind)
        elif notice:
            notices.append(notice)
        files.append(f)
    return files, notices


def reference_profile(bench: Bench, files: Sequence[SessionFile] | None = None) -> Any:
    """The bench's reference magnetometer profile, from the REFERENCE_PROFILE_KIND file
    among `files` (the copy stored with a session) when there is one, else as found now;
    its port is the bench's [reference] port when it gives one."""
    from drivers.errors import ProfileError
    from drivers.profiles import load_refmag_profile

    assert bench.reference is not None
    f = next((x for x in files or () if x.kind == REFERENCE_PROFILE_KIND), None)
    if f is None:
        f = reference_profile_file(bench)
    try:
        prof = load_refmag_profile(f.source, f.text)
    except ProfileError as exc:
        raise ProceduresInputError(str(exc)) from None
    port = bench.reference.port
    return dataclasses.replace(prof, port=port) if port else prof


def device_profiles(bench: Bench, files: Sequence[SessionFile] | None = None
                    ) -> tuple[Any, Any, str | None]:
    """The bench's turntable profile (with its connection overrides), probe profile and
    probe port, built from `files` (default: as found now): what `_connect` opens and
    `magbench check` talks to."""
    from drivers.profiles import probe_profile_from_text, turntable_profile_from_text

    by_kind = {f.kind: f for f in (files if files is not None else device_files(bench)[0])}
    tf, pf = by_kind[profile_kind("turntable")], by_kind[profile_kind("probe")]
    tprof = turntable_profile_from_text(tf.text, tf.source)
    overrides = {k: bench.turntable[k] for k in ("host", "port", "serial_port", "device_id")
                 if k in bench.turntable}
    if overrides:
        tprof = dataclasses.replace(tprof, **overrides)
    pprof = probe_profile_from_text(pf.text, pf.source)
    return tprof, pprof, bench.probe.get("port")


def chamber_profile(bench: Bench, files: Sequence[SessionFile] | None = None) -> Any:
    """The bench's chamber profile ([chamber] profile, default the reference "chamber-tcp")
    with its connection overrides, built from the `chamber-profile` among `files` (the
    copy stored with a session) when there is one, else from the file as found now."""
    from drivers.errors import ProfileError
    from drivers.profiles import load_chamber_profile

    f = next((x for x in files or () if x.kind == profile_kind("chamber")), None)
    if f is None:
        f = profile_file(bench, "chamber")
    try:
        prof = load_chamber_profile(f.source, f.text)
    except ProfileError as exc:
        raise ProceduresInputError(str(exc)) from None
    overrides = {k: bench.chamber[k] for k in ("host", "port", "serial_port", "device_id")
                 if k in bench.chamber}
    return dataclasses.replace(prof, **overrides) if overrides else prof


def _connect(bench: Bench, unit: str, sim: SimOptions | None, seed: int | None,
             stored: Sequence[SessionFile] | None = None, thermal: bool = False
             ) -> _Devices:
    """Start the simulators (sim) or open the bench's devices, turntable first (and the
    chamber last when the run is `thermal`).

    `stored`: the files a session was run with (resume): each profile is built from its
    stored text, not re-read relative to the current directory; a session recorded
    before profiles were stored falls back to reading them.
    """
    from drivers.probe import Probe
    from drivers.turntable import Turntable

    simb = None
    files: list[SessionFile] = []
    notices: list[str] = []
    if sim is not None:
        from procedures import simbench

        simb = simbench.start(unit, bench, sim, seed)
        tprof, pprof, port = (simb.turntable_profile,
                              simbench.sim_line_profile(simb.probe_profile), None)
    else:
        files, notices = device_files(bench, stored, thermal)
        tprof, pprof, port = device_profiles(bench, files)
    dev = _Devices(Turntable(tprof), Probe(pprof, port), simb, files, notices)
    try:
        with _device_errors():
            dev.turntable.connect()
            dev.probe.open()
            if thermal:
                from drivers.chamber import open_chamber

                cprof = (simb.chamber_profile if simb is not None
                         else chamber_profile(bench, files))
                dev.chamber = open_chamber(cprof)
                dev.chamber.connect()
        if bench.reference is not None:
            _open_reference(dev, bench, simb, files)
    except BaseException:
        dev.close()
        raise
    return dev


def _open_reference(dev: _Devices, bench: Bench, simb: Any,
                    files: Sequence[SessionFile]) -> None:
    """Open the bench's reference magnetometer line (the simulator's, when simulated); an
    optional one that cannot be opened is left out with a notice, the run goes on."""
    from drivers.errors import DriverError
    from drivers.refmag import Refmag

    assert bench.reference is not None
    sim_prof = getattr(simb, "refmag_profile", None) if simb is not None else None
    if simb is not None and sim_prof is None:
        return  # a simulated bench without a reference simulator
    if sim_prof is not None:
        from procedures import simbench

        prof = simbench.sim_line_profile(sim_prof)
    else:
        prof = reference_profile(bench, files)
    ref = Refmag(prof)
    try:
        ref.open()
    except DriverError as exc:
        if not bench.reference.optional:
            raise
        dev.notices.append(f"the optional reference magnetometer is left out: {exc}")
        return
    dev.reference = ref


#: a bench's connected devices, as `connect_bench` returns them
BenchDevices = _Devices


def connect_bench(bench: Bench, unit: str, sim: SimOptions | None = None,
                  seed: int | None = None, thermal: bool = False) -> BenchDevices:
    """Connect a bench's turntable and probe as `magbench run` does (the GUI too), and
    its chamber when `thermal` (`sim` then has `chamber` set, so its simulator starts).

    With `sim`, start the simulators for `unit` first; otherwise open the devices the
    bench file names, its [turntable]/[probe] address overrides applied. Driver errors
    are RunFailed; on any error nothing is left open.
    """
    return _connect(bench, unit, sim, seed, thermal=thermal)


def run_listeners(dev: BenchDevices, sim: SimOptions | None) -> list[Listener]:
    """The listeners a run on `dev` needs besides the caller's: for a simulated bench with
    a chamber, the clock that speeds its world through soaks (as `magbench run` has)."""
    return _soak_clock(dev, sim)


@contextlib.contextmanager
def _device_errors() -> Iterator[None]:
    """A driver error before the engine runs is one line (nothing recorded yet)."""
    from drivers.errors import DriverError

    try:
        yield
    except DriverError as exc:
        raise RunFailed(str(exc)) from exc


def check_serial(probe: Any, expected: str, what: str) -> Any:
    """The probe's identity, refused (SerialMismatchError) unless its serial is `expected`."""
    with _device_errors():
        ident = probe.identify()
    if str(ident.serial) != expected:
        raise SerialMismatchError(
            f"the probe on the bench reports serial {ident.serial!r}, {what} {expected!r}; "
            f"nothing was recorded")
    return ident


def ready_bench(turntable: Any, probe: Any, procedure: Procedure,
                on_message: Callable[[str], None] | None = None) -> tuple[float, float, float]:
    """Set the probe's rate, clear a latched (not e-stop) fault, home if needed; the attitude.

    Blocks while the table homes: call it off a GUI thread. Driver errors are RunFailed.
    """
    say = on_message or (lambda _msg: None)
    with _device_errors():
        probe.set_rate(int(round(procedure.acquisition.rate_hz)))
        st = turntable.status()
        if st.fault and not st.estop:
            say("clearing the turntable's latched fault…")
            turntable.reset()
            st = turntable.status()
        if not st.homed:
            say("homing the turntable…")
            turntable.home()
            say("turntable homed")
        a, t, p = turntable.attitude().as_tuple()
    return (float(a), float(t), float(p))


def prepare_session(
    store: Store,
    turntable: Any,
    probe: Any,
    bench: Bench,
    procedure: Procedure,
    unit: str,
    *,
    operator: str | None = None,
    sim: SimOptions | None = None,
    on_message: Callable[[str], None] | None = None,
    unit_label: str = "--unit",
    files: Sequence[SessionFile] = (),
    chamber: Any = None,
    reference: Any = None,
    notices: Sequence[str] = (),
    listeners: Sequence[Listener] = (),
) -> int:
    """Check the serial, ready the bench, order the plan and record a new session; its id.

    The one set-up shared by `run_calibration` and the GUI: the pre-flight first (plan,
    field, store; nothing moves unless it passes), nothing is recorded unless the
    probe reports `unit`; the plan is ordered from the table's attitude after homing; a
    simulated session records its options and the unit's true parameters (`truth`).
    `unit_label` names where `unit` came from in the mismatch error; `on_message` hears
    "homing the turntable…" and the like (from the calling thread). With a `reference`
    (the bench's open reference magnetometer) its pre-flight runs too, and its identity
    (or, if optional, why it is left out) is recorded with the new session, as are
    `notices`.
    """
    check_identifier(unit, unit_label)
    preflight.require(preflight.before_moving(  # refused here: nothing moved or recorded
        bench, preflight.plan_of(procedure), turntable.profile, store,
        procedure.plateaus, getattr(chamber, "profile", None)))
    ref_ident, ref_notes = reference_preflight(reference, bench)
    ident = check_serial(probe, unit, f"not {unit_label}")
    start = ready_bench(turntable, probe, procedure, on_message)
    items = _ordered_plan(procedure, start, bench)
    sim_rec = None
    if sim is not None:
        sim_rec = {**sim.to_dict(), "truth": unit_truth(unit, sim.chamber).to_dict()}
    sid = store.create_session(
        operator=operator or os.environ.get("USER", "unknown"),
        unit_serial=unit, probe_model=ident.model, probe_serial=ident.serial,
        probe_firmware=ident.firmware, bench_id=bench.id, bench=bench.to_dict(),
        procedure_name=procedure.name, procedure_text=procedure.text,
        plan=[(i.key, i.role, *i.attitude.angles) for i in items],
        simulated=sim is not None, sim=sim_rec, software_version=software_version(),
        files=files,
        plateaus=[PlateauRow(n, q.key, q.role, q.setpoint_c, dataclasses.asdict(q.soak))
                  for n, q in enumerate(procedure.plateaus)],
        plan_plateaus=([procedure.plateaus.index(i.plateau) for i in items if i.plateau]
                       if procedure.plateaus else ()),
    )
    for message in [*notices, *ref_notes]:
        _note(store, sid, Notice(message=message), listeners)
    if ref_ident is not None:
        _note(store, sid, reference_connected(reference, bench, ref_ident), listeners)
    return sid


def reference_preflight(reference: Any, bench: Bench) -> tuple[Any, list[str]]:
    """The reference magnetometer's pre-flight (preflight.reference_checks): refused
    (PreflightFailed, nothing moved or recorded) when it fails, unless the reference is
    optional: then each failed check is a notice and the engine, finding the reference
    still failing, records it lost and goes on. Its identity (None: it did not answer, or
    no reference) and the notices."""
    if reference is None or bench.reference is None:
        return None, []
    checks, ident = preflight.reference_checks(reference, bench.reference, bench)
    if not bench.reference.optional:
        preflight.require(checks)
    return ident, [f"the optional reference magnetometer failed its pre-flight: "
                   f"{c.name}: {c.detail}" for c in checks if not c.ok]


def reference_connected(reference: Any, bench: Bench, ident: Any) -> ReferenceConnected:
    """The stored event naming the reference a run segment records with."""
    assert bench.reference is not None
    return ReferenceConnected(model=ident.model, serial=ident.serial,
                              firmware=ident.firmware, port=str(reference.port),
                              axes=list(bench.reference.axes),
                              optional=bench.reference.optional)


def _note(store: Store, sid: int, event: Any, listeners: Sequence[Listener]) -> None:
    """Store an event in the session's record, then tell the listeners."""
    store.add_event(sid, event.kind, event.to_dict())
    _tell(listeners, event)


def _ordered_plan(procedure: Procedure, start: tuple[float, float, float],
                  bench: Bench) -> list[PlanItem]:
    """The plan in run order: plateau by plateau as written, each plateau's attitudes
    optimised from where the table is (when the procedure says so)."""
    items = procedure.plan_items()
    groups = ([items] if not procedure.plateaus else
              [[i for i in items if i.plateau is q] for q in procedure.plateaus])
    out: list[PlanItem] = []
    for group in groups:
        if procedure.ordering == "optimised" and group:
            group = [group[k] for k in optimise(start, [i.attitude.angles for i in group],
                                                bench.kinematics)]
        out += group
        if group:
            start = group[-1].attitude.angles
    return out


def engine_for(
    store: Store,
    session_id: int,
    turntable: Any,
    probe: Any,
    listeners: Sequence[Listener] = (),
    *,
    move_timeout_s: float | None = 120.0,
    procedure: Procedure | None = None,
    bench: Bench | None = None,
    chamber: Any = None,
    reference: Any = None,
) -> Engine:
    """The engine for a recorded session: its settle and acquisition rules and the bench's
    kinematics from `procedure` and `bench`, or else from the text stored with it (and
    the chamber a session with plateaus needs, and the bench's reference magnetometer,
    checked against the bench's stated total field)."""
    info = store.session(session_id)
    proc = procedure or parse_procedure(info.procedure_text,
                                        f"<session {session_id} procedure>")
    b = bench or Bench.from_dict(info.bench)
    return Engine(store, session_id, turntable, probe, proc.settle, proc.acquisition,
                  b.kinematics, listeners, move_timeout_s=move_timeout_s, chamber=chamber,
                  reference=reference if b.reference is not None else None,
                  reference_setup=b.reference, field_total_nt=b.field.total_nt,
                  stop=proc.stop, ramp=proc.ramp,
                  ramp_c_per_min=float(b.chamber.get("ramp_c_per_min",
                                                     DEFAULT_RAMP_C_PER_MIN)),
                  probe_lag_s=float(b.chamber.get("probe_lag_s", DEFAULT_PROBE_LAG_S)),
                  time_scale=sim_time_scale(listeners, proc.acquisition.rate_hz))


def sim_time_scale(listeners: Sequence[Listener], rate_hz: float) -> TimeScale | None:
    """How much faster than the wall clock a simulated run's soaks and ramps go, from the
    SoakClock among its `listeners` (None: none there, a real bench). A ramp streams at
    the acquisition's `rate_hz`, which caps its speed (simbench.ramp_time_scale)."""
    clock = next((x for x in listeners if isinstance(x, SoakClock)), None)
    if clock is None:
        return None
    soak, ramp = clock.scale, ramp_time_scale(clock.scale, rate_hz)
    return lambda kind: ramp if kind == "ramp" else soak


def session_started(store: Store, session_id: int,
                    resumed_at: int | None = None) -> SessionStarted:
    """The event that opens a run or a resumed run of a session."""
    info = store.session(session_id)
    return SessionStarted(id=session_id, uid=info.uid, unit=info.unit_serial,
                          procedure=info.procedure_name,
                          attitudes=len(store.plan(session_id)), resumed_at=resumed_at)


def prepare_resume(store: Store, session_id: int, turntable: Any, probe: Any,
                   on_message: Callable[[str], None] | None = None, *,
                   notices: Sequence[str] = (),
                   listeners: Sequence[Listener] = (), chamber: Any = None,
                   reference: Any = None) -> int:
    """Check the serial and ready the bench to continue a session; its next plan index.

    The one resume set-up shared by `resume_session` and the GUI: `notices` (which stored
    profile copy is used, and why) are recorded and told first; then the pre-flight of the
    plan still to run; a fully recorded session is refused (it needs a fit, not a run).
    """
    todo = store.next_plan_index(session_id)
    if todo is None:
        raise ProceduresInputError(f"session {session_id} is already fully recorded")
    for message in notices:
        _note(store, session_id, Notice(message=message), listeners)
    info = store.session(session_id)
    done = store.done(session_id)
    ramping = derived.unfinished_ramps(store, session_id)  # toured again, visited or not
    rest = [e for e in store.plan(session_id) if e.idx not in done or e.plateau in ramping]
    plateaus = {q.idx: q for q in store.plateaus(session_id)}
    proc = parse_procedure(info.procedure_text, f"<session {session_id} procedure>")
    by_key = {q.key: q for q in proc.plateaus}
    # each attitude still to run once (a thermal plan repeats them, one per plateau)
    once = {(e.key if e.plateau is None else e.key.split(".", 1)[1]): e for e in rest}
    preflight.require(preflight.before_moving(
        Bench.from_dict(info.bench),
        [(k, e.role, e.alpha_deg, e.theta_deg, e.phi_deg) for k, e in once.items()],
        turntable.profile, store,
        [by_key[plateaus[i].key] for i in sorted({e.plateau for e in rest
                                                  if e.plateau is not None})],
        getattr(chamber, "profile", None)))
    bench = Bench.from_dict(info.bench)
    ref_ident, ref_notes = reference_preflight(reference, bench)
    check_serial(probe, info.unit_serial, f"but session {session_id} is unit")
    for message in ref_notes:
        _note(store, session_id, Notice(message=message), listeners)
    if ref_ident is not None:
        _note(store, session_id, reference_connected(reference, bench, ref_ident), listeners)
    ready_bench(turntable, probe, proc, on_message)
    return todo


def _drive(engine: Engine, on_engine: Callable[[Engine], None] | None) -> Any:
    """Run the engine in its worker thread until it ends; SIGINT or SIGTERM aborts it.

    A signal stops the table at once (a move is cut short), the recorder stores every
    reading taken and the session stays resumable; more signals while stopping change
    nothing (they never interrupt the wait, see procedures/interrupt.py).
    """
    import sys

    from drivers.errors import DriverError
    from procedures.interrupt import ignore_further_stops, stop_requests

    if on_engine is not None:
        on_engine(engine)
    signals: list[str] = []

    def request_stop(name: str) -> None:
        signals.append(name)
        engine.abort()

    with stop_requests(request_stop):
        engine.start()
        table_stopped = False
        while (out := engine.wait(0.1)) is None:
            if signals and not table_stopped:
                table_stopped = True
                print(f"magbench: {signals[0]}: stopping the table; every reading taken "
                      f"is kept", file=sys.stderr, flush=True)
                interrupt = getattr(engine.turntable, "interrupt", engine.turntable.stop)
                try:
                    interrupt()
                except DriverError as exc:  # the engine stops it too on its way out
                    print(f"magbench: {exc}", file=sys.stderr, flush=True)
    if signals:
        ignore_further_stops()
    return out


def run_calibration(
    procedure: str | Path | Procedure,
    unit: str,
    *,
    bench: str | Path | Bench | None = None,
    sim: bool | SimOptions = False,
    db: str | Path | Store | None = None,
    operator: str | None = None,
    listeners: Sequence[Listener] = (),
    free: tuple[str, ...] | None = None,
    robust: str | None = None,
    seed: int | None = None,
    on_engine: Callable[[Engine], None] | None = None,
) -> CalibrationOutcome:
    """Calibrate one probe: move, settle, acquire every attitude, fit, verify, store."""
    check_identifier(unit, "--unit")  # before a simulator starts with it as its serial
    proc = procedure if isinstance(procedure, Procedure) else load_procedure(procedure)
    if isinstance(bench, Bench):
        b = bench
    elif bench is not None:
        b = load_bench(bench)
    elif sim:  # the built-in simulated bench (with a reference when the options say so)
        b = default_bench(sim if isinstance(sim, SimOptions) else SimOptions(),
                          thermal=bool(proc.plateaus))
    else:
        raise ProceduresInputError("no bench: give --bench BENCH.toml (or --sim)")
    sim_opt = (sim if isinstance(sim, SimOptions) else SimOptions()) if sim else None
    thermal = bool(proc.plateaus)
    if sim_opt is not None and thermal and not sim_opt.chamber:
        sim_opt = dataclasses.replace(sim_opt, chamber=True)
    if thermal:  # refused before a simulator starts or a device is opened
        preflight.require([preflight.plateau_check(b, proc.plateaus)])
    store = _as_store(db, create=True)
    dev = _connect(b, unit, sim_opt, seed, thermal=thermal)
    clock = _soak_clock(dev, sim_opt)
    try:
        sid = prepare_session(store, dev.turntable, dev.probe, b, proc, unit,
                              operator=operator, sim=sim_opt, files=dev.files,
                              chamber=dev.chamber, reference=dev.reference,
                              notices=dev.notices, listeners=listeners)
        _tell(listeners, session_started(store, sid))
        with session_lock(store, sid):
            engine = engine_for(store, sid, dev.turntable, dev.probe,
                                [*clock, *listeners], procedure=proc, bench=b,
                                chamber=dev.chamber, reference=dev.reference)
            out = _drive(engine, on_engine)
    finally:
        dev.close()
    return _with_bench_time(finish_run(store, sid, out, free, robust, listeners), clock)


def _soak_clock(dev: _Devices, sim: SimOptions | None) -> list[Any]:
    """For a simulated thermal run, the listener that speeds its world through soaks."""
    if dev.sim is None or dev.chamber is None or sim is None:
        return []
    from procedures.simbench import SoakClock

    return [SoakClock(dev.sim.world, sim.soak_time_scale)]


def _with_bench_time(out: CalibrationOutcome, clock: list[Any]) -> CalibrationOutcome:
    return dataclasses.replace(out, simulated_bench_s=clock[0].bench_s) if clock else out


def _tell(listeners: Sequence[Listener], event: Any) -> None:
    for listener in listeners:
        listener(event)


def finish_run(store: Store, sid: int, out: RunOutcome,
               free: tuple[str, ...] | None = None, robust: str | None = None,
               listeners: Sequence[Listener] = ()) -> CalibrationOutcome:
    """After the engine: fit and verify a completed run, or record why it cannot be fitted.

    The one ending shared by `run_calibration`, `resume_session` and the GUI. A fit the
    data cannot support leaves the session "acquired" with a `fit_failed` event.
    """
    from calibration.errors import CalibrationError

    if out.status != "completed":
        # The store may be what stopped the run (a database server gone): the outcome
        # still says how to resume, with the uid left out when the store cannot give it.
        uid = ""
        with contextlib.suppress(StoreError):
            uid = store.session(sid).uid
        return CalibrationOutcome(sid, uid, out.status, out.done, out.total, error=out.error)
    uid = store.session(sid).uid
    try:
        rep = analyse(store, sid, free=free, robust=robust)
    except CalibrationError as exc:
        # Every reading is stored; the session stays "acquired" (recorded, not fitted) and
        # the event log says why, so a refit with other free parameters can follow.
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        failed = FitFailed(error=msg, type=type(exc).__name__)
        store.add_event(sid, failed.kind, failed.to_dict())
        _tell(listeners, failed)
        return CalibrationOutcome(sid, uid, "acquired", out.done, out.total,
                                  error=f"recorded but not fitted: {msg}")
    _tell(listeners, FitDone(revision=rep.revision, passed=rep.passed, summary=rep.summary))
    return CalibrationOutcome(sid, uid, "completed", out.done, out.total, rep.passed,
                              rep.revision, rep.summary)


def resume_session(
    session: str | int,
    *,
    db: str | Path | Store | None = None,
    listeners: Sequence[Listener] = (),
    seed: int | None = None,
    on_engine: Callable[[Engine], None] | None = None,
) -> CalibrationOutcome:
    """Continue a session at its first attitude not fully recorded, then fit and verify."""
    store = _as_store(db, create=False)
    sid = store.resolve(session)
    info = store.session(sid)
    status = store.status(sid)
    if status == "complete":
        raise ProceduresInputError(
            f"session {sid} is complete; nothing to resume (magbench reanalyze {sid} refits)")
    proc = parse_procedure(info.procedure_text, f"<session {sid} procedure>")
    b = Bench.from_dict(info.bench)
    with session_lock(store, sid):
        if store.next_plan_index(sid) is None:  # recorded but never fitted (killed in the fit)
            n = len(store.plan(sid))
            return finish_run(store, sid, RunOutcome("completed", sid, n, n), None, None,
                              listeners)
        sim_opt = SimOptions.from_dict(info.sim) if info.simulated and info.sim else None
        dev = _connect(b, info.unit_serial, sim_opt, seed, store.session_files(sid),
                       thermal=bool(store.plateaus(sid)))
        clock = _soak_clock(dev, sim_opt)
        try:
            todo = prepare_resume(store, sid, dev.turntable, dev.probe,
                                  notices=dev.notices, listeners=listeners,
                                  chamber=dev.chamber, reference=dev.reference)
            _tell(listeners, session_started(store, sid, resumed_at=todo))
            engine = engine_for(store, sid, dev.turntable, dev.probe,
                                [*clock, *listeners], procedure=proc, bench=b,
                                chamber=dev.chamber, reference=dev.reference)
            out = _drive(engine, on_engine)
        finally:
            dev.close()
    return _with_bench_time(finish_run(store, sid, out, None, None, listeners), clock)


def reanalyze(
    session: str | int,
    *,
    db: str | Path | Store | None = None,
    free: tuple[str, ...] | None = None,
    robust: str | None = None,
) -> tuple[FitReport, FitReport | None]:
    """Refit a session's stored raw data as a new revision; (new, previous or None)."""
    store = _as_store(db, create=False)
    sid = store.resolve(session)
    fits = store.fits(sid)
    prev = None
    if fits:
        f = fits[-1]
        prev = FitReport(sid, f.revision, f.passed, FitSummary.from_dict(f.summary),
                         f.result_json, f.verification_json)
    new = analyse(store, sid, free=free, robust=robust, reason="reanalyze")
    return new, prev
