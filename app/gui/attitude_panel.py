"""Commanded and actual attitude (alpha, theta, phi in degrees) at a glance."""

from __future__ import annotations

import math

from PySide6.QtGui import QFont
from PySide6.QtWidgets import QGridLayout, QGroupBox, QLabel, QWidget

from app.gui.attitude_table import format_angle

AXES = (("alpha", "azimuth α"), ("theta", "zenith θ"), ("phi", "toolface φ"))


def angle_diff_deg(actual: float, commanded: float) -> float:
    """actual - commanded wrapped to (-180, 180]: 359.9 against 0 is -0.1, not 359.9."""
    d = (actual - commanded + 180.0) % 360.0 - 180.0
    return 180.0 if d == -180.0 else d


class AttitudePanel(QGroupBox):
    """Three rows (alpha, theta, phi): commanded, actual and their difference in degrees."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__("Attitude", parent)
        grid = QGridLayout(self)
        big = QFont()
        big.setPointSize(14)
        big.setFamily("monospace")
        for col, head in enumerate(("", "commanded", "actual", "difference")):
            grid.addWidget(QLabel(f"<b>{head}</b>"), 0, col)
        self.commanded: dict[str, QLabel] = {}
        self.actual: dict[str, QLabel] = {}
        self.diff: dict[str, QLabel] = {}
        for row, (key, title) in enumerate(AXES, start=1):
            grid.addWidget(QLabel(title), row, 0)
            for col, store in enumerate((self.commanded, self.actual, self.diff), start=1):
                label = QLabel("—")
                label.setFont(big)
                store[key] = label
                grid.addWidget(label, row, col)
        self._cmd: tuple[float, float, float] | None = None
        self._act: tuple[float, float, float] | None = None

    def set_commanded(self, alpha_deg: float, theta_deg: float, phi_deg: float) -> None:
        """Show the attitude the table was told to reach."""
        self._cmd = (alpha_deg, theta_deg, phi_deg)
        self._refresh()

    def set_actual(self, alpha_deg: float, theta_deg: float, phi_deg: float) -> None:
        """Show the attitude the table reports."""
        self._act = (alpha_deg, theta_deg, phi_deg)
        self._refresh()

    def clear(self) -> None:
        """Blank every field."""
        self._cmd = self._act = None
        self._refresh()

    def _refresh(self) -> None:
        for i, (key, _) in enumerate(AXES):
            c = self._cmd[i] if self._cmd else None
            a = self._act[i] if self._act else None
            self.commanded[key].setText(_fmt(c, 2, key != "theta"))
            self.actual[key].setText(_fmt(a, 3, key != "theta"))
            self.diff[key].setText(
                "—" if c is None or a is None else _signed(angle_diff_deg(a, c))
            )


def _signed(d: float) -> str:
    text = f"{d:+.3f}°"
    return "+0.000°" if text == "-0.000°" else text  # a rounding sign says nothing


def _fmt(x: float | None, digits: int, wraps: bool) -> str:
    if x is None or not math.isfinite(x):
        return "—"
    return format_angle(x, digits, wraps) + "°"
