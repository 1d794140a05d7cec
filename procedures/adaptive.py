"""Stop when the uncertainty is reached: a procedure's [stop] rule during a run.

After each recorded attitude the engine hands the attitude to `AdaptiveStop` (its hook
after `Record`) and goes on at once: a worker thread collects the attitude's acquisition
readings (from the `Reading` events the recorder publishes), adds a fit attitude to the
incremental fit (calibration.incremental) and records the predicted U (k=2) at the
procedure's held-out attitudes (`UncertaintyPredicted`), or keeps a held-out attitude's
readings for the check. The acquisition never waits for it: the engine's choice of the next
attitude reads the newest answer the worker has, so at worst it decides one attitude late.

The rule, checked before each plan entry: once the prediction meets every target, the
held-out attitudes still to run go first (they are always measured); when every one is
measured the worker fits the attitudes so far with calibration.fit, verifies the held-out
ones and applies the bench's decision rule, exactly as the run's analysis will. If they
pass, acquisition stops: `TargetReached` lists the plan entries skipped and the session is
complete (the store counts skipped entries as not missing, so `resume` has nothing to
run). If they fail, the run goes on through the plan. Never before the fewest attitudes
that identify every parameter: until then the prediction is "not yet identifiable". A plan
that runs out first ends with `TargetNotReached` and why.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from procedures.events import (
    Event,
    Reading,
    TargetNotReached,
    TargetReached,
    UncertaintyPredicted,
)
from procedures.procedure import StopRule
from procedures.store import PlanEntry, Store

log = logging.getLogger(__name__)

#: how long the worker waits for an attitude's readings to be published after its
#: Record (they are committed before it; the publication may trail by a batch)
READINGS_WAIT_S = 10.0
_QUANTITIES = (("az", "azimuth"), ("zen", "zenith"), ("tf", "toolface"))


@dataclass(frozen=True)
class _Latest:
    """The newest prediction: after how many fit attitudes, and U per quantity."""

    after: int
    u: dict[str, float | None]
    reason: str


def targets_of(rule: StopRule) -> dict[str, float]:
    """The rule's targets by quantity key ("az", "zen", "tf"), deg."""
    given = {"az": rule.target_u_az_deg, "zen": rule.target_u_zen_deg,
             "tf": rule.target_u_tf_deg}
    return {k: float(v) for k, v in given.items() if v is not None}


def meets(targets: dict[str, float], u: dict[str, float | None]) -> bool:
    """Whether every target is met (a quantity without a prediction does not meet it)."""
    return all(u.get(k) is not None and float(u[k] or 0.0) <= t for k, t in targets.items())


class AdaptiveStop:
    """The [stop] rule of one run segment of a session (see the module's docstring)."""

    def __init__(self, store: Store, session_id: int, rule: StopRule,
                 publish: Callable[[Event], None]) -> None:
        self.store, self.session_id, self.rule = store, session_id, rule
        self.targets = targets_of(rule)
        self.publish = publish
        self._lock = threading.Lock()
        self._arrived = threading.Condition(self._lock)
        self._readings: dict[int, dict[int, tuple[list[float], list[float]]]] = {}
        self._queue: queue.Queue[tuple[PlanEntry, int, int, int] | None] = queue.Queue()
        self._thread: threading.Thread | None = None
        self._t0 = time.time()
        self._latest: _Latest | None = None
        self._verified: tuple[int, bool, str] | None = None  # (fit attitudes, passed, why)
        self._verify_done: set[int] = set()
        self._fit_rows: list[tuple[PlanEntry, np.ndarray, np.ndarray]] = []
        self._verify_rows: list[tuple[PlanEntry, np.ndarray, np.ndarray]] = []
        self.error: BaseException | None = None
        self._inc: Any = None
        self._setup: Any = None
        self._seed: set[int] = set()
        self._n_verify = 0  # the plan's held-out entries (read by the worker's _prepare)

    # -- the engine's side (engine thread, recorder thread) ---------------------------
    def hear(self, event: Event) -> None:
        """A listener: keeps each attempt's acquisition readings until its Record."""
        if isinstance(event, Reading) and event.phase == "acquire":
            with self._arrived:
                self._readings.setdefault(event.attempt, {})[event.id] = (event.mag, event.acc)
                self._arrived.notify_all()

    def recorded(self, entry: PlanEntry, attempt: int, first: int, last: int) -> None:
        """The engine's hook after Record: hand the attitude over and return at once."""
        if entry.role == "verify":
            with self._lock:
                self._verify_done.add(entry.idx)
        self._queue.put((entry, attempt, first, last))

    def plan(self, todo: Iterable[PlanEntry], record: Callable[[Event], None]
             ) -> Iterator[PlanEntry]:
        """The entries to run, chosen one at a time: the plan's order until the targets are
        met, then the held-out entries still to run, then none once they pass."""
        pending = list(todo)
        plan = self.store.plan(self.session_id)
        done = set(self.store.done(self.session_id))
        with self._lock:
            self._verify_done |= {e.idx for e in plan if e.role == "verify" and e.idx in done}
        self._seed = done  # recorded before this segment: the worker starts from them
        verify_all = {e.idx for e in plan if e.role == "verify"}
        self._start()
        while pending:
            with self._lock:
                latest, verified = self._latest, self._verified
                verify_left = verify_all - self._verify_done
            met = latest is not None and meets(self.targets, latest.u)
            if met and latest is not None and not verify_left and verified is not None \
                    and verified[0] >= latest.after and verified[1]:
                record(TargetReached(
                    after_attitudes=latest.after, u_az_deg=latest.u["az"],
                    u_zen_deg=latest.u["zen"], u_tf_deg=latest.u["tf"],
                    targets=self.targets, skipped=[e.idx for e in pending],
                    reason=f"{self._describe(latest)} after {latest.after} fit attitudes; "
                           f"{verified[2]}; {len(pending)} planned attitudes skipped"))
                return
            nxt = pending[0]
            if met:
                nxt = next((e for e in pending if e.role == "verify"), nxt)
            pending.remove(nxt)
            yield nxt
        self._finish(record)

    def close(self) -> None:
        """Stop the worker (after the run segment); what it has not handled is dropped."""
        if self._thread is not None and self._thread.is_alive():
            self._queue.put(None)
            self._thread.join(timeout=30.0)

    # -- the worker --------------------------------------------------------------------
    def _start(self) -> None:
        if self._thread is None:
            self._t0 = time.time()
            self._thread = threading.Thread(target=self._run, name="magbench-adaptive",
                                            daemon=True)
            self._thread.start()

    def _finish(self, record: Callable[[Event], None]) -> None:
        """The plan ran out: wait for the worker's last answer, then say why no stop."""
        self.close()
        with self._lock:
            latest, verified = self._latest, self._verified
        if self.error is not None:
            record(TargetNotReached(
                after_attitudes=0 if latest is None else latest.after, u_az_deg=None,
                u_zen_deg=None, u_tf_deg=None, targets=self.targets,
                reason=f"the stop rule's refit failed ({type(self.error).__name__}: "
                       f"{self.error}); the whole plan was run"))
            return
        if latest is None:
            record(TargetNotReached(after_attitudes=0, u_az_deg=None, u_zen_deg=None,
                                    u_tf_deg=None, targets=self.targets,
                                    reason="the target was not reached: no prediction"))
            return
        if not meets(self.targets, latest.u):
            why = (f"the target was not reached: {self._describe(latest)} after all "
                   f"{latest.after} fit attitudes" if not latest.reason else
                   f"the target was not reached: {latest.reason}")
        elif verified is not None and not verified[1]:
            why = f"the target was met but the held-out attitudes did not pass: {verified[2]}"
        else:
            why = "the target was met at the last planned attitude; nothing left to skip"
        record(TargetNotReached(after_attitudes=latest.after, u_az_deg=latest.u["az"],
                                u_zen_deg=latest.u["zen"], u_tf_deg=latest.u["tf"],
                                targets=self.targets, reason=why))

    def _describe(self, latest: _Latest) -> str:
        parts = []
        for key, name in _QUANTITIES:
            if key in self.targets:
                u = latest.u.get(key)
                shown = "none" if u is None else f"{u:.4f}"
                parts.append(f"U({name}) {shown} deg (target {self.targets[key]:g})")
        return ", ".join(parts)

    def _run(self) -> None:
        try:
            self._prepare()
            # resumed: the attitudes recorded before this segment, told once as one answer
            seeded = None
            for entry, _, rows in self.store.acquisition(self.session_id):
                if entry.idx in self._seed:
                    seeded = self._take(entry, np.array([r.mag for r in rows]),
                                        np.array([r.acc for r in rows]), announce=False) \
                        or seeded
            if seeded is not None:
                self._announce(seeded)
                self._check_heldout()
            while (item := self._queue.get()) is not None:
                entry, attempt, first, last = item
                mag, acc = self._collect(attempt, first, last)
                self._take(entry, mag, acc)
        except Exception as exc:  # the rule then never stops the run: it runs the plan
            self.error = exc
            log.exception("the stop rule's refit failed")

    def _prepare(self) -> None:
        from calibration.incremental import IncrementalFit
        from procedures.analysis import DEFAULT_FREE, reference_of
        from procedures.bench import Bench

        info = self.store.session(self.session_id)
        bench = Bench.from_dict(info.bench)
        envelope = [(e.alpha_deg, e.theta_deg, e.phi_deg)
                    for e in self.store.plan(self.session_id) if e.role == "verify"]
        ref = reference_of(bench)
        self._setup = (bench, ref, info.probe_model)
        self._n_verify = len(envelope)  # the plan is fixed: read once, not per attitude
        self._inc = IncrementalFit(ref, envelope, DEFAULT_FREE)

    def _collect(self, attempt: int, first: int, last: int) -> tuple[np.ndarray, np.ndarray]:
        """The attempt's acquisition readings first..last, waiting for their publication."""
        deadline = time.time() + READINGS_WAIT_S
        with self._arrived:
            while True:
                got = self._readings.get(attempt, {})
                if last in got or time.time() >= deadline:
                    break
                self._arrived.wait(0.05)
            rows = [got[i] for i in sorted(got) if first <= i <= last]
            self._readings.pop(attempt, None)
        if not rows:
            raise RuntimeError(f"attempt {attempt}: no acquisition readings heard")
        return np.array([m for m, _ in rows]), np.array([a for _, a in rows])

    def _take(self, entry: PlanEntry, mag: np.ndarray, acc: np.ndarray,
              announce: bool = True) -> Any:
        """One recorded attitude: a held-out one kept for the check, a fit one added to the
        refit (its prediction recorded and told when `announce`); the prediction or None."""
        pred = None
        if entry.role == "verify":
            self._verify_rows.append((entry, mag, acc))
        else:
            self._fit_rows.append((entry, mag, acc))
            pred = self._inc.add(entry.alpha_deg, entry.theta_deg, entry.phi_deg, mag, acc)
            u = {"az": pred.u_az_deg, "zen": pred.u_zen_deg, "tf": pred.u_tf_deg}
            with self._lock:
                self._latest = _Latest(pred.after_attitudes, u, pred.reason)
            if announce:
                self._announce(pred)
        if announce:
            self._check_heldout()
        return pred

    def _announce(self, pred: Any) -> None:
        event = UncertaintyPredicted(after_attitudes=pred.after_attitudes,
                                     u_az_deg=pred.u_az_deg, u_zen_deg=pred.u_zen_deg,
                                     u_tf_deg=pred.u_tf_deg, elapsed_s=time.time() - self._t0,
                                     reason=pred.reason, targets=self.targets)
        self.store.add_event(self.session_id, event.kind, event.to_dict())
        self.publish(event)

    def _check_heldout(self) -> None:
        """With the targets met and every held-out attitude measured: the run's own fit,
        verification and decision rule on the attitudes so far."""
        with self._lock:
            latest, verified = self._latest, self._verified
        if (latest is None or not meets(self.targets, latest.u)
                or len(self._verify_rows) < self._n_verify
                or (verified is not None and verified[0] >= latest.after)):
            return
        passed, why = self._heldout_verdict()
        with self._lock:
            self._verified = (latest.after, passed, why)

    def _heldout_verdict(self) -> tuple[bool, str]:
        from calibration.errors import CalibrationError
        from calibration.fit import fit
        from calibration.verify import verify
        from procedures.analysis import DEFAULT_FREE, decide

        bench, ref, probe_model = self._setup
        try:
            fit_r = _readings(self._fit_rows)
            ver_r = _readings(self._verify_rows)
            result = fit(fit_r, ref, free=DEFAULT_FREE, source=f"session {self.session_id}")
            dec = decide(verify(ver_r, result, ref), ver_r, bench, probe_model)
        except CalibrationError as exc:
            return False, f"the fit so far was refused ({exc})"
        n = ver_r.n_attitudes
        if dec.passed:
            return True, f"the {n} held-out attitudes pass"
        return False, f"the {n} held-out attitudes do not pass ({'; '.join(dec.reasons())})"


def _readings(rows: list[tuple[PlanEntry, np.ndarray, np.ndarray]]) -> Any:
    """calibration Readings of (plan entry, mag, acc) rows, attitude ids = plan indices."""
    from calibration.readings import Readings

    ang = np.array([(e.alpha_deg, e.theta_deg, e.phi_deg) for e, m, _ in rows for _ in m])
    ids = np.array([e.idx for e, m, _ in rows for _ in m])
    mag = np.vstack([m for _, m, _ in rows])
    acc = np.vstack([a for _, _, a in rows])
    return Readings.from_degrees(ang[:, 0], ang[:, 1], ang[:, 2], mag, acc, attitude_id=ids)
