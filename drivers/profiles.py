"""Device profiles: TOML files that describe a turntable's or a probe's wire protocol.

Nothing about addresses, word order, scaling, status bits or frame layout is hard-coded
in the drivers; it all comes from here. Validation errors are one line naming the file,
the field (and its line when it can be found) and what was expected.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from drivers.errors import ProfileError

REFERENCE_PROFILES = ("turntable-tcp", "turntable-rtu", "probe-ascii", "probe-binary",
                      "chamber-tcp", "chamber-rtu", "refmag")

# Units the probe may report in, and the factor to the driver's units (nT, m/s^2).
MAG_UNITS = {"nT": 1.0, "uT": 1000.0, "mG": 100.0, "G": 100000.0}
ACC_UNITS = {"m/s^2": 1.0, "g": 9.80665, "mg": 0.00980665}
PROBE_FIELDS = ("mx", "my", "mz", "ax", "ay", "az", "temp_c")


# --- turntable -----------------------------------------------------------------------


@dataclass(frozen=True)
class AxisLimits:
    """Travel limits and motion parameters of one turntable axis, degrees."""

    name: str
    min_deg: float
    max_deg: float
    max_speed_deg_s: float
    accel_deg_s2: float
    wraps: bool  # a full-circle axis: 0 and 360 are the same place


@dataclass(frozen=True)
class TurntableProfile:
    """Everything the turntable driver needs to know about one controller."""

    path: str
    name: str
    transport: Literal["tcp", "rtu"]
    host: str
    port: int
    serial_port: str
    baud: int
    parity: str
    stopbits: int
    bytesize: int
    device_id: int
    angle_encoding: Literal["float32", "int32"]
    angle_scale: float  # counts per degree when int32
    word_order: Literal["big", "little"]
    holding: Mapping[str, int]
    inputs: Mapping[str, int]
    commands: Mapping[str, int]
    status_bits: Mapping[str, int]
    fault_codes: Mapping[str, int]
    axes: tuple[AxisLimits, AxisLimits, AxisLimits]
    speed_deg_s: float
    in_position_tol_deg: float
    timeout_s: float
    retries: int
    poll_interval_s: float
    heartbeat_timeout_s: float
    move_timeout_s: float
    home_timeout_s: float

    def axis(self, name: str) -> AxisLimits:
        """The limits of axis `name` (alpha, theta or phi)."""
        for ax in self.axes:
            if ax.name == name:
                return ax
        raise KeyError(name)


# --- probe ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ProbeProfile:
    """Everything the probe driver needs to know about one probe's serial protocol."""

    path: str
    name: str
    port: str
    baud: int
    parity: str
    stopbits: int
    bytesize: int
    framing: Literal["ascii", "binary"]
    checksum: Literal["xor8", "crc16-ccitt-false"]
    fields: tuple[str, ...]
    mag_unit: str
    acc_unit: str
    rate_hz: int
    timeout_s: float
    silence_timeout_s: float
    reconnect_interval_s: float
    max_line: int = 256
    binary_length: int = 36
    extra: Mapping[str, Any] = field(default_factory=dict)

    @property
    def mag_factor(self) -> float:
        """Multiply a raw magnetometer reading by this to get nT."""
        return MAG_UNITS[self.mag_unit]

    @property
    def acc_factor(self) -> float:
        """Multiply a raw accelerometer reading by this to get m/s^2."""
        return ACC_UNITS[self.acc_unit]


# --- reference magnetometer -------------------------------------------------------------


@dataclass(frozen=True)
class RefmagProfile:
    """Everything the reference magnetometer driver needs: its line, its rate, the ranges
    a frame's numbers must lie in to be believed."""

    path: str
    name: str
    port: str
    baud: int
    parity: str
    stopbits: int
    bytesize: int
    max_line: int
    rate_hz: int
    timeout_s: float
    silence_timeout_s: float
    reconnect_interval_s: float
    max_field_nt: float   # |bx|, |by|, |bz| above this: the frame is out of range
    min_temp_c: float
    max_temp_c: float


# --- thermal chamber ------------------------------------------------------------------


@dataclass(frozen=True)
class ChamberProfile:
    """Everything a chamber driver needs to know about one temperature controller.

    Values (setpoint, ramp, air, working setpoint, heater output) share one encoding:
    a signed int16 of `value_scale` counts per unit, or a float32 in two registers.
    """

    path: str
    name: str
    driver: str   # key of drivers.chamber.CHAMBER_DRIVERS
    transport: Literal["tcp", "rtu"]
    host: str
    port: int
    serial_port: str
    baud: int
    parity: str
    stopbits: int
    bytesize: int
    device_id: int
    value_encoding: Literal["int16", "float32"]
    value_scale: float   # counts per deg C (and per deg C/min, per %) when int16
    word_order: Literal["big", "little"]
    holding: Mapping[str, int]
    inputs: Mapping[str, int]
    modes: Mapping[str, int]
    commands: Mapping[str, int]
    status_bits: Mapping[str, int]
    min_c: float           # the chamber's rated range: setpoints outside are refused
    max_c: float
    max_ramp_c_min: float
    sensor_break_c: float  # what the air reads when the sensor is broken
    timeout_s: float
    retries: int
    poll_interval_s: float
    heartbeat_timeout_s: float

    @property
    def value_width(self) -> int:
        """Registers one value takes (1 for int16, 2 for float32)."""
        return 1 if self.value_encoding == "int16" else 2


# --- validation ----------------------------------------------------------------------


class _Reader:
    """Typed access to a parsed TOML table that reports errors with file, field, line."""

    def __init__(self, path: str, text: str, data: Mapping[str, Any]) -> None:
        self.path = path
        self.lines = text.splitlines()
        self.data = data
        self.known: set[tuple[str, str]] = set()   # (section, key) the loader asked for

    def check_unknown(self) -> None:
        """Refuse fields no loader reads: a typo must not silently fall back to a default."""
        def walk(node: Mapping[str, Any], section: str) -> None:
            for key, value in node.items():
                if isinstance(value, Mapping):
                    walk(value, f"{section}.{key}" if section else key)
                elif (section, key) not in self.known:
                    sec_keys = sorted(k for s_, k in self.known if s_ == section)
                    hint = ("expected one of " + ", ".join(sec_keys)) if sec_keys \
                        else "unknown section"
                    raise self.fail(section, key, f"unknown field; {hint}")
        walk(self.data, "")

    def _line(self, section: str, key: str) -> int | None:
        header = re.compile(r"^\s*\[\s*" + re.escape(section) + r"\s*\]")
        keyre = re.compile(r"^\s*\"?" + re.escape(key) + r"\"?\s*=")
        inside = section == ""
        for no, line in enumerate(self.lines, 1):
            if re.match(r"^\s*\[", line):
                inside = bool(header.match(line))
                continue
            if inside and keyre.match(line):
                return no
        return None

    def fail(self, section: str, key: str, expected: str) -> ProfileError:
        name = f"{section}.{key}" if section and key else section or key
        line = self._line(section, key) if key else None
        where = f"line {line}: {name}" if line else name
        return ProfileError(self.path, where, expected)

    def table(self, section: str, required: bool = True) -> Mapping[str, Any]:
        node: Any = self.data
        for part in section.split("."):
            if not isinstance(node, Mapping) or part not in node:
                if not required:
                    return {}
                raise ProfileError(self.path, f"[{section}]", "missing section")
            node = node[part]
        if not isinstance(node, Mapping):
            raise ProfileError(self.path, f"[{section}]", "expected a table")
        return node

    def get(self, section: str, key: str, kind: type, default: Any = ..., **rule: Any) -> Any:
        self.known.add((section, key))
        tab = self.table(section, required=default is ...)
        if key not in tab:
            if default is ...:
                raise self.fail(section, key, f"missing; expected {_describe(kind, rule)}")
            return default
        value = tab[key]
        ok = isinstance(value, kind) and not (kind is not bool and isinstance(value, bool))
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value, ok = float(value), True
        if ok and kind is float and not math.isfinite(value):
            ok = False  # TOML has inf and nan: inf passes "> 0", nan every comparison
        if ok and "choices" in rule and value not in rule["choices"]:
            ok = False
        if ok and "min" in rule and value < rule["min"]:
            ok = False
        if ok and "max" in rule and value > rule["max"]:
            ok = False
        if ok and rule.get("positive") and not value > 0:
            ok = False
        if not ok:
            raise self.fail(section, key, f"expected {_describe(kind, rule)}, got {value!r}")
        return value

    def int_map(self, section: str, lo: int, hi: int, required: tuple[str, ...]) -> dict[str, int]:
        tab = self.table(section)
        out: dict[str, int] = {}
        for key in required:
            if key not in tab:
                raise self.fail(section, key, f"missing; expected an integer {lo}..{hi}")
        for key in tab:
            out[key] = self.get(section, key, int, min=lo, max=hi)
        return out


def _describe(kind: type, rule: Mapping[str, Any]) -> str:
    if "choices" in rule:
        return "one of " + ", ".join(repr(c) for c in rule["choices"])
    noun = {int: "an integer", float: "a number", str: "a string", bool: "true or false",
            list: "a list"}.get(kind, kind.__name__)
    if "min" in rule and "max" in rule:
        return f"{noun} {rule['min']}..{rule['max']}"
    if "min" in rule:
        return f"{noun} >= {rule['min']}"
    if rule.get("positive"):
        return f"{noun} > 0"
    return noun


def _read(path: str | Path, kind: str, text: str | None = None) -> _Reader:
    path = Path(path)
    if text is None:  # else `text` is the file's content, read earlier (and stored)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ProfileError(path, "", "no such file") from None
        except OSError as exc:
            raise ProfileError(path, "", f"cannot read ({exc.strerror})") from None
        except UnicodeDecodeError as exc:
            raise ProfileError(path, "", f"not UTF-8 text (byte {exc.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(path, "", f"not valid TOML ({exc})") from None
    reader = _Reader(str(path), text, data)
    got = reader.get("device", "kind", str)
    if got != kind:
        raise reader.fail("device", "kind", f"expected {kind!r}, got {got!r}")
    return reader


@dataclass(frozen=True)
class ModbusLink:
    """A Modbus device's [transport] block (turntable, chamber): TCP host and port, or the
    RTU serial line; the fields of the same names in each profile."""

    transport: Literal["tcp", "rtu"]
    host: str
    port: int
    serial_port: str
    baud: int
    parity: str
    stopbits: int
    bytesize: int
    device_id: int

    def fields(self) -> dict[str, Any]:
        """The profile's keyword arguments."""
        return {f: getattr(self, f) for f in self.__dataclass_fields__}


def _modbus_link(r: _Reader, transport: Literal["tcp", "rtu"]) -> ModbusLink:
    """The [transport] block of a Modbus profile whose `type` is `transport`. A profile
    may carry both the TCP and the serial settings; only one set is read, the other is
    known (not refused as unknown)."""
    tcp = transport == "tcp"
    link = ModbusLink(
        transport=transport,
        host=r.get("transport", "host", str) if tcp else "",
        port=r.get("transport", "port", int, min=0, max=65535) if tcp else 0,
        serial_port=r.get("transport", "serial_port", str) if not tcp else "",
        baud=r.get("transport", "baud", int, positive=True) if not tcp else 0,
        parity=r.get("transport", "parity", str, default="N", choices=("N", "E", "O")),
        stopbits=r.get("transport", "stopbits", int, default=1, choices=(1, 2)),
        bytesize=r.get("transport", "bytesize", int, default=8, choices=(7, 8)),
        device_id=r.get("transport", "device_id", int, min=0, max=247),
    )
    r.known |= {("transport", k) for k in ("host", "port", "serial_port", "baud")}
    return link


def reference_profile(name: str) -> Path:
    """Path of a reference profile shipped with the project (e.g. 'turntable-tcp')."""
    if name not in REFERENCE_PROFILES:
        raise ProfileError(name, "", "unknown reference profile; expected one of "
                           + ", ".join(REFERENCE_PROFILES))
    return Path(str(resources.files("drivers") / "profiles" / f"{name}.toml"))


HOLDING_KEYS = ("target_alpha", "target_theta", "target_phi", "speed", "command")
INPUT_KEYS = ("actual_alpha", "actual_theta", "actual_phi", "status", "fault_code", "heartbeat")
COMMAND_KEYS = ("move", "home", "stop", "reset")
STATUS_KEYS = ("homed", "moving", "in_position", "fault", "estop", "limit")
FAULT_KEYS = ("target_out_of_range", "following_error", "limit", "not_homed", "estop")


def load_turntable_profile(path: str | Path, text: str | None = None) -> TurntableProfile:
    """Read and validate a turntable profile TOML file (or `text`, its content)."""
    r = _read(path, "turntable", text)
    transport = r.get("transport", "type", str, choices=("tcp", "rtu"))
    axes = []
    for name, (lo, hi, wraps) in {"alpha": (0.0, 360.0, True), "theta": (0.0, 180.0, False),
                                  "phi": (0.0, 360.0, True)}.items():
        sec = f"axes.{name}"
        amin = r.get(sec, "min_deg", float, min=lo, max=hi)
        amax = r.get(sec, "max_deg", float, min=amin, max=hi)
        axes.append(AxisLimits(
            name=name, min_deg=amin, max_deg=amax,
            max_speed_deg_s=r.get(sec, "max_speed_deg_s", float, positive=True),
            accel_deg_s2=r.get(sec, "accel_deg_s2", float, positive=True),
            wraps=wraps and amin == 0.0 and amax == 360.0,
        ))
    encoding = r.get("encoding", "angle", str, choices=("float32", "int32"))
    timeout = r.get("timing", "timeout_s", float, positive=True)
    name = r.get("device", "name", str, default=Path(r.path).stem)
    link = _modbus_link(r, transport)
    profile = TurntableProfile(
        path=r.path,
        name=name,
        **link.fields(),
        angle_encoding=encoding,
        angle_scale=(r.get("encoding", "scale", float, positive=True)
                     if encoding == "int32" else 1.0),
        word_order=r.get("encoding", "word_order", str, choices=("big", "little")),
        holding=r.int_map("holding", 0, 65535, HOLDING_KEYS),
        inputs=r.int_map("input", 0, 65535, INPUT_KEYS),
        commands=r.int_map("commands", 0, 65535, COMMAND_KEYS),
        status_bits=r.int_map("status_bits", 0, 15, STATUS_KEYS),
        fault_codes=r.int_map("fault_codes", 0, 65535, FAULT_KEYS),
        axes=(axes[0], axes[1], axes[2]),
        speed_deg_s=r.get("motion", "speed_deg_s", float, positive=True),
        in_position_tol_deg=r.get("motion", "in_position_tol_deg", float, positive=True),
        timeout_s=timeout,
        retries=r.get("timing", "retries", int, min=0, max=10),
        poll_interval_s=r.get("timing", "poll_interval_s", float, positive=True),
        heartbeat_timeout_s=r.get("timing", "heartbeat_timeout_s", float, positive=True),
        move_timeout_s=r.get("timing", "move_timeout_s", float, positive=True),
        home_timeout_s=r.get("timing", "home_timeout_s", float, positive=True),
    )
    if encoding == "float32":
        r.known.add(("encoding", "scale"))
    r.check_unknown()
    for key in ("target_alpha", "target_theta", "target_phi", "speed"):
        if profile.holding[key] + 1 == profile.holding["command"]:
            raise r.fail("holding", key, "a two-register value overlaps the command register")
    for key in ("actual_alpha", "actual_theta", "actual_phi"):
        for other in ("status", "fault_code", "heartbeat"):
            if profile.inputs[key] <= profile.inputs[other] <= profile.inputs[key] + 1:
                raise r.fail("input", key, f"two-register angle overlaps input.{other}")
    return profile


def load_probe_profile(path: str | Path, text: str | None = None) -> ProbeProfile:
    """Read and validate a probe profile TOML file (or `text`, its content)."""
    r = _read(path, "probe", text)
    framing = r.get("framing", "type", str, choices=("ascii", "binary"))
    checksum = r.get("framing", "checksum", str,
                     choices=("xor8",) if framing == "ascii" else ("crc16-ccitt-false",))
    fields = r.get("framing", "fields", list)
    if not all(isinstance(f, str) for f in fields) or sorted(fields) != sorted(PROBE_FIELDS):
        raise r.fail("framing", "fields",
                     "expected each of " + ", ".join(PROBE_FIELDS) + " exactly once")
    profile = ProbeProfile(
        path=r.path,
        name=r.get("device", "name", str, default=Path(r.path).stem),
        port=r.get("serial", "port", str),
        baud=r.get("serial", "baud", int, positive=True),
        parity=r.get("serial", "parity", str, default="N", choices=("N", "E", "O")),
        stopbits=r.get("serial", "stopbits", int, default=1, choices=(1, 2)),
        bytesize=r.get("serial", "bytesize", int, default=8, choices=(7, 8)),
        framing=framing,
        checksum=checksum,
        fields=tuple(fields),
        mag_unit=r.get("units", "mag", str, choices=tuple(MAG_UNITS)),
        acc_unit=r.get("units", "acc", str, choices=tuple(ACC_UNITS)),
        rate_hz=r.get("timing", "rate_hz", int, min=1, max=1000),
        timeout_s=r.get("timing", "timeout_s", float, positive=True),
        silence_timeout_s=r.get("timing", "silence_timeout_s", float, positive=True),
        reconnect_interval_s=r.get("timing", "reconnect_interval_s", float, positive=True),
        max_line=r.get("framing", "max_line", int, default=256, min=32, max=4096),
    )
    r.check_unknown()
    return profile


def turntable_profile_from_text(text: str, source: str) -> TurntableProfile:
    """A turntable profile from its TOML text; errors name `source` (where it came from)."""
    return load_turntable_profile(source, text)


def probe_profile_from_text(text: str, source: str) -> ProbeProfile:
    """A probe profile from its TOML text; errors name `source` (where it came from)."""
    return load_probe_profile(source, text)


def load_refmag_profile(path: str | Path, text: str | None = None) -> RefmagProfile:
    """Read and validate a reference magnetometer profile TOML file (or `text`)."""
    r = _read(path, "refmag", text)
    min_temp = r.get("range", "min_temp_c", float, min=-273.15)
    profile = RefmagProfile(
        path=r.path,
        name=r.get("device", "name", str, default=Path(r.path).stem),
        port=r.get("serial", "port", str),
        baud=r.get("serial", "baud", int, positive=True),
        parity=r.get("serial", "parity", str, default="N", choices=("N", "E", "O")),
        stopbits=r.get("serial", "stopbits", int, default=1, choices=(1, 2)),
        bytesize=r.get("serial", "bytesize", int, default=8, choices=(7, 8)),
        max_line=r.get("framing", "max_line", int, default=256, min=32, max=4096),
        rate_hz=r.get("timing", "rate_hz", int, min=1, max=100),
        timeout_s=r.get("timing", "timeout_s", float, positive=True),
        silence_timeout_s=r.get("timing", "silence_timeout_s", float, positive=True),
        reconnect_interval_s=r.get("timing", "reconnect_interval_s", float, positive=True),
        max_field_nt=r.get("range", "max_field_nt", float, positive=True),
        min_temp_c=min_temp,
        max_temp_c=r.get("range", "max_temp_c", float, min=min_temp),
    )
    r.check_unknown()
    return profile


CHAMBER_HOLDING_KEYS = ("setpoint", "ramp_rate", "mode", "command")
CHAMBER_INPUT_KEYS = ("air", "working_setpoint", "heater_output", "status", "heartbeat")
CHAMBER_VALUE_KEYS = {"holding": ("setpoint", "ramp_rate"),
                      "input": ("air", "working_setpoint", "heater_output")}
CHAMBER_MODE_KEYS = ("off", "auto")
CHAMBER_COMMAND_KEYS = ("reset_alarm",)
CHAMBER_STATUS_KEYS = ("at_setpoint", "ramping", "alarm", "sensor_break", "over_temperature")


def load_chamber_profile(path: str | Path, text: str | None = None) -> ChamberProfile:
    """Read and validate a thermal chamber profile TOML file (`text`: its content, read
    earlier and stored with a session)."""
    r = _read(path, "chamber", text)
    transport = r.get("transport", "type", str, choices=("tcp", "rtu"))
    encoding = r.get("encoding", "value", str, choices=("int16", "float32"))
    scale = r.get("encoding", "scale", float, positive=True) if encoding == "int16" else 1.0
    min_c = r.get("range", "min_c", float, min=-273.15)
    name = r.get("device", "name", str, default=Path(r.path).stem)
    driver = r.get("device", "driver", str, default="modbus-pid")
    link = _modbus_link(r, transport)
    profile = ChamberProfile(
        path=r.path,
        name=name,
        driver=driver,
        **link.fields(),
        value_encoding=encoding,
        value_scale=scale,
        word_order=r.get("encoding", "word_order", str, default="big",
                         choices=("big", "little")),
        holding=r.int_map("holding", 0, 65535, CHAMBER_HOLDING_KEYS),
        inputs=r.int_map("input", 0, 65535, CHAMBER_INPUT_KEYS),
        modes=r.int_map("modes", 0, 65535, CHAMBER_MODE_KEYS),
        commands=r.int_map("commands", 1, 65535, CHAMBER_COMMAND_KEYS),
        status_bits=r.int_map("status_bits", 0, 15, CHAMBER_STATUS_KEYS),
        min_c=min_c,
        max_c=r.get("range", "max_c", float, min=min_c),
        max_ramp_c_min=r.get("range", "max_ramp_c_min", float, positive=True),
        sensor_break_c=r.get("encoding", "sensor_break_c", float),
        timeout_s=r.get("timing", "timeout_s", float, positive=True),
        retries=r.get("timing", "retries", int, min=0, max=10),
        poll_interval_s=r.get("timing", "poll_interval_s", float, positive=True),
        heartbeat_timeout_s=r.get("timing", "heartbeat_timeout_s", float, positive=True),
    )
    if encoding == "float32":
        r.known.add(("encoding", "scale"))
    r.check_unknown()
    if encoding == "int16":
        top = 32767 / scale
        for key in ("min_c", "max_c", "max_ramp_c_min"):
            value = getattr(profile, key)
            if abs(value) > top:
                raise r.fail("range", key, f"{value:g} does not fit an int16 at scale "
                             f"{scale:g} (at most {top:g})")
    # A two-register value must not cover another register of the same table.
    for section, table in (("holding", profile.holding), ("input", profile.inputs)):
        for key in CHAMBER_VALUE_KEYS[section]:
            span = range(table[key], table[key] + profile.value_width)
            for other, addr in table.items():
                if other != key and addr in span:
                    raise r.fail(section, key, f"overlaps {section}.{other} "
                                 f"(a {encoding} value takes {profile.value_width} registers)")
    return profile
