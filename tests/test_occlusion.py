"""Obstacles hide what lies behind them (``Camera(occlusion=)``, sense.c's
``ftc_sight_blocked``): the line of sight from the camera to an image's or a tag's centre
through an obstacle's inside."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym import _ftc_core
from ftc_gym.apriltags import AprilTag
from ftc_gym.config import MAX_OBSTACLES, EnvConfig
from ftc_gym.core import CoreModel
from ftc_gym.field import CircleObstacle, Field, Image, RectObstacle

ENV_ID = "FTCMecanum-v0"
FACES_PLUS_X = (0.5, -0.5, -0.5, 0.5)
PATH = [(-60.0, -60.0), (-50.0, -60.0)]


def image_field(*obstacles: Any) -> Field:
    """One image on the bottom wall, centred at (0, -100)."""
    return Field(
        -100, 100, -100, 100, images=(Image((-5.0, -100.0), (5.0, -100.0)),), obstacles=obstacles
    )


def tag_field(*obstacles: Any) -> Field:
    tag = AprilTag(1, "T", 6.5, (-100.0, 0.0, 8.0), FACES_PLUS_X)
    return Field(-100, 100, -100, 100, tags=(tag,), obstacles=obstacles)


def visible(fld: Field, pose: tuple[float, float, float], **camera: Any) -> bool:
    env = gym.make(ENV_ID, observation="raw", field=fld, path=PATH, camera=camera)
    _, info = env.reset(seed=0, options={"state": [*pose, 0.0, 0.0, 0.0]})
    env.close()
    return bool(info["camera_visible"])


ABOVE_IMAGE = (0.0, -40.0, -math.pi / 2)  # 60 in above the image, facing it


@pytest.mark.parametrize(
    "obstacle",
    [RectObstacle(-3.0, 3.0, -75.0, -65.0), CircleObstacle((1.0, -70.0), 2.0)],
    ids=["rect", "circle"],
)
def test_an_image_behind_an_obstacle_is_hidden_with_occlusion_on(obstacle: Any) -> None:
    fld = image_field(obstacle)
    assert visible(image_field(), ABOVE_IMAGE, occlusion=True)
    assert not visible(fld, ABOVE_IMAGE, occlusion=True)
    # the paper's camera (and the default on a wall-picture field) sees through it
    assert visible(fld, ABOVE_IMAGE) and visible(fld, ABOVE_IMAGE, occlusion=False)


def test_a_sight_line_past_an_obstacle_or_along_its_edge_is_clear() -> None:
    beside = image_field(RectObstacle(2.0, 10.0, -75.0, -65.0))  # the line x = 0 misses it
    assert visible(beside, ABOVE_IMAGE, occlusion=True)
    edge = image_field(RectObstacle(0.0, 10.0, -75.0, -65.0))  # the line runs along x = 0
    assert visible(edge, ABOVE_IMAGE, occlusion=True)
    grazing = image_field(CircleObstacle((2.0, -70.0), 2.0))  # tangent to the line
    assert visible(grazing, ABOVE_IMAGE, occlusion=True)


def test_a_tag_behind_an_obstacle_is_hidden_by_default() -> None:
    pose = (-40.0, 0.0, math.pi)
    assert visible(tag_field(), pose)
    assert not visible(tag_field(RectObstacle(-80.0, -70.0, -1.0, 1.0)), pose)
    assert visible(tag_field(RectObstacle(-80.0, -70.0, -1.0, 1.0)), pose, occlusion=False)


def test_the_occlusion_test_on_random_lines_against_a_plain_statement() -> None:
    """ftc_sight_blocked through camera_select: an image hidden exactly when the segment
    from the camera to its centre passes through the rectangle's inside."""
    rect = RectObstacle(-20.0, 20.0, -10.0, 10.0)
    rng = np.random.default_rng(0)
    checked = hidden = 0
    for _ in range(400):
        cx, cy = rng.uniform(-60, 60, 2)
        if abs(cx) < 20 and abs(cy) < 10:
            continue
        ix, iy = rng.uniform(-60, 60, 2)
        fld = Field(
            -100, 100, -100, 100, images=(Image((ix - 0.5, iy), (ix + 0.5, iy)),), obstacles=(rect,)
        )
        c = CoreModel.from_config(
            EnvConfig(field=fld, path=PATH, camera={"occlusion": True, "fov_deg": 179.0})
        )
        heading = math.atan2(iy - cy, ix - cx)
        k, _ = _ftc_core.camera_select(c.params, c.images, cx, cy, heading)
        t = np.linspace(0.0, 1.0, 20001)
        x, y = cx + t * (ix - cx), cy + t * (iy - cy)
        inside = np.any((x > -20) & (x < 20) & (y > -10) & (y < 10))
        assert (k < 0) == inside, (cx, cy, ix, iy)
        checked += 1
        hidden += inside
    assert checked > 300 and 50 < hidden < checked - 50


def test_too_many_obstacles_or_a_bad_setting_is_refused() -> None:
    many = tuple(CircleObstacle((-90.0 + 10 * k, 90.0), 1.0) for k in range(MAX_OBSTACLES + 1))
    fld = Field(-100, 100, -100, 100, obstacles=many)
    with pytest.raises(ValueError, match=rf"Field\.obstacles: at most {MAX_OBSTACLES}"):
        EnvConfig(field=fld, path=PATH)
    with pytest.raises(ValueError, match=r"Camera\.occlusion must be None or a bool"):
        gym.make(ENV_ID, camera={"occlusion": "yes"})


def test_on_the_cycle_path_no_sighting_passes_through_an_obstacle() -> None:
    """Why the wall-picture fields keep occlusion off by default at no cost to realism on
    the paper's own path: with it on, the Freight Frenzy cycle path sees the same."""
    from ftc_gym.agents.pure_pursuit import PurePursuit

    seen = {}
    for occ in (None, True):
        env = gym.make(ENV_ID, path="cycle", observation="truth", camera={"occlusion": occ})
        cfg = env.unwrapped.config
        pp = PurePursuit(cfg.path, geometry=cfg.geometry)
        obs, _ = env.reset(seed=3)
        vis, done = [], False
        while not done:
            obs, _, term, trunc, info = env.step(pp.predict(obs)[0])
            vis.append(info["camera_visible"])
            done = term or trunc
        seen[occ] = np.array(vis)
        env.close()
    assert seen[None].sum() > 1000
    np.testing.assert_array_equal(seen[None], seen[True])
