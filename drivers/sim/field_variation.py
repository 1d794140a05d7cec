"""How the geomagnetic field at the bench varies with time, as data: a quiet-day (Sq-like)
daily variation, slow 1/f-ish noise, injectable storms and local steps. One model that
the reference magnetometer simulator (and later the probe simulator) evaluates, so both
see the same field: `FieldVariation(...).variation_ned(t) -> (3,) nT` north, east, down,
added to a steady main field.

The model is a pure function of world time t (s): no state, so any clock (the World's,
or a test's hand-moved one) gives the same field at the same t.

Magnitudes (DOMAIN.md "The field is not constant over hours"): Sq tens of nT over a day,
mostly daytime, at most about +-50 nT horizontal; storms hundreds of nT over about an
hour, with changes of a few nT/s; local disturbances steps of tens of nT.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

DAY_S = 86400.0
HOUR_S = 3600.0
Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Storm:
    """A magnetic storm: from `start_s` the field moves by up to `amplitude_nt` along
    `direction_ned` (mostly a decrease of north: the ring current), reaching it with time
    constant `rise_s`, held for `duration_s`, then recovering with `recovery_s`; with a
    pulsation of `pulsation_nt` at `pulsation_period_s` on top while it lasts."""

    start_s: float
    amplitude_nt: float = 300.0
    duration_s: float = HOUR_S
    rise_s: float = 600.0
    recovery_s: float = 1800.0
    direction_ned: Vec3 = (-1.0, 0.3, 0.2)
    pulsation_nt: float = 20.0
    pulsation_period_s: float = 120.0

    def envelope(self, t: float) -> float:
        """Share of the amplitude reached at t (0 before the storm, up to 1)."""
        dt = t - self.start_s
        if dt <= 0:
            return 0.0
        if dt <= self.duration_s:
            return 1.0 - math.exp(-dt / self.rise_s)
        peak = 1.0 - math.exp(-self.duration_s / self.rise_s)
        return peak * math.exp(-(dt - self.duration_s) / self.recovery_s)


@dataclass(frozen=True)
class Step:
    """A local disturbance (a parked vehicle, a lift, DC traction): the field shifts by
    `delta_ned` nT from `start_s` for `duration_s` seconds, sharply."""

    start_s: float
    duration_s: float
    delta_ned: Vec3

    def active(self, t: float) -> bool:
        """Whether the step is on at t."""
        return self.start_s <= t < self.start_s + self.duration_s


@dataclass(frozen=True)
class FieldVariation:
    """The field's variation about its steady value (nT, north/east/down).

    - Sq: a daytime bump between 06:00 and 18:00 local time peaking at noon,
      `sq_north_nt` (a dip of north), `sq_down_nt`; east swings `sq_east_nt` one way in
      the morning and the other in the afternoon. World t = 0 is `start_hour` local time.
    - Slow noise: a sum of `noise_terms` sinusoids, periods log-spaced between
      `noise_min_period_s` and `noise_max_period_s`, amplitudes falling as 1/sqrt(f) (power
      as 1/f), random phases from `seed`, rms `noise_rms_nt` per axis.
    - `storms` and `steps`, added on top.
    """

    sq_north_nt: float = -30.0
    sq_east_nt: float = 15.0
    sq_down_nt: float = -10.0
    start_hour: float = 10.0
    noise_rms_nt: float = 1.0
    noise_min_period_s: float = 60.0
    noise_max_period_s: float = 6 * HOUR_S
    noise_terms: int = 24
    seed: int = 0
    storms: tuple[Storm, ...] = ()
    steps: tuple[Step, ...] = ()

    def sq_ned(self, t: float) -> np.ndarray:
        """The quiet-day variation at world time t, nT."""
        hour = (self.start_hour + t / HOUR_S) % 24.0
        x = (hour - 12.0) / 6.0          # -1 at 06:00, 0 at noon, +1 at 18:00
        if abs(x) >= 1.0:
            return np.zeros(3)
        bump = math.cos(0.5 * math.pi * x) ** 2
        east = math.sin(math.pi * x) * math.cos(0.5 * math.pi * x)
        return np.array([self.sq_north_nt * bump, self.sq_east_nt * east,
                         self.sq_down_nt * bump])

    def noise_ned(self, t: float) -> np.ndarray:
        """The slow (1/f-ish) noise at world time t, nT."""
        omega, amp, phase = _noise_table(self.seed, self.noise_terms,
                                         self.noise_min_period_s, self.noise_max_period_s)
        out: np.ndarray = self.noise_rms_nt * (amp * np.sin(omega * t + phase)).sum(axis=1)
        return out

    def variation_ned(self, t: float) -> np.ndarray:
        """The whole variation at world time t: Sq + slow noise + storms + steps, nT."""
        v = self.sq_ned(t) + self.noise_ned(t)
        for storm in self.storms:
            e = storm.envelope(t)
            if e > 0.0:
                on = 1.0 if t - storm.start_s <= storm.duration_s else e
                puls = storm.pulsation_nt * on * math.sin(
                    2 * math.pi * (t - storm.start_s) / storm.pulsation_period_s)
                v = v + (storm.amplitude_nt * e + puls) * np.asarray(storm.direction_ned)
        for step in self.steps:
            if step.active(t):
                v = v + np.asarray(step.delta_ned)
        return v


QUIET = FieldVariation()

#: A quiet day of about 40 nT (peak of north's daytime dip), with 1 nT of slow noise.
QUIET_DAY = FieldVariation(sq_north_nt=-40.0, sq_east_nt=15.0, sq_down_nt=-10.0)
#: The named variations a simulated bench offers (procedures.simbench.SimOptions.variation,
#: `magbench sim --variation`), world time 0 being when the simulators start:
#: - none:  a steady field;
#: - quiet: QUIET_DAY;
#: - steps: QUIET_DAY and two local disturbances of 30 nT (a vehicle parked 60 s in for
#:   45 s, a lift 140 s in for 45 s), both inside a room-temperature run of ~3 minutes;
#: - storm: QUIET_DAY and a storm from t = 0, a 200 nT decrease of north over an hour
#:   (95 % reached: 1 - exp(-3)), with a 10 nT pulsation of period 120 s (about 0.5 nT/s).
VARIATION_PRESETS: dict[str, FieldVariation | None] = {
    "none": None,
    "quiet": QUIET_DAY,
    "steps": dataclasses.replace(QUIET_DAY, steps=(
        Step(start_s=60.0, duration_s=45.0, delta_ned=(30.0, 0.0, 0.0)),
        Step(start_s=140.0, duration_s=45.0, delta_ned=(0.0, -30.0, 0.0)))),
    "storm": dataclasses.replace(QUIET_DAY, storms=(
        Storm(start_s=0.0, amplitude_nt=200.0, duration_s=HOUR_S, rise_s=HOUR_S / 3.0,
              direction_ned=(-1.0, 0.0, 0.0), pulsation_nt=10.0),)),
}


def variation_preset(name: str) -> FieldVariation | None:
    """A named variation of VARIATION_PRESETS (None: a steady field); ValueError naming
    the choices for any other name."""
    try:
        return VARIATION_PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown field variation {name!r}; expected one of "
                         + ", ".join(VARIATION_PRESETS)) from None


@functools.lru_cache(maxsize=32)
def _noise_table(seed: int, n: int, min_period_s: float, max_period_s: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(omega (n,), amplitude (3, n), phase (3, n)), amplitudes scaled so that each axis
    has unit rms (a sum of sinusoids of amplitude a_k has rms sqrt(sum a_k^2 / 2))."""
    rng = np.random.default_rng(seed)
    f = np.geomspace(1.0 / max_period_s, 1.0 / min_period_s, n)
    a = 1.0 / np.sqrt(f)
    a = a / math.sqrt(float((a**2).sum()) / 2.0)
    phase = rng.uniform(0.0, 2 * math.pi, size=(3, n))
    return 2 * math.pi * f, np.broadcast_to(a, (3, n)), phase
