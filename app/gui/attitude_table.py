"""The table of a procedure's attitudes, filled in as each one is moved to, settled, recorded."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from PySide6.QtCore import QAbstractTableModel, QModelIndex, QPersistentModelIndex, Qt
from PySide6.QtGui import QBrush, QColor

# The life of one attitude in a run, in order; "failed" ends an attempt early.
STATES = ("pending", "moving", "settling", "recording", "done", "failed", "interrupted")
_STATE_COLOURS = {
    "moving": "#fff3c4",
    "settling": "#fde2b0",
    "recording": "#d8ecff",
    "done": "#d6f2d6",
    "failed": "#f8d0d0",
    "interrupted": "#e4e4e4",
}
COLUMNS = ("#", "role", "α cmd", "θ cmd", "φ cmd", "α", "θ", "φ", "state", "settle", "readings")

_Index = QModelIndex | QPersistentModelIndex
_DISPLAY = Qt.ItemDataRole.DisplayRole
_BACKGROUND = Qt.ItemDataRole.BackgroundRole
_ALIGN = Qt.ItemDataRole.TextAlignmentRole
_RIGHT = int(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
_BRUSHES = {state: QBrush(QColor(colour)) for state, colour in _STATE_COLOURS.items()}


def _brush(state: str) -> QBrush | None:
    return _BRUSHES.get(state)


def format_angle(x: float, digits: int, wraps: bool = True) -> str:
    """An angle for display; wrapping axes in [0, 360) so -0.0004 shows as 0.000, not 360.000."""
    if wraps:
        x = x % 360.0
        if round(x, digits) >= 360.0:
            x = 0.0
    return f"{x:.{digits}f}"


@dataclass
class AttitudeRow:
    """One planned attitude and what has happened to it so far (angles in degrees)."""

    idx: int
    role: str
    commanded: tuple[float, float, float]
    actual: tuple[float, float, float] | None = None
    state: str = "pending"
    settle: str = ""
    n_readings: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


class AttitudeTableModel(QAbstractTableModel):
    """Qt model over AttitudeRow objects; the view repaints only the rows that change."""

    def __init__(self, parent: Any = None) -> None:
        super().__init__(parent)
        self.rows: list[AttitudeRow] = []
        self._by_idx: dict[int, int] = {}
        # what each cell shows, computed once per change: a view asks data() for ten
        # roles of every visible cell on each repaint, and those calls run in Python
        self._texts: list[tuple[str, ...]] = []
        self._brushes: list[QBrush | None] = []

    def set_plan(self, plan: list[Any]) -> None:
        """Start over with `plan`: objects with idx, role, alpha_deg, theta_deg, phi_deg."""
        self.beginResetModel()
        self.rows = [
            AttitudeRow(
                idx=int(p.idx),
                role=str(getattr(p, "role", "")),
                commanded=(float(p.alpha_deg), float(p.theta_deg), float(p.phi_deg)),
            )
            for p in plan
        ]
        self._by_idx = {r.idx: i for i, r in enumerate(self.rows)}
        self._texts = [self._render(r) for r in self.rows]
        self._brushes = [_brush(r.state) for r in self.rows]
        self.endResetModel()

    def update(self, idx: int, **changes: Any) -> None:
        """Change fields of the row for plan index `idx` (state, actual, settle, n_readings)."""
        row = self._by_idx.get(idx)
        if row is None:
            return  # an event for an attitude not in this plan: nothing to show
        if "state" in changes and changes["state"] not in STATES:
            raise ValueError(f"unknown attitude state {changes['state']!r}")
        self.rows[row] = replace(self.rows[row], **changes)
        self._texts[row] = self._render(self.rows[row])
        self._brushes[row] = _brush(self.rows[row].state)
        self.dataChanged.emit(self.index(row, 0), self.index(row, len(COLUMNS) - 1))

    def row_of(self, idx: int) -> int | None:
        """Table row that shows plan index `idx`."""
        return self._by_idx.get(idx)

    def in_progress(self) -> list[int]:
        """Plan indices of attitudes being moved to, settled or recorded."""
        return [r.idx for r in self.rows if r.state in ("moving", "settling", "recording")]

    def count(self, state: str) -> int:
        """How many attitudes are in `state`."""
        return sum(1 for r in self.rows if r.state == state)

    # --- QAbstractTableModel ---------------------------------------------------------
    def rowCount(self, parent: _Index = QModelIndex()) -> int:  # noqa: B008, N802
        return 0 if parent.isValid() else len(self.rows)

    def columnCount(self, parent: _Index = QModelIndex()) -> int:  # noqa: B008, N802
        return 0 if parent.isValid() else len(COLUMNS)

    def headerData(  # noqa: N802
        self, section: int, orientation: Qt.Orientation, role: int = Qt.ItemDataRole.DisplayRole
    ) -> Any:
        if role == Qt.ItemDataRole.DisplayRole and orientation == Qt.Orientation.Horizontal:
            return COLUMNS[section]
        return None

    def data(self, index: _Index, role: int = Qt.ItemDataRole.DisplayRole) -> Any:
        if role == _DISPLAY:
            return self._texts[index.row()][index.column()]
        if role == _BACKGROUND:
            return self._brushes[index.row()]
        if role == _ALIGN and index.column() not in (1, 8, 9):
            return _RIGHT
        return None

    @classmethod
    def _render(cls, r: AttitudeRow) -> tuple[str, ...]:
        return tuple(cls._text(r, col) for col in range(len(COLUMNS)))

    @staticmethod
    def _text(r: AttitudeRow, col: int) -> str:
        if col == 0:
            return str(r.idx + 1)
        if col == 1:
            return r.role
        if 2 <= col <= 4:
            return f"{r.commanded[col - 2]:.1f}"
        if 5 <= col <= 7:
            return "" if r.actual is None else format_angle(r.actual[col - 5], 3, col != 6)
        if col == 8:
            return r.state
        if col == 9:
            return r.settle
        return str(r.n_readings) if r.n_readings else ""
