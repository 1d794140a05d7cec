"""Chamber test pieces: a float32 variant of the reference profile, a world whose clock
the test moves by hand, and a wait that polls a condition with a deadline."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from drivers.profiles import ChamberProfile, load_chamber_profile, reference_profile
from drivers.sim.world import World

T = TypeVar("T")

# float32 values take two registers each, so the map spreads out
FLOAT32_EDITS = [
    ('value = "int16"', 'value = "float32"'),
    ("ramp_rate = 1 ", "ramp_rate = 2 "), ("mode = 2", "mode = 4"),
    ("command = 3", "command = 5"), ("working_setpoint = 1 ", "working_setpoint = 2 "),
    ("heater_output = 2 ", "heater_output = 4 "), ("status = 3", "status = 6"),
    ("heartbeat = 4 ", "heartbeat = 7 "),
]


def edited_profile(tmp_path: Path, edits: list[tuple[str, str]],
                   name: str = "chamber-tcp") -> Path:
    """The reference profile `name` with each (old, new) replaced once, written to tmp."""
    text = reference_profile(name).read_text()
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    path = tmp_path / f"{name}-edited.toml"
    path.write_text(text)
    return path


def float32_profile(tmp_path: Path, name: str = "chamber-tcp") -> ChamberProfile:
    """The reference chamber map with float32 values (high word first)."""
    return load_chamber_profile(edited_profile(tmp_path, FLOAT32_EDITS, name))


class ManualWorld(World):
    """A world whose clock moves only when the test says so (deterministic physics)."""

    def __init__(self) -> None:
        super().__init__()
        self.t = 0.0

    def now(self) -> float:
        return self.t


def wait_for(what: str, fn: Callable[[], T | None], timeout: float = 5.0,
             every: float = 0.02) -> T:
    """Poll `fn` until it returns something truthy; fail naming `what` after `timeout`."""
    deadline = time.monotonic() + timeout
    while True:
        got = fn()
        if got:
            return got
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout:g} s")
        time.sleep(every)
