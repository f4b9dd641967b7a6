"""Statistical tests of the noise model (paper eq. 26 and 32, reference-parameters.md).

Tolerance: for n independent N(0, sigma^2) samples, the variance estimate about the
known mean 0, mean(z^2), has relative standard deviation sqrt(2 / n). Each check allows
``K_SIGMA = 5`` of those (a false alarm has probability ~6e-7 per check, and the seeds are
fixed, so the suite is deterministic). With n = 3000 that is +-13 %, with n = 9000
(three components pooled) +-7.5 %.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.config import Camera, EncoderNoise, ProcessNoise, RobotGeometry, Timing
from ftc_gym.kinematics import encoder_matrix, wheel_matrix, wheel_mix
from ftc_gym.state import wrap_angle_array

K_SIGMA = 5.0
N = 3000  # control steps per statistical run (30 s)
DT = 0.001
SUB = 10
GEOM = RobotGeometry()
LONG = Timing(episode_time=60.0)  # one episode holds the whole run (N steps = 30 s)
CENTRE = [60.0, 40.0, 0.0, 0.0, 0.0, 0.0]
SCALES = [1.0, 0.5]


def make_raw(**kw):
    return gym.make("FTCMecanum-v0", observation="raw", timing=LONG, **kw)


def collect(env, action, steps=N, state0=CENTRE, seed=0):
    """Observations (steps + 1, 7), true states (steps + 1, 6) and the seen image's index
    (steps + 1,); row 0 is from reset."""
    obs, info = env.reset(seed=seed, options={"state": list(state0)})
    a = np.asarray(action, dtype=np.float32)
    obs_l, st_l, cam_l = [obs], [info["state"]], [info["camera_image"]]
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(a)
        assert not (term or trunc)
        obs_l.append(obs)
        st_l.append(info["state"])
        cam_l.append(info["camera_image"])
    env.close()
    return np.array(obs_l, dtype=np.float64), np.array(st_l), np.array(cam_l)


def assert_variance(samples, expected, label=""):
    """mean(z^2) of zero-mean samples matches ``expected`` within K_SIGMA sqrt(2/n)."""
    z = np.asarray(samples, dtype=np.float64).ravel()
    n = z.size
    est = float(np.mean(z * z))
    tol = K_SIGMA * math.sqrt(2.0 / n)
    assert abs(est / expected - 1.0) < tol, f"{label}: var {est:.6g} vs {expected:.6g} (n={n})"
    # and the mean is zero: |mean| < K_SIGMA sigma / sqrt(n)
    assert abs(z.mean()) < K_SIGMA * math.sqrt(expected / n), f"{label}: mean {z.mean():.3g}"


def body_velocity_of_action(action):
    a = np.asarray(action, dtype=np.float32).astype(np.float64)
    return wheel_matrix(GEOM) @ (np.clip(a, -1, 1) * GEOM.max_wheel_speed)


# a forward + counter-clockwise command: a 4.6 in circle around the field centre
ARC = [0.2 - 0.5, 0.2 + 0.5, 0.2 - 0.5, 0.2 + 0.5]


@pytest.mark.parametrize("scale", SCALES)
def test_process_velocity_noise_is_white_with_variance_045(scale):
    _, st, _ = collect(make_raw(noise_scale=scale), ARC)
    resid = st[1:, 3:6] - body_velocity_of_action(ARC)
    var = 0.45 * scale
    assert_variance(resid, var, "velocity (pooled)")
    for j, name in enumerate(("xdot", "ydot", "thetadot")):
        assert_variance(resid[:, j], var, name)
        # white: the lag-1 autocorrelation of n white samples has std 1/sqrt(n); an
        # accumulating velocity noise would give ~1
        r = resid[:, j]
        rho = float(np.mean(r[1:] * r[:-1]) / np.mean(r * r))
        assert abs(rho) < K_SIGMA / math.sqrt(r.size), f"{name}: lag-1 autocorr {rho:.3f}"


def test_process_noise_scales_with_sqrt_of_noise_scale_exactly():
    # Same seed, same normals: the velocity residuals scale by sqrt(noise_scale) exactly.
    _, st1, _ = collect(make_raw(noise_scale=1.0), ARC, steps=200)
    _, st2, _ = collect(make_raw(noise_scale=0.5), ARC, steps=200)
    bv = body_velocity_of_action(ARC)
    np.testing.assert_allclose(st2[1:, 3:] - bv, math.sqrt(0.5) * (st1[1:, 3:] - bv), atol=1e-12)


@pytest.mark.parametrize("scale", SCALES)
def test_position_noise_in_isolation(scale):
    # velocity_var = 0, zero action: the robot never moves except by the position noise,
    # 10 truth steps of variance 0.002 * dt each per control step.
    env = make_raw(noise_scale=scale, process_noise=ProcessNoise(0.002, 0.0))
    _, st, _ = collect(env, [0.0] * 4)
    np.testing.assert_array_equal(st[:, 3:], 0.0)
    inc = np.diff(st[:, :3], axis=0)
    var = SUB * 0.002 * DT * scale
    assert_variance(inc, var, "x, y, theta increments (pooled)")
    for j, name in enumerate(("dx", "dy", "dtheta")):
        assert_variance(inc[:, j], var, name)


@pytest.mark.parametrize("scale", SCALES)
def test_position_increments_include_integrated_velocity_noise(scale):
    # Zero action, full process noise. Eq. 22 moves with the previous step's velocity,
    # which is pure noise here (variance 0.45, white, isotropic so the rotation by theta
    # does not change it). Over one control step:
    #   dx = dt * (v_prev_last + v_0 + ... + v_8) + sum of 10 position noises
    # -> var = 10 dt^2 0.45 + 10 * 0.002 dt = 4.5e-6 + 2e-5 = 2.45e-5 (times the scale),
    # and successive increments use disjoint velocity samples, so they are independent.
    # The first increment starts from rest (only 9 noisy velocities) and is dropped.
    _, st, _ = collect(make_raw(noise_scale=scale), [0.0] * 4)
    inc = np.diff(st[:, :3], axis=0)[1:]
    var = (SUB * DT**2 * 0.45 + SUB * 0.002 * DT) * scale
    assert_variance(inc, var, "x, y, theta increments (pooled)")
    # the velocity part is not negligible: position noise alone (2e-5) is rejected
    est = float(np.mean(inc * inc))
    assert abs(est / (SUB * 0.002 * DT * scale) - 1.0) > K_SIGMA * math.sqrt(2.0 / inc.size)


@pytest.mark.parametrize("scale", SCALES)
def test_encoder_noise_variance(scale):
    # Velocity noise off, so the true body velocity is exactly constant. Body velocity
    # (3, 0, 1.5) gives E_L = 3 - 2 * 1.5 = 0 (floor only), E_R = 6, E_a = -1.5.
    wheels = wheel_mix(GEOM) @ np.array([3.0, 0.0, 1.5])
    action = (wheels / GEOM.max_wheel_speed).astype(np.float32)
    env = make_raw(noise_scale=scale, process_noise=ProcessNoise(0.0, 0.0))
    obs, st, _ = collect(env, action)
    e_true = st[1:, 3:6] @ encoder_matrix(GEOM).T
    np.testing.assert_allclose(e_true, np.broadcast_to(e_true[0], e_true.shape), atol=1e-12)
    np.testing.assert_allclose(e_true[0], [0.0, 6.0, -1.5], atol=1e-5)
    resid = obs[1:, :3] - e_true
    var = (0.002 * e_true[0] ** 2 + 0.001) * scale
    for j, name in enumerate(("E_L", "E_R", "E_a")):
        assert_variance(resid[:, j], var[j], name)
    assert_variance(resid / np.sqrt(var), 1.0, "normalised encoders (pooled)")


def test_encoder_noise_slope_and_floor_are_used():
    # EncoderNoise(slope, floor) from the config, at E_R = 6: var = 0.01 * 36 + 0.05
    wheels = wheel_mix(GEOM) @ np.array([3.0, 0.0, 1.5])
    action = (wheels / GEOM.max_wheel_speed).astype(np.float32)
    env = make_raw(process_noise=ProcessNoise(0.0, 0.0), encoder_noise=EncoderNoise(0.01, 0.05))
    obs, st, _ = collect(env, action)
    e_true = st[1:, 3:6] @ encoder_matrix(GEOM).T
    var = 0.01 * e_true[0] ** 2 + 0.05
    assert_variance((obs[1:, :3] - e_true) / np.sqrt(var), 1.0, "normalised encoders")


# Still poses with an image in view, and the distance d to its centre (inches):
POSES = [
    ([60.0, -10.0, -math.pi / 2], 0, 10.0),  # bottom image at +-26.6 degrees
    ([60.0, 0.0, -math.pi / 2], 0, 20.0),  # bottom image at +-14.0 degrees
    ([58.0, 100.0 - 12.0, math.pi / 2], 1, math.hypot(2.0, 12.0)),  # top image, off-centre
]


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize(("pose", "image", "d"), POSES)
def test_camera_noise_variance(scale, pose, image, d):
    # Zero process noise and zero action: the robot stands still. var = 0.001 d^2 + 0.001
    # for x_m, y_m and theta_m (theta_m's std is at most 0.64 rad here, so wrapping to
    # (-pi, pi] never folds a sample: the residual is wrapped anyway).
    env = make_raw(noise_scale=scale, process_noise=ProcessNoise(0.0, 0.0))
    obs, st, cam = collect(env, [0.0] * 4, state0=[*pose, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(st, np.broadcast_to(st[0], st.shape))
    assert np.all(obs[:, 6] == 1.0) and np.all(cam == image)
    resid = obs[:, 3:6] - st[:, :3]
    resid[:, 2] = wrap_angle_array(resid[:, 2])
    var = (0.001 * d * d + 0.001) * scale
    assert_variance(resid, var, "camera (pooled)")
    for j, name in enumerate(("x_m", "y_m", "theta_m")):
        assert_variance(resid[:, j], var, name)


def test_camera_floor_alone():
    # slope 0: var = floor = 0.001 wherever the robot is
    env = make_raw(process_noise=ProcessNoise(0.0, 0.0), camera=Camera(slope=0.0))
    obs, st, _ = collect(env, [0.0] * 4, state0=[60.0, 0.0, -math.pi / 2, 0, 0, 0])
    resid = obs[:, 3:6] - st[:, :3]
    resid[:, 2] = wrap_angle_array(resid[:, 2])
    assert_variance(resid, 0.001, "camera floor")


def quiet_configs():
    return dict(
        process_noise=ProcessNoise(0.0, 0.0),
        encoder_noise=EncoderNoise(0.0, 0.0),
        camera=Camera(slope=0.0, floor=0.0),
    )


def test_noise_scale_zero_is_exactly_noise_free():
    rng = np.random.default_rng(0)
    # random commands, then a turn that takes the image out of view
    turn = np.tile(np.float32([-0.5, 0.5, -0.5, 0.5]), (100, 1))
    actions = np.vstack([rng.uniform(-1, 1, size=(300, 4)).astype(np.float32), turn])
    runs = []
    for seed, kw in [(1, {"noise_scale": 0.0}), (2, {"noise_scale": 0.0}), (3, quiet_configs())]:
        env = gym.make("FTCMecanum-v0", observation="raw", **kw)
        # facing the bottom image from 20 in away: the camera sees it for a while
        obs, info = env.reset(seed=seed, options={"state": [60.0, 0.0, -math.pi / 2, 0, 0, 0]})
        trace = [(obs, info["state"])]
        for a in actions:
            obs, _, term, _, info = env.step(a)
            assert not term
            trace.append((obs, info["state"]))
        runs.append(trace)
        env.close()
    # the same trajectory and readings, whatever the seed, as with every source off
    for other in runs[1:]:
        for (o1, s1), (o2, s2) in zip(runs[0], other, strict=True):
            np.testing.assert_array_equal(o1, o2)
            np.testing.assert_array_equal(s1, s2)
    # and the readings are eq. 30 / the pose, exactly
    e = encoder_matrix(GEOM)
    seen = unseen = 0
    for obs, s in runs[0]:
        vx, vy, w = (float(v) for v in s[3:])
        enc = [float(e[i, 0]) * vx + float(e[i, 1]) * vy + float(e[i, 2]) * w for i in range(3)]
        np.testing.assert_array_equal(obs[:3], np.float32(enc))
        if obs[6] == 1.0:
            seen += 1
            np.testing.assert_array_equal(obs[3:5], np.float32(s[:2]))
            assert obs[5] == np.float32(wrap_angle_array(s[2]))
        else:
            unseen += 1
            np.testing.assert_array_equal(obs[3:6], 0.0)
    # the truth's velocity is exactly the commanded one
    np.testing.assert_allclose(runs[0][-1][1][3:], body_velocity_of_action(actions[-1]), atol=1e-12)
    assert seen > 0 and unseen > 0


def run_trace(seed=11, steps=300, **kw):
    env = gym.make("FTCMecanum-v0", observation="raw", **kw)
    obs, info = env.reset(seed=seed)  # the default start sees the bottom image
    rng = np.random.default_rng(7)
    obs_l, st_l = [obs], [info["state"]]
    for _ in range(steps):
        obs, _, term, _, info = env.step(rng.uniform(-0.3, 0.3, 4).astype(np.float32))
        assert not term
        obs_l.append(obs)
        st_l.append(info["state"])
    env.close()
    return np.array(obs_l), np.array(st_l)


def test_streams_are_independent():
    obs_ref, st_ref = run_trace()
    visible = obs_ref[:, 6] == 1.0
    assert visible.sum() > 20

    # camera noise off: the same truth and the same encoder readings, other camera readings
    obs_c, st_c = run_trace(camera=Camera(slope=0.0, floor=0.0))
    np.testing.assert_array_equal(st_c, st_ref)
    np.testing.assert_array_equal(obs_c[:, :3], obs_ref[:, :3])
    np.testing.assert_array_equal(obs_c[:, 6], obs_ref[:, 6])
    assert not np.array_equal(obs_c[visible, 3:6], obs_ref[visible, 3:6])
    np.testing.assert_array_equal(obs_c[visible, 3:5], np.float32(st_ref[visible, :2]))

    # encoder noise off: the same truth and the same camera readings
    obs_e, st_e = run_trace(encoder_noise=EncoderNoise(0.0, 0.0))
    np.testing.assert_array_equal(st_e, st_ref)
    np.testing.assert_array_equal(obs_e[:, 3:], obs_ref[:, 3:])
    assert not np.array_equal(obs_e[:, :3], obs_ref[:, :3])

    # camera disabled: the truth and the encoders are unchanged too
    obs_d, st_d = run_trace(camera=Camera(enabled=False))
    np.testing.assert_array_equal(st_d, st_ref)
    np.testing.assert_array_equal(obs_d[:, :3], obs_ref[:, :3])

    # a different seed changes the truth (the check above is not vacuous)
    _, st_other = run_trace(seed=12)
    assert not np.array_equal(st_other, st_ref)


# --- the in-kernel generator (ftc_gym.noise) ----------------------------------------

M64 = (1 << 64) - 1


def _xoshiro256pp(s, n):
    """Reference xoshiro256++ on Python ints (Blackman & Vigna's published algorithm)."""

    def rotl(x, k):
        return ((x << k) | (x >> (64 - k))) & M64

    s = [int(v) for v in s]
    out = []
    for _ in range(n):
        out.append((rotl((s[0] + s[3]) & M64, 23) + s[0]) & M64)
        t = (s[1] << 17) & M64
        s[2] ^= s[0]
        s[3] ^= s[1]
        s[1] ^= s[2]
        s[0] ^= s[3]
        s[2] ^= t
        s[3] = rotl(s[3], 45)
    return out, s


def test_generator_is_xoshiro256pp():
    from ftc_gym.noise import next_outputs

    st = np.array([1, 2, 3, 4, 0x9E3779B97F4A7C15, M64, 1 << 63, 12345], dtype=np.uint64)
    for o in (0, 4):
        ref, ref_state = _xoshiro256pp(st[o : o + 4], 1000)
        got = next_outputs(st, o, 1000)
        assert [int(v) for v in got] == ref
        assert [int(v) for v in st[o : o + 4]] == ref_state
    # by hand: the first output of the state (1, 2, 3, 4) is rotl(1 + 4, 23) + 1
    assert int(next_outputs(np.array([1, 2, 3, 4], dtype=np.uint64), 0, 1)[0]) == (5 << 23) + 1


def test_ziggurat_layers_have_equal_area():
    from ftc_gym.noise import ZIGGURAT_R, ZIGGURAT_V, ziggurat_tables

    x, k, f = ziggurat_tables()
    assert x[1] == ZIGGURAT_R and x[256] == 0.0 and np.all(np.diff(x[1:]) < 0)
    tail = math.sqrt(math.pi / 2) * math.erfc(ZIGGURAT_R / math.sqrt(2))
    assert x[0] * f[1] == pytest.approx(ZIGGURAT_R * f[1] + tail, rel=1e-9)  # base + tail
    areas = x[1:256] * (f[2:257] - f[1:256])  # layers 1..255 (the recursion's residue)
    np.testing.assert_allclose(areas, ZIGGURAT_V, rtol=1e-8)
    assert np.all(k < 2.0**52) and np.all(k[:255] > 0) and k[255] == 0.0  # top: all wedge


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_normals_are_standard_normal(seed):
    from scipy import stats

    from ftc_gym import _ftc_core
    from ftc_gym.config import EnvConfig
    from ftc_gym.core import CoreSimulator
    from ftc_gym.noise import ZIGGURAT_R, NoiseStreams, draw_normals

    # the C generator the simulator draws from (stream `seed`), and this module's plain
    # Python one on its first draws: the same numbers
    sim = CoreSimulator(EnvConfig(), 1)
    sim.start_robot(0, np.zeros(6), 0.0, np.random.default_rng(seed))
    ns = NoiseStreams(1)
    ns.reset_robot(0, np.random.default_rng(seed))
    n = 1_000_000
    z = _ftc_core.draw_normals(sim.robots, 0, seed, n)
    np.testing.assert_array_equal(z[:2000], draw_normals(ns.state[0], 4 * seed, 2000))
    assert np.isfinite(z).all()
    se = 1.0 / math.sqrt(n)
    assert abs(z.mean()) < K_SIGMA * se
    assert abs(z.var() - 1.0) < K_SIGMA * math.sqrt(2.0) * se
    assert stats.kstest(z, "norm").pvalue > 1e-4
    q = stats.norm.ppf(np.linspace(0.0, 1.0, 101)[1:-1])
    assert stats.chisquare(np.bincount(np.searchsorted(q, z), minlength=100)).pvalue > 1e-4
    # the tail (beyond the ziggurat's base layer) has its exact probability
    p = 2.0 * stats.norm.sf(ZIGGURAT_R)
    tail = np.mean(np.abs(z) > ZIGGURAT_R)
    assert abs(tail - p) < K_SIGMA * math.sqrt(p / n)
    assert abs(np.mean(z > 0) - 0.5) < K_SIGMA * 0.5 * se
    # consecutive draws are uncorrelated
    assert abs(np.corrcoef(z[:-1], z[1:])[0, 1]) < K_SIGMA * se


def test_draws_continue_the_stream_and_streams_differ():
    from ftc_gym.noise import NoiseStreams, draw_normals

    ns = NoiseStreams(2)
    ns.reset_robot(0, np.random.default_rng(5))
    ns.reset_robot(1, np.random.default_rng(5))
    np.testing.assert_array_equal(ns.state[0], ns.state[1])  # a seed fixes the streams
    a = ns.state[0].copy()
    whole = draw_normals(a, 0, 20)
    b = ns.state[1].copy()
    parts = np.concatenate([draw_normals(b, 0, 7), draw_normals(b, 0, 13)])
    np.testing.assert_array_equal(whole, parts)
    np.testing.assert_array_equal(a, b)
    other = draw_normals(ns.state[0].copy(), 4, 20)  # the encoder stream
    assert not np.array_equal(whole, other)
    ns.reset_robot(1, np.random.default_rng(6))
    assert not np.array_equal(ns.state[0], ns.state[1])


def test_an_all_zero_stream_state_is_replaced():
    from ftc_gym.noise import NoiseStreams

    class Raw:
        def __init__(self, words):
            self.words = np.asarray(words, dtype=np.uint64)

        def random_raw(self, n):
            return self.words[:n].copy()

    class Fake:
        def __init__(self, words):
            self.bit_generator = Raw(words)

    ns = NoiseStreams(1)
    ns.reset_robot(0, Fake(np.zeros(12)))  # type: ignore[arg-type]
    assert all(ns.state[0, 4 * j : 4 * j + 4].any() for j in range(3))
    words = np.arange(1, 13, dtype=np.uint64)
    words[4:8] = 0  # only the encoder stream is all zero: only it changes
    ns.reset_robot(0, Fake(words))  # type: ignore[arg-type]
    expect = words.copy()
    expect[4] = 1
    np.testing.assert_array_equal(ns.state[0], expect)


def test_stream_states_are_the_generators_next_raw_outputs():
    from ftc_gym.noise import NoiseStreams

    ns = NoiseStreams(1)
    a, b = np.random.default_rng(9), np.random.default_rng(9)
    ns.reset_robot(0, a)
    np.testing.assert_array_equal(ns.state[0], b.integers(0, 2**64, 12, dtype=np.uint64))
    assert a.random() == b.random()  # and the generator advanced alike


def test_the_core_draws_stream_states_as_reset_robot_does():
    """Batch.start_drawn (the envs' resets) takes the words from the bit generator in C:
    the same words, and the same advance of the generator, as NoiseStreams.reset_robot."""
    from ftc_gym.config import EnvConfig
    from ftc_gym.core import CoreSimulator
    from ftc_gym.noise import NoiseStreams

    sim = CoreSimulator(EnvConfig(), 2)
    for seed in (0, 9, 12345):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        sim.start_robot(1, np.zeros(6), 0.0, a)
        ns = NoiseStreams(1)
        ns.reset_robot(0, b)
        np.testing.assert_array_equal(sim.robots["rng"][1].ravel(), ns.state[0])
        assert a.random() == b.random()


def test_the_core_replaces_an_all_zero_stream_state():
    from ftc_gym.config import EnvConfig
    from ftc_gym.core import CoreSimulator

    sim = CoreSimulator(EnvConfig(), 1)
    words = np.arange(1, 13, dtype=np.uint64)
    words[8:12] = 0  # only the camera stream is all zero: only it changes
    sim._batch.start(0, np.zeros(6), 0.0, words)
    expect = words.copy()
    expect[8] = 1
    np.testing.assert_array_equal(sim.robots["rng"][0].ravel(), expect)
    sim._batch.start(0, np.zeros(6), 0.0, np.zeros(12, dtype=np.uint64))
    assert all(sim.robots["rng"][0][j].any() for j in range(3))
