import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calibration.error_model import PARAM_NAMES, TriadParams
from calibration.errors import CalibrationInputError
from calibration.reference import FieldReference
from calibration.result import (
    BenchQuantity,
    CalibrationResult,
    DownWeighted,
    ResidualStats,
    TriadResult,
)


def make_result(seed: int, with_acc: bool = True) -> CalibrationResult:
    rng = np.random.default_rng(seed)

    def triad(name, scale):
        p = TriadParams(
            0.01 * rng.standard_normal(6),
            1 + 0.02 * rng.standard_normal(3),
            scale * rng.standard_normal(3),
        )
        A = rng.standard_normal((12, 12))
        stats = ResidualStats(720, 36, 2146, 9.9, (9.8, 10.1, 9.7), 41.0)
        return TriadResult(name, p, 1e-6 * A @ A.T, stats)

    return CalibrationResult(
        magnetometer=triad("magnetometer", 300.0),
        accelerometer=triad("accelerometer", 0.05) if with_acc else None,
        bench={
            "dip": BenchQuantity(np.radians(65.2), 1e-4, "rad", True),
            "alpha0": BenchQuantity(0.01, 2e-4, "rad", True),
            "total_field": BenchQuantity(50_000.0, 0.0, "nT", False),
        },
        reference=FieldReference(50_000.0, 65.0),
        free=("dip", "alpha0"),
        robust="soft_l1",
        downweighted=(DownWeighted("magnetometer", 3, 17, 0.2),),
        created_utc="2026-12-13T09:30:00Z",
    )


@settings(max_examples=30)
@given(st.integers(0, 10_000), st.booleans())
def test_json_round_trip(seed, with_acc):
    r = make_result(seed, with_acc)
    back = CalibrationResult.from_json(r.to_json())
    for name, t in r.triads().items():
        b = back.triads()[name]
        # The numbers a firmware loads are written as they are.
        assert np.array_equal(b.matrix, t.matrix)
        assert np.array_equal(b.offset, t.offset)
        np.testing.assert_allclose(b.params.vector(), t.params.vector(), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(b.covariance, t.covariance, rtol=1e-12, atol=1e-30)
        assert b.residuals == t.residuals
    assert back.bench["dip"].value == pytest.approx(r.bench["dip"].value, rel=1e-15)
    assert back.downweighted == r.downweighted and back.free == r.free
    # A second trip: M and o still bit for bit; degrees <-> radians may move the last digit.
    again = CalibrationResult.from_json(back.to_json())
    for name, t in back.triads().items():
        assert np.array_equal(again.triads()[name].matrix, t.matrix)
        assert np.array_equal(again.triads()[name].offset, t.offset)
    a, b = json.loads(again.to_json()), json.loads(back.to_json())
    assert a["bench"]["alpha0"]["value"] == pytest.approx(b["bench"]["alpha0"]["value"], rel=1e-15)
    for pname, e in b["magnetometer"]["parameters"].items():
        assert a["magnetometer"]["parameters"][pname]["value"] == e["value"]  # from M
        assert a["magnetometer"]["parameters"][pname]["u1"] == pytest.approx(e["u1"], rel=1e-14)


def test_json_carries_units_degrees_and_k2():
    d = json.loads(make_result(1).to_json())
    mag = d["magnetometer"]
    assert set(mag["parameters"]) == set(PARAM_NAMES)
    m = mag["parameters"]["misalignment_xy"]
    assert m["unit"] == "deg" and m["U_k2"] == pytest.approx(2 * m["u1"])
    assert mag["parameters"]["offset_x"]["unit"] == "nT"
    assert d["accelerometer"]["parameters"]["offset_z"]["unit"] == "m/s^2"
    assert d["bench"]["dip"]["value"] == pytest.approx(65.2)
    assert np.array(mag["matrix"]).shape == (3, 3) and len(mag["offset"]) == 3
    assert np.array(mag["matrix_U_k2"]).shape == (3, 3)
    assert d["version"] == 2 and d["schema"] == "magbench.calibration-result"


def test_matrix_uncertainty_by_delta_method_matches_sampling():
    r = make_result(2)
    t = r.magnetometer
    rng = np.random.default_rng(0)
    draws = rng.multivariate_normal(t.params.vector(), t.covariance, size=4000)
    Ms = np.array([TriadParams.from_vector(v).M for v in draws])
    np.testing.assert_allclose(Ms.std(axis=0), t.matrix_sigma, rtol=0.1)


def test_bad_documents_are_refused_with_the_source_named():
    with pytest.raises(CalibrationInputError, match="r.json: line 1: not JSON"):
        CalibrationResult.from_json("{", where="r.json")
    d = make_result(3).to_dict()
    d["version"] = 99
    with pytest.raises(CalibrationInputError, match="r.json: version 99 not supported"):
        CalibrationResult.from_dict(d, where="r.json")
    d = make_result(3).to_dict()
    del d["magnetometer"]["offset"]
    with pytest.raises(
        CalibrationInputError, match="r.json: magnetometer: missing or bad field 'offset'"
    ):
        CalibrationResult.from_dict(d, where="r.json")
