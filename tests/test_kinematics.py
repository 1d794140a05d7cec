import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from calibration.azimuth import attitude, azimuth, dip_angle, wrap_pi, zenith_toolface
from calibration.kinematics import (
    cy,
    cz,
    dcm,
    field_vector,
    gravity_vector,
    quat_rotate,
    quaternion,
)

angle = st.floats(-2 * np.pi, 2 * np.pi, allow_nan=False)
# Azimuth and toolface are undefined with the tool axis vertical: keep theta away from 0, pi.
theta_ok = st.floats(np.radians(1.0), np.radians(179.0))
vec = st.lists(st.floats(-1e5, 1e5, allow_nan=False), min_size=3, max_size=3)


@given(angle, angle, angle, vec)
def test_quaternion_and_matrix_agree(a, t, p, v0):
    v0 = np.array(v0)
    np.testing.assert_allclose(
        quat_rotate(quaternion(a, t, p), v0), dcm(a, t, p) @ v0, atol=1e-9 * (1 + np.abs(v0).max())
    )


@given(angle, angle, angle)
def test_closed_form_dcm_is_the_plane_rotation_product(a, t, p):
    np.testing.assert_allclose(dcm(a, t, p), cz(p) @ cy(t) @ cz(a), atol=1e-14)


def test_dcm_is_a_rotation_and_broadcasts():
    rng = np.random.default_rng(0)
    a, t, p = rng.uniform(0, 6, (3, 5, 4))
    C = dcm(a, t, p)
    assert C.shape == (5, 4, 3, 3)
    np.testing.assert_allclose(
        C @ np.swapaxes(C, -1, -2), np.broadcast_to(np.eye(3), C.shape), atol=1e-14
    )
    np.testing.assert_allclose(np.linalg.det(C), 1.0)


def test_known_attitudes():
    # Level tool pointing down, toolface 0: the case frame is R0 rotated by alpha only.
    T0 = field_vector(50_000.0, np.radians(60.0))
    np.testing.assert_allclose(dcm(0.0, 0.0, 0.0) @ T0, T0)
    # Horizontal tool (theta 90) pointing north: Z3 along north, so b_z = horizontal field.
    b = dcm(0.0, np.pi / 2, 0.0) @ T0
    assert abs(b[2] - 25_000.0) < 1e-9
    g = dcm(0.3, np.pi / 2, 0.0) @ gravity_vector(9.8)
    np.testing.assert_allclose(g, [-9.8, 0.0, 0.0], atol=1e-12)


@given(st.floats(0, 2 * np.pi), theta_ok, st.floats(0, 2 * np.pi), st.floats(-1.3, 1.3))
def test_eq5_recovers_alpha_for_an_ideal_triad(a, t, p, dip):
    b3 = dcm(a, t, p) @ field_vector(48_000.0, dip)
    assert abs(wrap_pi(azimuth(b3, t, p) - a)) < 1e-9


@given(st.floats(0, 2 * np.pi), theta_ok, st.floats(0, 2 * np.pi), st.floats(-1.3, 1.3))
def test_attitude_from_field_and_gravity(a, t, p, dip):
    C = dcm(a, t, p)
    b3, a3 = C @ field_vector(48_000.0, dip), C @ gravity_vector(9.80665)
    aa, tt, pp = attitude(b3, a3)
    assert abs(wrap_pi(aa - a)) < 1e-8
    assert abs(tt - t) < 1e-9
    assert abs(wrap_pi(pp - p)) < 1e-8
    assert abs(dip_angle(b3, a3) - dip) < 1e-9


@settings(max_examples=50)
@given(st.floats(0.0, np.pi), st.floats(0, 2 * np.pi))
def test_zenith_over_the_whole_range(t, p):
    th, _ = zenith_toolface(dcm(0.0, t, p) @ gravity_vector(9.8))
    assert abs(th - t) < 1e-9


def test_vectorised_azimuth():
    rng = np.random.default_rng(3)
    a = rng.uniform(0, 2 * np.pi, 100)
    t = rng.uniform(0.2, 2.9, 100)
    p = rng.uniform(0, 2 * np.pi, 100)
    b3 = dcm(a, t, p) @ field_vector(50_000.0, 1.2)
    assert np.abs(wrap_pi(azimuth(b3, t, p) - a)).max() < 1e-9
