"""The camera's timing (the sense layer): at its own frame rate (``Camera(rate=Hz)``,
``ftc_camera_due``) frame k is taken at the truth step nearest k / rate, seen from the
truth of that step; with ``Camera(latency=s)`` it arrives that much later, in the first
packet at or after its arrival, its ``camera_time`` the capture."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.config import MAX_LATENCY_PERIODS, Camera, EnvConfig, Timing
from ftc_gym.core import ROBOT_DTYPE

ENV_ID = "FTCMecanum-v0"

#: At rest facing the bottom image from 10 in with a wide camera: an image is in view
#: nearly all the episode (as in tests/test_sensors.py).
FACING_IMAGE = [60.0, -10.0, 1.5 * math.pi, 0.0, 0.0, 0.0]
WIDE = 160.0


def episode(
    camera: Camera, seed: int, steps: int, *, state: list[float] | None = None, **kw: Any
) -> dict[str, np.ndarray]:
    """Per control step (the reset's included): true state, packet, ``info`` camera
    truth and the observation, under random actions from a fixed generator."""
    env = gym.make(ENV_ID, camera=camera, **kw)
    options = None if state is None else {"state": state}
    obs, info = env.reset(seed=seed, options=options)
    rng = np.random.default_rng(seed + 100)
    rows: dict[str, list[Any]] = {k: [] for k in ("state", "packet", "image", "seen", "obs")}
    for k in range(steps + 1):
        rows["state"].append(env.unwrapped.state)
        rows["packet"].append(env.unwrapped.packet)
        rows["image"].append(info["camera_image"])
        rows["seen"].append(info["camera_visible"])
        rows["obs"].append(obs)
        if k == steps:
            break
        a = rng.uniform(-0.3, 0.3, 4).astype(np.float32) if state is None else np.zeros(4, "f")
        obs, _, term, trunc, info = env.step(a)
        assert not term and (not trunc or k == steps - 1)
    env.close()
    return {k: np.array(v) for k, v in rows.items()}


def same_rows(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    for key in a:
        assert a[key].tobytes() == b[key].tobytes(), key


@pytest.mark.parametrize("dropout", [0.0, 0.5])
@pytest.mark.parametrize("kw", [{}, {"observation": "raw"}], ids=["ekf", "raw"])
def test_frames_on_the_control_steps_ends_are_the_papers_camera(
    dropout: float, kw: dict[str, Any]
) -> None:
    """100 Hz at the 10 ms period: every frame is captured at a control step's last truth
    step, so each packet, observation and info entry equals the paper's camera's."""
    base = episode(Camera(dropout=dropout), 3, 400, **kw)
    timed = episode(Camera(dropout=dropout, rate=100.0), 3, 400, **kw)
    same_rows(base, timed)
    assert base["packet"]["camera_valid"].sum() > 100


def test_truth_and_encoders_do_not_depend_on_the_rate() -> None:
    base = episode(Camera(), 5, 300)
    for rate in (7.0, 30.0, 1000.0):
        r = episode(Camera(rate=rate), 5, 300, observation="truth")
        np.testing.assert_array_equal(r["state"], base["state"])
        np.testing.assert_array_equal(r["packet"]["encoders"], base["packet"]["encoders"])
        np.testing.assert_array_equal(r["image"], base["image"])


def capture_ticks(rate: float, r: dict[str, np.ndarray]) -> np.ndarray:
    pk = r["packet"]
    valid = pk["camera_valid"] == 1
    return np.rint(pk["camera_time"][valid] * 1000.0).astype(np.int64)


@pytest.mark.parametrize("rate", [30.0, 50.0, 120.0, 7.5])
def test_frame_k_is_captured_at_the_truth_step_nearest_k_over_rate(rate: float) -> None:
    steps = 1500  # 15 s
    r = episode(Camera(fov_deg=WIDE, rate=rate), 0, steps, state=FACING_IMAGE)
    ticks = capture_ticks(rate, r)
    seen = r["packet"]["camera_valid"] == 1
    t = np.rint(r["packet"]["time"][seen] * 1000.0).astype(np.int64)
    every = np.rint(np.arange(int(steps * 10 * rate / 1000.0) + 2) * 1000.0 / rate)
    every = every[every <= steps * 10].astype(np.int64)
    # a packet carries the last frame captured in its control step, (t - 10 ms, t]
    step_of = -(-every // 10)
    last = every[np.r_[step_of[1:] != step_of[:-1], True]]
    assert np.isin(ticks, last).all()
    assert np.all((ticks <= t) & (ticks > t - 10))
    assert len(ticks) >= 0.9 * len(last)  # the few out of view (the heading drifts) are not
    k = np.rint(ticks * rate / 1000.0).astype(np.int64)
    gaps = np.diff(ticks)[np.diff(k) == 1]
    assert len(gaps) > 0.8 * len(ticks) or rate > 100.0
    assert set(gaps.tolist()) <= {math.floor(1000.0 / rate), math.ceil(1000.0 / rate)}


def test_30_hz_gives_frames_33_or_34_ms_apart_and_30_fixes_a_second() -> None:
    r = episode(Camera(fov_deg=WIDE, rate=30.0), 1, 1500, state=FACING_IMAGE)
    ticks = capture_ticks(30.0, r)
    gaps = np.diff(ticks)
    assert set(gaps[gaps < 40].tolist()) == {33, 34}
    assert len(ticks) / 15.0 == pytest.approx(30.0, abs=1.5)


def test_the_fix_is_the_true_pose_at_its_capture() -> None:
    """Noise off: the fix of a 10 ms step equals the true pose of its capture's truth
    step, which a 1 ms control period (holding each action for ten steps) shows."""
    rate, steps = 30.0, 200
    env = gym.make(ENV_ID, camera=Camera(rate=rate), noise_scale=0.0, observation="raw")
    fine = gym.make(
        ENV_ID,
        camera=Camera(rate=rate),
        noise_scale=0.0,
        observation="raw",
        timing=Timing(control_period=0.001),
    )
    env.reset(seed=2)
    fine.reset(seed=2)
    truth = {0: fine.unwrapped.state}
    rng = np.random.default_rng(0)
    checked = mid = 0
    for k in range(steps):
        a = rng.uniform(-0.5, 0.5, 4).astype(np.float32)
        env.step(a)
        for j in range(10):
            fine.step(a)
            truth[10 * k + j + 1] = fine.unwrapped.state
        pk = env.unwrapped.packet
        if pk["camera_valid"] != 1:
            continue
        tick = int(round(float(pk["camera_time"]) * 1000.0))
        true = truth[tick]
        np.testing.assert_array_equal(pk["camera"][:2], true[:2])
        assert pk["camera"][2] == pytest.approx(math.remainder(true[2], 2 * math.pi), abs=1e-12)
        checked += 1
        # 30 Hz: two frames in three are captured mid-step, off the step's end state
        at_end = np.array_equal(pk["camera"][:2], env.unwrapped.state[:2])
        assert at_end == (tick % 10 == 0), tick
        mid += tick % 10 != 0
    assert checked > 30 and mid > 0.5 * checked
    env.close()
    fine.close()


def test_dropout_at_a_rate_loses_that_fraction_of_the_frames() -> None:
    rate, steps = 40.0, 1500
    base = episode(Camera(fov_deg=WIDE, rate=rate), 6, steps, state=FACING_IMAGE)
    r = episode(Camera(fov_deg=WIDE, rate=rate, dropout=0.3), 6, steps, state=FACING_IMAGE)
    n = int((base["packet"]["camera_valid"] == 1).sum())
    kept = int((r["packet"]["camera_valid"] == 1).sum())
    se = math.sqrt(0.7 * 0.3 / n)
    assert abs(kept / n - 0.7) <= 4 * se
    lost = (base["packet"]["camera_valid"] == 1) & (r["packet"]["camera_valid"] == 0)
    np.testing.assert_array_equal(r["packet"]["image"][lost], -1)
    assert np.all(r["image"][lost] >= 0)  # info keeps the image in view


def test_info_reports_the_image_in_view_at_the_steps_end() -> None:
    base = episode(Camera(), 8, 300)
    timed = episode(Camera(rate=30.0), 8, 300)
    np.testing.assert_array_equal(timed["image"], base["image"])
    np.testing.assert_array_equal(timed["seen"], base["seen"])
    pk = timed["packet"]
    np.testing.assert_array_equal(pk["image"][pk["camera_valid"] == 0], -1)
    steps_without = (pk["camera_valid"] == 0) & (timed["image"] >= 0)
    assert steps_without.sum() > 100  # 30 Hz: about two control steps in three


def test_1000_hz_fixes_every_control_step_at_its_end() -> None:
    r = episode(Camera(rate=1000.0, fov_deg=WIDE), 2, 200, state=FACING_IMAGE)
    pk = r["packet"]
    valid = pk["camera_valid"] == 1
    assert valid.sum() > 150
    np.testing.assert_array_equal(pk["camera_time"][valid], pk["time"][valid])


@pytest.mark.parametrize("bad", [0.0, -30.0, math.nan, math.inf, "30", True, 2e6])
def test_a_bad_rate_is_refused_naming_the_setting_and_unit(bad: Any) -> None:
    with pytest.raises(ValueError, match=r"Camera\.rate.*Hz"):
        Camera(rate=bad)


def test_a_rate_above_one_frame_per_truth_step_is_refused() -> None:
    with pytest.raises(ValueError, match=r"Camera\.rate must be in \(0, 1000\] Hz.*1001"):
        EnvConfig(camera=Camera(rate=1001.0))
    with pytest.raises(ValueError, match=r"Camera\.rate must be in \(0, 500\] Hz"):
        EnvConfig(camera=Camera(rate=600.0), timing=Timing(dt=0.002, control_period=0.01))
    with pytest.raises(ValueError, match=r"Camera\.rate"):
        gym.make(ENV_ID, camera={"rate": 2000.0})
    assert EnvConfig(camera=Camera(rate=1000.0)).camera.rate == 1000.0


def test_the_rate_is_packed_and_survives_the_specs_json() -> None:
    env = gym.make(ENV_ID, camera={"rate": 30})
    assert env.unwrapped.config.camera.rate == 30.0
    assert isinstance(env.unwrapped.config.camera.rate, float)
    assert env.unwrapped.sim.model.params["camera_rate"] == 30.0
    spec = gym.envs.registration.EnvSpec.from_json(env.spec.to_json())
    again = gym.make(spec)
    assert again.unwrapped.config.camera.rate == 30.0
    assert gym.make(ENV_ID).unwrapped.sim.model.params["camera_rate"] == 0.0
    env.close()
    again.close()


def test_episodes_repeat_under_a_seed_and_differ_across_seeds() -> None:
    a = episode(Camera(rate=30.0, dropout=0.4), 9, 200)
    b = episode(Camera(rate=30.0, dropout=0.4), 9, 200)
    same_rows(a, b)
    c = episode(Camera(rate=30.0, dropout=0.4), 10, 200)
    assert not np.array_equal(a["packet"]["camera"], c["packet"]["camera"])


# -- latency ----------------------------------------------------------------------------
def fixes_by_capture(r: dict[str, np.ndarray]) -> dict[int, tuple[int, np.ndarray, int]]:
    """capture tick -> (packet tick, fix, image) of every delivered fix."""
    pk = r["packet"]
    out = {}
    for row in pk[pk["camera_valid"] == 1]:
        c = int(round(float(row["camera_time"]) * 1000.0))
        out[c] = (int(round(float(row["time"]) * 1000.0)), row["camera"].copy(), int(row["image"]))
    return out


@pytest.mark.parametrize(("rate", "latency"), [(30.0, 0.06), (30.0, 0.001), (120.0, 0.1)])
def test_a_late_fix_is_the_same_frame_in_the_first_packet_after_its_arrival(
    rate: float, latency: float
) -> None:
    kw = {"state": FACING_IMAGE}
    now = episode(Camera(fov_deg=WIDE, rate=rate), 4, 600, **kw)
    late = episode(Camera(fov_deg=WIDE, rate=rate, latency=latency), 4, 600, **kw)
    lt = round(latency * 1000)
    a, b = fixes_by_capture(now), fixes_by_capture(late)
    assert len(b) > 0.9 * 600 * 10 * min(rate, 100.0) / 1000.0 - 2 * lt
    for c, (t, fix, image) in b.items():
        assert c + lt <= t < c + lt + 10, (c, t)  # the first packet at or after arrival
        if c in a:  # the frame itself: the same draws, from the truth at its capture
            np.testing.assert_array_equal(fix, a[c][1])
            assert image == a[c][2]
    # truth, encoders and what is in view do not wait for the camera
    np.testing.assert_array_equal(late["state"], now["state"])
    np.testing.assert_array_equal(late["image"], now["image"])
    if rate <= 100.0:  # one frame per control step at most: every frame arrives
        assert set(b) == {c for c in a if c + lt <= 6000}


def test_the_papers_camera_with_latency_is_its_fixes_three_packets_later() -> None:
    now = episode(Camera(), 12, 400)
    late = episode(Camera(latency=0.03), 12, 400)
    p, q = now["packet"], late["packet"]
    np.testing.assert_array_equal(q["camera_valid"][:3], 0)
    for key in ("camera", "camera_time", "camera_valid", "image"):
        np.testing.assert_array_equal(q[key][3:], p[key][:-3], err_msg=key)
    assert p["camera_valid"].sum() > 50
    np.testing.assert_array_equal(late["image"], now["image"])  # info: the truth now


def test_the_longest_latency_fills_the_ring_of_fixes_in_flight_without_loss() -> None:
    assert ROBOT_DTYPE["queue_capture"].shape == (MAX_LATENCY_PERIODS + 1,)
    most = MAX_LATENCY_PERIODS * 0.01
    r = episode(Camera(fov_deg=WIDE, rate=1000.0, latency=most), 2, 400, state=FACING_IMAGE)
    pk = r["packet"]
    t = np.rint(pk["time"] * 1000.0).astype(np.int64)
    valid = pk["camera_valid"] == 1
    assert not valid[t < 310].any()
    assert valid[t >= 310].mean() > 0.95
    ct = np.rint(pk["camera_time"][valid] * 1000.0).astype(np.int64)
    np.testing.assert_array_equal(ct, t[valid] - 310)  # the newest frame to arrive


@pytest.mark.parametrize(
    ("camera", "timing", "match"),
    [
        ({"latency": -0.01}, {}, r"Camera\.latency must be in \[0, 10\] s, got -0\.01"),
        ({"latency": math.nan}, {}, r"Camera\.latency must be finite and in \[0, 10\] s"),
        ({"latency": "60 ms"}, {}, r"Camera\.latency must be a real number in \[0, 10\] s"),
        ({"latency": 0.0605}, {}, r"Camera\.latency must be a whole number of 0\.001 s truth"),
        ({"latency": 0.32}, {}, r"Camera\.latency .* in \[0, 0\.31\] s \(31 control periods"),
        ({"latency": 0.64}, {"control_period": 0.02}, r"Camera\.latency .* \[0, 0\.62\] s"),
    ],
)
def test_a_bad_latency_is_refused_naming_the_setting_range_and_unit(
    camera: dict[str, Any], timing: dict[str, Any], match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        gym.make(ENV_ID, camera=camera, timing=timing)


def test_a_latency_is_packed_in_truth_steps() -> None:
    env = gym.make(ENV_ID, camera={"latency": 0.06}, timing={"dt": 0.002, "control_period": 0.01})
    assert env.unwrapped.sim.model.params["camera_latency"] == 30
    assert gym.make(ENV_ID, camera={"latency": 0.62}, timing={"control_period": 0.02})
    env.close()
