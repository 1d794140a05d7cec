"""What the rest of magbench may ask of a session store, whatever holds it.

The engine, analysis, export, certification, the simulator checks and the GUI services
type their store as `Store`; `procedures.store.sqlite.SessionStore` is one backend (a
second, e.g. PostgreSQL, implements the same methods). Nothing here names a file or an
SQL type: a backend says who it is with `identity` (for messages and locks) and locks a
session for recording with `lock_session` (a file lock, an advisory lock, ...).

Every method returns the typed rows of `procedures.store.rows`; every failure of the
store itself is a `procedures.errors.StoreError` and an unknown session an
`UnknownSessionError`.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from contextlib import AbstractContextManager
from typing import Any, Protocol

from procedures.store.rows import (
    AttemptDone,
    FitRevision,
    PlanEntry,
    PlateauRow,
    RawData,
    ReadingRow,
    ReferenceRow,
    ReferenceStatusRow,
    SessionFile,
    SessionInfo,
    SessionSummary,
)


class Store(Protocol):
    """An append-only session store (see docs/procedures.md "Session store")."""

    @property
    def identity(self) -> str:
        """Which store this is, the same however it was reached (resolved path, URL)."""
        ...

    def close(self) -> None:
        """Release the connection; everything committed stays."""
        ...

    def lock_session(self, session_id: int) -> AbstractContextManager[None]:
        """Hold while recording a session; a second holder is refused with StoreError."""
        ...

    # -- writing
    def create_session(
        self, *, operator: str, unit_serial: str, probe_model: str, probe_serial: str,
        probe_firmware: str, bench_id: str, bench: dict[str, Any], procedure_name: str,
        procedure_text: str, plan: Sequence[tuple[str, str, float, float, float]],
        simulated: bool = False, sim: dict[str, Any] | None = None,
        software_version: str = "", files: Sequence[SessionFile] = (),
        plateaus: Sequence[PlateauRow] = (), plan_plateaus: Sequence[int | None] = (),
    ) -> int: ...

    def add_event(self, session_id: int, kind: str, data: dict[str, Any] | None = None,
                  attempt_id: int | None = None) -> int: ...

    def start_attempt(self, session_id: int, plan_idx: int) -> int: ...

    def add_readings(self, attempt_id: int,
                     rows: Iterable[tuple[str, ReadingRow]]) -> list[int]: ...

    def finish_attempt(self, attempt_id: int, actual: tuple[float, float, float],
                       settle: dict[str, Any], first_reading_id: int,
                       last_reading_id: int) -> None: ...

    def add_fit(self, session_id: int, options: dict[str, Any], result_json: str,
                verification_json: str | None, passed: bool | None,
                summary: dict[str, Any]) -> int: ...

    def add_reference_samples(self, session_id: int, rows: Sequence[ReferenceRow]) -> None:
        """Store a batch of raw reference frames (its own axes and clock) in one
        transaction, in the order given; a non-finite or out-of-range number refuses the
        whole batch with StoreError (procedures.store.reference_checks)."""
        ...

    def add_reference_status(self, session_id: int, row: ReferenceStatusRow) -> None:
        """Store one status row of the reference line (clock offset, counters)."""
        ...

    # -- reading
    def resolve(self, ref: str | int) -> int: ...

    def session(self, session_id: int) -> SessionInfo: ...

    def session_ids(self) -> list[int]: ...

    def session_files(self, session_id: int) -> list[SessionFile]: ...

    def plan(self, session_id: int) -> list[PlanEntry]: ...

    def plateaus(self, session_id: int) -> list[PlateauRow]: ...

    def done(self, session_id: int) -> dict[int, AttemptDone]: ...

    def completed(self, session_id: int) -> list[AttemptDone]: ...

    def attempts(self, session_id: int) -> list[tuple[int, int, bool]]: ...

    def next_plan_index(self, session_id: int) -> int | None: ...

    def acquisition(
        self, session_id: int
    ) -> list[tuple[PlanEntry, AttemptDone, list[ReadingRow]]]: ...

    def count_readings(self, session_id: int) -> int: ...

    def readings_fingerprint(self, session_id: int) -> dict[int, str]: ...

    def reference_samples(self, session_id: int) -> list[ReferenceRow]:
        """A session's reference frames in arrival order (none without a reference)."""
        ...

    def reference_status(self, session_id: int) -> list[ReferenceStatusRow]:
        """A session's reference status rows in the order they were stored."""
        ...

    def events(self, session_id: int) -> list[tuple[float, str, int | None, dict[str, Any]]]: ...

    def fits(self, session_id: int) -> list[FitRevision]: ...

    def status(self, session_id: int) -> str: ...

    def summary(self, session_id: int) -> SessionSummary: ...

    # -- the raw-data digest (procedures.store.digest serialises `raw_data`)
    def raw_data(self, session_id: int) -> RawData: ...

    def raw_lines(self, session_id: int) -> Iterator[str]: ...

    def raw_digest(self, session_id: int) -> str: ...
