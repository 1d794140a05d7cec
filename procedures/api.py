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
import fcntl
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from procedures.analysis import FitReport, analyse, software_version
from procedures.bench import Bench, load_bench, sim_bench
from procedures.engine import Engine, Listener, RunOutcome
from procedures.errors import (
    ProceduresInputError,
    RunFailed,
    SerialMismatchError,
    StoreError,
)
from procedures.events import FitDone, FitFailed, SessionStarted
from procedures.fit_summary import FitSummary
from procedures.ordering import optimise
from procedures.procedure import Procedure, load_procedure, parse_procedure
from procedures.simbench import SimOptions, unit_truth
from procedures.store import SessionStore, default_db_path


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

    @property
    def exit_code(self) -> int:
        """0 completed and passed, 1 completed and out of tolerance, 2 anything else."""
        if self.status == "completed" and self.passed is not None:
            return 0 if self.passed else 1
        return 2


def open_store(db: str | Path | None = None, create: bool = True) -> SessionStore:
    """The session store at `db` (default: one file in the user's data directory)."""
    return SessionStore(default_db_path() if db is None else db, create=create)


@contextlib.contextmanager
def session_lock(store: SessionStore, session_id: int) -> Iterator[None]:
    """One process records a session at a time (released by the OS if it is killed)."""
    path = store.path.with_name(f"{store.path.name}.session-{session_id}.lock")
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise StoreError(f"session {session_id} is being recorded by another magbench "
                             f"process ({path})") from None
        yield
    finally:
        os.close(fd)


@dataclass
class _Devices:
    """A bench's connected turntable and probe (and the simulators behind them, if any)."""

    turntable: Any
    probe: Any
    sim: Any = None  # drivers.sim.SimulatedBench when simulated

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


def _connect(bench: Bench, unit: str, sim: SimOptions | None, seed: int | None) -> _Devices:
    """Start the simulators (sim) or open the bench's devices, turntable first."""
    from drivers.probe import Probe
    from drivers.profiles import load_probe_profile, load_turntable_profile
    from drivers.turntable import Turntable

    simb = None
    if sim is not None:
        from procedures import simbench

        simb = simbench.start(unit, bench, sim, seed)
        tprof, pprof, port = simb.turntable_profile, simb.probe_profile, None
    else:
        tprof = load_turntable_profile(profile_path(
            str(bench.turntable.get("profile", "turntable-tcp")), bench, "turntable"))
        overrides = {k: bench.turntable[k] for k in ("host", "port", "serial_port", "device_id")
                     if k in bench.turntable}
        if overrides:
            tprof = dataclasses.replace(tprof, **overrides)
        pprof = load_probe_profile(profile_path(
            str(bench.probe.get("profile", "probe-ascii")), bench, "probe"))
        port = bench.probe.get("port")
    dev = _Devices(Turntable(tprof), Probe(pprof, port), simb)
    try:
        with _device_errors():
            dev.turntable.connect()
            dev.probe.open()
    except BaseException:
        dev.close()
        raise
    return dev


#: a bench's connected devices, as `connect_bench` returns them
BenchDevices = _Devices


def connect_bench(bench: Bench, unit: str, sim: SimOptions | None = None,
                  seed: int | None = None) -> BenchDevices:
    """Connect a bench's turntable and probe as `magbench run` does (the GUI too).

    With `sim`, start the simulators for `unit` first; otherwise open the devices the
    bench file names, its [turntable]/[probe] address overrides applied. Driver errors
    are RunFailed; on any error nothing is left open.
    """
    return _connect(bench, unit, sim, seed)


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
    store: SessionStore,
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
) -> int:
    """Check the serial, ready the bench, order the plan and record a new session; its id.

    The one set-up shared by `run_calibration` and the GUI: nothing is recorded unless the
    probe reports `unit`; the plan is ordered from the table's attitude after homing; a
    simulated session records its options and the unit's true parameters (`truth`).
    `unit_label` names where `unit` came from in the mismatch error; `on_message` hears
    "homing the turntable…" and the like (from the calling thread).
    """
    ident = check_serial(probe, unit, f"not {unit_label}")
    start = ready_bench(turntable, probe, procedure, on_message)
    atts = list(procedure.attitudes)
    if procedure.ordering == "optimised":
        atts = [atts[i] for i in optimise(start, [a.angles for a in atts], bench.kinematics)]
    sim_rec = None
    if sim is not None:
        sim_rec = {**sim.to_dict(), "truth": unit_truth(unit).to_dict()}
    return store.create_session(
        operator=operator or os.environ.get("USER", "unknown"),
        unit_serial=unit, probe_model=ident.model, probe_serial=ident.serial,
        probe_firmware=ident.firmware, bench_id=bench.id, bench=bench.to_dict(),
        procedure_name=procedure.name, procedure_text=procedure.text,
        plan=[(a.key, a.role, *a.angles) for a in atts],
        simulated=sim is not None, sim=sim_rec, software_version=software_version(),
    )


def engine_for(
    store: SessionStore,
    session_id: int,
    turntable: Any,
    probe: Any,
    listeners: Sequence[Listener] = (),
    *,
    move_timeout_s: float | None = 120.0,
    procedure: Procedure | None = None,
    bench: Bench | None = None,
) -> Engine:
    """The engine for a recorded session: its settle and acquisition rules and the bench's
    kinematics from `procedure` and `bench`, or else from the text stored with it."""
    info = store.session(session_id)
    proc = procedure or parse_procedure(info.procedure_text,
                                        f"<session {session_id} procedure>")
    b = bench or Bench.from_dict(info.bench)
    return Engine(store, session_id, turntable, probe, proc.settle, proc.acquisition,
                  b.kinematics, listeners, move_timeout_s=move_timeout_s)


def session_started(store: SessionStore, session_id: int,
                    resumed_at: int | None = None) -> SessionStarted:
    """The event that opens a run or a resumed run of a session."""
    info = store.session(session_id)
    return SessionStarted(id=session_id, uid=info.uid, unit=info.unit_serial,
                          procedure=info.procedure_name,
                          attitudes=len(store.plan(session_id)), resumed_at=resumed_at)


def prepare_resume(store: SessionStore, session_id: int, turntable: Any, probe: Any,
                   on_message: Callable[[str], None] | None = None) -> int:
    """Check the serial and ready the bench to continue a session; its next plan index.

    The one resume set-up shared by `resume_session` and the GUI; a fully recorded
    session is refused (it needs a fit, not a run).
    """
    todo = store.next_plan_index(session_id)
    if todo is None:
        raise ProceduresInputError(f"session {session_id} is already fully recorded")
    info = store.session(session_id)
    check_serial(probe, info.unit_serial, f"but session {session_id} is unit")
    proc = parse_procedure(info.procedure_text, f"<session {session_id} procedure>")
    ready_bench(turntable, probe, proc, on_message)
    return todo


def _drive(engine: Engine, on_engine: Callable[[Engine], None] | None) -> Any:
    """Run the engine in its worker thread; Ctrl-C aborts (table stopped, data kept)."""
    if on_engine is not None:
        on_engine(engine)
    engine.start()
    try:
        while (out := engine.wait(0.1)) is None:
            pass
    except KeyboardInterrupt:
        engine.abort()
        out = engine.wait()
    return out


def run_calibration(
    procedure: str | Path | Procedure,
    unit: str,
    *,
    bench: str | Path | Bench | None = None,
    sim: bool | SimOptions = False,
    db: str | Path | SessionStore | None = None,
    operator: str | None = None,
    listeners: Sequence[Listener] = (),
    free: tuple[str, ...] | None = None,
    robust: str | None = None,
    seed: int | None = None,
    on_engine: Callable[[Engine], None] | None = None,
) -> CalibrationOutcome:
    """Calibrate one probe: move, settle, acquire every attitude, fit, verify, store."""
    proc = procedure if isinstance(procedure, Procedure) else load_procedure(procedure)
    if isinstance(bench, Bench):
        b = bench
    elif bench is not None:
        b = load_bench(bench)
    elif sim:
        b = sim_bench()
    else:
        raise ProceduresInputError("no bench: give --bench BENCH.toml (or --sim)")
    sim_opt = (sim if isinstance(sim, SimOptions) else SimOptions()) if sim else None
    store = db if isinstance(db, SessionStore) else open_store(db)
    dev = _connect(b, unit, sim_opt, seed)
    try:
        sid = prepare_session(store, dev.turntable, dev.probe, b, proc, unit,
                              operator=operator, sim=sim_opt)
        _tell(listeners, session_started(store, sid))
        with session_lock(store, sid):
            engine = engine_for(store, sid, dev.turntable, dev.probe, listeners,
                                procedure=proc, bench=b)
            out = _drive(engine, on_engine)
    finally:
        dev.close()
    return finish_run(store, sid, out, free, robust, listeners)


def _tell(listeners: Sequence[Listener], event: Any) -> None:
    for listener in listeners:
        listener(event)


def finish_run(store: SessionStore, sid: int, out: RunOutcome,
               free: tuple[str, ...] | None = None, robust: str | None = None,
               listeners: Sequence[Listener] = ()) -> CalibrationOutcome:
    """After the engine: fit and verify a completed run, or record why it cannot be fitted.

    The one ending shared by `run_calibration`, `resume_session` and the GUI. A fit the
    data cannot support leaves the session "acquired" with a `fit_failed` event.
    """
    from calibration.errors import CalibrationError

    uid = store.session(sid).uid
    if out.status != "completed":
        return CalibrationOutcome(sid, uid, out.status, out.done, out.total, error=out.error)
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
    db: str | Path | SessionStore | None = None,
    listeners: Sequence[Listener] = (),
    seed: int | None = None,
    on_engine: Callable[[Engine], None] | None = None,
) -> CalibrationOutcome:
    """Continue a session at its first attitude not fully recorded, then fit and verify."""
    store = db if isinstance(db, SessionStore) else open_store(db, create=False)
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
        dev = _connect(b, info.unit_serial, sim_opt, seed)
        try:
            todo = prepare_resume(store, sid, dev.turntable, dev.probe)
            _tell(listeners, session_started(store, sid, resumed_at=todo))
            engine = engine_for(store, sid, dev.turntable, dev.probe, listeners,
                                procedure=proc, bench=b)
            out = _drive(engine, on_engine)
        finally:
            dev.close()
    return finish_run(store, sid, out, None, None, listeners)


def reanalyze(
    session: str | int,
    *,
    db: str | Path | SessionStore | None = None,
    free: tuple[str, ...] | None = None,
    robust: str | None = None,
) -> tuple[FitReport, FitReport | None]:
    """Refit a session's stored raw data as a new revision; (new, previous or None)."""
    store = db if isinstance(db, SessionStore) else open_store(db, create=False)
    sid = store.resolve(session)
    fits = store.fits(sid)
    prev = None
    if fits:
        f = fits[-1]
        prev = FitReport(sid, f.revision, f.passed, FitSummary.from_dict(f.summary),
                         f.result_json, f.verification_json)
    new = analyse(store, sid, free=free, robust=robust, reason="reanalyze")
    return new, prev
