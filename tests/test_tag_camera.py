"""The AprilTag camera (sense.c's ``tags_seen``, ``Camera``'s tag settings): which tags
it sees at the edges of each limit, the noise of a fix, and the AprilTag field presets."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.agents.pure_pursuit import PurePursuit
from ftc_gym.apriltags import AprilTag
from ftc_gym.config import Camera, EnvConfig
from ftc_gym.core import PACKET_DTYPE, landmarks
from ftc_gym.estimation.builtin import CoreEstimator
from ftc_gym.field import Field

ENV_ID = "FTCMecanum-v0"
FACES_PLUS_X = (0.5, -0.5, -0.5, 0.5)  # the SDK's audience-wall tags: the face along +X
EPS = 1e-6


def one_tag_field(z: float = 8.0, size: float = 4.0, y: float = 0.0) -> Field:
    tag = AprilTag(1, "T", size, (-90.0, y, z), FACES_PLUS_X)
    return Field(xmin=-100, xmax=100, ymin=-100, ymax=100, tags=(tag,), name="one")


def seen(pose: tuple[float, float, float], fld: Field, **camera: Any) -> bool:
    env = gym.make(
        ENV_ID,
        observation="raw",
        field=fld,
        path=[(0.0, 0.0), (10.0, 0.0)],
        camera=camera,
    )
    _, info = env.reset(seed=0, options={"state": [*pose, 0.0, 0.0, 0.0]})
    env.close()
    return bool(info["camera_visible"])


def test_the_horizontal_field_of_view_takes_both_edges() -> None:
    """Facing -X from 40 in in front of a 4 in tag: the far edge's bearing decides."""
    fld, half = one_tag_field(), math.radians(35.0)
    # the far edge (y = +2) at exactly the half field of view: y0 = 2 - 40 tan(35 deg)
    y0 = 2.0 - 40.0 * math.tan(half)
    assert seen((-50.0, y0 + 1e-3, math.pi), fld)
    assert not seen((-50.0, y0 - 1e-3, math.pi), fld)
    # the near edge does not matter, the far one does: the tag's centre is well inside
    assert abs(math.atan2(0.0 - (y0 - 1e-3), -40.0) - math.pi) < half


def test_the_vertical_field_of_view_and_the_cameras_height_and_pitch() -> None:
    """A tag 60 in away: its top edge at the half vertical field of view (21 deg)."""
    half = math.radians(21.0)
    top = 60.0 * math.tan(half)  # the top edge's height above the camera at the limit
    for pitch in (0.0, 0.2):
        z = 8.0 + 60.0 * math.tan(half + pitch) - 2.0  # centre 2 in below the top edge
        assert seen((-30.0, 0.0, math.pi), one_tag_field(z=z - 1e-3), pitch=pitch)
        assert not seen((-30.0, 0.0, math.pi), one_tag_field(z=z + 1e-3), pitch=pitch)
    assert top > 2.0
    # a camera mounted higher sees a tag the lower one does not
    z = 8.0 + 60.0 * math.tan(half) - 2.0 + 3.0
    assert not seen((-30.0, 0.0, math.pi), one_tag_field(z=z))
    assert seen((-30.0, 0.0, math.pi), one_tag_field(z=z), height=11.0)


def test_the_range_grows_with_the_tag_size() -> None:
    for size in (2.0, 4.0, 6.5):
        d = 24.0 * size  # tag_range 24 in per in of size, the tag at camera height
        assert seen((-90.0 + d - 1e-3, 0.0, math.pi), one_tag_field(size=size))
        assert not seen((-90.0 + d + 1e-3, 0.0, math.pi), one_tag_field(size=size))
    assert seen((-90.0 + 100.0, 0.0, math.pi), one_tag_field(size=2.0), tag_range=51.0)


@pytest.mark.parametrize("limit", [60.0, 45.0])
def test_a_tag_is_seen_up_to_its_largest_viewing_angle(limit: float) -> None:
    """The camera 40 in from the tag at an angle a from its normal, facing it."""
    for a, expect in ((limit - 0.01, True), (limit + 0.01, False)):
        r = math.radians(a)
        x, y = -90.0 + 40.0 * math.cos(r), 40.0 * math.sin(r)
        heading = math.atan2(-y, -90.0 - x)
        got = seen((x, y, heading), one_tag_field(), fov_deg=120.0, max_view_angle_deg=limit)
        assert got == expect, a


def test_a_tag_behind_the_camera_or_seen_from_behind_is_not_seen() -> None:
    fld = one_tag_field()
    assert seen((-50.0, 0.0, math.pi), fld)
    assert not seen((-50.0, 0.0, 0.0), fld)  # facing away
    behind = Field(
        -100, 100, -100, 100, tags=(AprilTag(1, "T", 4.0, (50.0, 0.0, 8.0), FACES_PLUS_X),)
    )
    assert not seen((0.0, 0.0, 0.0), behind)  # in front of the camera, its back to it


def fixes(fld: Field, pose: tuple[float, float, float], steps: int = 1500, **camera: Any) -> dict:
    env = gym.make(
        ENV_ID, observation="raw", field=fld, path=[(0.0, 0.0), (10.0, 0.0)], camera=camera
    )
    env.reset(seed=1, options={"state": [*pose, 0.0, 0.0, 0.0]})
    err, sd = [], []
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(np.zeros(4, np.float32))
        if term or trunc:
            break
        pk, st = env.unwrapped.packet, env.unwrapped.state
        if pk["camera_valid"]:
            d = pk["camera"] - st[:3]
            d[2] = math.remainder(d[2], 2 * math.pi)
            err.append(d)
            sd.append(pk["camera_sd"].copy())
    env.close()
    return {"err": np.array(err), "sd": np.array(sd)}


def test_a_fix_reports_its_sds_and_its_errors_follow_them() -> None:
    """Face on, 50 in away: sd = (1 in, 0.02 rad) (1 + (50 / 215.6)^2); the heading's is
    its own, and the fix's spread matches the reported sds."""
    r = fixes(one_tag_field(), (-40.0, 0.0, math.pi), tag_noise=(1.0, 0.02))
    g = 1.0 + (50.0 / 215.6) ** 2
    np.testing.assert_allclose(r["sd"][0], [g, g, 0.02 * g], rtol=1e-4)  # (it drifts a little)
    assert len(r["err"]) > 1000
    np.testing.assert_allclose(r["err"].std(axis=0), r["sd"][0], rtol=0.1)
    a = math.radians(59.0)
    x, y = -90.0 + 40.0 * math.cos(a), 40.0 * math.sin(a)
    oblique = fixes(one_tag_field(), (x, y, math.atan2(-y, -90.0 - x)), fov_deg=120.0, steps=5)
    g = (1.0 + (40.0 / 215.6) ** 2) / math.cos(a)
    assert oblique["sd"][0][0] == pytest.approx(g, rel=1e-3)


def test_two_tags_in_view_give_one_fix_with_their_combined_noise() -> None:
    one = fixes(one_tag_field(size=4.0), (-40.0, 0.0, math.pi), steps=5)
    tags = (
        AprilTag(1, "A", 4.0, (-90.0, 6.0, 8.0), FACES_PLUS_X),
        AprilTag(2, "B", 4.0, (-90.0, -6.0, 8.0), FACES_PLUS_X),
    )
    two = fixes(Field(-100, 100, -100, 100, tags=tags), (-40.0, 0.0, math.pi), steps=5)
    d = math.hypot(50.0, 6.0)
    g = (1.0 + (d / 215.6) ** 2) / (50.0 / d)
    np.testing.assert_allclose(two["sd"][0][0], g / math.sqrt(2), rtol=1e-4)
    assert two["sd"][0][0] < one["sd"][0][0] * 0.75


def test_the_filter_uses_the_fixs_reported_sds() -> None:
    cfg = EnvConfig(field=one_tag_field(), path=[(0.0, 0.0), (10.0, 0.0)])
    pk = np.zeros(1, dtype=PACKET_DTYPE)
    pk["time"], pk["camera"], pk["camera_valid"], pk["image"] = 0.01, (-40.0, 0.0, 3.1), 1, 0
    pk["camera_sd"] = (0.5, 0.5, 0.01)
    for kind in ("ekf", "ukf"):
        est = CoreEstimator(cfg, 1, kind=kind)
        est.reset(np.array([0]), np.array([[-40.0, 0.0, 3.1, 0, 0, 0]]), est.initial_covariance(1))
        before = est.ekf["cov"][0].copy()
        est.step(pk)
        s = np.diag(est.ekf["innovation_cov"][0])[:3]
        # S = P_pose (predicted: P + Q of one step) + R; R's camera rows the sds squared
        assert s[2] - s[0] == pytest.approx(
            0.01**2 - 0.5**2 + (before[2, 2] - before[0, 0]), abs=1e-6
        )


@pytest.mark.parametrize("season", ["decode", "into_the_deep", "centerstage"])
def test_each_season_is_a_field_and_a_path_the_camera_localizes_on(season: str) -> None:
    env = gym.make(ENV_ID, field=season, observation="truth")
    cfg = env.unwrapped.config
    assert cfg.path.name == season and cfg.field.name == season
    assert cfg.timing.episode_time == 30.0
    pp = PurePursuit(cfg.path, geometry=cfg.geometry)
    obs, info = env.reset(seed=0)
    done, n_fix = False, 0
    while not done:
        obs, _, term, trunc, info = env.step(pp.predict(obs)[0])
        done = term or trunc
        n_fix += int(env.unwrapped.packet["camera_valid"])
    assert info["is_success"] and n_fix > 100
    assert info["localization"]["rmse_xy"] < 4.0
    env.close()


def test_decode_localizes_on_two_tags_and_the_wall_fields_keep_their_images() -> None:
    assert len(landmarks(gym.make(ENV_ID, field="decode").unwrapped.config.field)) == 2
    env = gym.make(ENV_ID, camera={"fov_deg": 160.0})
    p = env.unwrapped.sim.model.params
    assert p["tag_camera"] == 0 and p["n_images"] == 2
    env.reset(seed=0, options={"state": [60.0, -10.0, -math.pi / 2, 0, 0, 0]})
    env.step(np.zeros(4, np.float32))
    pk = env.unwrapped.packet
    assert pk["camera_valid"] == 1 and np.all(pk["camera_sd"] == 0.0)  # the paper's: none


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"vfov_deg": 0.0}, r"Camera\.vfov_deg must be in \(0, 180\] degrees"),
        ({"height": -1.0}, r"Camera\.height must be in \[0, 100\] in"),
        ({"pitch": 2.0}, r"Camera\.pitch must be in \[-1\.5708, 1\.5708\] rad"),
        ({"tag_range": 0.0}, r"Camera\.tag_range must be in \(0, 10000\] in per in"),
        ({"max_view_angle_deg": 95.0}, r"Camera\.max_view_angle_deg must be in \(0, 90\]"),
        ({"tag_noise": (0.0, 0.1)}, r"Camera\.tag_noise\[0\] must be in \(0, 1000\] in"),
        ({"tag_noise_distance": -5.0}, r"Camera\.tag_noise_distance must be in \(0, "),
    ],
)
def test_bad_tag_camera_settings_name_the_parameter(kw: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Camera(**kw)
