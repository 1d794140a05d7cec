import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from calibration.error_model import (
    MISALIGNMENT_NAMES,
    PARAM_NAMES,
    TriadParams,
    axes_matrix,
    correction_jacobian,
    physical_jacobian,
)
from calibration.errors import CalibrationError

small_angle = st.floats(-0.2, 0.2)
sens = st.floats(0.5, 2.0)
off = st.floats(-1e4, 1e4)


@given(
    st.lists(small_angle, min_size=6, max_size=6),
    st.lists(sens, min_size=3, max_size=3),
    st.lists(off, min_size=3, max_size=3),
)
def test_params_matrix_correction_round_trip(gam, s, o):
    p = TriadParams(np.array(gam), np.array(s), np.array(o))
    K = p.K
    np.testing.assert_allclose(np.linalg.norm(p.N, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(p.M @ K, np.eye(3), atol=1e-12)
    q = TriadParams.from_matrix(K, p.offset)
    np.testing.assert_allclose(q.misalignment, gam, atol=1e-13)
    np.testing.assert_allclose(q.sensitivity, s, rtol=1e-13)
    r = TriadParams.from_correction(p.M, p.offset)
    np.testing.assert_allclose(r.vector(), p.vector(), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(TriadParams.from_vector(p.vector()).K, K)


def test_angles_are_exact_not_small_angle():
    # A 10 deg tilt of the x axis toward y: the axis is (cos 10, sin 10, 0) exactly.
    g = np.radians(10.0)
    N = axes_matrix([g, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(N[0], [np.cos(g), np.sin(g), 0.0], atol=1e-15)
    assert MISALIGNMENT_NAMES[0] == "xy"
    assert len(PARAM_NAMES) == 12


def test_general_matrix_has_twelve_parameters():
    rng = np.random.default_rng(5)
    K = np.diag([1.1, 0.9, 1.02]) @ (np.eye(3) + 0.02 * rng.standard_normal((3, 3)))
    p = TriadParams.from_matrix(K, [1, 2, 3])
    np.testing.assert_allclose(p.K, K, atol=1e-15)


def test_jacobians_match_finite_differences():
    rng = np.random.default_rng(2)
    K = np.eye(3) + 0.03 * rng.standard_normal((3, 3))
    J, Jm = physical_jacobian(K), correction_jacobian(K)
    h = 1e-7
    for k in range(9):
        d = np.zeros(9)
        d[k] = h
        up = TriadParams.from_matrix(K + d.reshape(3, 3), np.zeros(3)).vector()[:9]
        dn = TriadParams.from_matrix(K - d.reshape(3, 3), np.zeros(3)).vector()[:9]
        np.testing.assert_allclose((up - dn) / (2 * h), J[:, k], atol=1e-7)
        dM = (np.linalg.inv(K + d.reshape(3, 3)) - np.linalg.inv(K - d.reshape(3, 3))) / (2 * h)
        np.testing.assert_allclose(dM.ravel(), Jm[:, k], atol=1e-7)


def test_bad_shapes_and_flipped_axes_are_refused():
    with pytest.raises(CalibrationError, match="misalignment: expected 6"):
        TriadParams(misalignment=np.zeros(5))
    with pytest.raises(CalibrationError, match="within 90 deg"):
        TriadParams.from_matrix(np.diag([1.0, -1.0, 1.0]), np.zeros(3))
    with pytest.raises(CalibrationError, match="too large"):
        axes_matrix([1.2, 1.2, 0, 0, 0, 0])
