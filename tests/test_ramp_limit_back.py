"""A ramp writes its own rate into the chamber controller's ramp limit; when the ramp is
over the lab's limit is written back, so the soaks after it (and the next session's) ramp
as the bench file's estimate says, not at the ramp's rate. On the simulated bench over
real sockets and ptys (tests/data/ramp-short.toml, a 24-40 deg C ramp at 5 deg C/min, then
a soaked plateau; its hold cut to a minute)."""

from __future__ import annotations

from pathlib import Path

from procedures.procedure import Procedure, parse_procedure
from tests.thermal_helpers import thermal_rig

ROOT = Path(__file__).resolve().parents[1]
LAB_LIMIT = 2.5  # deg C/min: what the lab set on the controller, not the ramp's 5


def short_ramp() -> Procedure:
    """ramp-short.toml with a 1-minute hold: the limit, not the ramp's length, is tested."""
    text = (ROOT / "tests" / "data" / "ramp-short.toml").read_text()
    assert "hold_min = 15" in text
    return parse_procedure(text.replace("hold_min = 15", "hold_min = 1"), "ramp-short-1.toml")


def test_the_labs_ramp_limit_is_back_once_the_ramp_is_over(tmp_path):
    proc = short_ramp()
    assert proc.ramp is not None and proc.ramp.rate_c_per_min != LAB_LIMIT
    with thermal_rig(tmp_path, "SN-RLIM1", proc) as rig:
        rig.chamber.set_ramp(LAB_LIMIT)
        limits: list[tuple[str, float]] = []

        def hear(e):  # the controller's limit while the ramp runs, and after it
            if e.kind in ("ramp_start", "ramp_done", "soak_start"):
                limits.append((e.kind, rig.sim.chamber.ramp_c_min))

        out = rig.engine([hear]).run()
        assert out.status == "completed", out.error
        events = {k: d for _, k, _, d in rig.store.events(rig.session_id)}
        assert events["ramp_start"]["limit_before_c_per_min"] == LAB_LIMIT
        kinds = [k for k, _ in limits]
        during = limits[kinds.index("ramp_start")][1]
        assert during == proc.ramp.rate_c_per_min
        # the plateau soaked after the ramp soaks at the lab's limit again
        after = [v for k, v in limits[kinds.index("ramp_done") + 1:] if k == "soak_start"]
        assert after and all(v == LAB_LIMIT for v in after), limits
        assert rig.sim.chamber.ramp_c_min == LAB_LIMIT
        assert rig.sim.chamber.mode == "off"


def test_a_ramp_aborted_mid_way_puts_the_labs_limit_back_and_so_does_its_resume(tmp_path):
    proc = short_ramp()
    assert proc.ramp is not None
    with thermal_rig(tmp_path, "SN-RLIM2", proc) as rig:
        rig.chamber.set_ramp(LAB_LIMIT)
        engine = rig.engine()
        seen = {"visits": 0}

        def hear(e):
            if e.kind == "recorded":
                seen["visits"] += 1
                if seen["visits"] == 3:
                    engine.abort()

        engine.add_listener(hear)
        out = engine.run()
        assert out.status == "aborted"
        assert rig.sim.chamber.ramp_c_min == LAB_LIMIT
        assert rig.sim.chamber.mode == "off"
        # a SIGKILL would have left the ramp's own limit on the controller: the resumed
        # run takes the lab's from the record, not from the controller, and writes it back
        rig.chamber.set_ramp(proc.ramp.rate_c_per_min)
        out = rig.engine().run()
        assert out.status == "completed", out.error
        starts = [d for _, k, _, d in rig.store.events(rig.session_id) if k == "ramp_start"]
        assert [d["resumed"] for d in starts] == [False, True]
        assert [d["limit_before_c_per_min"] for d in starts] == [LAB_LIMIT, LAB_LIMIT]
        assert rig.sim.chamber.ramp_c_min == LAB_LIMIT
