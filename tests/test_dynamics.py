"""The 1 ms truth (paper eq. 22, 24, 25) against closed forms in a noise-free world.

Eq. 22 moves the position with the *previous* step's velocity, and eq. 24 sets the
velocity from the wheels, so from rest the first 1 ms step moves nothing: after n truth
steps under a constant body velocity v, x = (n - 1) dt v.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.config import RobotGeometry
from ftc_gym.kinematics import wheel_matrix, wheel_mix

DT = 0.001
SUB = 10  # truth steps per control step
MAXW = 30.0
GEOM = RobotGeometry()


def make_quiet():
    return gym.make("FTCMecanum-v0", observation="raw", noise_scale=0.0)


def run(action, steps, state0=(60.0, 40.0, 0.0, 0.0, 0.0, 0.0)):
    """States after each control step (shape (steps, 6)) and the last info."""
    env = make_quiet()
    env.reset(seed=0, options={"state": list(state0)})
    out = []
    a = np.asarray(action, dtype=np.float32)
    info = {}
    for _ in range(steps):
        _, _, term, trunc, info = env.step(a)
        assert not (term or trunc)
        out.append(info["state"])
    env.close()
    return np.array(out), info


def closed_form(state0, body_vel, n_truth):
    """The discrete eq. 22 from rest at ``state0``: positions after 1..n_truth truth steps.

    Step j (1-based) moves with the velocity of step j - 1 (zero for j = 1) at the heading
    of step j - 1, so after n steps: theta_n = theta0 + (n - 1) dt w and
    x_n = x0 + dt sum_{i=0}^{n-2} (vx cos theta_i - vy sin theta_i), theta_i = theta0 + i dt w.
    """
    x0, y0, th0 = state0[:3]
    vx, vy, w = body_vel
    i = np.arange(n_truth - 1)
    th = th0 + i * DT * w
    dx = DT * (vx * np.cos(th) - vy * np.sin(th))
    dy = DT * (vx * np.sin(th) + vy * np.cos(th))
    x = x0 + np.concatenate([[0.0], np.cumsum(dx)])
    y = y0 + np.concatenate([[0.0], np.cumsum(dy)])
    theta = th0 + np.arange(n_truth) * DT * w
    return x, y, theta  # index n-1 is the state after n truth steps


@pytest.mark.parametrize("a", [1.0, 0.4, -0.7])
def test_pure_forward_closed_form(a):
    k = 37
    states, _ = run([a] * 4, k)
    # r/4 * 4 wheels * (a * 30 rad/s); the action is float32, as the action space says
    v = float(np.float32(a)) * MAXW * GEOM.r
    for j, s in enumerate(states, start=1):
        n = SUB * j
        assert s[0] == pytest.approx(60.0 + (n - 1) * DT * v, rel=0, abs=1e-11)
        assert s[1] == 40.0 and s[2] == 0.0
        np.testing.assert_allclose(s[3:], [v, 0.0, 0.0], atol=1e-13)


def test_first_truth_step_from_rest_moves_nothing():
    # One control step from rest = 10 truth steps, the first of which moves nothing:
    # x = 9 dt v exactly (not 10 dt v).
    states, _ = run([1.0] * 4, 1)
    assert states[0, 0] - 60.0 == pytest.approx(9 * DT * 30.0, abs=1e-12)


def test_pure_strafe_left_via_wheel_mix():
    vy = 12.0
    wheels = wheel_mix(GEOM) @ np.array([0.0, vy, 0.0])
    m1, m2, m3, m4 = wheels
    assert m1 > 0 and m2 < 0 and m3 < 0 and m4 > 0
    states, info = run(wheels / MAXW, 20)
    # eq. 24: ydot = r/4 (m1 - m2 - m3 + m4) > 0 for this left command
    ydot_eq24 = GEOM.r / 4 * (m1 - m2 - m3 + m4)
    assert ydot_eq24 > 0
    assert states[-1, 4] == pytest.approx(vy, rel=1e-6)
    assert states[-1, 4] == pytest.approx(ydot_eq24, rel=1e-6)
    assert np.all(np.diff(states[:, 1]) > 0)  # y increases: the robot moves left
    for j, s in enumerate(states, start=1):
        assert s[1] == pytest.approx(40.0 + (SUB * j - 1) * DT * vy, rel=1e-6)
        assert s[0] == pytest.approx(60.0, abs=1e-9)
        assert s[2] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(info["wheel_speeds"], wheels, rtol=1e-6)


def test_pure_strafe_right_moves_down():
    wheels = wheel_mix(GEOM) @ np.array([0.0, -12.0, 0.0])
    states, _ = run(wheels / MAXW, 5)
    assert states[-1, 4] < 0 and states[-1, 1] < 40.0


@pytest.mark.parametrize("b", [0.5, -0.25])
def test_pure_rotation_closed_form(b):
    k = 25
    state0 = (60.0, 40.0, 0.3, 0.0, 0.0, 0.0)
    states, _ = run(b * np.array([-1.0, 1.0, -1.0, 1.0]), k, state0)
    w = GEOM.r / (4 * (GEOM.L + GEOM.l)) * 4 * b * MAXW
    for j, s in enumerate(states, start=1):
        assert s[2] == pytest.approx(0.3 + (SUB * j - 1) * DT * w, abs=1e-12)
        assert s[0] == 60.0 and s[1] == 40.0  # exactly unchanged: no translation
        np.testing.assert_allclose(s[3:], [0.0, 0.0, w], atol=1e-13)


@pytest.mark.parametrize(
    "action",
    [
        [0.2 - 0.5, 0.2 + 0.5, 0.2 - 0.5, 0.2 + 0.5],  # forward + counter-clockwise arc
        [0.9, -0.3, 0.1, 0.6],  # a general body velocity (forward, strafe and turn)
    ],
    ids=["forward+rotation", "general"],
)
def test_constant_command_arc_closed_form(action):
    k = 150  # 1.5 s
    state0 = (60.0, 40.0, -0.8, 0.0, 0.0, 0.0)
    states, _ = run(action, k, state0)
    bv = wheel_matrix(GEOM) @ (np.asarray(action, dtype=np.float32).astype(np.float64) * MAXW)
    assert abs(bv[2]) > 0.4  # it really turns (> 0.6 rad over the run)
    x, y, th = closed_form(state0, bv, SUB * k)
    idx = SUB * np.arange(1, k + 1) - 1
    np.testing.assert_allclose(states[:, 0], x[idx], atol=1e-9)
    np.testing.assert_allclose(states[:, 1], y[idx], atol=1e-9)
    np.testing.assert_allclose(states[:, 2], th[idx], atol=1e-12)
    np.testing.assert_allclose(states[:, 3:], np.broadcast_to(bv, (k, 3)), atol=1e-12)
    # the "new velocity" variant (moving in step 1 already) differs by ~dt |v| = 0.01 in,
    # far above the tolerance, so the test pins the paper's previous-velocity form
    assert math.hypot(states[0, 0] - x[SUB], states[0, 1] - y[SUB]) > 1e-3


def test_arc_moves_with_previous_velocity_from_a_moving_start():
    # Starting with a non-zero velocity, the first truth step moves with it (eq. 22).
    state0 = (60.0, 40.0, math.pi / 2, 5.0, 0.0, 0.0)  # moving forward (= +y) at 5 in/s
    states, _ = run([0.0] * 4, 1, state0)
    # step 1 moves dt * 5 along +y, then the velocity is 0 and nothing more moves
    assert states[0, 1] == pytest.approx(40.0 + DT * 5.0, abs=1e-12)
    assert states[0, 0] == pytest.approx(60.0, abs=1e-12)
    np.testing.assert_array_equal(states[0, 3:], 0.0)


def test_info_wheel_speeds_is_clipped_action_times_max():
    env = make_quiet()
    env.reset(seed=0, options={"state": [60.0, 40.0, 0.0, 0, 0, 0]})
    rng = np.random.default_rng(1)
    for _ in range(20):
        a = rng.uniform(-1.6, 1.6, size=4).astype(np.float32)
        _, _, _, _, info = env.step(a)
        expected = np.clip(a.astype(np.float64), -1.0, 1.0) * 30.0
        np.testing.assert_array_equal(info["wheel_speeds"], expected)
    env.close()


@pytest.mark.parametrize("noise_scale", [0.0, 1.0])
def test_out_of_range_action_is_clipped(noise_scale):
    raw = np.array([2.0, -3.0, 0.5, 1.5], dtype=np.float32)
    clipped = np.clip(raw, -1, 1)
    results = []
    for a in (raw, clipped):
        env = gym.make("FTCMecanum-v0", observation="raw", noise_scale=noise_scale)
        env.reset(seed=5, options={"state": [60.0, 40.0, 0.0, 0, 0, 0]})
        trace = [env.step(a) for _ in range(15)]
        results.append(trace)
        env.close()
    for (o1, r1, _, _, i1), (o2, r2, _, _, i2) in zip(*results, strict=True):
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(i1["state"], i2["state"])
        np.testing.assert_array_equal(i1["wheel_speeds"], [30.0, -30.0, 15.0, 30.0])
        assert r1 == r2
