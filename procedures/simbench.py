"""The simulated bench behind `magbench run --sim`: the drivers' simulators fed by the
calibration core's synthetic probe, with a truth derived from the unit's serial number.

The truth of a unit is a pure function of its serial (`unit_truth`), so a resumed
session, `magbench sim`-style tools and tests all see the same probe. On a bench with a
chamber the unit's truth is thermal (`unit_truth(serial, thermal=True)`): the same
room-temperature errors, plus typical temperature coefficients of every parameter
(calibration.synthetic.random_thermal_truth), evaluated at the probe's simulated core
temperature for every frame (`probe_source`). Its temperature channel lags that core
temperature (`SimOptions.lag_s`, DEFAULT_CHANNEL_LAG_S with a chamber): while the chamber
ramps the probe reports a temperature that trails its sensors' by about lag x slope, as a
real probe's does (issue 13), and equals it when soaked.

The field at the bench may vary (`SimOptions.variation`, a name of
drivers.sim.field_variation.VARIATION_PRESETS): the world carries the variation, the
probe's truth sees the site field plus it at each frame's world time, and on a bench with
a `[reference]` a simulated reference magnetometer measures the same variation, in its own
axes and on its own clock (`SimOptions.reference_clock_offset_s` off the host's).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from calibration.reference import FieldReference
from calibration.synthetic import (
    FloatArray,
    Noise,
    ProbeTruth,
    SyntheticProbe,
    random_thermal_truth,
    random_truth,
)
from calibration.thermal_lag import MAX_LAG_S
from procedures.bench import Bench, sim_bench

if TYPE_CHECKING:  # drivers.sim (pymodbus servers, ptys) is imported when a bench starts
    from drivers.sim import FieldVariation, RefmagSimConfig

SIM_MODEL = "MB-3"
#: the least silence (s) that makes a simulated device's line silent. The simulators run in
#: this process, so a paused interpreter (a loaded machine, a long repaint or collection on
#: another thread) pauses the sender with the reader; a real device keeps sending into the
#: OS buffer. The GUI's practice run failed with "no data for 0.53 s (limit 0.5 s)" so.
SIM_SILENCE_TIMEOUT_S = 5.0
#: the same for a command's reply: at load 12-15 on two cores the GUI's practice run also
#: failed with "no reply to $CMD,RATE,1 within 0.5 s", and once with "no data for 2.01 s"
SIM_REPLY_TIMEOUT_S = 2.0
SIM_FIRMWARE = "1.2.0"


def unit_seed(serial: str) -> int:
    """A 64-bit seed from a serial number (stable across runs and machines)."""
    return int.from_bytes(hashlib.sha256(serial.encode("utf-8")).digest()[:8], "big")


def unit_truth(serial: str, thermal: bool = False) -> ProbeTruth:
    """The simulated probe's true error model for a serial number; `thermal`: with the
    temperature coefficients it shows on a bench with a chamber (its errors at 25 deg C are
    the room-temperature truth's)."""
    rng = np.random.default_rng(unit_seed(serial))
    base = random_truth(rng)
    return random_thermal_truth(rng, base=base) if thermal else base


def probe_source(probe: SyntheticProbe) -> Any:
    """A drivers.sim ThermalSource from a synthetic probe: with a chamber simulator on the
    world the probe's errors are those of its truth at the probe's simulated temperature,
    which it also reports; without one, its own (reference or drift) temperature."""

    def source(alpha_deg: float, theta_deg: float, phi_deg: float, t: float,
               probe_temp_c: float | None = None) -> Any:
        mag, acc, temp = probe.sample(alpha_deg, theta_deg, phi_deg, t, temp_c=probe_temp_c)
        return (tuple(map(float, mag)), tuple(map(float, acc)), float(temp))

    return source


#: While soaking the simulated probe streams 1 frame per simulated second, so X frames per
#: wall second at soak time scale X; the reference probe's 115200 baud line carries about
#: 160 of its ~70-byte frames a second, and at 200 the command replies queue behind them
#: until the run ends in ProbeNoReply. 120 leaves the line a margin.
MAX_SOAK_TIME_SCALE = 120.0
#: The frames per wall second that bound MAX_SOAK_TIME_SCALE, for ramps (`ramp_time_scale`).
MAX_FRAMES_PER_WALL_S = 120.0
#: `magbench run --sim` and the GUI's practice mode: hours of soak in minutes
DEFAULT_SOAK_TIME_SCALE = 100.0
#: The simulated reference's clock runs this far ahead of the host's (s): off enough that
#: an alignment that forgot the offset would show, inside the +-5 s the issue asks to find.
DEFAULT_REFERENCE_CLOCK_OFFSET_S = 1.7
#: SimOptions.faults names that go to the reference magnetometer simulator: this prefix
#: and one of drivers.sim.REFMAG_FAULTS (e.g. "reference.silence")
REFERENCE_FAULT_PREFIX = "reference."
#: The simulated probe's temperature channel lags its sensors by this much (s) on a bench
#: with a chamber (issue 13): the order of a probe's sensor-to-channel lag, 1-5 minutes
#: (bench/bench_ramp.py draws 60-300 s), so a fit that ignores it is judged honestly. At
#: room temperature the temperature does not move and the default is 0.
DEFAULT_CHANNEL_LAG_S = 120.0


def channel_lag_problem(value: object) -> str | None:
    """What is wrong with a simulated channel lag (s), or None: a number 0..MAX_LAG_S."""
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not 0.0 <= value <= MAX_LAG_S:
        return f"expected a lag in seconds from 0 to {MAX_LAG_S:g}, got {value!r}"
    return None


@dataclass(frozen=True)
class SimOptions:
    """How the simulated probe behaves (stored with the session, so resume matches)."""

    mag_noise_nt: float = 10.0
    acc_noise_ms2: float = 0.002
    alpha0_deg: float = 1.5  # the bench's azimuth zero is not exactly magnetic north
    speed_scale: float = 10.0  # matches the built-in simulated bench's kinematics
    model: str = SIM_MODEL
    firmware: str = SIM_FIRMWARE
    faults: tuple[tuple[str, float], ...] = ()
    #: a thermal run: the chamber simulator too, and the world (table, probe, chamber)
    #: running `soak_time_scale` times faster than real time during each soak (attitudes
    #: run in real time), so hours of soak take minutes
    chamber: bool = False
    soak_time_scale: float = 1.0
    #: the field's variation at the bench (a name of VARIATION_PRESETS)
    variation: str = "none"
    #: the built-in simulated bench has a reference magnetometer (`default_bench`); a
    #: bench file's [reference] is simulated whatever this says
    reference: bool = False
    #: the simulated reference's clock minus the host's, s (|offset| <= 5)
    reference_clock_offset_s: float = DEFAULT_REFERENCE_CLOCK_OFFSET_S
    #: the lag (s, 0..calibration.thermal_lag.MAX_LAG_S) of the probe's temperature channel
    #: behind its sensors' temperature on a bench with a chamber (`lag_s`)
    channel_lag_s: float = DEFAULT_CHANNEL_LAG_S

    def __post_init__(self) -> None:
        from drivers.sim.field_variation import variation_preset
        from drivers.sim.refmag_sim import MAX_CLOCK_OFFSET_S

        variation_preset(self.variation)   # ValueError naming the choices
        if not abs(self.reference_clock_offset_s) <= MAX_CLOCK_OFFSET_S:
            raise ValueError(f"reference_clock_offset_s {self.reference_clock_offset_s!r} "
                             f"outside +-{MAX_CLOCK_OFFSET_S:g} s")
        if (problem := channel_lag_problem(self.channel_lag_s)) is not None:
            raise ValueError(f"channel_lag_s: {problem}")

    @property
    def lag_s(self) -> float:
        """The channel lag the simulated probe has (s): `channel_lag_s` with a chamber; 0
        without one (at room temperature the probe's temperature does not move). Read
        when used, so `dataclasses.replace(options, chamber=True)` gets the lag."""
        return float(self.channel_lag_s) if self.chamber else 0.0

    def to_dict(self) -> dict[str, Any]:
        """Plain dict for the session's sim record (a room-temperature session in a steady
        field without a reference holds what it always has)."""
        d: dict[str, Any] = {
            "mag_noise_nt": self.mag_noise_nt, "acc_noise_ms2": self.acc_noise_ms2,
            "alpha0_deg": self.alpha0_deg, "speed_scale": self.speed_scale,
            "model": self.model, "firmware": self.firmware,
            "faults": [list(f) for f in self.faults]}
        if self.chamber:
            d.update(chamber=True, soak_time_scale=self.soak_time_scale)
        if self.variation != "none":
            d["variation"] = self.variation
        if self.reference:
            d["reference"] = True
        if self.reference_clock_offset_s != DEFAULT_REFERENCE_CLOCK_OFFSET_S:
            d["reference_clock_offset_s"] = self.reference_clock_offset_s
        if self.lag_s:  # the lag in effect, so a resume simulates the same probe
            d["channel_lag_s"] = self.lag_s
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SimOptions:
        """Inverse of to_dict (a thermal record from before the channel lag: no lag)."""
        return cls(float(d["mag_noise_nt"]), float(d["acc_noise_ms2"]), float(d["alpha0_deg"]),
                   float(d["speed_scale"]), str(d["model"]), str(d["firmware"]),
                   tuple((str(a), float(b)) for a, b in d.get("faults", [])),
                   bool(d.get("chamber", False)), float(d.get("soak_time_scale", 1.0)),
                   str(d.get("variation", "none")), bool(d.get("reference", False)),
                   float(d.get("reference_clock_offset_s", DEFAULT_REFERENCE_CLOCK_OFFSET_S)),
                   float(d.get("channel_lag_s",
                               0.0 if d.get("chamber") else DEFAULT_CHANNEL_LAG_S)))


def default_bench(opt: SimOptions, thermal: bool = False) -> Bench:
    """The built-in simulated bench these options run on when no bench file is given
    (with a chamber when `thermal`, with a reference magnetometer when `opt.reference`)."""
    return sim_bench(thermal=thermal, reference=opt.reference)


def variation_function(variation: FieldVariation | None) -> Any:
    """A calibration.synthetic Variation (times (n,) s -> (n, 3) nT NED) evaluating
    `variation` (None: None, a steady field)."""
    if variation is None:
        return None

    def at(times: FloatArray) -> FloatArray:
        tt = np.asarray(times, dtype=float).reshape(-1)
        return np.array([variation.variation_ned(float(t)) for t in tt]).reshape(-1, 3)

    return at


def _site(bench: Bench) -> FieldReference:
    return FieldReference(bench.field.total_nt, bench.field.dip_deg, bench.field.gravity_ms2)


def _source(serial: str, bench: Bench, opt: SimOptions, rng: np.random.Generator,
            variation: FieldVariation | None = None) -> Any:
    """The readings of unit `serial` on `bench`: a drivers.sim Source (thermal with a
    chamber), in the site field plus `variation` (the world's) at each frame's time."""
    return probe_source(SyntheticProbe(
        unit_truth(serial, thermal=opt.chamber),
        noise=Noise(opt.mag_noise_nt, opt.acc_noise_ms2),
        rng=rng,
        reference=_site(bench),
        alpha0_deg=opt.alpha0_deg,
        variation=variation_function(variation),
        channel_lag_s=opt.lag_s,
    ))


def reference_config(bench: Bench, opt: SimOptions) -> RefmagSimConfig:
    """The simulated reference magnetometer of `bench` (which has a [reference]): the
    bench's site field, its axes as the bench file states them, the options' clock
    offset."""
    from drivers.sim import RefmagSimConfig

    assert bench.reference is not None
    to_own = bench.reference.to_ned().T   # rows: its axes in NED
    return RefmagSimConfig(
        main_ned_nt=_vec(_site(bench).field_vector()),
        variation=None,   # the world's is used
        clock_offset_s=opt.reference_clock_offset_s,
        axes_ned=(_vec(to_own[0]), _vec(to_own[1]), _vec(to_own[2])),
    )


def _vec(v: FloatArray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _split_faults(faults: tuple[tuple[str, float], ...]
                  ) -> tuple[dict[str, float], dict[str, float]]:
    """(probe and table faults, reference faults) of SimOptions.faults."""
    from drivers.sim import REFMAG_FAULTS

    own: dict[str, float] = {}
    ref: dict[str, float] = {}
    for name, rate in faults:
        if name.startswith(REFERENCE_FAULT_PREFIX):
            fault = name[len(REFERENCE_FAULT_PREFIX):]
            if fault not in REFMAG_FAULTS:
                raise ValueError(f"unknown reference fault {name!r}; expected "
                                 + ", ".join(REFERENCE_FAULT_PREFIX + f for f in REFMAG_FAULTS))
            ref[fault] = rate
        else:
            own[name] = rate
    return own, ref


def start(serial: str, bench: Bench, options: SimOptions | None = None,
          seed: int | None = None) -> Any:
    """Start the simulators for a unit; returns a drivers.sim.SimulatedBench."""
    from drivers.sim import ProbeIdentityData, TurntableSimConfig, start_simulated_bench
    from drivers.sim.field_variation import variation_preset

    opt = options or SimOptions()
    rng = np.random.default_rng(seed)
    variation = variation_preset(opt.variation)
    source = _source(serial, bench, opt, rng, variation)
    faults, ref_faults = _split_faults(opt.faults)
    ref = bench.reference
    return start_simulated_bench(
        source,
        seed=int(rng.integers(1 << 31)),
        config=TurntableSimConfig(speed_scale=opt.speed_scale),
        faults=faults or None,
        identity=ProbeIdentityData(model=opt.model, serial=serial, firmware=opt.firmware),
        chamber=opt.chamber,
        variation=variation,
        reference=reference_config(bench, opt) if ref is not None else None,
        refmag_profile=_refmag_profile(ref.profile) if ref is not None else None,
        refmag_faults=ref_faults or None,
    )


def _refmag_profile(profile: str) -> Path:
    """A [reference] profile as procedures.bench stores it: a reference profile's name or
    a file's absolute path."""
    from drivers.profiles import REFERENCE_PROFILES, reference_profile

    return reference_profile(profile) if profile in REFERENCE_PROFILES else Path(profile)


def ramp_time_scale(soak_time_scale: float, rate_hz: float) -> float:
    """How much faster than real time a simulated world runs during a ramp: the soak's
    scale, unless the probe's stream would then overrun its line. While ramping the probe
    streams at the acquisition rate (not the soak's 1 Hz), so `rate_hz` frames per
    simulated second are `rate_hz * scale` per wall second, and the line carries about
    MAX_FRAMES_PER_WALL_S (see MAX_SOAK_TIME_SCALE): at 10 Hz a ramp runs at 12x."""
    return max(1.0, min(soak_time_scale, MAX_FRAMES_PER_WALL_S / rate_hz))


class SoakClock:
    """A listener that runs a simulated world `scale` times faster during each soak, at
    `ramp_time_scale` during a ramp, and in real time otherwise; `bench_s` is the world
    time the run stood for so far."""

    def __init__(self, world: Any, scale: float) -> None:
        self.world = world
        self.scale = scale
        self.start = world.now()

    @property
    def bench_s(self) -> float:
        """Simulated bench seconds since this clock was made."""
        return float(self.world.now() - self.start)

    def __call__(self, event: Any) -> None:
        from procedures.events import RampDone, RampStarted, RunStopped, SoakOutcome, SoakStarted

        if isinstance(event, SoakStarted):
            self.world.set_time_scale(self.scale)
        elif isinstance(event, RampStarted):
            self.world.set_time_scale(ramp_time_scale(self.scale, event.rate_hz))
        elif isinstance(event, SoakOutcome | RampDone | RunStopped):
            self.world.set_time_scale(1.0)


def serial_of(sim: Any) -> str:
    """The serial number the running simulated probe reports."""
    return str(sim.probe.identity.serial)


def set_unit(sim: Any, serial: str, bench: Bench, options: SimOptions | None = None,
             seed: int | None = None) -> None:
    """Put unit `serial` on a running simulated bench: its identity and its true errors.

    Practice mode connects before the trainee types a serial; the simulated probe then
    becomes whatever unit they enter, as a real probe on the bench would be that unit.
    The turntable keeps running (and stays homed). The probe reads its source and
    identity afresh for every frame and every ID reply, so swapping both is enough.
    """
    from drivers.sim import ProbeIdentityData

    opt = options or SimOptions()
    sim.probe.source = _source(serial, bench, opt, np.random.default_rng(seed),
                               sim.world.variation)
    sim.probe.identity = ProbeIdentityData(model=opt.model, serial=serial,
                                           firmware=opt.firmware)


def sim_line_profile(profile: Any) -> Any:
    """A simulated device's profile (probe or reference) with its silence and reply limits
    raised to SIM_SILENCE_TIMEOUT_S and SIM_REPLY_TIMEOUT_S: the simulator shares this
    interpreter (see the constants)."""
    import dataclasses

    return dataclasses.replace(
        profile, silence_timeout_s=max(profile.silence_timeout_s, SIM_SILENCE_TIMEOUT_S),
        timeout_s=max(profile.timeout_s, SIM_REPLY_TIMEOUT_S))
