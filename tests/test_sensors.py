"""Sensors: the FOV-gated camera selection and the noise-free encoder / camera readings."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.config import Camera, RobotGeometry
from ftc_gym.kinematics import encoder_matrix
from ftc_gym.sensors import camera_select
from ftc_gym.state import wrap_angle

HALF = Camera().half_fov  # 35 degrees in radians
EPS = 1e-7  # rad: "just inside" / "just beyond" the edge, far above rounding (~1e-15)


def image_at(x, y, theta, b1, b2, dist=20.0):
    """An image ``[x1, y1, x2, y2]`` whose end points lie at bearings ``b1``, ``b2`` (radians,
    relative to the heading ``theta``) and distance ``dist`` from ``(x, y)``."""
    return [
        x + dist * math.cos(theta + b1),
        y + dist * math.sin(theta + b1),
        x + dist * math.cos(theta + b2),
        y + dist * math.sin(theta + b2),
    ]


def select(x, y, theta, images, half=HALF):
    k, d = camera_select(float(x), float(y), float(theta), np.array(images, dtype=np.float64), half)
    return int(k), float(d)


def test_half_fov_is_35_degrees():
    assert math.degrees(HALF) == pytest.approx(35.0, abs=1e-12)
    assert Camera(fov_deg=90).half_fov == pytest.approx(math.pi / 4)


def test_end_points_exactly_on_the_edge_are_visible():
    # Robot at the origin facing +x: the kernel's bearing of an end point is atan2(y, x)
    # exactly (wrapping an angle already in (-pi, pi] is the identity), so taking the half
    # FOV equal to that bearing puts both end points exactly on the boundary.
    p = (10.0, 10.0 * math.tan(HALF))
    edge = math.atan2(p[1], p[0])
    assert math.degrees(edge) == pytest.approx(35.0, abs=1e-9)
    img = [[p[0], p[1], p[0], -p[1]]]
    assert select(0.0, 0.0, 0.0, img, half=edge)[0] == 0  # boundary included
    assert select(0.0, 0.0, 0.0, img, half=math.nextafter(edge, 0.0))[0] == -1


@pytest.mark.parametrize(
    ("x", "y", "theta"),
    [(0.0, 0.0, 0.0), (3.0, -2.0, 1.0), (60.0, 40.0, -2.5), (10.0, 5.0, math.pi)],
)
def test_fov_edges_just_inside_and_just_beyond(x, y, theta):
    inside = [image_at(x, y, theta, HALF - EPS, -(HALF - EPS))]
    assert select(x, y, theta, inside)[0] == 0
    for b1, b2 in [(HALF + EPS, 0.0), (0.0, -(HALF + EPS)), (HALF + EPS, -(HALF + EPS))]:
        assert select(x, y, theta, [image_at(x, y, theta, b1, b2)])[0] == -1


def test_one_end_point_in_view_one_out_is_not_visible():
    x, y, th = 5.0, 5.0, 0.4
    img = image_at(x, y, th, math.radians(20), math.radians(40))
    k, d = select(x, y, th, [img])
    assert k == -1 and math.isnan(d)
    img = image_at(x, y, th, math.radians(-50), math.radians(-10))
    assert select(x, y, th, [img])[0] == -1
    # the same image with both ends in view is visible
    img = image_at(x, y, th, math.radians(20), math.radians(30))
    assert select(x, y, th, [img])[0] == 0


def test_image_spanning_the_whole_view_is_not_visible():
    # ends at +-60 degrees: both outside even though the image crosses the heading
    img = image_at(0.0, 0.0, 0.0, math.radians(60), math.radians(-60))
    assert select(0.0, 0.0, 0.0, [img])[0] == -1


def test_nearest_of_two_visible_images_wins():
    near = [30.0, -2.0, 30.0, 2.0]  # centre (30, 0): d = 30
    far = [50.0, -3.0, 50.0, 3.0]  # centre (50, 0): d = 50
    k, d = select(0.0, 0.0, 0.0, [far, near])
    assert (k, d) == (1, pytest.approx(30.0))
    k, d = select(0.0, 0.0, 0.0, [near, far])
    assert (k, d) == (0, pytest.approx(30.0))
    # distance is to the image centre, from the robot position
    k, d = select(1.0, 2.0, 0.0, [[30.0, -1.0, 30.0, 3.0]])
    assert (k, d) == (0, pytest.approx(math.hypot(29.0, -1.0)))


def test_nearest_in_view_wins_over_a_nearer_one_out_of_view():
    in_view = [50.0, -3.0, 50.0, 3.0]
    behind_near = [-10.0, -1.0, -10.0, 1.0]
    assert select(0.0, 0.0, 0.0, [behind_near, in_view])[0] == 1


def test_behind_the_robot_is_not_visible():
    img = [-30.0, -2.0, -30.0, 2.0]  # straddles the +-pi bearing
    assert select(0.0, 0.0, 0.0, [img])[0] == -1
    assert select(0.0, 0.0, math.pi, [img])[0] == 0  # turn around: visible


def test_no_images_sees_nothing():
    k, d = select(0.0, 0.0, 0.0, np.zeros((0, 4)))
    assert k == -1 and math.isnan(d)


@pytest.mark.parametrize("turns", [1, -1, 2, -3])
def test_unwrapped_heading_gives_the_same_answer(turns):
    rng = np.random.default_rng(2)
    images = [[55.0, -20.0, 65.0, -20.0], [55.0, 100.0, 65.0, 100.0], [-10, 30, -10, 40]]
    for _ in range(300):
        x, y = rng.uniform(-10, 130), rng.uniform(-20, 100)
        th = rng.uniform(-math.pi, math.pi)
        k0, d0 = select(x, y, th, images)
        k1, d1 = select(x, y, th + 2 * math.pi * turns, images)
        assert k0 == k1
        if k0 >= 0:
            assert d0 == d1


def test_wrap_angle_range():
    assert wrap_angle(math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)  # (-pi, pi]
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(-7.0) == pytest.approx(-7.0 + 2 * math.pi)


# --- readings through the env ------------------------------------------------------


def quiet_env(**kw):
    return gym.make("FTCMecanum-v0", observation="raw", noise_scale=0.0, **kw)


def eq30(state, g=None):
    """[E_L, E_R, E_a] of eq. 30, summed in the same order as the kernel (float64)."""
    g = RobotGeometry() if g is None else g
    vx, vy, w = (float(v) for v in state[3:6])
    e = encoder_matrix(g)
    return [float(e[i, 0]) * vx + float(e[i, 1]) * vy + float(e[i, 2]) * w for i in range(3)]


def test_noise_free_encoders_equal_eq30_of_the_true_state():
    env = quiet_env()
    obs, info = env.reset(seed=0, options={"state": [60.0, 40.0, 0.2, 3.0, -1.0, 0.5]})
    np.testing.assert_array_equal(obs[:3], np.float32(eq30(info["state"])))
    assert obs[0] != obs[1]  # a rotating start: E_L != E_R
    rng = np.random.default_rng(3)
    for _ in range(100):
        obs, _, term, _, info = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
        assert not term
        np.testing.assert_array_equal(obs[:3], np.float32(eq30(info["state"])))
    env.close()


def test_noise_free_camera_is_true_pose_with_wrapped_theta():
    # (60, -10) facing down (theta = 3 pi / 2, not wrapped): the bottom image
    # (55, -20)-(65, -20) is at bearings +-26.6 degrees, 10 in away.
    env = quiet_env()
    obs, info = env.reset(seed=0, options={"state": [60.0, -10.0, 1.5 * math.pi, 0, 0, 0.2]})
    for t in range(30):
        s = info["state"]
        assert info["camera_visible"] is True and info["camera_image"] == 0
        assert obs[6] == 1.0
        np.testing.assert_array_equal(obs[3:5], np.float32(s[:2]))
        assert obs[5] == np.float32(wrap_angle(float(s[2])))
        assert -math.pi < obs[5] <= np.float32(math.pi)
        if t == 0:
            assert env.unwrapped.state[2] > math.pi  # the truth is not wrapped, the reading is
        obs, _, _, _, info = env.step(np.array([-0.1, 0.1, -0.1, 0.1], dtype=np.float32))
    env.close()


def test_top_image_index_and_reading():
    env = quiet_env()
    obs, info = env.reset(seed=0, options={"state": [60.0, 80.0, math.pi / 2, 0, 0, 0]})
    assert info["camera_image"] == 1 and obs[6] == 1.0
    np.testing.assert_array_equal(obs[3:6], np.float32([60.0, 80.0, math.pi / 2]))
    env.close()


def test_no_image_in_view_gives_exact_zeros():
    # From (0, 40) facing +x on the accuracy field, the images' near ends are at
    # bearings atan2(-60, 55) = -47.5 and atan2(60, 55) = +47.5 degrees: both outside the
    # 35-degree half FOV, and driving forward (towards x = 55) only widens them. With noise
    # on, the absent reading must still be exactly zero.
    env = gym.make("FTCMecanum-v0", observation="raw")
    obs, info = env.reset(seed=4, options={"state": [0.0, 40.0, 0.0, 0, 0, 0]})
    for _ in range(60):
        assert info["camera_visible"] is False and info["camera_image"] == -1
        np.testing.assert_array_equal(obs[3:7], 0.0)
        assert obs[0] != 0.0  # the encoders are still read (with noise)
        obs, _, _, _, info = env.step(np.full(4, 0.5, dtype=np.float32))
    env.close()


def test_camera_disabled_never_sees():
    # The default start (0, 0) facing +x sees the bottom image at bearings -20/-17 degrees
    state = [0.0, 0.0, 0.0, 0, 0, 0]
    on = gym.make("FTCMecanum-v0", observation="raw")
    obs, info = on.reset(seed=1, options={"state": state})
    assert info["camera_visible"] and obs[6] == 1.0
    off = gym.make("FTCMecanum-v0", observation="raw", camera=Camera(enabled=False))
    obs, info = off.reset(seed=1, options={"state": state})
    rng = np.random.default_rng(5)
    for _ in range(200):
        assert info["camera_visible"] is False and info["camera_image"] == -1
        np.testing.assert_array_equal(obs[3:7], 0.0)
        obs, _, term, _, info = off.step(rng.uniform(-1, 1, 4).astype(np.float32))
        assert not term
    on.close()
    off.close()
