"""What the GUI does to the rest of magbench: devices, runs, the store, fits, certificates.

The window never calls a driver, the store or the fitter itself; it calls this module,
which adapts the workflow of `procedures.api` (the one the CLI runs: connect a bench with
its address overrides, prepare or resume a session, run the engine, fit and record a
failed fit) to Qt signals and threads. Calls here may block (a connection, a fit): the
window makes them through `Background` or a `RunJob` thread, never on the GUI thread.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app.gui.results_panel import ParameterRow, ResultSummary
from app.gui.sessions_browser import CompareRow, SessionRow
from app.gui.thermal_results import parameter_curves
from procedures.events import Fault
from procedures.fit_summary import FitSummary

SIM_UNIT = "SIM-0001"


@dataclass(frozen=True)
class ChamberView:
    """What the chamber lights show: the last status read and the controller's settings
    (either None until first read)."""

    status: Any = None  # drivers.types.ChamberStatus
    settings: Any = None  # drivers.types.ChamberSettings
    error: str = ""  # why the last poll failed ("" when it did not)


@dataclass
class Devices:
    """A connected turntable and probe (and the simulators behind them, in practice mode)."""

    turntable: Any
    probe: Any
    identity: Any
    description: str
    sim: Any = None  # drivers.sim.SimulatedBench when simulated
    sim_options: Any = None
    files: list[Any] = field(default_factory=list)  # the profiles connected with (stored)
    chamber: Any = None  # a connected drivers.chamber driver when the bench has [chamber]
    #: listeners every run on these devices needs (a simulated chamber's soak clock)
    run_listeners: list[Any] = field(default_factory=list)
    reference: Any = None  # an open drivers.refmag.Refmag when the bench has [reference]
    _status: Any = None
    _chamber_view: ChamberView = field(default_factory=ChamberView)
    _stop: threading.Event = field(default_factory=threading.Event)
    _poller: threading.Thread | None = None

    def take_over(self, other: Devices) -> None:
        """Become `other` (newly opened, not polling) and poll it; this one was closed."""
        for name in ("turntable", "probe", "identity", "description", "sim", "sim_options",
                     "files", "chamber", "run_listeners", "reference"):
            setattr(self, name, getattr(other, name))
        self._status, self._chamber_view = None, ChamberView()
        self._stop, self._poller = threading.Event(), None
        self.start_polling()

    def start_polling(self, interval_s: float = 0.5) -> None:
        """Read the turntable's (and chamber's) status in a thread (the drivers serialise
        their requests)."""
        self.turntable.on_status = self._remember  # also hears the engine's own polls
        if self.chamber is not None:
            self.chamber.on_status = self._remember_chamber

        def loop() -> None:
            while not self._stop.wait(interval_s):
                with contextlib.suppress(Exception):  # shown by the run, if it matters
                    self.turntable.status()
                if self.chamber is not None:
                    self._poll_chamber()

        self._poller = threading.Thread(target=loop, name="magbench-status-poll", daemon=True)
        self._poller.start()

    def _remember(self, status: Any) -> None:
        self._status = status

    def _remember_chamber(self, status: Any) -> None:
        self._chamber_view = dataclasses.replace(self._chamber_view, status=status, error="")

    def _poll_chamber(self) -> None:
        try:
            settings = self.chamber.settings()
            self.chamber.status()  # heard by _remember_chamber
        except Exception as exc:  # a silent controller: its light shows it
            self._chamber_view = dataclasses.replace(self._chamber_view, error=str(exc))
            return
        self._chamber_view = dataclasses.replace(self._chamber_view, settings=settings)

    def chamber_view(self) -> ChamberView | None:
        """The chamber's last status and settings (None: no chamber connected)."""
        return None if self.chamber is None else self._chamber_view

    def last_status(self) -> Any:
        """The most recent turntable status read by anyone (None before the first)."""
        return self._status

    def probe_stats(self) -> Any:
        """The probe reader's counters."""
        return getattr(self.probe, "stats", None)

    def home(self) -> Any:
        """Home the turntable (blocks until homed)."""
        return self.turntable.home()

    def reset(self) -> None:
        """Clear a latched turntable fault, and an injected e-stop in simulation."""
        if self.sim is not None:  # in practice mode the trainee "releases" the e-stop too
            with contextlib.suppress(Exception):
                self.sim.turntable.clear("estop")
        self.turntable.reset()
        self.turntable.status()

    def close(self) -> None:
        """Stop polling, close the drivers, stop the simulators."""
        self._stop.set()
        if self._poller is not None:
            self._poller.join(5)
        steps = [self.probe.close, self.turntable.close]
        if self.chamber is not None:
            steps.append(self.chamber.close)
        if self.reference is not None:
            steps.append(self.reference.close)
        for step in steps:
            with contextlib.suppress(Exception):
                step()
        if self.sim is not None:
            self.sim.stop()
            self.sim = None


class RunJob:
    """One run segment in its own thread: engine, then fit and verify (bench readied first)."""

    def __init__(
        self, services: GuiServices, devices: Devices, session_id: int, bridge: Any
    ) -> None:
        from procedures.api import engine_for

        self.services = services
        self.devices = devices
        self.session_id = session_id
        self.bridge = bridge
        self.engine = engine_for(
            services.store,
            session_id,
            devices.turntable,
            devices.probe,
            [*devices.run_listeners, bridge.listener],
            move_timeout_s=services.move_timeout_s,
            chamber=devices.chamber,
            reference=devices.reference,
        )
        self.pause_requested = False
        self._thread = threading.Thread(target=self._run, name="magbench-run", daemon=True)
        self.outcome: dict[str, Any] | None = None

    def start(self) -> RunJob:
        """Start the thread."""
        self._thread.start()
        return self

    def alive(self) -> bool:
        """True until the engine has stopped and the fit (if any) is done."""
        return self._thread.is_alive()

    def pause(self) -> None:
        """Pause before the next move."""
        self.pause_requested = True
        self.engine.pause()

    def resume(self) -> None:
        """Continue after a pause."""
        self.pause_requested = False
        self.engine.resume()

    def abort(self) -> None:
        """Abort at the engine's next check; the engine stops the table."""
        self.pause_requested = False
        self.engine.abort()

    def join(self, timeout: float | None = None) -> None:
        """Wait for the thread."""
        self._thread.join(timeout)

    def _run(self) -> None:
        store = self.services.store
        out: dict[str, Any] = {"session_id": self.session_id, "status": "failed"}
        try:
            self.bridge.started.emit(self.session_id, store.plan(self.session_id))
            # the bench was readied (fault cleared, homed, probe rate set) by start_run or
            # resume_run, through procedures.api as `magbench run` does
            from procedures.api import finish_run, session_lock  # as `magbench run` does

            with session_lock(store, self.session_id):
                outcome = self.engine.run()
            out.update(
                status=outcome.status, done=outcome.done, total=outcome.total, error=outcome.error
            )
            if outcome.status == "completed":
                self.bridge.message.emit("fitting and verifying…")
            # fit and verify, or record why the data cannot be fitted ("acquired")
            result = finish_run(store, self.session_id, outcome, listeners=[self.bridge.listener])
            out.update(status=result.status, error=result.error)
            if result.revision is not None:
                out["revision"] = result.revision
                out["summary"] = self.services.summary(self.session_id, result.revision)
        except Exception as exc:  # before the engine ran or in the fit
            with contextlib.suppress(Exception):
                self.devices.turntable.stop()
            out["error_exc"] = exc
            out["error"] = f"{type(exc).__name__}: {exc}"
            if out["status"] != "completed":  # recorded fine when completed: not a fault
                self.bridge.fault.emit(Fault(error=str(exc), type=type(exc).__name__))
        self.outcome = out
        self.bridge.finished.emit(out)


class GuiServices:
    """Devices, store, procedures, fits and certificates for one GUI session."""

    def __init__(
        self,
        db_path: str | Path | None = None,
        bench_path: Path | None = None,
        certificate_dir: Path | None = None,
        sim_options: Any = None,
        move_timeout_s: float = 120.0,
        open_files: bool = True,
        lab_path: Path | None = None,
        procedure_files: tuple[Path, ...] = (),
    ) -> None:
        """`db_path` is an SQLite file or a postgresql:// URL (None: the default file)."""
        from procedures.store import default_db_path
        from procedures.store.select import is_url, open_store

        self.db: str | Path = (
            db_path
            if isinstance(db_path, str) and is_url(db_path)
            else Path(db_path) if db_path else default_db_path()
        )
        if isinstance(self.db, Path):
            self.db.parent.mkdir(parents=True, exist_ok=True)
        self.store = open_store(self.db)  # a bad URL or server: one line, before any window
        self.bench_path = Path(bench_path) if bench_path else None
        self._certificate_dir = certificate_dir
        self.sim_options = sim_options
        self.move_timeout_s = move_timeout_s
        self.open_files = open_files
        self.lab_path = lab_path
        self.procedure_files = tuple(Path(p) for p in procedure_files)
        self._bench: Any = None
        self._jobs: list[RunJob] = []  # every run started, so a closing window can end them

    # --- bench and procedures ----------------------------------------------------------
    def bench(self) -> Any:
        """The bench file's Bench, or the built-in simulated bench."""
        if self._bench is None:
            from procedures.bench import load_bench, sim_bench

            self._bench = (load_bench(self.bench_path) if self.bench_path
                           else sim_bench(reference=self._sim_reference()))
        return self._bench

    def _sim_reference(self) -> bool:
        """The practice option: the built-in simulated bench has a reference magnetometer
        (SimOptions.reference, as `magbench run --sim --reference`)."""
        return bool(getattr(self.sim_options, "reference", False))

    def bench_for(self, thermal: bool) -> Any:
        """The bench a run records: the bench file's, or as `magbench run --sim` builds
        it (the built-in simulated bench, with its chamber for a `thermal` procedure)."""
        if self.bench_path is not None:
            return self.bench()
        from procedures.bench import sim_bench

        return sim_bench(thermal=True, reference=self._sim_reference()) if thermal else self.bench()

    def has_reference(self) -> bool:
        """Whether the bench has a reference magnetometer ([reference])."""
        return getattr(self.bench(), "reference", None) is not None

    def needs_chamber(self, thermal: bool) -> bool:
        """Whether to connect the chamber: always when the bench file has [chamber];
        on the built-in simulated bench, for a `thermal` procedure (as the CLI does)."""
        return bool(self.bench_for(thermal).chamber)

    def bench_label(self) -> str:
        """One line saying which bench file is in use."""
        return (
            f"bench file: {self.bench_path}"
            if self.bench_path
            else "bench: built-in simulated bench"
        )

    def procedures(self) -> list[tuple[str, str]]:
        """(name, label) of each built-in procedure, quickest first."""
        from procedures.procedure import builtin_names, describe, load_procedure

        rows = []
        for name in builtin_names():
            proc = load_procedure(name)
            d = describe(proc)
            n = len(proc.attitudes)
            rows.append((n, name, f"{name}: {n} attitudes — {d.get('title', proc.title)}"))
        rows.sort()
        extra = []
        for path in self.procedure_files:  # a lab's own files, after the built-ins
            proc = load_procedure(path)
            extra.append(
                (
                    str(path),
                    f"{proc.name}: {len(proc.attitudes)} attitudes — {proc.title} ({path.name})",
                )
            )
        return [(name, label) for _, name, label in rows] + extra

    def is_thermal(self, procedure: str) -> bool:
        """Whether a procedure (name or file) has temperature plateaus."""
        from procedures.procedure import load_procedure

        return bool(load_procedure(procedure).plateaus)

    # --- devices ---------------------------------------------------------------------------
    def connect(self, sim: bool, unit: str | None = None, thermal: bool = False) -> Devices:
        """Connect the bench as `magbench run` does (the bench file's profiles and address
        overrides), the chamber too when `needs_chamber(thermal)`; with `sim`, start the
        simulators first (the probe reports `unit`; the chamber's soaks run faster)."""
        devices = self._open(sim, unit, thermal)
        devices.start_polling()
        return devices

    def _open(self, sim: bool, unit: str | None, thermal: bool) -> Devices:
        from procedures import simbench
        from procedures.api import connect_bench, run_listeners
        from procedures.errors import RunFailed

        chamber = self.needs_chamber(thermal)
        options = None
        if sim:
            options = self.sim_options or simbench.SimOptions(
                soak_time_scale=simbench.DEFAULT_SOAK_TIME_SCALE
            )
            if chamber and not options.chamber:  # as run_calibration does
                options = dataclasses.replace(options, chamber=True)
        try:
            bench = connect_bench(
                self.bench_for(thermal), unit or SIM_UNIT, options, thermal=chamber
            )
        except RunFailed as exc:
            # nothing ran yet: the window explains the driver's own error (no answer at
            # the address, a wrong port), not "the run stopped"
            if exc.__cause__ is not None:
                raise exc.__cause__ from None
            raise
        try:
            identity = bench.probe.identify()
        except BaseException:
            bench.close()
            raise
        return Devices(
            bench.turntable, bench.probe, identity, bench.description(), bench.sim, options,
            bench.files, bench.chamber, run_listeners(bench, options),
            reference=bench.reference,
        )

    def ready_devices(self, devices: Devices, thermal: bool) -> None:
        """Practice mode: the simulators `magbench run --sim` starts for a procedure that is
        `thermal` or not (the chamber's with a thermal one); those running are restarted
        in place when they differ. Blocks (call it off the GUI thread)."""
        from procedures import simbench

        if devices.sim is None or (devices.chamber is not None) == self.needs_chamber(thermal):
            return
        unit = simbench.serial_of(devices.sim)
        devices.close()
        devices.take_over(self._open(True, unit, thermal))

    # --- runs ------------------------------------------------------------------------------
    def start_run(
        self, devices: Devices, procedure: str, unit: str, operator: str, bridge: Any
    ) -> RunJob:
        """Record a new session for `unit` and start running it (serial checked first).

        Blocks while the table homes: the window calls it through `Background`.
        """
        from procedures.api import prepare_session
        from procedures.errors import ProceduresInputError
        from procedures.procedure import load_procedure

        if not unit:
            raise ProceduresInputError("unit serial: enter the serial number on the probe")
        if not operator:
            raise ProceduresInputError("operator: enter your name")
        proc = load_procedure(procedure)
        sid = prepare_session(
            self.store,
            devices.turntable,
            devices.probe,
            self.bench_for(bool(proc.plateaus)),
            proc,
            unit,
            operator=operator,
            sim=devices.sim_options if devices.sim is not None else None,
            on_message=bridge.message.emit,
            unit_label="the unit entered",
            files=devices.files,
            chamber=devices.chamber,
            reference=devices.reference,
            listeners=[bridge.listener],  # the reference's identity lights its lamp
        )
        return self._start(RunJob(self, devices, sid, bridge))

    def _start(self, job: RunJob) -> RunJob:
        self._jobs = [j for j in self._jobs if j.alive()]
        self._jobs.append(job)
        return job.start()

    def stop_runs(self, timeout: float) -> None:
        """Abort every run still alive and wait for its thread (up to `timeout` s in all).

        A run started by a preparation that finished while the window was shutting down
        never reached the window; this still stops it before the devices close.
        """
        deadline = time.monotonic() + timeout
        for job in list(self._jobs):
            if job.alive():
                job.abort()
                job.join(max(0.0, deadline - time.monotonic()))

    def resume_run(self, devices: Devices, session_id: int, bridge: Any) -> RunJob:
        """Continue a stored session at its first attitude not fully recorded.

        Blocks while the table homes: the window calls it through `Background`.
        """
        from procedures.api import prepare_resume

        prepare_resume(
            self.store,
            session_id,
            devices.turntable,
            devices.probe,
            bridge.message.emit,
            chamber=devices.chamber,
            reference=devices.reference,
            listeners=[bridge.listener],
        )
        return self._start(RunJob(self, devices, session_id, bridge))

    def done_indices(self, session_id: int) -> list[int]:
        """Plan indices already fully recorded."""
        return sorted(self.store.done(session_id))

    # --- fits ------------------------------------------------------------------------------
    def reanalyse(self, session_id: int, free: tuple[str, ...], robust: bool) -> int:
        """Refit with other options, stored as a new revision (as `magbench reanalyze`)."""
        from procedures.analysis import DEFAULT_ROBUST
        from procedures.api import reanalyze

        new, _previous = reanalyze(
            session_id, db=self.store, free=free, robust=DEFAULT_ROBUST if robust else None
        )
        return new.revision

    def list_sessions(self) -> list[SessionRow]:
        """Every stored session, newest first."""
        rows = []
        for sid in reversed(self.store.session_ids()):
            s = self.store.summary(sid)
            rows.append(
                SessionRow(
                    id=sid,
                    created_at=s.info.created_at,
                    unit_serial=s.info.unit_serial,
                    operator=s.info.operator,
                    procedure=s.info.procedure_name,
                    status=s.status,
                    n_done=s.n_done,
                    n_planned=s.n_planned,
                    revision=s.last_fit_revision,
                    passed=s.last_fit_passed,
                    bench=str(s.info.bench.get("id", s.info.bench_id)),
                )
            )
        return rows

    def revisions(self, session_id: int) -> list[tuple[int, dict[str, Any]]]:
        """(revision, options) of each stored fit."""
        return [(f.revision, f.options) for f in self.store.fits(session_id)]

    def _fit(self, session_id: int, revision: int | None) -> Any:
        fits = self.store.fits(session_id)
        if not fits:
            from procedures.errors import ProceduresInputError

            raise ProceduresInputError(f"session {session_id} has no fit yet")
        if revision is None:
            return fits[-1]
        for f in fits:
            if f.revision == revision:
                return f
        from procedures.errors import ProceduresInputError

        raise ProceduresInputError(f"session {session_id} has no revision {revision}")

    def summary(self, session_id: int, revision: int | None) -> ResultSummary:
        """What the results panel shows for one stored fit revision."""
        from calibration.result import CalibrationResult

        f = self._fit(session_id, revision)
        result = CalibrationResult.from_json(f.result_json)
        params: list[ParameterRow] = []
        for name, triad in result.triads().items():
            unit = triad.unit.replace("^2", "²")  # the fit's own unit, typeset
            for pname, est in triad.parameters().items():
                if est.unit == "rad":
                    params.append(
                        ParameterRow(
                            name, pname, math.degrees(est.value), math.degrees(est.expanded), "°", 3
                        )
                    )
                elif pname.startswith("offset"):
                    params.append(ParameterRow(name, pname, est.value, est.expanded, unit, 4))
                else:
                    params.append(ParameterRow(name, pname, est.value, est.expanded, "", 6))
        for bname, q in result.bench.items():
            if q.unit == "rad":
                params.append(
                    ParameterRow(
                        "bench",
                        bname + ("" if q.free else " (given)"),
                        math.degrees(q.value),
                        math.degrees(q.expanded) if q.free else None,
                        "°",
                        5,
                    )
                )
            else:
                params.append(
                    ParameterRow(
                        "bench",
                        bname + ("" if q.free else " (given)"),
                        q.value,
                        q.expanded if q.free else None,
                        q.unit,
                        6,
                    )
                )
        before: list[float] = []
        after: list[float] = []
        mag_res: list[float] = []
        if f.verification_json:
            ver = json.loads(f.verification_json)
            for a in ver.get("attitudes", []):
                b, c = a["before"].get("azimuth"), a["after"].get("azimuth")
                before.append(float("nan") if b is None else float(b))
                after.append(float("nan") if c is None else float(c))
                r = a.get("mag_residual_nt") or []
                if r and all(x is not None for x in r):
                    mag_res.append(math.sqrt(sum(float(x) ** 2 for x in r)))
        summ = FitSummary.from_dict(f.summary or {})
        decision = (
            f"{summ.headline()}; "
            f"fit options: free={','.join(f.options.get('free', []))}"
            + (f", robust={f.options['robust']}" if f.options.get("robust") else "")
        )
        return ResultSummary(
            session=str(session_id),
            revision=f.revision,
            passed=f.passed,
            decision=decision,
            parameters=params,
            mag_residual_nt=mag_res,
            az_before_deg=before,
            az_after_deg=after,
            notes=summ.lines(),  # the words `magbench` prints under its verdict
            curves=parameter_curves(result),
        )

    def compare(self, session_id: int, rev_a: int, rev_b: int) -> list[CompareRow]:
        """Every parameter of two revisions side by side (angles in degrees)."""
        a, b = self.summary(session_id, rev_a), self.summary(session_id, rev_b)
        key = lambda p: (p.triad, p.name.replace(" (given)", ""))  # noqa: E731
        pa = {key(p): p for p in a.parameters}
        pb = {key(p): p for p in b.parameters}
        names = list(dict.fromkeys([*pa, *pb]))
        rows = [
            CompareRow(
                f"{t} {n}",
                pa[(t, n)].value if (t, n) in pa else None,
                pb[(t, n)].value if (t, n) in pb else None,
                (pa.get((t, n)) or pb[(t, n)]).unit,
            )
            for t, n in names
        ]

        def rms(x: list[float]) -> float:
            v = [e for e in x if math.isfinite(e)]
            return math.sqrt(sum(e * e for e in v) / len(v)) if v else math.nan

        rows.append(
            CompareRow("azimuth error RMS after", rms(a.az_after_deg), rms(b.az_after_deg), "°")
        )
        return rows

    # --- certificates ---------------------------------------------------------------------
    @property
    def db_path(self) -> Path | None:
        """The SQLite store file (None when the store is a PostgreSQL database)."""
        return self.db if isinstance(self.db, Path) else None

    def db_label(self) -> str:
        """The store as the window names it: the file, or the URL without its password."""
        return str(self.store.identity if self.db_path is None else self.db)

    def certificate_dir(self) -> Path:
        """Where certificates go: next to the store file unless told otherwise; with a
        PostgreSQL store (no folder of its own), beside the user's default store file."""
        from procedures.store import default_db_path

        if self._certificate_dir is not None:
            return self._certificate_dir
        return (self.db_path or default_db_path()).parent / "certificates"

    def register_label(self) -> str:
        """Which register numbers the GUI's certificates (for the status bar)."""
        if self.db_path is None:
            return f"lab register in {self.store.identity}"
        from reports import register

        return f"register {register.default_path(self.db_path)}"

    def certificate(self, session_id: str | int, revision: int | None, out_dir: Path) -> list[Path]:
        """Issue the certificate of a fit revision (PDF, JSON, firmware files); their paths.

        On a PostgreSQL store the number comes from the lab register in that database
        (`procedures.certify.issue`); the lab file is `--lab` (there is no folder to find
        lab.toml in), practice sessions falling back on the example lab as on a file."""
        from procedures.certify import issue

        lab = self.lab_path
        beside = self.db_path is not None and (self.db_path.parent / "lab.toml").is_file()
        if lab is None and not beside:
            info = self.store.session(int(session_id))
            if info.simulated:  # practice runs certify against the example lab
                lab = Path(__file__).resolve().parents[2] / "reports" / "example-lab.toml"
        files = issue(self.db, int(session_id), out_dir, revision=revision, lab_path=lab)
        return [files.pdf, files.json, files.header, files.coefficients]

    # --- store -------------------------------------------------------------------------------
    def open_db(self, db: str | Path) -> None:
        """Switch to another session store (a file or a postgresql:// URL)."""
        from procedures.store.select import is_url, open_store

        where: str | Path = db if isinstance(db, str) and is_url(db) else Path(db)
        store = open_store(where)
        self.store.close()
        self.store, self.db = store, where

    def close(self) -> None:
        """Close the store."""
        with contextlib.suppress(Exception):
            self.store.close()
