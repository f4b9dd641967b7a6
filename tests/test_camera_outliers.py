"""Wrong camera fixes (``Camera(outlier_rate=, outlier_size=)``, the sense layer): a
delivered fix is an outlier with that probability, decided by one uniform after the
frame's other draws, and is then offset by three more normals of the outlier's size."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.config import Camera
from ftc_gym.noise import STREAM_CAMERA, _unit, draw_normals, next_outputs

ENV_ID = "FTCMecanum-v0"
FACING_IMAGE = [60.0, -10.0, 1.5 * math.pi, 0.0, 0.0, 0.0]
CAM = slice(4 * STREAM_CAMERA, 4 * STREAM_CAMERA + 4)


def at_rest(camera: Camera, seed: int, steps: int = 1400) -> dict[str, np.ndarray]:
    env = gym.make(ENV_ID, observation="raw", camera=camera)
    env.reset(seed=seed, options={"state": FACING_IMAGE})
    rows: dict[str, list[Any]] = {"packet": [], "state": [], "image": []}
    for _ in range(steps):
        _, _, term, trunc, info = env.step(np.zeros(4, np.float32))
        assert not (term or trunc)
        rows["packet"].append(env.unwrapped.packet)
        rows["state"].append(env.unwrapped.state)
        rows["image"].append(info["camera_image"])
    env.close()
    return {k: np.array(v) for k, v in rows.items()}


def test_the_outlier_draws_follow_the_frames_other_draws() -> None:
    """The camera stream replayed in Python: three normals, the dropout's uniform (with
    dropout), then the outlier's uniform for a delivered frame and, for an outlier, three
    more normals."""
    for dropout in (0.0, 0.3):
        cam = Camera(fov_deg=160.0, dropout=dropout, outlier_rate=0.2)
        env = gym.make(ENV_ID, observation="raw", camera=cam)
        env.reset(seed=4, options={"state": FACING_IMAGE})
        sim = env.unwrapped.sim
        outliers = kept = 0
        for k in range(600):
            st = sim.robots["rng"][0].reshape(-1).copy()
            o = CAM.start
            obs, _, _, _, info = env.step(np.zeros(4, np.float32))
            draw_normals(st, o, 3)
            seen = info["camera_image"] >= 0
            delivered = seen
            if seen and dropout > 0:
                delivered = _unit(next_outputs(st, o, 1)[0]) >= dropout
            assert (obs[6] == 1.0) == delivered, k
            if delivered:
                kept += 1
                if _unit(next_outputs(st, o, 1)[0]) < 0.2:
                    draw_normals(st, o, 3)
                    outliers += 1
                    err = env.unwrapped.packet["camera"][:2] - env.unwrapped.state[:2]
                    assert np.hypot(*err) > 0.2, k  # far more than the 0.32 in noise, mostly
            assert np.array_equal(sim.robots["rng"][0].reshape(-1)[CAM], st[CAM]), k
        assert kept > 300 and 0.1 < outliers / kept < 0.3
        env.close()


@pytest.mark.parametrize(("rate", "seed"), [(0.05, 0), (0.2, 1), (1.0, 2)])
def test_the_share_of_wild_fixes_matches_the_rate(rate: float, seed: int) -> None:
    r = at_rest(Camera(fov_deg=160.0, outlier_rate=rate, outlier_size=(24.0, 0.5)), seed)
    pk = r["packet"]
    valid = pk["camera_valid"] == 1
    err = np.hypot(*(pk["camera"][valid, :2] - r["state"][valid, :2]).T)
    n = int(valid.sum())
    assert n > 1300
    wild = err > 3.0  # normal noise: sd 0.32 in at 10 in; an outlier's: 24 in per axis
    # an outlier lands within 3 in with probability 1 - exp(-9 / (2 * 24^2)) = 0.8 %
    p = rate * math.exp(-9.0 / (2 * 24.0**2))
    assert abs(wild.mean() - p) <= 4 * math.sqrt(p * (1 - p) / n) + 1.0 / n
    if rate < 1.0:
        assert np.median(err) < 0.6


def test_outliers_change_neither_truth_encoders_nor_what_is_in_view() -> None:
    base = at_rest(Camera(fov_deg=160.0), 7, 300)
    wild = at_rest(Camera(fov_deg=160.0, outlier_rate=0.5), 7, 300)
    np.testing.assert_array_equal(wild["state"], base["state"])
    np.testing.assert_array_equal(wild["image"], base["image"])
    np.testing.assert_array_equal(wild["packet"]["encoders"], base["packet"]["encoders"])
    np.testing.assert_array_equal(wild["packet"]["camera_valid"], base["packet"]["camera_valid"])


def test_the_heading_offset_follows_its_size() -> None:
    r = at_rest(Camera(fov_deg=160.0, outlier_rate=1.0, outlier_size=(0.0, 0.5)), 3)
    pk = r["packet"]
    valid = pk["camera_valid"] == 1
    dth = np.remainder(pk["camera"][valid, 2] - r["state"][valid, 2] + math.pi, 2 * math.pi)
    dth -= math.pi
    noise = math.sqrt(0.001 * 10.0**2 + 0.001)  # eq. 32 at 10 in: the heading's sd too
    assert np.std(dth) == pytest.approx(math.hypot(0.5, noise), rel=0.08)
    assert np.abs(pk["camera"][valid, :2] - r["state"][valid, :2]).max() < 2.0


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"outlier_rate": 1.5}, r"Camera\.outlier_rate must be in \[0, 1\], got 1\.5"),
        ({"outlier_rate": "5%"}, r"Camera\.outlier_rate must be a real number in \[0, 1\]"),
        (
            {"outlier_size": (24.0,)},
            r"Camera\.outlier_size must be \(position sd in, heading sd rad\)",
        ),
        ({"outlier_size": (-1.0, 0.5)}, r"Camera\.outlier_size\[0\] must be in \[0, 1000\] in"),
        ({"outlier_size": (1.0, 20.0)}, r"Camera\.outlier_size\[1\] must be in \[0, 10\] rad"),
    ],
)
def test_bad_outlier_settings_name_the_parameter_range_and_unit(
    kw: dict[str, Any], match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        Camera(**kw)


def test_outlier_settings_are_packed() -> None:
    env = gym.make(ENV_ID, camera={"outlier_rate": 0.05, "outlier_size": [12, 0.25]})
    p = env.unwrapped.sim.model.params
    assert p["camera_outlier"] == 0.05
    assert (p["outlier_position"], p["outlier_heading"]) == (12.0, 0.25)
    assert env.unwrapped.sim.robots["camera_outlier"][0] == 0.0  # set at the reset
    env.reset(seed=0)
    assert env.unwrapped.sim.robots["camera_outlier"][0] == 0.05
    env.close()
