"""Sensors: the FOV-gated camera selection and the noise-free encoder / camera readings."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.config import Camera, EnvConfig, RobotGeometry, Timing
from ftc_gym.core import CoreModel
from ftc_gym.env import FTCMecanumEnv
from ftc_gym.kinematics import encoder_matrix
from ftc_gym.noise import STREAM_CAMERA, _unit, draw_normals, next_outputs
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


def test_fov_reaches_the_camera() -> None:
    # facing +y from (60, 40): the top image (55..65, 100) spans +-4.8 degrees
    start = [60.0, 40.0, math.pi / 2 + math.radians(20), 0, 0, 0]
    narrow = FTCMecanumEnv(camera=Camera(fov_deg=30), noise_scale=0)
    wide = FTCMecanumEnv(camera=Camera(fov_deg=60), noise_scale=0)
    assert not narrow.reset(seed=0, options={"state": start})[1]["camera_visible"]
    assert wide.reset(seed=0, options={"state": start})[1]["camera_visible"]


# -- camera frame dropout (Camera.dropout): a frame that would deliver a reading is lost
# with that probability, decided by one uniform from the robot's camera stream drawn after
# the frame's three camera normals; with 0 nothing is drawn (the goldens hold that).
ENV_ID = "FTCMecanum-v0"


#: (60, -10) facing down: the bottom image (55, -20)-(65, -20) is in view, 10 in away, at
#: bearings +-26.6 degrees; at rest with zero actions, with a FOV_DEG camera, the process
#: noise's drift of the heading keeps it in view nearly all of a 15 s episode.
FACING_IMAGE = [60.0, -10.0, 1.5 * math.pi, 0.0, 0.0, 0.0]


FOV_DEG = 160.0


ZERO = np.zeros(4, dtype=np.float32)


CAM = slice(4 * STREAM_CAMERA, 4 * STREAM_CAMERA + 4)


def run(dropout: float, seed: int = 0, steps: int | None = None, **kw: Any) -> dict[str, Any]:
    """An episode of the raw env at rest facing an image: per step (the reset's included)
    the observation, the image truly in view, the true state and the packet."""
    camera = Camera(fov_deg=FOV_DEG, dropout=dropout)
    env = gym.make(ENV_ID, observation="raw", camera=camera, **kw)
    obs, info = env.reset(seed=seed, options={"state": FACING_IMAGE})
    rows: dict[str, list[Any]] = {"obs": [], "image": [], "state": [], "packet": []}
    done, k = False, 0
    while not done and (steps is None or k < steps):
        rows["obs"].append(obs)
        rows["image"].append(info["camera_image"])
        rows["state"].append(env.unwrapped.state)
        rows["packet"].append(env.unwrapped.packet)
        obs, _, term, trunc, info = env.step(ZERO)
        done, k = term or trunc, k + 1
    env.close()
    return {key: np.array(v) for key, v in rows.items()}


@pytest.mark.parametrize("bad", [-0.1, 1.0, 1.5, math.nan, math.inf, "0.5", None, True])
def test_dropout_outside_0_1_is_refused(bad: Any) -> None:
    with pytest.raises(ValueError, match=r"Camera\.dropout"):
        Camera(dropout=bad)


def test_dropout_range_is_in_the_message() -> None:
    with pytest.raises(ValueError, match=r"Camera\.dropout must be in \[0, 1\), got 1\.0"):
        Camera(dropout=1.0)


def test_dropout_is_packed_and_reaches_make_as_a_dict() -> None:
    assert Camera().dropout == 0.0 and Camera(dropout=0).dropout == 0.0
    assert isinstance(Camera(dropout=0).dropout, float)
    c = CoreModel.from_config(EnvConfig(camera=Camera(dropout=0.3)))
    assert c.params["camera_dropout"] == 0.3
    assert CoreModel.from_config(EnvConfig()).params["camera_dropout"] == 0.0
    env = gym.make(ENV_ID, camera={"dropout": 0.3})
    assert env.unwrapped.config.camera.dropout == 0.3
    assert env.unwrapped.sim.model.params["camera_dropout"] == 0.3
    env.reset(seed=0)
    env.step(env.action_space.sample())
    spec = gym.envs.registration.EnvSpec.from_json(env.spec.to_json())  # JSON round trip
    again = gym.make(spec)
    assert again.unwrapped.config.camera.dropout == 0.3
    env.close()
    again.close()
    with pytest.raises(ValueError, match=r"Camera\.dropout"):
        gym.make(ENV_ID, camera={"dropout": 1.0})


def test_dropout_loses_about_that_fraction_of_the_frames_in_view() -> None:
    for dropout, seed in ((0.0, 0), (0.5, 0), (0.5, 1), (0.2, 2), (0.999, 0)):
        r = run(dropout, seed)
        seen = r["image"] >= 0
        valid = r["obs"][:, 6] == 1.0
        n = int(seen.sum())
        assert n > 1400, (dropout, seed, n)  # an image is in view nearly all the episode
        assert not np.any(valid & ~seen)  # no reading without an image in view
        kept = int(valid[seen].sum())
        if dropout == 0.0:
            assert kept == n
            continue
        p = 1.0 - dropout
        se = math.sqrt(p * (1.0 - p) / n)
        assert abs(kept / n - p) <= 4 * se + 1.0 / n, (dropout, seed, kept, n)
        if dropout > 0.99:
            assert kept <= 10
        else:  # losses are spread over the episode, not one block
            lost = seen & ~valid
            assert lost[: n // 2].any() and lost[n // 2 :].any()


def test_a_dropped_frame_is_a_frame_without_an_image_and_info_keeps_the_truth() -> None:
    r = run(0.5, seed=3)
    pk = r["packet"]
    dropped = (r["image"] >= 0) & (pk["camera_valid"] == 0)
    assert 500 < dropped.sum() < 1000
    # the packet says no image; info["camera_image"] (r["image"]) keeps the one in view
    np.testing.assert_array_equal(pk["image"][dropped], -1)
    delivered = pk["camera_valid"] == 1
    np.testing.assert_array_equal(pk["image"][delivered], r["image"][delivered])
    np.testing.assert_array_equal(pk["image"][r["image"] < 0], -1)
    np.testing.assert_array_equal(pk["camera"][dropped], 0.0)
    np.testing.assert_array_equal(pk["camera_time"][dropped], 0.0)
    np.testing.assert_array_equal(r["obs"][dropped, 3:7], 0.0)
    kept = pk["camera_valid"] == 1
    assert np.all(pk["camera_time"][kept] == pk["time"][kept])
    # a kept frame is a reading: the true position plus noise of sd ~0.32 in at 10 in
    assert np.all(np.abs(pk["camera"][kept, :2] - r["state"][kept, :2]) < 2.0)


def test_truth_and_encoders_do_not_depend_on_dropout() -> None:
    base = run(0.0, seed=5)
    for dropout in (0.5, 0.999):
        r = run(dropout, seed=5)
        assert np.array_equal(r["state"], base["state"])
        assert np.array_equal(r["image"], base["image"])
        assert np.array_equal(r["packet"]["encoders"], base["packet"]["encoders"])
        assert np.array_equal(r["obs"][:, :3], base["obs"][:, :3])


def test_dropout_draws_one_uniform_after_the_three_camera_normals() -> None:
    """The camera stream, replayed in Python (ftc_gym.noise): each frame draws three
    normals; a frame with an image in view then one 64-bit output, lost when its uniform
    is below ``dropout``; a frame without one, or with dropout 0, draws nothing more."""
    for dropout in (0.0, 0.4):
        env = gym.make(ENV_ID, observation="raw", camera=Camera(dropout=dropout))
        env.reset(seed=11, options={"state": FACING_IMAGE})
        sim = env.unwrapped.sim
        rng = np.random.default_rng(0)
        dropped = unseen = 0
        for k in range(400):
            st = sim.robots["rng"][0].reshape(-1).copy()
            o = CAM.start
            # turning sweeps the image in and out of view
            a = np.float32([-1, 1, -1, 1]) * np.float32(0.3 if k % 80 < 40 else -0.3)
            obs, _, term, trunc, info = env.step(a + rng.uniform(-0.05, 0.05, 4).astype("f"))
            assert not (term or trunc)
            draw_normals(st, o, 3)
            valid = obs[6] == 1.0
            if info["camera_image"] >= 0 and dropout > 0:
                u = _unit(next_outputs(st, o, 1)[0])
                assert valid == (u >= dropout), k
                dropped += not valid
            else:
                assert valid == (info["camera_image"] >= 0), k
                unseen += info["camera_image"] < 0
            assert np.array_equal(sim.robots["rng"][0].reshape(-1)[CAM], st[CAM]), k
        assert unseen > 20
        assert dropped > 20 or dropout == 0.0
        env.close()


def test_report_always_drops_any_frame() -> None:
    kw = {"noise_scale": 1.0}
    env = gym.make(ENV_ID, observation="raw", camera=Camera(report="always", dropout=0.5), **kw)
    obs, info = env.reset(seed=2)
    rng = np.random.default_rng(1)
    valid, unseen_valid, n = 0, 0, 600
    for _ in range(n):
        assert obs[6] in (0.0, 1.0)
        if obs[6] == 0.0:
            np.testing.assert_array_equal(obs[3:6], 0.0)
        valid += obs[6] == 1.0
        unseen_valid += obs[6] == 1.0 and info["camera_image"] < 0
        obs, _, term, trunc, info = env.step(rng.uniform(-0.3, 0.3, 4).astype(np.float32))
        assert not (term or trunc)
    assert abs(valid / n - 0.5) <= 4 * math.sqrt(0.25 / n)
    assert unseen_valid > 0  # the reference camera's readings without an image are kept too
    env.close()


def test_reproducible_under_a_seed() -> None:
    a, b = run(0.5, seed=8, steps=300), run(0.5, seed=8, steps=300)
    for key in a:
        assert np.array_equal(a[key], b[key]), key
    c = run(0.5, seed=9, steps=300)
    assert not np.array_equal(a["obs"][:, 6], c["obs"][:, 6])


def test_the_filter_fuses_only_the_frames_kept() -> None:
    env = gym.make(ENV_ID, camera=Camera(fov_deg=FOV_DEG, dropout=0.5))  # the EKF, camera
    env.reset(seed=4, options={"state": FACING_IMAGE})
    fused = valid = 0
    for _ in range(300):
        _, _, term, trunc, info = env.step(ZERO)
        assert not (term or trunc)
        pk = env.unwrapped.packet
        assert info["camera_fused"] == bool(pk["camera_valid"])
        assert info["camera_image"] >= 0  # facing the image: always truly in view
        assert int(pk["image"]) == (info["camera_image"] if pk["camera_valid"] else -1)
        fused += info["camera_fused"]
        valid += int(pk["camera_valid"])
    assert 100 < fused == valid < 200
    env.close()


@pytest.mark.parametrize("observation", ["raw", "estimate"])
def test_vector_sub_env_i_equals_the_single_env_seeded_s_plus_i(observation: str) -> None:
    n, seed = 3, 21
    camera = Camera(fov_deg=FOV_DEG, dropout=0.5)
    kw = {"observation": observation, "camera": camera, "timing": Timing(episode_time=3.0)}
    venv = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    envs = [gym.make(ENV_ID, **kw) for _ in range(n)]
    vo, vinfo = venv.reset(seed=seed, options={"state": FACING_IMAGE})
    outs = [e.reset(seed=seed + i, options={"state": FACING_IMAGE}) for i, e in enumerate(envs)]
    rng = np.random.default_rng(6)
    dropped = 0
    for k in range(250):
        for i, (o, info) in enumerate(outs):
            assert np.array_equal(vo[i], o), (k, i)
            assert vinfo["camera_image"][i] == info["camera_image"], (k, i)
            assert np.array_equal(vinfo["state"][i], info["state"]), (k, i)
            if observation == "estimate" and k > 0:
                assert vinfo["camera_fused"][i] == info["camera_fused"], (k, i)
                assert np.array_equal(vinfo["estimate"][i], info["estimate"]), (k, i)
            pk = envs[i].unwrapped.packet
            dropped += info["camera_image"] >= 0 and not pk["camera_valid"]
        a = rng.uniform(-0.1, 0.1, (n, 4)).astype(np.float32)
        vo, _, vt, vtr, vinfo = venv.step(a)
        outs = []
        for i, e in enumerate(envs):
            o, _, t, tr, info = e.step(a[i])
            assert vt[i] == t and vtr[i] == tr and not (t or tr), (k, i)
            outs.append((o, info))
    assert dropped > 100
    venv.close()
    for e in envs:
        e.close()
