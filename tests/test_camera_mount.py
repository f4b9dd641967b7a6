"""The camera's mounting pose on the robot (``Camera(mount=(forward, left, yaw))``): the
camera sees from its own pose, its noise's distance is its own, and the fix is still the
robot's pose; the built-in filters use the same mount."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.config import Camera, EnvConfig
from ftc_gym.core import PACKET_DTYPE
from ftc_gym.estimation.builtin import CoreEstimator

ENV_ID = "FTCMecanum-v0"


def seen_at(pose: list[float], mount: tuple[float, float, float]) -> int:
    env = gym.make(ENV_ID, observation="raw", camera=Camera(mount=mount))
    _, info = env.reset(seed=0, options={"state": [*pose, 0.0, 0.0, 0.0]})
    env.close()
    return int(info["camera_image"])


def camera_of(pose: list[float], mount: tuple[float, float, float]) -> list[float]:
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    return [x + c * mount[0] - s * mount[1], y + s * mount[0] + c * mount[1], th + mount[2]]


def test_the_camera_sees_from_its_own_pose() -> None:
    rng = np.random.default_rng(0)
    seen = 0
    for _ in range(150):
        pose = [*rng.uniform(-50, 50, 2), rng.uniform(-math.pi, math.pi)]
        mount = (rng.uniform(-9, 9), rng.uniform(-9, 9), rng.uniform(-math.pi, math.pi))
        cam = camera_of(pose, mount)
        if max(abs(cam[0]), abs(cam[1])) > 65:
            continue
        k = seen_at(pose, mount)
        assert k == seen_at(cam, (0.0, 0.0, 0.0)), (pose, mount)
        seen += k >= 0
    assert seen > 20


def test_a_camera_facing_sideways_sees_what_a_turned_robot_sees_and_reports_the_robot() -> None:
    pose = [60.0, 10.0, 0.0]  # facing +x; the bottom image (55, -20)-(65, -20) is to its right
    assert seen_at(pose, (0.0, 0.0, 0.0)) < 0
    right = seen_at(pose, (0.0, 0.0, -math.pi / 2))
    assert right >= 0 and right == seen_at([60.0, 10.0, -math.pi / 2], (0.0, 0.0, 0.0))
    env = gym.make(ENV_ID, observation="raw", noise_scale=0.0, camera={"mount": (0, 0, -1.5)})
    env.reset(seed=0, options={"state": [*pose, 0.0, 0.0, 0.0]})
    env.step(np.zeros(4, np.float32))
    pk = env.unwrapped.packet
    assert pk["camera_valid"] == 1
    np.testing.assert_array_equal(pk["camera"], env.unwrapped.state[:3])  # the robot's pose
    env.close()


def test_the_noise_distance_is_the_cameras() -> None:
    """A camera 10 in forward, 20 in from the image: the fix's spread is that of 10 in."""
    facing = [60.0, 10.0, -math.pi / 2, 0.0, 0.0, 0.0]  # 30 in above the bottom image

    def spread(mount: tuple[float, float, float]) -> float:
        env = gym.make(ENV_ID, observation="raw", camera={"mount": mount, "fov_deg": 120.0})
        env.reset(seed=3, options={"state": facing})
        err = []
        for _ in range(400):
            env.step(np.zeros(4, np.float32))
            pk, st = env.unwrapped.packet, env.unwrapped.state
            if pk["camera_valid"]:
                err.append(pk["camera"][0] - st[0])
        env.close()
        return float(np.std(err))

    near, centre = spread((20.0, 0.0, 0.0)), spread((0.0, 0.0, 0.0))
    assert near == pytest.approx(math.sqrt(0.001 * 10.0**2 + 0.001), rel=0.15)
    assert centre == pytest.approx(math.sqrt(0.001 * 30.0**2 + 0.001), rel=0.15)


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_the_filters_camera_rows_use_the_mount(kind: str) -> None:
    """The same packet and estimate: the camera rows' R differs by eq. 32 at the two
    distances, so S's camera diagonal does by exactly that."""
    pk = np.zeros(1, dtype=PACKET_DTYPE)
    pk["time"], pk["camera"], pk["camera_valid"], pk["image"] = 0.01, (60.0, 10.0, 0.0), 1, 0
    out = {}
    for mount in ((0.0, 0.0, 0.0), (0.0, -20.0, 0.0)):
        cfg = EnvConfig(camera=Camera(mount=mount))
        est = CoreEstimator(cfg, 1, kind=kind)
        est.reset(np.array([0]), np.array([[60.0, 10.0, 0.0, 0, 0, 0]]), est.initial_covariance(1))
        est.step(pk)
        image = cfg.field.images_array[0]
        centre = ((image[0] + image[2]) / 2, (image[1] + image[3]) / 2)
        out[mount] = (est.ekf["innovation_cov"][0, 0, 0], centre)
    (s0, c), (s1, _) = out[(0.0, 0.0, 0.0)], out[(0.0, -20.0, 0.0)]
    d0 = math.hypot(60.0 - c[0], 10.0 - c[1])
    d1 = math.hypot(60.0 - c[0], -10.0 - c[1])
    assert s0 - s1 == pytest.approx(0.001 * (d0**2 - d1**2), rel=1e-6)


@pytest.mark.parametrize(
    ("mount", "match"),
    [
        ((0.0, 0.0), r"Camera\.mount must be \(forward in, left in, yaw rad\)"),
        ((40.0, 0.0, 0.0), r"Camera\.mount\[0\] must be in \[-36, 36\] in"),
        ((0.0, math.nan, 0.0), r"Camera\.mount\[1\] must be finite"),
        ((0.0, 0.0, 4.0), r"Camera\.mount\[2\] must be in \[-3\.14159, 3\.14159\] rad"),
    ],
)
def test_a_bad_mount_is_refused_by_name(mount: Any, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Camera(mount=mount)
