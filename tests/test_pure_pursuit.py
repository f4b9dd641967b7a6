"""The pure-pursuit baseline (paper section 5) and its PID (eq. 34-37)."""

from __future__ import annotations

import math

import gymnasium
import numpy as np
import pytest

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.agents.pid import PID, PIDGains
from ftc_gym.agents.pure_pursuit import PurePursuit, PurePursuitConfig
from ftc_gym.config import RobotGeometry, Timing
from ftc_gym.kinematics import wheel_matrix
from ftc_gym.paths import GAP, HUB_DROP, WAREHOUSE, Path, Waypoint

GEOM = RobotGeometry()
MAXW = GEOM.max_wheel_speed
#: The heading loop's turn rate per radian of error (paper units, closed form):
#: P r / (L + l) = 15 / 11.5 rad/s
TURN = 15.0 * GEOM.r / (GEOM.L + GEOM.l)


def body_of(cmd: np.ndarray) -> np.ndarray:
    """Body velocity [xdot, ydot, thetadot] (in/s, rad/s) of wheel commands in [-1, 1]."""
    return wheel_matrix(GEOM) @ (np.asarray(cmd, dtype=np.float64).reshape(4) * MAXW)


def run(env: gymnasium.Env, pp: PurePursuit, seed: int) -> dict:
    """One episode through SB3-style predict; per-step logs and the final step's flags."""
    obs, info = env.reset(seed=seed)
    start = np.ones(1, dtype=bool)
    ct, xy = [], []
    while True:
        action, _ = pp.predict(obs, episode_start=start)
        start[0] = False
        obs, _, terminated, truncated, info = env.step(action)
        ct.append(abs(info["cross_track"]))
        xy.append(info["state"][:2].copy())
        if terminated or truncated:
            break
    return {
        "terminated": terminated,
        "truncated": truncated,
        "info": info,
        "mean_ct": float(np.mean(ct)),
        "xy": np.array(xy),
    }


def finished(res: dict) -> bool:
    return bool(res["terminated"] and res["info"]["reward_terms"]["goal"] > 0.0)


# -- closed loop on the env ---------------------------------------------------------------
# Measured (seeds 0-4, the heading gain in the paper's units): mean |cross-track|
# 0.220-0.228 in on the truth, 0.2222 in noise-free, finishing in ~12.3 s. Bound: 0.25 in
# (the measured values + about 10 %).
CT_BOUND = 0.25


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_finishes_accuracy_path_on_truth(seed: int) -> None:
    env = gymnasium.make("FTCMecanum-v0", observation="truth")
    res = run(env, PurePursuit.for_env(env), seed)
    assert finished(res)
    assert res["info"]["time"] < 15.0
    assert res["mean_ct"] < CT_BOUND


def test_finishes_accuracy_path_noise_free_and_deterministic() -> None:
    env = gymnasium.make("FTCMecanum-v0", observation="truth", noise_scale=0)
    pp = PurePursuit.for_env(env)
    a, b = run(env, pp, 0), run(env, pp, 1)
    assert finished(a) and finished(b)
    assert a["mean_ct"] < CT_BOUND
    # no noise: the seed does not matter, and predict's episode_start reset the controller
    np.testing.assert_array_equal(a["xy"], b["xy"])


def test_finishes_on_the_estimate_with_camera() -> None:
    env = gymnasium.make("FTCMecanum-v0")  # EKF estimate, model+odometry+camera
    pp = PurePursuit.for_env(env)
    ok = sum(finished(run(env, pp, s)) for s in range(20))
    assert ok == 20  # measured: 20 / 20 (seeds 0-19, deterministic)


def test_finishes_all_five_cycles() -> None:
    """The target moves at most one circle diameter of arc length per step, so on the
    cycle path (legs overlap going down and coming back) it cannot jump to a later leg."""
    env = gymnasium.make(
        "FTCMecanum-v0",
        observation="truth",
        field="freight_frenzy",
        path="cycle",
        timing=Timing(episode_time=120.0),
    )
    cfg = env.unwrapped.config
    res = run(env, PurePursuit.for_env(env), 0)
    assert finished(res)
    assert res["info"]["progress"] >= cfg.path.length - cfg.goal_tolerance - 1e-9
    # and it really drove every cycle: 5 separate visits to the hub drop, 10 passes through
    # the gap (the look-ahead circle cuts the corner: measured closest 3.8-4.0 in to the
    # hub drop, 1.4 in to the gap)
    xy = res["xy"]
    for point, radius, visits in ((HUB_DROP, 4.5, 5), (GAP, 3.0, 10)):
        near = np.hypot(*(xy - np.array(point)).T) < radius
        assert int(np.sum(near[1:] & ~near[:-1]) + near[0]) == visits, point
    # measured: ~49 s for the 793 in path, mean |cross-track| 0.11 in
    assert res["mean_ct"] < 0.25
    assert np.hypot(*(xy[-1] - np.array(WAREHOUSE))) <= cfg.goal_tolerance


# -- the wheel mix ------------------------------------------------------------------------
def straight(dx: float, dy: float, heading: float = 0.0) -> Path:
    return Path((Waypoint(0.0, 0.0, heading), Waypoint(dx, dy, heading)), start=(0, 0, 0))


def test_wheel_mix_forward_left_rotate() -> None:
    pose = np.zeros((1, 3))
    fwd = body_of(PurePursuit(straight(10.0, 0.0)).act(pose))
    assert fwd[0] > 0 and abs(fwd[1]) < 1e-9 and abs(fwd[2]) < 1e-9
    left = body_of(PurePursuit(straight(0.0, 10.0)).act(pose))
    assert left[1] > 0 and abs(left[0]) < 1e-9 and abs(left[2]) < 1e-9
    right = body_of(PurePursuit(straight(0.0, -10.0)).act(pose))
    assert right[1] < 0 and abs(right[0]) < 1e-9
    # pure rotation: no position gains, a heading error of +0.01 rad (counter-clockwise)
    cfg = PurePursuitConfig(x_gains=PIDGains(0.0), y_gains=PIDGains(0.0))
    rot = body_of(PurePursuit(straight(10.0, 0.0, 0.01), cfg).act(pose))
    assert rot[2] > 0 and abs(rot[0]) < 1e-9 and abs(rot[1]) < 1e-9
    # unsaturated: exactly P e as a wheel-rim speed, i.e. a turn rate of P e r / (L + l)
    np.testing.assert_allclose(rot[2], TURN * 0.01, rtol=1e-12)
    # forward at 4 in of look-ahead: 5 * 4 = 20 in/s, inside the wheel limit
    np.testing.assert_allclose(fwd[0], 20.0, rtol=1e-12)


def test_wheel_commands_desaturated_together() -> None:
    pose = np.zeros((1, 3))
    big = PIDGains(100.0)
    cfg = PurePursuitConfig(x_gains=big, y_gains=big, theta_gains=PIDGains(300.0))
    path = Path((Waypoint(0.0, 0.0, 0.2), Waypoint(10.0, 10.0, 0.2)), start=(0, 0, 0))
    cmd = PurePursuit(path, cfg).act(pose)[0]
    assert np.all(np.abs(cmd) <= 1.0) and math.isclose(np.abs(cmd).max(), 1.0)
    # the unsaturated command, scaled down: same ratios, so the same body direction
    e = 4.0 / math.sqrt(2.0)
    w = 300.0 * 0.2 * GEOM.r / (GEOM.L + GEOM.l)  # the heading output as a turn rate
    want = np.linalg.pinv(wheel_matrix(GEOM)) @ np.array([100.0 * e, 100.0 * e, w])
    np.testing.assert_allclose(cmd, want / np.abs(want).max(), rtol=1e-12)
    v = body_of(cmd)
    np.testing.assert_allclose(
        v / np.linalg.norm(v),
        [100 * e, 100 * e, w] / np.linalg.norm([100 * e, 100 * e, w]),
        rtol=1e-12,
    )


def test_heading_error_wrapped_turns_the_short_way() -> None:
    path = Path((Waypoint(0.0, 0.0, 3.1), Waypoint(10.0, 0.0, 3.1)), start=(0.0, 0.0, -3.1))
    pose = np.array([[0.0, 0.0, -3.1]])
    wrapped = PurePursuit(path).act(pose)
    unwrapped = PurePursuit(path, PurePursuitConfig(wrap_heading=False)).act(pose)
    w_short = body_of(wrapped)[2]
    w_long = body_of(unwrapped)[2]
    err = 6.2 - 2.0 * math.pi  # wrap(3.1 - (-3.1)) = -0.0832 rad
    # small and clockwise, unsaturated: exactly TURN * err
    np.testing.assert_allclose(w_short, TURN * err, rtol=1e-9)
    # +6.2 rad the long way round: TURN * 6.2 = 8.1 rad/s of wanted turn rate saturates
    # together with the forward command
    assert w_long > 1.0 and w_long > 10.0 * abs(w_short)
    assert np.all(np.abs(wrapped) <= 1.0) and np.all(np.abs(unwrapped) <= 1.0)
    # the heading command alone (no position gains): exactly TURN * err when wrapped; the
    # unwrapped 15 * 6.2 = 93 rad/s of rim speed saturates at the robot's top turn rate
    cfg = dict(x_gains=PIDGains(0.0), y_gains=PIDGains(0.0))
    w_short = body_of(PurePursuit(path, PurePursuitConfig(**cfg)).act(pose))[2]
    unw = PurePursuit(path, PurePursuitConfig(wrap_heading=False, **cfg)).act(pose)
    np.testing.assert_allclose(w_short, TURN * err, rtol=1e-9)
    top_turn = MAXW * GEOM.r / (GEOM.L + GEOM.l)  # all four wheels at full speed
    np.testing.assert_allclose(body_of(unw)[2], top_turn, rtol=1e-9)
    np.testing.assert_allclose(np.abs(unw), 1.0, rtol=1e-12)


@pytest.mark.parametrize(
    "geom", [RobotGeometry(), RobotGeometry(L=4.0, l=8.0, r=2.0, W=3.0, D=1.5)]
)
@pytest.mark.parametrize("err", [0.05, -0.3, 1.0])
def test_heading_gain_in_paper_units_closed_form(geom: RobotGeometry, err: float) -> None:
    """A pure heading error e gives a turn rate of P e r / (L + l) rad/s (the heading PID's
    output is a wheel-rim speed added to every wheel, as in the reference mix), and the
    wheels carry exactly +-P e in the mix's turning pattern."""
    from ftc_gym.kinematics import turn_rate_per_rim_speed

    assert math.isclose(turn_rate_per_rim_speed(geom), geom.r / (geom.L + geom.l), rel_tol=1e-12)
    P = 15.0
    cfg = PurePursuitConfig(x_gains=PIDGains(0.0), y_gains=PIDGains(0.0), theta_gains=PIDGains(P))
    path = Path((Waypoint(0.0, 0.0, err), Waypoint(10.0, 0.0, err)), start=(0.0, 0.0, 0.0))
    cmd = PurePursuit(path, cfg, geom).act(np.zeros((1, 3)))[0] * geom.max_wheel_speed
    assert np.abs(cmd).max() < geom.max_wheel_speed  # unsaturated
    body = wheel_matrix(geom) @ cmd
    np.testing.assert_allclose(body[2], P * err * geom.r / (geom.L + geom.l), rtol=1e-12)
    np.testing.assert_allclose(body[:2], 0.0, atol=1e-12)
    # the reference mix m = (-t, t, -t, t) with t = P e (the sign pattern of eq. 24's turn)
    np.testing.assert_allclose(cmd, P * err * np.array([-1.0, 1.0, -1.0, 1.0]), rtol=1e-12)


# -- degenerate inputs and the SB3 interface ----------------------------------------------
def test_degenerate_inputs_give_finite_actions() -> None:
    two = Path((Waypoint(0.0, 0.0), Waypoint(10.0, 5.0)))
    pp = PurePursuit(two)
    for pose in ([0.0, 0.0, 0.0], [1000.0, -1000.0, 2.0], [10.0, 5.0, 0.0], [5.0, 2.5, 7.0]):
        a = pp.act(np.array([pose]))
        assert a.shape == (1, 4) and np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0)
    far = PurePursuit("accuracy").act(np.array([[1000.0, 1000.0, 0.0]]))
    assert np.all(np.isfinite(far)) and np.all(np.abs(far) <= 1.0)
    pp = PurePursuit("accuracy")
    before = pp._ctrl.copy()
    for bad in ([np.nan, 0.0, 0.0], [0.0, np.inf, 0.0], [0.0, 0.0, np.nan]):
        np.testing.assert_array_equal(pp.act(np.array([bad])), np.zeros((1, 4)))
    np.testing.assert_array_equal(pp._ctrl, before)  # NaN leaves the controller state alone


def test_predict_shapes_and_dtype() -> None:
    env = gymnasium.make("FTCMecanum-v0")
    obs, _ = env.reset(seed=0)
    pp = PurePursuit.for_env(env)
    a, state = pp.predict(obs)
    assert a.shape == (4,) and a.dtype == np.float32 and state is None
    assert env.action_space.contains(a)
    n = 3
    batch = np.stack([obs] * n)
    batch[1, :3] = [50.0, 50.0, 0.5]
    ppn = PurePursuit.for_env(env, n_envs=n)
    an, _ = ppn.predict(batch, episode_start=np.ones(n, dtype=bool))
    assert an.shape == (n, 4) and an.dtype == np.float32
    np.testing.assert_array_equal(an[0], a)
    np.testing.assert_array_equal(an[0], an[2])
    assert not np.array_equal(an[0], an[1])
    with pytest.raises(ValueError, match="n_envs"):
        pp.predict(batch)


def test_episode_start_resets_that_robot() -> None:
    env = gymnasium.make("FTCMecanum-v0", observation="truth", noise_scale=0)
    obs0, _ = env.reset(seed=0)
    pp = PurePursuit.for_env(env, n_envs=2)
    obs = obs0
    for _ in range(2000):
        a, _ = pp.predict(np.stack([obs, obs]))
        obs, _, term, trunc, _ = env.step(a[0])
        if term or trunc:
            break
    assert pp.holding.all()  # both robots' targets reached the path's end
    fresh, _ = PurePursuit.for_env(env).predict(obs0)
    # robot 0 starts over (episode_start); robot 1 stays where it is, at the path's end
    out, _ = pp.predict(np.stack([obs0, obs]), episode_start=np.array([True, False]))
    np.testing.assert_array_equal(out[0], fresh)  # robot 0 was reset
    assert pp.holding.tolist() == [False, True]  # robot 1 still holds the path's end
    pp.reset()
    assert not pp.holding.any()


def test_for_env_takes_the_robot_count_of_a_vector_env() -> None:
    venv = gymnasium.make_vec(
        "FTCMecanum-v0", num_envs=3, vectorization_mode="vector_entry_point", path="cycle"
    )
    obs, _ = venv.reset(seed=0)
    pp = PurePursuit.for_env(venv)  # n_envs from venv.num_envs
    act, _ = pp.predict(obs, episode_start=np.ones(3, dtype=bool))
    assert act.shape == (3, 4) and venv.action_space.contains(act)
    assert pp.path == venv.unwrapped.config.path  # the env's path, not the default
    assert PurePursuit.for_env(venv, n_envs=3).predict(obs)[0].shape == (3, 4)
    with pytest.raises(ValueError, match=r"n_envs=2 disagrees with the env's num_envs \(3\)"):
        PurePursuit.for_env(venv, n_envs=2)
    venv.close()
    single = gymnasium.make("FTCMecanum-v0")  # no num_envs: one robot unless told
    assert PurePursuit.for_env(single)._ctrl.shape[0] == 1
    assert PurePursuit.for_env(single, n_envs=4)._ctrl.shape[0] == 4


def test_config_validation() -> None:
    for bad in (np.nan, math.inf, "1"):
        with pytest.raises(ValueError):
            PIDGains(bad)
    with pytest.raises(ValueError):
        PIDGains(1.0, D=np.nan)
    for r in (0, -1.0, np.nan):
        with pytest.raises(ValueError, match="follow_radius"):
            PurePursuitConfig(follow_radius=r)
    with pytest.raises(ValueError, match="wrap_heading"):
        PurePursuitConfig(wrap_heading=1)
    with pytest.raises(ValueError, match="segments_ahead"):
        PurePursuitConfig(segments_ahead=-1)
    with pytest.raises(ValueError, match="x_gains"):
        PurePursuitConfig(x_gains=(5.0, 0.0, 0.0))


def test_sb3_evaluate_policy_beats_zero_action() -> None:
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda: Monitor(gymnasium.make("FTCMecanum-v0"))])
    venv.seed(0)
    pp = PurePursuit("accuracy")
    mean_pp, _ = evaluate_policy(pp, venv, n_eval_episodes=2)

    class Zero:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):  # noqa: ANN001, ANN202
            return np.zeros((len(obs), 4), dtype=np.float32), state

    mean_zero, _ = evaluate_policy(Zero(), venv, n_eval_episodes=2)
    venv.close()
    # measured: pure pursuit +4.3 (episodes +2.6, +6.0: progress +23.2, goal +10, time
    # -12.8, cross-track of the true pose -11 to -28); zero action -17.8 (time -15, and the
    # cross-track of the drift under process noise)
    assert mean_zero <= -15.0 + 1e-9
    assert mean_pp > mean_zero + 10.0


# -- the PID (eq. 34-37) ------------------------------------------------------------------
def test_pid_terms_closed_form() -> None:
    errors = [2.0, -1.0, 0.5, 4.0, 0.0, -3.0]
    P, I, D = 1.5, 0.25, 2.0  # noqa: E741 - the paper's names
    pid = PID(PIDGains(P, I, D))
    for k, e in enumerate(errors):
        i_k = sum(errors[: k + 1])  # eq. 36: i_t = i_{t-1} + p_t
        d_k = e - errors[k - 1] if k > 0 else 0.0  # eq. 37 (no previous error at first)
        assert pid(e) == pytest.approx(P * e + I * i_k + D * d_k, abs=1e-12)  # eq. 34
    # each term alone
    for gains, want in (
        (PIDGains(1.0), errors),
        (PIDGains(I=1.0), np.cumsum(errors)),
        (PIDGains(D=1.0), [0.0, *np.diff(errors)]),
    ):
        pid = PID(gains)
        np.testing.assert_allclose([pid(e) for e in errors], want, atol=1e-12)
    pid.reset()
    assert pid(5.0) == 0.0  # D only, first update after reset: no previous error


def test_reused_without_reset_resets_itself_at_a_new_episode() -> None:
    """A plain loop that never passes episode_start nor calls reset(): the second episode
    drives as the first (the controller notices the robot is back at the path's start)."""
    env = gymnasium.make("FTCMecanum-v0", observation="truth")
    pp = PurePursuit.for_env(env)
    results = []
    for _ in range(2):
        obs, _ = env.reset(seed=0)
        while True:
            obs, _, term, trunc, info = env.step(pp.predict(obs)[0])
            if term or trunc:
                break
        results.append((term, info["time"], info["state"].copy()))
    assert results[0][0] and results[1][0]  # both reach the goal
    assert results[0][1] == results[1][1]
    np.testing.assert_array_equal(results[0][2], results[1][2])


# -- the estimate more than one look-ahead radius off the path (issue 10, item 5) ---------
def test_target_recovers_after_the_pose_left_the_look_ahead_circle() -> None:
    """A camera fix can move the estimate sideways by more than the look-ahead radius; the
    circle then crosses no segment. The controller heads for the segment's end, and its
    progress window moves along with the pose, so back on the path it follows the path
    on. (Before, the window stayed where the circle last crossed the path: at the gap
    every crossing lay beyond it, the target stayed at the gap itself, under the robot,
    and the robot stopped there turning on the spot.)"""
    pp = PurePursuit("cycle")
    x0, down = WAREHOUSE[0], -math.pi / 2
    poses = [(x0, y, down) for y in np.arange(130.0, 120.0, -0.3)]  # on the path
    poses += [(x0 + 4.6, y, down) for y in np.arange(120.0, 82.0, -0.3)]  # 4.6 in off
    poses += [(x, 81.0, down) for x in np.arange(x0 + 4.6, x0, -0.3)]  # back
    for p in poses:
        pp.act(np.array([p]))
    cmd = pp.act(np.array([(x0, GAP[1], down)]))  # at the gap, facing down the lane
    v = body_of(cmd)
    c, s = math.cos(down), math.sin(down)
    vx, vy = c * v[0] - s * v[1], s * v[0] + c * v[1]  # field frame (in/s)
    to_hub = math.atan2(HUB_DROP[1] - GAP[1], HUB_DROP[0] - GAP[0])
    # drives on (measured 14.4 in/s; before the fix 0: the target was the gap itself)
    assert math.hypot(vx, vy) > 10.0
    assert abs(math.atan2(vy, vx) - to_hub) < 0.2  # towards the hub drop, along the path


@pytest.mark.parametrize("theta_p", [15.0, 172.5])
def test_cycle_path_on_the_estimate_never_stalls_before_the_end(theta_p: float) -> None:
    """Acting on the EKF estimate over the five cycles (60 s), no episode stops short of
    the path's end: each reaches the goal, leaves the field, or holds the end pose.
    Before the fix, with the heading gain 11.5 times stiffer (P = 172.5, the controller
    before issue 12) seeds 0, 2 and 3 of these stalled at the gap (6.9, 80) turning on
    the spot; with the paper's gain seeds 37, 71 and 131 stalled at the warehouse and
    161 at the gap (4 of seeds 0-199). Whether a run *succeeds* is another matter: the
    estimate's error in the warehouse lane (no image in view driving up it) often
    exceeds the lane's 6.9 in to the wall or, at the end, the 3 in goal tolerance."""
    seeds = (0, 1, 2, 3, 4) if theta_p > 100.0 else (37, 71, 131, 161)
    env = gymnasium.make(
        "FTCMecanum-v0", field="freight_frenzy", path="cycle", timing=Timing(episode_time=60.0)
    )
    pp = PurePursuit.for_env(env, PurePursuitConfig(theta_gains=PIDGains(theta_p)))
    for seed in seeds:
        res = run(env, pp, seed)
        end = res["info"]["episode_end"]
        assert end in ("goal", "off_field") or bool(pp.holding[0]), (seed, end)
    env.close()
