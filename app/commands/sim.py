"""`magbench sim`: start the simulated turntable (Modbus) and probe (pty), and with
`--chamber` the thermal chamber (Modbus, device id 2), and print where they listen, until
Ctrl+C. The probe's readings come from `calibration.synthetic` with the truth given by
`--unit-truth` (docs/calibration.md, "Simulated truth file"); it answers ID with the
serial number given by `--serial`. With the chamber the probe reports the temperature its
core reaches in the simulated chamber (and the truth is evaluated there), through a channel
that lags it by `--channel-lag` seconds (issue 13). `--variation`
makes the field at the bench vary (a named preset); `--reference` starts a simulated
reference magnetometer (a pty) that measures the same variation, north-east-down, its
clock `--reference-clock-offset` seconds off the host's.

Every option and every number of the truth file is checked here, where it enters: a
mistake is one line naming the option or the file's field, exit code 2.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np

from app.errors import UserError
from calibration.errors import CalibrationInputError
from calibration.reference import FieldReference
from calibration.synthetic import Drift, Noise, ProbeTruth, SyntheticProbe
from calibration.thermal_lag import MAX_LAG_S
from drivers.identifiers import check_identifier
from drivers.profiles import (
    ChamberProfile,
    RefmagProfile,
    load_chamber_profile,
    load_probe_profile,
    load_turntable_profile,
    reference_profile,
)
from drivers.sim import (
    ProbeIdentityData,
    RefmagSimConfig,
    TurntableSimConfig,
    start_simulated_bench,
)
from drivers.sim.field_variation import VARIATION_PRESETS, FieldVariation
from drivers.sim.refmag_sim import MAX_CLOCK_OFFSET_S
from procedures.simbench import (
    DEFAULT_CHANNEL_LAG_S,
    DEFAULT_REFERENCE_CLOCK_OFFSET_S,
    channel_lag_problem,
    probe_source,
    variation_function,
)

#: the serial number the simulated probe reports without --serial
DEFAULT_SERIAL = ProbeIdentityData().serial
#: --speed-scale: the simulated table at most this many times its profile's speeds
SPEED_SCALE_MAX = 1000.0


def register(subparsers: Any) -> None:
    """Add the `sim` subcommand."""
    p = subparsers.add_parser(
        "sim", help="run the turntable and probe (and chamber) simulators until Ctrl+C",
        description="Start the simulated turntable (Modbus TCP or RTU) and probe (a pty), "
                    "with --chamber the thermal chamber too, and print where they listen.")
    p.add_argument("--unit-truth", metavar="FILE", type=Path,
                   help="JSON truth of the simulated probe (default: an ideal probe)")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    p.add_argument("--port", type=int, default=None,
                   help="Modbus TCP port (default: the profile's, 5020; 0: any free port)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (127.0.0.1)")
    p.add_argument("--transport", choices=("tcp", "rtu"), default="tcp",
                   help="Modbus over TCP, or RTU over a pty pair (default tcp)")
    p.add_argument("--turntable-profile", metavar="FILE", type=Path,
                   help="turntable profile (default: the reference turntable-tcp.toml)")
    p.add_argument("--probe-profile", metavar="FILE", type=Path,
                   help="probe profile (default: the reference probe-ascii.toml)")
    p.add_argument("--speed-scale", type=float, default=1.0,
                   help="multiply the table's speeds and accelerations "
                        f"(default 1, at most {SPEED_SCALE_MAX:g})")
    p.add_argument("--serial", metavar="SN", default=DEFAULT_SERIAL,
                   help="serial number the simulated probe reports "
                        f"(default {DEFAULT_SERIAL})")
    p.add_argument("--chamber", action="store_true",
                   help="start the simulated thermal chamber too (Modbus over --transport, "
                        "device id 2)")
    p.add_argument("--chamber-profile", metavar="FILE", type=Path,
                   help="chamber profile, served on its own transport (implies --chamber; "
                        "default: the reference chamber-tcp.toml, or chamber-rtu.toml with "
                        "--transport rtu)")
    p.add_argument("--chamber-port", type=int, default=None,
                   help="the chamber's Modbus TCP port (default: the profile's, 5021; "
                        "0: any free port)")
    p.add_argument("--variation", metavar="NAME", default="none",
                   help="how the field at the bench varies: "
                        + ", ".join(VARIATION_PRESETS) + " (default none)")
    p.add_argument("--reference", action="store_true",
                   help="start a simulated reference magnetometer too (a pty; axes north, "
                        "east, down) measuring the same field variation")
    p.add_argument("--reference-clock-offset", metavar="S", type=float, default=None,
                   help="the reference's clock minus the host's, seconds (default "
                        f"{DEFAULT_REFERENCE_CLOCK_OFFSET_S:g}, at most "
                        f"{MAX_CLOCK_OFFSET_S:g} either way)")
    p.add_argument("--channel-lag", metavar="S", type=float, default=None,
                   help="the probe's temperature channel lags its sensors' temperature by S "
                        "seconds (default: the truth file's channel_lag_s, else "
                        f"{DEFAULT_CHANNEL_LAG_S:g} with --chamber and 0 without; at most "
                        f"{MAX_LAG_S:g})")
    p.set_defaults(func=run)


def channel_lag(args: argparse.Namespace, synthetic: SyntheticProbe, chamber: bool) -> float:
    """The simulated channel lag (s): --channel-lag (checked: one UserError line), else the
    truth file's `channel_lag_s`, else the default of a bench with or without a chamber."""
    if args.channel_lag is not None:
        if (problem := channel_lag_problem(args.channel_lag)) is not None:
            raise UserError(f"--channel-lag: {problem}")
        return float(args.channel_lag)
    if args.unit_truth is not None:
        return synthetic.channel_lag_s
    return DEFAULT_CHANNEL_LAG_S if chamber else 0.0


def check_serial(value: str) -> str:
    """A serial number as the probe would report it: the one identifier rule
    (drivers.identifiers), or an IdentifierError naming --serial and the rule."""
    return check_identifier(value, "--serial")


def check_speed_scale(value: float) -> float:
    """--speed-scale: finite, > 0 and at most SPEED_SCALE_MAX."""
    if not (math.isfinite(value) and 0 < value <= SPEED_SCALE_MAX):
        raise UserError(f"--speed-scale: expected a number > 0 and <= {SPEED_SCALE_MAX:g}, "
                        f"got {value:g}")
    return value


def check_port(value: int, option: str) -> int:
    """A TCP port (0: any free one), or a UserError naming `option`."""
    if not 0 <= value <= 65535:
        raise UserError(f"{option}: expected 0..65535, got {value}")
    return value


def chamber_profile(args: argparse.Namespace) -> ChamberProfile | None:
    """The chamber profile to serve (None without --chamber or --chamber-profile): the
    given file, served on its own transport as a real controller would be, or the
    reference profile of --transport; either way the printed [chamber] lines fit it."""
    if args.chamber_profile is None and not args.chamber:
        return None
    return load_chamber_profile(args.chamber_profile or reference_profile(
        "chamber-rtu" if args.transport == "rtu" else "chamber-tcp"))


def chamber_line(prof: ChamberProfile, address: str, profile_file: Path | None) -> str:
    """The chamber's address as printed, then as a bench file's [chamber] takes it
    (profile and connection override), e.g.
    `chamber: Modbus TCP 127.0.0.1:5021 device id 2; [chamber] profile = "chamber-tcp",
    host = "127.0.0.1", port = 5021`."""
    name = str(profile_file.resolve()) if profile_file is not None else (
        "chamber-rtu" if prof.transport == "rtu" else "chamber-tcp")
    if prof.transport == "tcp":
        kind, where = "Modbus TCP", f'host = "{prof.host}", port = {prof.port}'
    else:
        kind, where = "Modbus RTU", f'serial_port = "{prof.serial_port}"'
    return (f"chamber: {kind} {address} device id {prof.device_id}; "
            f'[chamber] profile = "{name}", {where}')


def check_variation(value: str) -> FieldVariation | None:
    """--variation: a name of VARIATION_PRESETS (None: a steady field)."""
    if value not in VARIATION_PRESETS:
        raise UserError(f"--variation: expected one of {', '.join(VARIATION_PRESETS)}, "
                        f"got {value!r}")
    return VARIATION_PRESETS[value]


def reference_config(args: argparse.Namespace, synthetic: SyntheticProbe
                     ) -> RefmagSimConfig | None:
    """The simulated reference (None without --reference): the probe's site field, NED
    axes, the --reference-clock-offset checked here."""
    if not args.reference:
        if args.reference_clock_offset is not None:
            raise UserError("--reference-clock-offset: given without --reference")
        return None
    offset = (DEFAULT_REFERENCE_CLOCK_OFFSET_S if args.reference_clock_offset is None
              else args.reference_clock_offset)
    if not (math.isfinite(offset) and abs(offset) <= MAX_CLOCK_OFFSET_S):
        raise UserError(f"--reference-clock-offset: expected seconds from "
                        f"{-MAX_CLOCK_OFFSET_S:g} to {MAX_CLOCK_OFFSET_S:g}, got {offset:g}")
    b = synthetic.reference.field_vector()
    return RefmagSimConfig(main_ned_nt=(float(b[0]), float(b[1]), float(b[2])),
                           variation=None, clock_offset_s=offset)


def reference_line(prof: RefmagProfile, serial: str) -> str:
    """The reference's pty (`prof`: the profile pointing at it) as printed, then as a bench
    file's [reference] takes it, e.g. `reference: /tmp/.../refmag (115200 baud, 10 Hz),
    serial SIMREF01; [reference] profile = "refmag", port = "/tmp/.../refmag"`."""
    return (f"reference: {prof.port} ({prof.baud} baud, {prof.rate_hz} Hz), serial "
            f'{serial}; [reference] profile = "refmag", port = "{prof.port}"')


def load_truth(path: Path, seed: int) -> SyntheticProbe:
    """A SyntheticProbe from a truth JSON file (per triad matrix K and offset o, noise)."""
    where = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise UserError(f"{where}: cannot read ({exc.strerror})") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UserError(f"{where}: line {exc.lineno}: not JSON ({exc.msg})") from None
    try:
        truth = ProbeTruth.from_dict(doc, where)
    except CalibrationInputError as exc:
        raise UserError(str(exc)) from None
    for name, triad in (("magnetometer", truth.mag), ("accelerometer", truth.acc)):
        for part, values in (("matrix", triad.matrix), ("offset", triad.offset)):
            if not np.isfinite(values).all():
                raise UserError(f"{where}: {name}.{part}: expected finite numbers, got "
                                f"{values.tolist()}")
    noise = Noise(**_numbers(doc.get("noise", {}), where, "noise",
                             {"mag_nt", "acc_ms2", "temp_c"}, vector=False))
    drift = None
    if "drift" in doc:
        drift = Drift(**_numbers(doc["drift"], where, "drift",
                                 {"temp0_c", "ramp_c_per_s", "mag_offset_per_c",
                                  "mag_scale_per_c", "acc_offset_per_c", "acc_scale_per_c"},
                                 vector=True))
    ref = _numbers(doc.get("field", {}), where, "field", {"total_nt", "dip_deg"}, vector=False)
    try:
        reference = FieldReference(ref.get("total_nt", 50000.0), ref.get("dip_deg", 65.0))
    except CalibrationInputError as exc:
        raise UserError(f"{where}: {exc}") from None
    alpha0 = doc.get("alpha0_deg", 0.0)
    if not isinstance(alpha0, int | float) or isinstance(alpha0, bool) \
            or not math.isfinite(alpha0):
        raise UserError(f"{where}: alpha0_deg: expected a finite number, got {alpha0!r}")
    lag = doc.get("channel_lag_s", 0.0)
    if (problem := channel_lag_problem(lag)) is not None:
        raise UserError(f"{where}: channel_lag_s: {problem}")
    return SyntheticProbe(truth, noise=noise, drift=drift, rng=np.random.default_rng(seed),
                          reference=reference, alpha0_deg=float(alpha0),
                          channel_lag_s=float(lag))


def _numbers(d: Any, where: str, name: str, keys: set[str], vector: bool) -> dict[str, Any]:
    if not isinstance(d, dict):
        raise UserError(f"{where}: {name}: expected an object")
    out: dict[str, Any] = {}
    for key, value in d.items():
        if key not in keys:
            raise UserError(f"{where}: {name}.{key}: unknown field; expected one of "
                            + ", ".join(sorted(keys)))
        is_num = isinstance(value, int | float) and not isinstance(value, bool)
        is_vec = (vector and isinstance(value, list) and len(value) == 3
                  and all(isinstance(v, int | float) and not isinstance(v, bool)
                          for v in value))
        if is_num or is_vec:  # JSON's NaN and Infinity are numbers to Python, not here
            is_num = is_num and math.isfinite(value)
            is_vec = is_vec and all(math.isfinite(v) for v in value)
            if not (is_num or is_vec):
                raise UserError(f"{where}: {name}.{key}: expected finite numbers, got {value!r}")
        if not (is_num or is_vec):
            want = "a number or a list of 3 numbers" if vector else "a number"
            raise UserError(f"{where}: {name}.{key}: expected {want}, got {value!r}")
        if is_num and key in ("mag_nt", "acc_ms2", "temp_c") and value < 0:
            raise UserError(f"{where}: {name}.{key}: expected a number >= 0, got {value!r}")
        out[key] = value
    return out


def run(args: argparse.Namespace) -> int:
    """Start the simulators, print their addresses, serve until Ctrl+C or SIGTERM."""
    serial = check_serial(args.serial)
    speed_scale = check_speed_scale(args.speed_scale)
    if args.seed < 0:
        raise UserError(f"--seed: expected an integer >= 0, got {args.seed}")
    tprof = load_turntable_profile(args.turntable_profile
                                   or reference_profile("turntable-tcp"))
    pprof = load_probe_profile(args.probe_profile or reference_profile("probe-ascii"))
    synthetic = load_truth(args.unit_truth, args.seed) if args.unit_truth else \
        SyntheticProbe(ProbeTruth.ideal(), rng=np.random.default_rng(args.seed))
    variation = check_variation(args.variation)
    synthetic.variation = variation_function(variation)   # the world's, below
    refcfg = reference_config(args, synthetic)
    port = check_port(tprof.port if args.port is None else args.port, "--port")
    cprof = chamber_profile(args)
    synthetic.channel_lag_s = channel_lag(args, synthetic, cprof is not None)
    cport = 0
    if cprof is not None:
        cport = check_port(cprof.port if args.chamber_port is None else args.chamber_port,
                           "--chamber-port")
    elif args.chamber_port is not None:
        raise UserError("--chamber-port: given without --chamber")
    try:
        bench = start_simulated_bench(
            probe_source(synthetic), seed=args.seed,
            turntable_profile=tprof, probe_profile=pprof,
            transport=args.transport, host=args.host, port=port,
            config=TurntableSimConfig(speed_scale=speed_scale),
            identity=ProbeIdentityData(serial=serial),
            chamber=cprof if cprof is not None else False,
            chamber_transport=cprof.transport if cprof is not None else None,
            chamber_port=cport, variation=variation, reference=refcfg)
    except RuntimeError as exc:
        ports = f"{port}" + (f" and chamber port {cport}" if cprof is not None else "")
        raise UserError(f"cannot start the simulated turntable on {args.host}:{ports} "
                        f"({exc})") from None
    done = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda *_: done.set())
    try:
        tp = bench.turntable_profile
        kind = "Modbus TCP" if args.transport == "tcp" else "Modbus RTU"
        print(f"turntable: {kind} {bench.modbus_address} device id {tp.device_id}")
        print(f"probe: {bench.probe_path} ({pprof.framing}, {pprof.baud} baud), "
              f"serial {serial}")
        if bench.chamber_profile is not None:
            print(chamber_line(bench.chamber_profile, bench.chamber_address,
                               args.chamber_profile))
        if bench.refmag is not None and bench.refmag_profile is not None:
            print(reference_line(bench.refmag_profile, bench.refmag.config.serial))
        try:   # a Ctrl+C right after the prompt (a script that read it) is a stop too
            print("Ctrl+C to stop", flush=True)
            while not done.wait(0.2):
                pass
        except KeyboardInterrupt:
            pass
    finally:
        bench.stop()
        signal.signal(signal.SIGTERM, previous)
    print("simulators stopped", file=sys.stderr)
    return 0
