"""Frame conversions between ENU/FLU and the model's NED/FRD."""

import math

import numpy as np

from nsb_transport import frames


def test_ned_enu_round_trip_and_axes():
    v = np.array([1.0, 2.0, 3.0])
    assert np.allclose(frames.enu_to_ned(frames.ned_to_enu(v)), v)
    # North (NED x) is ENU y; down (NED z) is ENU -z.
    assert np.allclose(frames.ned_to_enu(np.array([1.0, 0.0, 0.0])), [0.0, 1.0, 0.0])
    assert np.allclose(frames.ned_to_enu(np.array([0.0, 0.0, 1.0])), [0.0, 0.0, -1.0])
    assert np.allclose(frames.NED_TO_ENU @ v, frames.ned_to_enu(v))


def test_yaw_conversion_east_and_north():
    # Facing east: NED heading 90 deg, ENU heading 0.
    assert math.isclose(frames.yaw_ned_to_enu(math.pi / 2), 0.0, abs_tol=1e-12)
    # Facing north: NED 0, ENU 90 deg.
    assert math.isclose(frames.yaw_ned_to_enu(0.0), math.pi / 2, abs_tol=1e-12)
    for psi in np.linspace(-3.0, 3.0, 13):
        assert math.isclose(frames.yaw_enu_to_ned(frames.yaw_ned_to_enu(psi)), psi, abs_tol=1e-12)


def test_quaternion_euler_round_trip_and_heading_rotation():
    rng = np.random.default_rng(1)
    for _ in range(20):
        roll, pitch, yaw = rng.uniform(-1.2, 1.2, 3)
        q = frames.euler_to_quat(roll, pitch, yaw)
        assert math.isclose(float(np.linalg.norm(q)), 1.0, rel_tol=1e-12)
        assert np.allclose(frames.quat_to_euler(q), [roll, pitch, yaw], atol=1e-10)
        r = frames.quat_to_rotmat(q)
        assert np.allclose(r @ r.T, np.eye(3), atol=1e-12)
    # A 90 deg yaw turns body x (forward) into navigation y.
    r = frames.quat_to_rotmat(frames.euler_to_quat(0.0, 0.0, math.pi / 2))
    assert np.allclose(r @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)


def test_wrap_angle_range():
    for a in np.linspace(-20.0, 20.0, 101):
        w = frames.wrap_angle(a)
        assert -math.pi < w <= math.pi
        assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
        assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)


def test_attitude_conversion_to_enu_flu_matches_rotation_matrices():
    rng = np.random.default_rng(2)
    frd_from_flu = np.diag([1.0, -1.0, -1.0])
    for _ in range(10):
        q = frames.euler_to_quat(*rng.uniform(-1.0, 1.0, 3))
        q_enu = frames.quat_ned_frd_to_enu_flu(q)
        expected = frames.NED_TO_ENU @ frames.quat_to_rotmat(q) @ frd_from_flu
        assert np.allclose(frames.quat_to_rotmat(q_enu), expected, atol=1e-12)
    # Level, nose north in NED (yaw 0) is yaw +90 deg in ENU.
    q_enu = frames.quat_ned_frd_to_enu_flu(frames.euler_to_quat(0.0, 0.0, 0.0))
    assert np.allclose(frames.quat_to_euler(q_enu), [0.0, 0.0, math.pi / 2], atol=1e-12)


def test_the_flu_pitch_is_the_frd_pitch_turned_and_matches_the_flu_attitude():
    """euler_flu_enu: a nose-up FRD attitude (pitch > 0 in FRD) has a negative FLU pitch (> 0 is
    nose down), the same as the Euler angles of the FLU -> ENU quaternion of that attitude."""
    for roll, pitch, yaw in ((0.0, 0.2, 0.3), (0.1, -0.35, -2.0), (-0.4, 0.05, 3.0)):
        q_ned_frd = frames.euler_to_quat(roll, pitch, yaw)
        euler_ned = frames.quat_to_euler(q_ned_frd)
        flu = frames.euler_flu_enu(euler_ned, frames.yaw_ned_to_enu(euler_ned[2]))
        assert flu[1] == -euler_ned[1] and flu[0] == euler_ned[0]
        # The Euler angles of the same attitude as FLU body -> ENU: the same three.
        assert np.allclose(flu, frames.quat_to_euler(frames.quat_ned_frd_to_enu_flu(q_ned_frd)), atol=1e-12)
    rows = frames.euler_flu_enu(np.array([[0.1, 0.2, 0.3], [0.0, -0.1, 1.0]]), np.array([1.5, -1.5]))
    assert np.array_equal(rows, [[0.1, -0.2, 1.5], [0.0, 0.1, -1.5]])
