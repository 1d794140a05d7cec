"""Status lights: the turntable's state bits, the probe's link quality, the probe's identity,
and on a bench with one, the reference magnetometer's link and the field it sees."""

from __future__ import annotations

from typing import Any

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QFormLayout, QGroupBox, QHBoxLayout, QLabel, QVBoxLayout, QWidget

from procedures.events import ReferenceConnected, ReferenceReading

# state -> colour; "bad" is reserved for what stops a run (fault, emergency stop)
_COLOURS = {
    "off": "#c8c8c8",
    "on": "#2e9d3a",
    "busy": "#e5a50a",
    "bad": "#d01b1b",
    "unknown": "#ffffff",
}


class Light(QWidget):
    """A round lamp with a label; `state` is one of off, on, busy, bad, unknown."""

    def __init__(self, text: str, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self._lamp = QLabel()
        self._lamp.setFixedSize(14, 14)
        self.label = QLabel(text)
        row = QHBoxLayout(self)
        row.setContentsMargins(0, 0, 0, 0)
        row.addWidget(self._lamp)
        row.addWidget(self.label, 1)
        self.state = "unknown"
        self.set_state("unknown")

    def set_state(self, state: str) -> None:
        """Switch the lamp to `state`."""
        if state not in _COLOURS:
            raise ValueError(f"unknown light state {state!r}")
        if state == self.state and self._lamp.styleSheet():
            return  # a style sheet change re-polishes the widget: only when it changes
        self.state = state
        self._lamp.setStyleSheet(
            f"background:{_COLOURS[state]}; border:1px solid #555; border-radius:7px;"
        )
        self._lamp.setToolTip(state)


class StatusLights(QWidget):
    """Turntable homed/moving/fault/e-stop, probe rate/lost frames/checksum errors, identity."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        outer = QVBoxLayout(self)
        outer.setContentsMargins(0, 0, 0, 0)

        table = QGroupBox("Turntable")
        tl = QVBoxLayout(table)
        self.connected = Light("connected")
        self.homed = Light("homed")
        self.moving = Light("moving")
        self.in_position = Light("in position")
        self.fault = Light("fault")
        self.estop = Light("emergency stop")
        for light in (
            self.connected,
            self.homed,
            self.moving,
            self.in_position,
            self.fault,
            self.estop,
        ):
            tl.addWidget(light)
        self.fault_text = QLabel("")
        self.fault_text.setWordWrap(True)
        tl.addWidget(self.fault_text)
        outer.addWidget(table)

        probe = QGroupBox("Probe")
        pl = QFormLayout(probe)
        pl.setLabelAlignment(Qt.AlignmentFlag.AlignLeft)
        self.probe_link = Light("streaming")
        pl.addRow(self.probe_link)
        self.identity = QLabel("—")
        self.rate = QLabel("—")
        self.lost = QLabel("—")
        self.checksum = QLabel("—")
        self.reconnects = QLabel("—")
        pl.addRow("identity", self.identity)
        pl.addRow("rate", self.rate)
        pl.addRow("lost frames", self.lost)
        pl.addRow("checksum errors", self.checksum)
        pl.addRow("reconnects", self.reconnects)
        outer.addWidget(probe)

        # the reference magnetometer, on a bench that has one
        self.reference_box = QGroupBox("Reference magnetometer")
        rl = QFormLayout(self.reference_box)
        rl.setLabelAlignment(Qt.AlignmentFlag.AlignLeft)
        self.reference_link = Light("not connected")
        rl.addRow(self.reference_link)
        self.reference_identity = QLabel("—")
        self.reference_field = QLabel("—")
        self.reference_text = QLabel("")
        self.reference_text.setWordWrap(True)
        rl.addRow("identity", self.reference_identity)
        rl.addRow("field", self.reference_field)
        rl.addRow(self.reference_text)
        self.reference_box.hide()
        outer.addWidget(self.reference_box)
        outer.addStretch(1)

    def show_disconnected(self) -> None:
        """Every light to unknown: nothing is known about devices that are not connected."""
        for light in (
            self.connected,
            self.homed,
            self.moving,
            self.in_position,
            self.fault,
            self.estop,
            self.probe_link,
        ):
            light.set_state("unknown")
        self.connected.set_state("off")
        self.fault_text.setText("")
        for label in (self.identity, self.rate, self.lost, self.checksum, self.reconnects):
            label.setText("—")
        self.show_reference_idle()

    def show_reference_idle(self) -> None:
        """The reference light before a run has connected it."""
        self.reference_link.set_state("unknown")
        self.reference_link.label.setText("not connected")
        self.reference_identity.setText("—")
        self.reference_field.setText("—")
        self.reference_text.setText("")
        self._style(self.reference_field, "")

    def show_reference_connected(self, event: ReferenceConnected) -> None:
        """A `procedures.events.ReferenceConnected`: who answered, on which port."""
        self.reference_box.show()
        self.reference_link.set_state("on")
        optional = " (optional)" if event.optional else ""
        self.reference_link.label.setText(f"connected on {event.port}{optional}")
        self.reference_identity.setText(f"{event.model}  SN {event.serial}  fw {event.firmware}")
        self.reference_text.setText("")

    def show_reference_lost(self, error: str, stops_run: bool) -> None:
        """The reference went away: red when that stopped the run (a required reference),
        amber when the run goes on without it (an optional one)."""
        self.reference_box.show()
        self.reference_link.set_state("bad" if stops_run else "busy")
        self.reference_link.label.setText(
            "lost: the run stopped" if stops_run else "lost: the run goes on without it"
        )
        self.reference_text.setText(error)

    def show_reference_field(self, reading: ReferenceReading | None) -> None:
        """The newest `procedures.events.ReferenceReading`: the field's rate of change."""
        if reading is None:
            return
        rate, disturbed = float(reading.rate_nt_per_s), bool(reading.disturbed)
        self.reference_field.setText(
            f"{rate:.1f} nT/s" + ("  DISTURBED" if disturbed else "  quiet")
        )
        self._style(self.reference_field, "color:#b36b00; font-weight:bold" if disturbed else "")

    @staticmethod
    def _style(label: QLabel, style: str) -> None:
        if label.styleSheet() != style:  # a style sheet change re-polishes the widget
            label.setStyleSheet(style)

    def show_turntable(self, status: Any) -> None:
        """Show a `drivers.types.TurntableStatus` (homed, moving, in_position, fault, estop)."""
        self.connected.set_state("on")
        self.homed.set_state("on" if _flag(status, "homed") else "off")
        self.moving.set_state("busy" if _flag(status, "moving") else "off")
        self.in_position.set_state("on" if _flag(status, "in_position") else "off")
        self.fault.set_state("bad" if _flag(status, "fault") else "off")
        self.estop.set_state("bad" if _flag(status, "estop", "emergency_stop") else "off")
        code = getattr(status, "fault_code", 0) or 0
        text = getattr(status, "fault_text", None)
        self.fault_text.setText(
            "" if not code else f"fault code {int(code)}" + (f": {text}" if text else "")
        )

    def show_identity(self, identity: Any) -> None:
        """Show a `drivers.types.ProbeIdentity` (model, serial, firmware)."""
        self.identity.setText(
            f"{getattr(identity, 'model', '?')}  SN {getattr(identity, 'serial', '?')}"
            f"  fw {getattr(identity, 'firmware', '?')}"
        )

    def show_probe(self, stats: Any, rate_hz: float | None) -> None:
        """Show `drivers.types.ProbeStats` and the measured reading rate."""
        streaming = rate_hz is not None and rate_hz > 0
        lost = int(getattr(stats, "lost_frames", 0) or 0)
        bad = int(getattr(stats, "checksum_errors", 0) or 0)
        self.probe_link.set_state("on" if streaming else "off")
        self.rate.setText("—" if rate_hz is None else f"{rate_hz:.0f} readings/s")
        self.lost.setText(str(lost))
        self.checksum.setText(str(bad))
        self.reconnects.setText(str(int(getattr(stats, "reconnects", 0) or 0)))
        for label, value in ((self.lost, lost), (self.checksum, bad)):
            style = "color:#d01b1b; font-weight:bold" if value else ""
            if label.styleSheet() != style:
                label.setStyleSheet(style)


def _flag(obj: Any, *names: str) -> bool:
    for name in names:
        if hasattr(obj, name):
            return bool(getattr(obj, name))
    return False
