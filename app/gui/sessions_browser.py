"""Browse stored sessions, reanalyse one with other options, compare two fit revisions."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QDialog,
    QDialogButtonBox,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QPushButton,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from app.gui.results_panel import ResultSummary


@dataclass(frozen=True)
class SessionRow:
    """One line of the sessions list."""

    id: int
    created_at: str
    unit_serial: str
    operator: str
    procedure: str
    status: str
    n_done: int
    n_planned: int
    revision: int | None
    passed: bool | None
    bench: str = ""  # the id the session's bench file gives (several benches share a lab store)

    def matches(self, text: str) -> bool:
        """Whether the filter `text` (words, any case) is in the unit, bench, operator,
        procedure or status of this session; every word must be found."""
        hay = " ".join((self.unit_serial, self.bench, self.operator, self.procedure,
                        self.status)).lower()
        return all(w in hay for w in text.lower().split())


@dataclass(frozen=True)
class CompareRow:
    """One quantity in two revisions."""

    name: str
    a: float | None
    b: float | None
    unit: str


class SessionsBackend(Protocol):
    """What the browser needs from the store (implemented by app.gui.services)."""

    def list_sessions(self) -> list[SessionRow]: ...
    def revisions(self, session_id: int) -> list[tuple[int, dict[str, Any]]]: ...
    def reanalyse(self, session_id: int, free: tuple[str, ...], robust: bool) -> int: ...
    def compare(self, session_id: int, rev_a: int, rev_b: int) -> list[CompareRow]: ...
    def summary(self, session_id: int, revision: int | None) -> ResultSummary: ...


FREE_CHOICES = (
    ("dip", "magnetic dip"),
    ("alpha0", "bench azimuth zero (α0)"),
    ("total", "total field |T|"),
)


class ReanalyseDialog(QDialog):
    """Which bench quantities to estimate, and whether to down-weight outliers."""

    def __init__(
        self, parent: QWidget | None = None, free: tuple[str, ...] = ("dip", "alpha0")
    ) -> None:
        super().__init__(parent)
        self.setWindowTitle("Reanalyse session")
        layout = QVBoxLayout(self)
        box = QGroupBox("Estimate from the data (otherwise taken from the bench file)")
        bl = QVBoxLayout(box)
        self.free_boxes: dict[str, QCheckBox] = {}
        for key, text in FREE_CHOICES:
            cb = QCheckBox(text)
            cb.setChecked(key in free)
            self.free_boxes[key] = cb
            bl.addWidget(cb)
        layout.addWidget(box)
        self.robust = QCheckBox("robust fit (down-weight outlying readings)")
        layout.addWidget(self.robust)
        buttons = QDialogButtonBox(
            QDialogButtonBox.StandardButton.Ok | QDialogButtonBox.StandardButton.Cancel
        )
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        layout.addWidget(buttons)

    def options(self) -> tuple[tuple[str, ...], bool]:
        """(free quantities, robust) as chosen."""
        free = tuple(k for k, cb in self.free_boxes.items() if cb.isChecked())
        return free, self.robust.isChecked()


class SessionsBrowser(QWidget):
    """The sessions list with Refresh, Show, Reanalyse and Compare."""

    reanalyse_requested = Signal(int, tuple, bool)  # session id, free, robust
    show_requested = Signal(int, object)  # session id, revision (None = latest)
    resume_requested = Signal(int)

    HEADERS = (
        "id",
        "date",
        "bench",
        "unit",
        "operator",
        "procedure",
        "status",
        "attitudes",
        "rev",
        "result",
    )

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.backend: SessionsBackend | None = None
        layout = QVBoxLayout(self)
        bar = QHBoxLayout()
        self.refresh_button = QPushButton("Refresh")
        self.show_button = QPushButton("Show result")
        self.reanalyse_button = QPushButton("Reanalyse…")
        self.resume_button = QPushButton("Resume run")
        for b in (self.refresh_button, self.show_button, self.reanalyse_button, self.resume_button):
            bar.addWidget(b)
        bar.addStretch(1)
        bar.addWidget(QLabel("filter"))
        self.filter = QLineEdit()
        self.filter.setPlaceholderText("unit, bench, operator, procedure, status")
        self.filter.setClearButtonEnabled(True)
        bar.addWidget(self.filter)
        layout.addLayout(bar)
        self.table = QTableWidget(0, len(self.HEADERS))
        self.table.setHorizontalHeaderLabels(self.HEADERS)
        self.table.setSelectionBehavior(QTableWidget.SelectionBehavior.SelectRows)
        self.table.setSelectionMode(QTableWidget.SelectionMode.SingleSelection)
        self.table.setEditTriggers(QTableWidget.EditTrigger.NoEditTriggers)
        self.table.verticalHeader().setVisible(False)
        self.table.horizontalHeader().setStretchLastSection(True)
        layout.addWidget(self.table, 2)

        cmp_box = QGroupBox("Compare revisions")
        cl = QVBoxLayout(cmp_box)
        row = QHBoxLayout()
        self.rev_a = QComboBox()
        self.rev_b = QComboBox()
        self.compare_button = QPushButton("Compare")
        row.addWidget(QLabel("revision"))
        row.addWidget(self.rev_a)
        row.addWidget(QLabel("against"))
        row.addWidget(self.rev_b)
        row.addWidget(self.compare_button)
        row.addStretch(1)
        cl.addLayout(row)
        self.compare_table = QTableWidget(0, 5)
        self.compare_table.setHorizontalHeaderLabels(["quantity", "A", "B", "B − A", "unit"])
        self.compare_table.verticalHeader().setVisible(False)
        self.compare_table.setEditTriggers(QTableWidget.EditTrigger.NoEditTriggers)
        self.compare_table.horizontalHeader().setStretchLastSection(True)
        cl.addWidget(self.compare_table)
        layout.addWidget(cmp_box, 1)
        self.rows: list[SessionRow] = []

        self.refresh_button.clicked.connect(self.refresh)
        self.show_button.clicked.connect(self._show)
        self.reanalyse_button.clicked.connect(self._reanalyse)
        self.resume_button.clicked.connect(self._resume)
        self.compare_button.clicked.connect(self.compare)
        self.table.itemSelectionChanged.connect(self._selection_changed)
        self.filter.textChanged.connect(self.refresh)

    def set_backend(self, backend: SessionsBackend | None) -> None:
        """Use `backend` (None: no database open) and refresh."""
        self.backend = backend
        self.refresh()

    def selected_id(self) -> int | None:
        """Id of the selected session."""
        sel = self.table.selectionModel().selectedRows()
        return self.rows[sel[0].row()].id if sel else None

    def select_session(self, session_id: int) -> None:
        """Select the row of `session_id`."""
        for i, r in enumerate(self.rows):
            if r.id == session_id:
                self.table.selectRow(i)
                return

    def refresh(self) -> None:
        """Reload the sessions list from the store, keeping the selection."""
        keep = self.selected_id()
        every = self.backend.list_sessions() if self.backend else []
        self.rows = [r for r in every if r.matches(self.filter.text())]
        self.table.setRowCount(len(self.rows))
        for i, r in enumerate(self.rows):
            result = {True: "PASS", False: "FAIL", None: ""}[r.passed]
            cells = (
                str(r.id),
                r.created_at[:19].replace("T", " "),
                r.bench,
                r.unit_serial,
                r.operator,
                r.procedure,
                r.status,
                f"{r.n_done}/{r.n_planned}",
                "" if r.revision is None else str(r.revision),
                result,
            )
            for j, text in enumerate(cells):
                item = QTableWidgetItem(text)
                if j == 9 and r.passed is not None:
                    item.setForeground(Qt.GlobalColor.darkGreen if r.passed else Qt.GlobalColor.red)
                self.table.setItem(i, j, item)
        self.table.resizeColumnsToContents()
        if keep is not None:
            self.select_session(keep)
        self._selection_changed()

    def _selection_changed(self) -> None:
        sid = self.selected_id()
        row = next((r for r in self.rows if r.id == sid), None)
        self.show_button.setEnabled(row is not None and row.revision is not None)
        self.reanalyse_button.setEnabled(row is not None and row.n_done > 0)
        self.resume_button.setEnabled(row is not None and row.status not in ("complete", "fitted"))
        for combo in (self.rev_a, self.rev_b):
            combo.clear()
        if row is not None and self.backend is not None:
            revs = [r for r, _ in self.backend.revisions(row.id)]
            for combo in (self.rev_a, self.rev_b):
                for r in revs:
                    combo.addItem(str(r), r)
            if len(revs) >= 2:
                self.rev_a.setCurrentIndex(len(revs) - 2)
                self.rev_b.setCurrentIndex(len(revs) - 1)
        self.compare_button.setEnabled(self.rev_a.count() >= 2)
        self.compare_table.setRowCount(0)

    def _show(self) -> None:
        sid = self.selected_id()
        if sid is not None:
            self.show_requested.emit(sid, None)

    def _resume(self) -> None:
        sid = self.selected_id()
        if sid is not None:
            self.resume_requested.emit(sid)

    def _reanalyse(self) -> None:
        sid = self.selected_id()
        if sid is None:
            return
        dialog = ReanalyseDialog(self)
        if dialog.exec() == QDialog.DialogCode.Accepted:
            free, robust = dialog.options()
            self.reanalyse_requested.emit(sid, free, robust)

    def compare(self) -> None:
        """Fill the comparison table with the two chosen revisions."""
        sid = self.selected_id()
        if sid is None or self.backend is None or self.rev_a.count() < 2:
            return
        rows = self.backend.compare(
            sid, int(self.rev_a.currentData()), int(self.rev_b.currentData())
        )
        self.compare_table.setRowCount(len(rows))
        for i, r in enumerate(rows):
            diff = None if r.a is None or r.b is None else r.b - r.a
            cells = (r.name, _num(r.a), _num(r.b), _num(diff, signed=True), r.unit)
            for j, text in enumerate(cells):
                self.compare_table.setItem(i, j, QTableWidgetItem(text))
        self.compare_table.resizeColumnsToContents()


def _num(x: float | None, signed: bool = False) -> str:
    if x is None:
        return "—"
    return f"{x:+.6g}" if signed else f"{x:.6g}"
