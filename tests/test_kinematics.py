"""Kinematics: the wheel matrix (paper eq. 23/24), its pseudo-inverse, eq. 30, desaturation."""

from __future__ import annotations

import numpy as np
import pytest

from ftc_gym.config import RobotGeometry
from ftc_gym.kinematics import (
    body_velocity,
    desaturate,
    encoder_matrix,
    wheel_matrix,
    wheel_mix,
    wheel_speeds_for,
)

REF = RobotGeometry()  # r = 1, L = 5, l = 6.5, W = 2, D = 1
OTHER = RobotGeometry(r=2.0, L=3.0, l=4.0, W=1.5, D=0.5)


def test_reference_geometry_defaults():
    assert (REF.r, REF.L, REF.l, REF.W, REF.D, REF.max_wheel_speed) == (1, 5, 6.5, 2, 1, 30)


def test_wheel_matrix_entries_eq23_reference():
    # r/4 = 0.25; r / (4 (L + l)) = 1 / 46
    k = 1.0 / 46.0
    expected = np.array([[0.25, 0.25, 0.25, 0.25], [0.25, -0.25, -0.25, 0.25], [-k, k, -k, k]])
    m = wheel_matrix(REF)
    assert m.shape == (3, 4)
    np.testing.assert_allclose(m, expected, rtol=1e-15, atol=0)


def test_wheel_matrix_uses_geometry():
    # r = 2, L + l = 7: r/4 = 0.5, r / (4 (L + l)) = 1/14
    k = 1.0 / 14.0
    expected = np.array([[0.5, 0.5, 0.5, 0.5], [0.5, -0.5, -0.5, 0.5], [-k, k, -k, k]])
    np.testing.assert_allclose(wheel_matrix(OTHER), expected, rtol=1e-15, atol=0)


def test_eq24_ydot_sign_of_the_paper():
    # eq. 24: ydot = r/4 (m1 - m2 - m3 + m4) -- not the authors' code's opposite sign
    m = np.array([1.0, -2.0, -3.0, 4.0])
    v = body_velocity(m, REF)
    assert v[1] == pytest.approx(0.25 * (1 + 2 + 3 + 4))
    assert v[0] == pytest.approx(0.25 * (1 - 2 - 3 + 4))
    assert v[2] == pytest.approx((-1 - 2 + 3 + 4) / 46.0)


@pytest.mark.parametrize("g", [REF, OTHER], ids=["reference", "other"])
def test_wheel_mix_is_pseudo_inverse(g):
    m = wheel_matrix(g)
    mix = wheel_mix(g)
    assert mix.shape == (4, 3)
    np.testing.assert_allclose(m @ mix, np.eye(3), atol=1e-12)
    # Moore-Penrose conditions: M mix M = M, mix M mix = mix, both products symmetric
    np.testing.assert_allclose(m @ mix @ m, m, atol=1e-12)
    np.testing.assert_allclose(mix @ m @ mix, mix, atol=1e-12)
    np.testing.assert_allclose((mix @ m).T, mix @ m, atol=1e-12)
    # The rows of eq. 23 are orthogonal, so the pseudo-inverse is the textbook inverse
    # kinematics: m1 = (x + y - (L+l) t) / r, m2 = (x - y + (L+l) t) / r,
    # m3 = (x - y - (L+l) t) / r, m4 = (x + y + (L+l) t) / r.
    a = g.L + g.l
    expected = np.array([[1, 1, -a], [1, -1, a], [1, -1, -a], [1, 1, a]]) / g.r
    np.testing.assert_allclose(mix, expected, atol=1e-12)


def test_wheel_mix_bits_do_not_depend_on_the_cpu():
    """With the reference geometry every entry is exact (pinv's were off by a few ulps,
    differently on each CPU, and the controllers' golden commands with them)."""
    expected = np.array([[1, 1, -11.5], [1, -1, 11.5], [1, -1, -11.5], [1, 1, 11.5]])
    assert np.array_equal(wheel_mix(REF), expected)


def test_round_trip_body_wheels_body_batched():
    rng = np.random.default_rng(0)
    v = rng.uniform(-20, 20, size=(50, 3))
    w = wheel_speeds_for(v, REF)
    assert w.shape == (50, 4)
    np.testing.assert_allclose(body_velocity(w, REF), v, atol=1e-10)
    # a single vector works too
    np.testing.assert_allclose(body_velocity(wheel_speeds_for(v[0], REF), REF), v[0], atol=1e-10)


def test_mix_pattern_forward_strafe_rotate():
    mix = wheel_mix(REF)
    fwd = mix @ np.array([1.0, 0.0, 0.0])
    assert np.all(fwd > 0)
    np.testing.assert_allclose(fwd, fwd[0], atol=1e-12)  # four equal wheels

    left = mix @ np.array([0.0, 1.0, 0.0])  # ydot > 0: strafe left
    m1, m2, m3, m4 = left
    assert m1 > 0 and m2 < 0 and m3 < 0 and m4 > 0
    np.testing.assert_allclose(np.abs(left), abs(m1), atol=1e-12)

    ccw = mix @ np.array([0.0, 0.0, 1.0])  # thetadot > 0: counter-clockwise
    m1, m2, m3, m4 = ccw
    assert m1 < 0 and m2 > 0 and m3 < 0 and m4 > 0
    np.testing.assert_allclose(np.abs(ccw), REF.L + REF.l, atol=1e-12)


def test_encoder_matrix_eq30():
    e = encoder_matrix(REF)  # W = 2, D = 1
    np.testing.assert_array_equal(e, [[1, 0, -2], [1, 0, 2], [0, 1, -1]])
    e2 = encoder_matrix(OTHER)  # W = 1.5, D = 0.5
    np.testing.assert_array_equal(e2, [[1, 0, -1.5], [1, 0, 1.5], [0, 1, -0.5]])
    # eq. 29 inverts eq. 30: thetadot = (E_R - E_L) / 2W, xdot = (E_R + E_L) / 2,
    # ydot = E_a + D thetadot
    v = np.array([3.0, -2.0, 0.7])
    el, er, ea = e @ v
    assert (er - el) / (2 * REF.W) == pytest.approx(v[2])
    assert (er + el) / 2 == pytest.approx(v[0])
    assert ea + REF.D * v[2] == pytest.approx(v[1])


def test_constant_matrices_are_read_only():
    for a in (wheel_matrix(REF), wheel_mix(REF), encoder_matrix(REF)):
        with pytest.raises(ValueError):
            a[0, 0] = 1.0


def test_desaturate_keeps_ratios_and_caps_peak():
    w = np.array([60.0, -30.0, 15.0, 45.0])
    out = desaturate(w, 30.0)
    np.testing.assert_allclose(out, w / 2.0, rtol=1e-15)
    assert np.abs(out).max() == pytest.approx(30.0)
    # negative peak
    w = np.array([-90.0, 30.0, 0.0, 45.0])
    out = desaturate(w, 30.0)
    np.testing.assert_allclose(out, w / 3.0, rtol=1e-15)
    assert out[0] == pytest.approx(-30.0)


def test_desaturate_leaves_in_range_rows_unchanged():
    w = np.array([29.9, -30.0, 0.0, 12.5])
    out = desaturate(w, 30.0)
    np.testing.assert_array_equal(out, w)
    assert out is not w  # a new array


def test_desaturate_batch_rows_independent():
    w = np.array(
        [
            [10.0, 20.0, -5.0, 0.0],  # in range
            [120.0, -60.0, 30.0, 0.0],  # peak 120 -> / 4
            [0.0, 0.0, 0.0, 0.0],  # zeros stay zeros (no division by zero)
            [-45.0, 45.0, -45.0, 45.0],  # peak 45 -> / 1.5
        ]
    )
    before = w.copy()
    out = desaturate(w, 30.0)
    assert out.shape == (4, 4)
    np.testing.assert_array_equal(out[0], w[0])
    np.testing.assert_allclose(out[1], w[1] / 4.0, rtol=1e-15)
    np.testing.assert_array_equal(out[2], 0.0)
    np.testing.assert_allclose(out[3], w[3] / 1.5, rtol=1e-15)
    assert np.all(np.abs(out).max(axis=1) <= 30.0 + 1e-12)
    np.testing.assert_array_equal(w, before)  # input not modified


def test_desaturate_keeps_commanded_body_velocity_direction():
    v = np.array([40.0, -25.0, 3.0])  # too fast for 30 rad/s wheels
    w = wheel_speeds_for(v, REF)
    assert np.abs(w).max() > 30
    out = desaturate(w, 30.0)
    v2 = body_velocity(out, REF)
    np.testing.assert_allclose(v2 / np.linalg.norm(v2), v / np.linalg.norm(v), atol=1e-12)
