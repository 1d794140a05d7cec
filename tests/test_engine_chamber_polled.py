"""The engine's chamber polls reach its listeners as typed events (ChamberPolled), during
soaks and the attitudes after them, without filling the session's stored record."""

from __future__ import annotations

from procedures import events as ev
from tests.thermal_helpers import thermal_rig


def test_every_chamber_poll_is_heard_with_the_air_and_working_setpoint(tmp_path):
    with thermal_rig(tmp_path) as rig:
        heard: list[ev.Event] = []
        out = rig.engine([heard.append]).run()
        assert out.status == "completed", out.error
        polled = [e for e in heard if isinstance(e, ev.ChamberPolled)]
        assert len(polled) >= 10
        # heard from the first soak on, and between attitudes (after the first move)
        first_soak = next(i for i, e in enumerate(heard) if isinstance(e, ev.SoakStarted))
        first_move = next(i for i, e in enumerate(heard) if isinstance(e, ev.AttitudeStarted))
        idx = [i for i, e in enumerate(heard) if isinstance(e, ev.ChamberPolled)]
        assert idx[0] > first_soak and idx[-1] > first_move
        # the air heats from the room towards the plateaus (24 then 27 deg C); the
        # controller's working setpoint ramps to the last one
        air = [e.air_c for e in polled]
        assert all(a is not None for a in air)
        assert min(air) < 24.0 and max(air) >= 26.0  # type: ignore[type-var]
        assert abs(polled[-1].working_setpoint_c - 27.0) <= 0.1
        assert not any(e.alarm or e.sensor_break or e.over_temperature for e in polled)
        assert all(e.time > 0 for e in polled)
        # a listener's event: not in the session's record
        kinds = {k for _, k, _, _ in rig.store.events(rig.session_id)}
        assert ev.ChamberPolled.kind not in kinds
