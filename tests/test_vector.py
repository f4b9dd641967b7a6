"""The native vector env (``ftc_gym.vector.FTCMecanumVectorEnv``) against the single env.

``gymnasium.make_vec("FTCMecanum-v0", num_envs=N, vectorization_mode="vector_entry_point")``
must behave exactly like N ``gymnasium.make("FTCMecanum-v0")`` envs seeded ``s, s+1, ...``
with Gymnasium's autoreset semantics, and keep the vector-env contract (spaces, dtypes,
``_key`` info masks, fresh arrays, validation).
"""

from __future__ import annotations

import copy
import math
import pickle
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from ftc_gym import Path, Timing, _ftc_core
from ftc_gym.agents.pure_pursuit import PurePursuit
from ftc_gym.schema import END_NAMES, OUTPUTS, REWARD_TERMS, SCHEMA
from ftc_gym.vector import FTCMecanumVectorEnv

ENV_ID = "FTCMecanum-v0"
SHORT = Timing(episode_time=1.0)  # 100 control steps: episodes end often
#: A short L-shaped path pure pursuit finishes in ~1.8 s, so 2 s episodes mix goal
#: terminations and time-limit truncations.
SHORT_PATH = Path(((0.0, 0.0), (18.0, 0.0), (18.0, 14.0)), start=(0.0, 0.0, 0.0))

#: info keys of the raw env, and those the EKF wrapper adds (all per sub-env arrays).
ENV_KEYS = (
    "state",
    "wheel_speeds",
    "camera_visible",
    "camera_image",
    "time",
    "progress",
    "cross_track",
    "distance_to_goal",
)
FILTER_KEYS = (
    "estimate",
    "covariance_diag",
    "error",
    "nees",
    "nis",
    "camera_fused",
    "rejected_readings",
    "camera_gated",
)


def make_vec(n: int, **kwargs: Any) -> FTCMecanumVectorEnv:
    env = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    assert isinstance(env, FTCMecanumVectorEnv)
    return env


def same(a: Any, b: Any) -> bool:
    """Exact equality of values/arrays; NaN equals NaN (NEES may be NaN)."""
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape:
        return False
    nan = a.dtype.kind in "fc" and b.dtype.kind in "fc"
    return bool(np.array_equal(a, b, equal_nan=nan))


def same_state(a: FTCMecanumVectorEnv, b: FTCMecanumVectorEnv) -> bool:
    """The two vector envs' whole internal state is equal bit for bit (the C core's
    structs, NaN included)."""
    sa, sb = a._state_arrays(), b._state_arrays()
    return len(sa) == len(sb) and all(
        x.dtype == y.dtype and x.tobytes() == y.tobytes() for x, y in zip(sa, sb, strict=True)
    )


def assert_sub_env_equals(
    vinfo: dict[str, Any], i: int, info: dict[str, Any], keys: tuple[str, ...], where: str
) -> None:
    for k in keys:
        assert vinfo[f"_{k}"][i], (where, k)
        assert same(vinfo[k][i], info[k]), (where, k, vinfo[k][i], info[k])


def lockstep(
    n: int,
    seed: int,
    steps: int,
    act: Callable[[np.ndarray, np.ndarray], np.ndarray],
    **kwargs: Any,
) -> dict[str, int]:
    """Run the vector env (NEXT_STEP autoreset) beside ``n`` single envs seeded
    ``seed + i`` and assert they agree exactly at every step. ``act(obs, fresh)`` gives
    the ``(n, 4)`` actions (``fresh[i]``: obs[i] is an episode's first observation).
    Returns counts of episode ends, goal terminations and checked localization dicts."""
    venv = make_vec(n, **kwargs)
    envs = [gym.make(ENV_ID, **kwargs) for _ in range(n)]
    keys = ENV_KEYS + (() if kwargs.get("observation") == "raw" else FILTER_KEYS)
    vo, vinfo = venv.reset(seed=seed)
    for i, e in enumerate(envs):
        o, info = e.reset(seed=seed + i)
        assert same(vo[i], o), ("reset", i)
        assert_sub_env_equals(vinfo, i, info, keys, "reset")
    pending = np.zeros(n, dtype=bool)
    fresh = np.ones(n, dtype=bool)
    counts = {"ends": 0, "goals": 0, "localization": 0, "resets": 0}
    for k in range(steps):
        a = act(vo, fresh)
        vo, vr, vt, vtr, vinfo = venv.step(a)
        assert vo.dtype == np.float32 and vr.dtype == np.float64
        for i, e in enumerate(envs):
            where = f"step {k} sub-env {i}"
            if pending[i]:  # NEXT_STEP: the vector env reset it in this step
                o, info = e.reset()
                r, t, tr = 0.0, False, False
                counts["resets"] += 1
            else:
                o, r, t, tr, info = e.step(a[i])
            assert same(vo[i], o), (where, vo[i], o)
            assert vr[i] == r and vt[i] == t and vtr[i] == tr, (where, vr[i], r, vt[i], t)
            assert_sub_env_equals(vinfo, i, info, keys, where)
            for name, v in info["reward_terms"].items():
                assert vinfo["reward_terms"][name][i] == v, (where, name)
            if "localization" in info:
                assert vinfo["_localization"][i], where
                for name, v in info["localization"].items():
                    w = vinfo["localization"][name][i]
                    assert w == v or (math.isnan(w) and math.isnan(v)), (where, name)
                counts["localization"] += 1
            else:
                assert "localization" not in vinfo or not vinfo["_localization"][i], where
            if t or tr:
                counts["ends"] += 1
                counts["goals"] += int(info["reward_terms"]["goal"] > 0.0)
        fresh = pending.copy()
        pending = vt | vtr
    return counts


def random_actions(n: int, seed: int = 0) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    rng = np.random.default_rng(seed)
    return lambda obs, fresh: rng.uniform(-1.0, 1.0, (n, 4)).astype(np.float32)


# -- equality with the single env ----------------------------------------------------
@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"observation": "truth"},
        {"observation": "raw"},
        {"localization": "model"},
        {"localization": "odometry"},
        {"camera": {"rate": 30.0, "dropout": 0.3, "latency": 0.05}},
    ],
    ids=["estimate", "truth", "raw", "model", "odometry", "camera-rate"],
)
def test_n1_equals_single_env_through_resets(kwargs: dict[str, Any]) -> None:
    c = lockstep(1, 7, 350, random_actions(1), timing=SHORT, **kwargs)
    assert c["ends"] == 3 and c["resets"] == 3
    assert c["localization"] == (0 if kwargs.get("observation") == "raw" else 3)


def test_n_sub_envs_equal_n_single_envs_seeded_s_plus_i() -> None:
    c = lockstep(4, 123, 320, random_actions(4, seed=1), timing=SHORT)
    assert c["ends"] == 4 * 3 and c["localization"] == 4 * 3


def test_sub_envs_equal_single_envs_with_a_camera_at_its_own_rate() -> None:
    camera = {"rate": 45.0, "latency": 0.02}
    c = lockstep(3, 40, 320, random_actions(3, seed=4), timing=SHORT, camera=camera)
    assert c["ends"] == 3 * 3 and c["localization"] == 3 * 3


@pytest.mark.parametrize("estimator", ["ekf", "ukf", "pf"])
def test_sub_envs_equal_single_envs_with_latency_compensation(estimator: str) -> None:
    kw = {
        "camera": {"rate": 30.0, "latency": 0.06},
        "filter_config": {"latency_compensation": True, "history": 0.2},
        "estimator": estimator,
    }
    c = lockstep(2, 8, 320, random_actions(2, seed=6), timing=SHORT, **kw)
    assert c["ends"] == 2 * 3 and c["localization"] == 2 * 3


def test_equal_under_pure_pursuit_policy_with_goal_terminations() -> None:
    n = 3
    pp = PurePursuit(SHORT_PATH, n_envs=n)

    def act(obs: np.ndarray, fresh: np.ndarray) -> np.ndarray:
        return pp.predict(obs, episode_start=fresh)[0]

    c = lockstep(n, 5, 650, act, timing=Timing(episode_time=2.0), path=SHORT_PATH)
    assert c["ends"] >= n * 3
    assert c["goals"] >= n  # the policy really reaches the goal (terminated)


def test_equals_sync_vector_env_next_step_and_same_step() -> None:
    """Gymnasium's own SyncVectorEnv over single envs is the reference semantics."""
    n = 3
    for mode in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
        venv = make_vec(n, timing=SHORT, autoreset_mode=mode)
        sync = gym.vector.SyncVectorEnv(
            [lambda: gym.make(ENV_ID, timing=SHORT) for _ in range(n)], autoreset_mode=mode
        )
        vo, _ = venv.reset(seed=3)
        so, _ = sync.reset(seed=3)
        assert same(vo, so)
        rng = np.random.default_rng(2)
        ends = 0
        for k in range(230):
            a = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
            vo, vr, vt, vtr, vi = venv.step(a)
            so, sr, st, s_tr, si = sync.step(a)
            where = (mode, k)
            assert same(vo, so) and same(vr, sr) and same(vt, st) and same(vtr, s_tr), where
            for key in ("estimate", "covariance_diag", "error", "nees", "time", "progress"):
                assert same(vi[key], si[key]), (where, key)
            if mode == AutoresetMode.SAME_STEP and (st | s_tr).any():
                ends += 1
                m = st | s_tr
                assert same(vi["_final_obs"], si["_final_obs"]), where
                for i in np.flatnonzero(m):
                    assert same(vi["final_obs"][i], si["final_obs"][i]), where
                    fi, sfi = vi["final_info"], si["final_info"]
                    for key in ("state", "estimate", "error"):
                        assert same(fi[key][i], sfi[key][i]), (where, key)
                    for key, v in sfi["localization"].items():
                        if not key.startswith("_"):
                            assert fi["localization"][key][i] == v[i], (where, key)
        assert mode == AutoresetMode.NEXT_STEP or ends == 2


# -- autoreset semantics ---------------------------------------------------------------
def _off_field_start(n: int) -> np.ndarray:
    """Start states: sub-env 0 next to the left wall (driving backwards leaves the field
    on the 4th step), the others at the path start."""
    st = np.zeros((n, 6))
    st[0, 0] = -9.0
    return st


BACK = np.full(4, -1.0, dtype=np.float32)


def test_next_step_autoreset_returns_reset_obs_and_ignores_the_action() -> None:
    n = 2
    venv = make_vec(n, noise_scale=0.0)
    fresh_obs, _ = make_vec(1, noise_scale=0.0).reset(seed=0)
    single = gym.make(ENV_ID, noise_scale=0.0)
    single.reset(seed=1, options={"state": np.zeros(6)})
    venv.reset(seed=0, options={"state": _off_field_start(n)})
    for _ in range(4):
        obs, r, term, trunc, info = venv.step(np.stack([BACK, BACK]))
        so, sr, st, _, sinfo = single.step(BACK)
    assert term.tolist() == [True, False] and not trunc.any()
    assert r[0] < -9.0 and info["_localization"].tolist() == [True, False]
    # the step after the end: the action of sub-env 0 (NaN here) is ignored
    live = np.array([0.5, -0.2, 0.3, 0.9], dtype=np.float32)
    obs, r, term, trunc, info = venv.step(np.stack([np.full(4, np.nan, np.float32), live]))
    so, sr, st, _, sinfo = single.step(live)
    assert same(obs[0], fresh_obs[0])  # a fresh env's first observation
    assert r[0] == 0.0 and not term[0] and not trunc[0]
    assert r.dtype == np.float64 and term.dtype == np.bool_
    assert same(info["state"][0], np.zeros(6)) and info["time"][0] == 0.0
    assert all(info["reward_terms"][k][0] == 0.0 for k in info["reward_terms"])
    assert "localization" not in info
    # sub-env 1 took its action as usual
    assert same(obs[1], so) and r[1] == sr and same(info["state"][1], sinfo["state"])
    # and the next episode of sub-env 0 runs normally from the start
    obs, r, term, trunc, info = venv.step(np.stack([live, live]))
    assert r[0] != 0.0 and not same(info["state"][0], np.zeros(6))


def test_next_step_ignored_action_does_not_change_the_result() -> None:
    """The ignored slot's action (0, NaN, 1e9) leaves every output of that step alone."""
    results = []
    for bad in (0.0, np.nan, 1e9):
        venv = make_vec(2, timing=SHORT)
        venv.reset(seed=4, options={"state": _off_field_start(2)})
        for _ in range(4):
            venv.step(np.stack([BACK, BACK]))
        a = np.stack([np.full(4, bad, np.float32), BACK])
        results.append(venv.step(a))
    for res in results[1:]:
        for x, y in zip(results[0][:4], res[:4], strict=True):
            assert same(x, y)
        for k in ENV_KEYS + FILTER_KEYS:
            assert same(results[0][4][k], res[4][k]), k


@pytest.mark.parametrize("mode", ["SameStep", AutoresetMode.SAME_STEP])
def test_same_step_autoreset(mode: Any) -> None:
    n = 2
    venv = make_vec(n, autoreset_mode=mode)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    ref = make_vec(n)  # NEXT_STEP, same seeds: the terminal step is the same
    start = _off_field_start(n)
    venv.reset(seed=9, options={"state": start})
    ref.reset(seed=9, options={"state": start})
    single = gym.make(ENV_ID)  # sub-env 0's twin, to get its next episode's reset obs
    single.reset(seed=9, options={"state": start[0]})
    for k in range(4):
        obs, r, term, trunc, info = venv.step(np.stack([BACK, BACK]))
        ro, rr, rt, rtr, rinfo = ref.step(np.stack([BACK, BACK]))
        so, *_ = single.step(BACK)
        assert same(r, rr) and same(term, rt) and same(trunc, rtr)
        if k < 3:
            assert "final_obs" not in info and "final_info" not in info
            assert same(obs, ro)
    assert term.tolist() == [True, False]
    reset_obs, reset_info = single.reset()
    # the returned obs is already the next episode's first one; sub-env 1 is untouched
    assert same(obs[0], reset_obs) and not same(obs[0], ro[0])
    assert same(obs[1], ro[1])
    # the terminal observation and info
    assert info["_final_obs"].tolist() == [True, False]
    assert info["final_obs"].dtype == object and info["final_obs"][1] is None
    assert same(info["final_obs"][0], ro[0]) and same(info["final_obs"][0], so)
    fin = info["final_info"]
    assert info["_final_info"].tolist() == [True, False]
    assert fin["_state"].tolist() == [True, False]
    assert same(fin["state"][0], rinfo["state"][0])
    assert fin["reward_terms"]["off_field"][0] < 0.0
    assert fin["_localization"].tolist() == [True, False]
    for key, v in rinfo["localization"].items():
        assert fin["localization"][key][0] == v[0], key
    # the returned info describes the reset sub-env, like gymnasium's SyncVectorEnv
    assert same(info["state"][0], reset_info["state"])
    assert same(info["estimate"][0], reset_info["estimate"])
    assert info["time"][0] == 0.0
    # stepping on needs no extra reset; the episode continues from the start
    obs2, r2, *_ = venv.step(np.stack([BACK, BACK]))
    so2, sr2, *_ = single.step(BACK)
    assert same(obs2[0], so2) and r2[0] == sr2


def test_disabled_autoreset_and_reset_mask() -> None:
    n = 2
    venv = make_vec(n, autoreset_mode="Disabled")
    venv.reset(seed=2, options={"state": _off_field_start(n)})
    for _ in range(4):
        obs, r, term, trunc, info = venv.step(np.stack([BACK, BACK]))
    assert term.tolist() == [True, False]
    before = venv.states
    with pytest.raises(RuntimeError, match=r"\[0\]"):
        venv.step(np.stack([BACK, BACK]))
    assert same(venv.states, before)  # nothing moved
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": [True, False, True]})
    twin = gym.make(ENV_ID)  # sub-env 0's twin: same generator, reset once more
    twin.reset(seed=2, options={"state": _off_field_start(n)[0]})
    for _ in range(4):
        twin.step(BACK)
    t_obs, _ = twin.reset()
    obs2, info2 = venv.reset(options={"reset_mask": np.array([True, False])})
    assert same(obs2[0], t_obs) and same(info2["state"][0], np.zeros(6))
    assert same(obs2[1], obs[1]) and same(venv.states[1], before[1])  # untouched
    assert venv.np_random_seeds == (2, 3)
    obs3, r3, t3, tr3, _ = venv.step(np.stack([BACK, BACK]))
    assert not t3.any()
    so3, sr3, *_ = twin.step(BACK)
    assert same(obs3[0], so3) and r3[0] == sr3


# -- threads ---------------------------------------------------------------------------
def test_threads_bit_identical() -> None:
    # (at least FTC_THREAD_MIN_ROBOTS = 256 robots: fewer never start the threads)
    n, steps = 300, 200
    a_env = make_vec(n, timing=SHORT)
    b_env = make_vec(n, timing=SHORT, threads=True)
    assert b_env.threads and not a_env.threads
    oa, _ = a_env.reset(seed=11)
    ob, _ = b_env.reset(seed=11)
    assert same(oa, ob)
    rng = np.random.default_rng(3)
    ended = 0
    for _ in range(steps):
        a = rng.uniform(-1.2, 1.2, (n, 4))
        ra = a_env.step(a)
        rb = b_env.step(a)
        for x, y in zip(ra[:4], rb[:4], strict=True):
            assert same(x, y)
        for k in ENV_KEYS + FILTER_KEYS:
            assert same(ra[4][k], rb[4][k]), k
        if "localization" in ra[4]:
            for k, v in ra[4]["localization"].items():
                assert same(v, rb[4]["localization"][k]), k
        ended += int((ra[2] | ra[3]).sum())
    assert ended >= n  # every robot ended at least once
    assert same_state(a_env, b_env)


def same_tree(a: Any, b: Any, where: str) -> None:
    """Equal values, dtypes and shapes, recursively through dicts and tuples (NaN equals
    NaN)."""
    if isinstance(a, dict):
        assert list(a) == list(b), (where, list(a), list(b))
        for k in a:
            same_tree(a[k], b[k], f"{where}/{k}")
        return
    if isinstance(a, tuple):
        assert isinstance(b, tuple) and len(a) == len(b), where
        for j, (u, v) in enumerate(zip(a, b, strict=True)):
            same_tree(u, v, f"{where}[{j}]")
        return
    x, y = np.asarray(a), np.asarray(b)
    assert x.dtype == y.dtype and x.shape == y.shape, (where, x.dtype, y.dtype)
    if x.dtype == object:
        for u, v in zip(x.ravel(), y.ravel(), strict=True):
            same_tree(u, v, where)
    else:
        assert same(x, y), where


@pytest.mark.parametrize(
    ("n", "kwargs"),
    [
        (5, {}),  # the NEXT_STEP restarts in one C call (Pipeline.restart)
        (5, {"random_start": True}),  # restarts that draw a start: the Python sequence
        (300, {"threads": True}),
        (4, {"autoreset_mode": "SameStep"}),
    ],
    ids=["fast-restart", "random-start", "threads", "same-step"],
)
def test_restarts_in_one_call_equal_the_python_sequence(n: int, kwargs: dict[str, Any]) -> None:
    """The step with its NEXT_STEP restarts in one C call (``Pipeline.restart``) returns
    exactly what the step with the restarts done in Python (``start_episode``, the
    simulator's and the estimator's resets, the entries read from the structs) returns,
    through autoresets, for every kind of action array; an action of a sub-env being
    reset is ignored even when it is not finite."""
    fused = make_vec(n, timing=SHORT, **kwargs)
    general = make_vec(n, timing=SHORT, **kwargs)
    assert fused._fast_restart == (not kwargs.get("random_start", False))
    general._fast_restart = False
    same_tree(fused.reset(seed=2), general.reset(seed=2), "reset")
    rng = np.random.default_rng(4)
    ends = 0
    for k in range(260):
        a = rng.uniform(-1.2, 1.2, (n, 4))
        if k % 4 == 1:
            a = a.astype(np.float32)
        elif k % 4 == 2:
            a = np.asfortranarray(a)  # not C-contiguous: converted first
        elif k % 4 == 3:
            a = a.tolist()
        if k % 4 != 3 and fused._autoreset.any():
            a = np.array(a, copy=True)
            a[fused._autoreset] = np.nan
        rf, rg = fused.step(a), general.step(a)
        same_tree(rf, rg, f"step {k}")
        ends += int((rf[2] | rf[3]).sum())
    assert ends >= n  # through several autoresets
    assert same_state(fused, general)


def test_fused_step_errors_name_the_sub_env_and_change_nothing() -> None:
    env = make_vec(3)
    env.reset(seed=1)
    before = [x.copy() for x in env._state_arrays()]
    a = np.zeros((3, 4), dtype=np.float32)
    a[2, 1] = np.inf
    with pytest.raises(ValueError, match=r"sub-env 2 got .*inf"):
        env.step(a)
    with pytest.raises(ValueError, match=r"shape \(3, 4\)"):
        env.step(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="numeric"):
        env.step(np.full((3, 4), "x"))
    assert all(x.tobytes() == y.tobytes() for x, y in zip(before, env._state_arrays(), strict=True))


# -- vector-env contract ----------------------------------------------------------------
@pytest.mark.parametrize("observation", ["estimate", "truth", "raw"])
def test_vector_contract(observation: str) -> None:
    n = 5
    venv = make_vec(n, observation=observation, timing=SHORT)
    single = gym.make(ENV_ID, observation=observation, timing=SHORT)
    assert venv.num_envs == n
    assert venv.single_observation_space == single.observation_space
    assert venv.single_action_space == single.action_space
    assert venv.observation_space == gym.vector.utils.batch_space(single.observation_space, n)
    assert venv.action_space.shape == (n, 4)
    venv.action_space.seed(0)
    obs, info = venv.reset(seed=0)
    obs_again, _ = make_vec(n, observation=observation, timing=SHORT).reset(seed=0)
    assert same(obs, obs_again)  # reset(seed) is deterministic
    previous = [obs]
    for k in range(120):
        obs, rew, term, trunc, info = venv.step(venv.action_space.sample())
        assert obs.dtype == np.float32 and obs.shape == (n, *single.observation_space.shape)
        assert venv.observation_space.contains(obs), k
        assert rew.dtype == np.float64 and rew.shape == (n,)
        assert term.dtype == np.bool_ and term.shape == (n,)
        assert trunc.dtype == np.bool_ and trunc.shape == (n,)
        assert not (term & trunc).any()
        for key, v in info.items():
            if key.startswith("_"):
                continue
            mask = info[f"_{key}"]
            assert mask.dtype == np.bool_ and mask.shape == (n,), key
            if isinstance(v, dict):
                assert all(np.shape(x)[0] == n for x in v.values()), key
            else:
                assert np.shape(v)[0] == n, key
        # fresh arrays every step: nothing returned earlier is a view of a buffer
        for p in previous:
            assert not np.shares_memory(obs, p)
        previous = [obs]
        if observation != "raw":
            assert not any(np.shares_memory(info["estimate"], r) for r in venv._state_arrays())
        assert not any(np.shares_memory(info["state"], r) for r in venv._state_arrays())
    assert np.all(info["time"] >= 0.0)
    # a returned array modified by the caller changes nothing inside
    obs[:] = 1e6
    info["state"][:] = 1e6
    assert not np.any(venv.states == 1e6)


def test_reset_seed_determinism_and_options_state() -> None:
    n = 3
    venv = make_vec(n)
    o1, _ = venv.reset(seed=42)
    a = np.full((n, 4), 0.4)
    s1 = [venv.step(a)[0] for _ in range(5)]
    o2, _ = venv.reset(seed=42)
    s2 = [venv.step(a)[0] for _ in range(5)]
    assert same(o1, o2) and all(same(x, y) for x, y in zip(s1, s2, strict=True))
    assert venv.np_random_seeds == (42, 43, 44)
    o3, _ = venv.reset(seed=[42, 7, 44])
    assert same(o3[0], o1[0]) and same(o3[2], o1[2])
    with pytest.raises(ValueError, match="num_envs=3"):
        venv.reset(seed=[1, 2])
    # options["state"]: one (6,) state for all, or one per sub-env
    s = np.array([10.0, 20.0, 0.5, 0.0, 0.0, 0.0])
    _, info = venv.reset(seed=1, options={"state": s})
    assert same(info["state"], np.tile(s, (n, 1)))
    per = np.arange(18, dtype=float).reshape(n, 6) * 0.1
    _, info = venv.reset(seed=1, options={"state": per})
    assert same(info["state"], per) and same(venv.states, per)
    single = gym.make(ENV_ID)
    so, sinfo = single.reset(seed=2, options={"state": per[1]})
    vo, _ = venv.reset(seed=1, options={"state": per})
    assert same(vo[1], so)
    for bad in (np.zeros(5), np.zeros((n + 1, 6)), [np.nan] * 6, "abc"):
        with pytest.raises(ValueError, match="options"):
            venv.reset(options={"state": bad})


# -- validation --------------------------------------------------------------------------
def test_bad_actions_raise_and_leave_state_unchanged() -> None:
    n = 3
    venv = make_vec(n)
    single = gym.make(ENV_ID)
    venv.reset(seed=0)
    single.reset(seed=0)
    venv.step(np.zeros((n, 4)))
    before = (venv.states, venv.estimates, *(r.copy() for r in venv._state_arrays()))
    nan = np.zeros((n, 4), np.float32)
    nan[1, 2] = np.nan
    inf = np.zeros((n, 4))
    inf[2, 0] = np.inf
    with pytest.raises(ValueError, match="sub-env 1"):
        venv.step(nan)
    with pytest.raises(ValueError, match="sub-env 2"):
        venv.step(inf)
    for bad in (np.zeros((n, 3)), np.zeros(4), np.zeros((n + 1, 4)), "left", [["a"] * 4] * n, None):
        with pytest.raises(ValueError):
            venv.step(bad)
    # the single env rejects the same kinds of action with ValueError
    for bad in (np.array([0.0, np.nan, 0.0, 0.0]), np.zeros(3), "left"):
        with pytest.raises(ValueError):
            single.step(bad)
    after = (venv.states, venv.estimates, *venv._state_arrays())
    for x, y in zip(before, after, strict=True):
        assert x.tobytes() == y.tobytes()  # bit for bit (NaN included)
    # still usable, and a list of lists is a valid action
    obs, *_ = venv.step([[0.1, 0.1, 0.1, 0.1]] * n)
    assert obs.shape == (n, 16)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"num_envs": 0}, "num_envs"),
        ({"num_envs": -2}, "num_envs"),
        ({"num_envs": 2.5}, "num_envs"),
        ({"num_envs": True}, "num_envs"),
        ({"observation": "bogus"}, "observation"),
        ({"localization": "bogus"}, "localization"),
        ({"autoreset_mode": "bogus"}, "autoreset_mode"),
        ({"render_mode": "human"}, "render"),
        ({"render_mode": "rgb_array"}, "render"),
        ({"threads": 1}, "threads"),
        ({"filter_config": {"a": 1}}, "filter_config"),
    ],
)
def test_bad_constructor_args(kwargs: dict[str, Any], match: str) -> None:
    kw = {"num_envs": 2, **kwargs}
    with pytest.raises(ValueError, match=match):
        FTCMecanumVectorEnv(**kw)
    if "num_envs" not in kwargs:  # the same through make_vec
        with pytest.raises(ValueError, match=match):
            make_vec(2, **kwargs)


def test_unknown_override_and_step_before_reset() -> None:
    with pytest.raises(TypeError, match="unknown EnvConfig"):
        make_vec(2, noise_scal=0.0)
    venv = make_vec(2)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((2, 4)))


def test_core_bindings_check_their_array_sizes() -> None:
    # The C core reads raw pointers: every size it relies on is checked when the arrays
    # are bound, and a wrong array raises naming it, writing nothing.
    from ftc_gym.config import EnvConfig
    from ftc_gym.core import EKF_DTYPE, PACKET_DTYPE, CoreSimulator
    from ftc_gym.estimation.paper_ekf import PaperEKF

    n = 3
    sim = CoreSimulator(EnvConfig(), n)
    m = sim.model
    args = [m.params, m.images, m.path, sim.robots, sim.packets, sim.tasks, sim.actions]
    with pytest.raises(ValueError, match=r"readings must have shape \(3, 7\)"):
        _ftc_core.Batch(*args, np.zeros((n, 6), np.float32))
    with pytest.raises(TypeError, match="readings must be a numpy array of dtype float32"):
        _ftc_core.Batch(*args, np.zeros((n, 7)))
    with pytest.raises(ValueError, match=r"tasks must have shape \(3,\)"):
        _ftc_core.Batch(*args[:5], sim.tasks[:2].copy(), sim.actions)
    ekf = PaperEKF(EnvConfig(), n)
    fp = ekf.model.filter_params
    with pytest.raises(ValueError, match=r"ekf must have shape \(3,\)"):
        _ftc_core.Filter(fp, ekf.model.images, np.zeros(n, PACKET_DTYPE), np.zeros(2, EKF_DTYPE))
    before = ekf.ekf.copy()
    with pytest.raises(ValueError, match=r"mean0 must have shape \(1, 6\)"):
        ekf.reset(np.array([1]), np.zeros((1, 5)), np.zeros((1, 6, 6)))
    with pytest.raises(ValueError, match=r"rows must lie in \[0, 3\)"):
        ekf.reset(np.array([3]), np.zeros((1, 6)), np.zeros((1, 6, 6)))
    np.testing.assert_array_equal(ekf.ekf, before)


def test_step_outputs_check_their_robots_and_are_fresh_aligned_arrays() -> None:

    env = make_vec(4)
    env.reset(seed=0)
    loc = env._loc
    pipe = loc.pipeline()
    a = np.zeros((4, 4), np.float32)
    with pytest.raises(ValueError, match="outputs must hold 4 robots, they hold 3"):
        pipe.step_actions(a, None, _ftc_core.Outputs(SCHEMA, 3, 0.001))
    with pytest.raises(ValueError, match="need an assessor"):
        _ftc_core.Outputs(SCHEMA, 4, 0.001).fill(env._sim.batch)
    with pytest.raises(ValueError, match="generators must hold one per robot"):
        pipe.restart(np.ones(4, bool), env._rngs[:2], env._start[0], 0.0, loc.initial_variance)
    first = env.step(a)
    second = env.step(a)
    for x, y in (
        (first[0], second[0]),
        (first[4]["state"], second[4]["state"]),
        (first[4]["nees"], second[4]["nees"]),
    ):
        assert not np.shares_memory(x, y)  # each step's arrays are its own
    for key in ("state", "wheel_speeds", "estimate", "camera_visible", "rejected_readings"):
        assert first[4][key].ctypes.data % 64 == 0, key  # threads share no line at a chunk
    assert first[0].ctypes.data % 64 == 0 and first[1].ctypes.data % 64 == 0


# -- options gymnasium.make takes work in make_vec too ------------------------------
def test_policy_period_equals_single_envs_with_ends_inside_the_period() -> None:
    """Held actions (5 control steps): the short path's goal and the 2 s time limit end
    episodes, goals inside a period; each sub-env equals a single env under
    ``PolicyPeriod`` step for step through NEXT_STEP resets."""
    n = 3
    pp = PurePursuit(SHORT_PATH, n_envs=n)

    def act(obs: np.ndarray, fresh: np.ndarray) -> np.ndarray:
        return pp.predict(obs, episode_start=fresh)[0]

    c = lockstep(
        n, 11, 140, act, timing=Timing(episode_time=2.0), path=SHORT_PATH, policy_period=0.05
    )
    assert c["ends"] >= n * 2 and c["goals"] >= n and c["localization"] == c["ends"]


def test_policy_period_same_step_equals_sync_vector_env() -> None:
    n = 2
    kw = {"timing": Timing(episode_time=1.0), "policy_period": 0.03}
    mode = AutoresetMode.SAME_STEP
    venv = make_vec(n, autoreset_mode=mode, **kw)
    sync = gym.vector.SyncVectorEnv(
        [lambda: gym.make(ENV_ID, **kw) for _ in range(n)], autoreset_mode=mode
    )
    vo, _ = venv.reset(seed=8)
    so, _ = sync.reset(seed=8)
    rng = np.random.default_rng(4)
    ends = 0
    for k in range(80):
        a = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
        vo, vr, vt, vtr, vi = venv.step(a)
        so, sr, st, s_tr, si = sync.step(a)
        assert same(vo, so) and same(vr, sr) and same(vt, st) and same(vtr, s_tr), k
        for key in ("estimate", "time", "progress"):
            assert same(vi[key], si[key]), (k, key)
        ends += int((st | s_tr).sum())
    assert ends >= 2 * n  # 34 policy steps per 1 s episode


def test_make_vec_takes_max_episode_steps_and_policy_period() -> None:
    venv = make_vec(2, max_episode_steps=30, policy_period=0.02)
    assert venv.config.timing.episode_time == pytest.approx(0.6)
    venv.reset(seed=0)
    for _ in range(30):
        _, _, term, trunc, info = venv.step(np.zeros((2, 4), dtype=np.float32))
    assert trunc.all() and not term.any() and info["_localization"].all()
    assert np.allclose(info["time"], 0.6)
    with pytest.raises(ValueError, match="policy_period"):
        make_vec(2, policy_period=0.015)
    with pytest.raises(ValueError, match="max_episode_steps"):
        make_vec(2, max_episode_steps=0)
    assert make_vec(1, observation="raw").obs_names[-1] == "camera_valid"
    assert make_vec(1).obs_names[-1] == "distance_to_goal"


def test_openmp_wait_policy_is_set_only_while_the_core_loads() -> None:
    """The core's threads sleep at barriers (OMP_WAIT_POLICY=PASSIVE while its libgomp
    initialises); the process environment is left as it was, a user's value kept."""
    import os
    import subprocess
    import sys

    code = "import os, ftc_gym; print(os.environ.get('OMP_WAIT_POLICY'))"
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "None"
    out = subprocess.run(
        [sys.executable, "-c", code],
        env={**env, "OMP_WAIT_POLICY": "ACTIVE"},
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip() == "ACTIVE"


@pytest.mark.parametrize(
    "kwargs",
    [
        {},  # the fused step
        {"autoreset_mode": AutoresetMode.SAME_STEP},
        {"policy_period": 0.02},  # the general path
        {"observation": "raw"},
    ],
    ids=["fused", "same_step", "policy_period", "raw"],
)
@pytest.mark.parametrize("dtype", [">f8", ">f4"])
def test_big_endian_actions_are_read_by_value(kwargs: dict, dtype: str) -> None:
    """A non-native byte order is converted on every step path (wheels at 15 rad/s for
    0.5, not 8.5e-318); a big-endian NaN is refused and changes nothing."""
    n = 2
    venv, ref = make_vec(n, **kwargs), make_vec(n, **kwargs)
    venv.reset(seed=5)
    ref.reset(seed=5)
    a = np.tile([0.5, -0.25, 0.125, 1.0], (n, 1))
    out, want = venv.step(a.astype(dtype)), ref.step(a.astype(dtype[1:]))
    assert same(out[4]["wheel_speeds"], np.tile([15.0, -7.5, 3.75, 30.0], (n, 1)))
    assert same(out[0], want[0]) and same(out[4]["state"], want[4]["state"])
    bad = np.zeros((n, 4))
    bad[1, 3] = np.nan
    before = venv.states
    with pytest.raises(ValueError, match="sub-env 1"):
        venv.step(bad.astype(dtype))
    assert same(venv.states, before)


def test_numpy_integer_seeds_are_accepted_and_bad_seeds_refused() -> None:
    venv, ref = make_vec(2), make_vec(2)
    for seed in (np.int64(5), [np.int64(5), np.uint16(6)]):
        assert same(venv.reset(seed=seed)[0], ref.reset(seed=5)[0])
    for bad in (True, 5.0, -1, np.int64(-3), [5, True], [5, 6.0]):
        with pytest.raises(ValueError, match="seed"):
            venv.reset(seed=bad)


# -- the return schema (ftc_gym.schema): every step output declared once, in C -----------
def _names(group: str) -> list[str]:
    return [o.name for o in OUTPUTS if o.group == group]


def test_the_schema_table_names_every_output_once_in_its_group() -> None:
    assert len({o.name for o in OUTPUTS}) == len(OUTPUTS)
    assert _names("outcome") == ["reward", "reward_terms", "end", "terminated", "truncated"]
    assert _names("raw") == list(ENV_KEYS)
    assert _names("estimate") == list(FILTER_KEYS)
    width = {o.name: o.width for o in OUTPUTS}
    assert width["reward_terms"] == len(REWARD_TERMS) and width["features"] == 16
    assert width["state"] == 6 and width["wheel_speeds"] == 4 and width["nees"] == 0


def test_outputs_allocate_each_output_as_the_table_says() -> None:
    n = 3
    outs = _ftc_core.Outputs(SCHEMA, n, 0.001, True, True, True, True)
    for o in OUTPUTS:
        a = outs[o.name]
        want = (len(REWARD_TERMS), n) if o.name == "reward_terms" else (n, o.width)
        assert a.dtype == o.dtype and a.shape == (want if o.width else (n,)), o.name
        assert a.ctypes.data % 64 == 0 and a.flags.c_contiguous, o.name
    raw_only = _ftc_core.Outputs(SCHEMA, n, 0.001, False, True, False, False)
    with pytest.raises(KeyError, match="reward"):
        raw_only["reward"]


def test_both_envs_info_keys_come_from_the_table() -> None:
    """The single env's info is the N = 1 view of the vector env's: the same keys in the
    same order (raw entries, reward_terms, the estimate's), scalars where the vector env
    has (N,) arrays; the vector env adds one "_key" mask per key. A reset's info also
    names the estimator."""
    keys = [*_names("raw"), "reward_terms", *_names("estimate")]
    env = gym.make("FTCMecanum-v0")
    _, info = env.reset(seed=1)
    assert list(info) == [*keys, "estimator"]
    _, _, _, _, info = env.step(np.zeros(4, np.float32))
    assert list(info) == keys
    assert type(info["nees"]) is float and type(info["camera_visible"]) is bool
    assert type(info["camera_image"]) is int and info["state"].shape == (6,)
    venv = FTCMecanumVectorEnv(2)
    _, vinfo = venv.reset(seed=1)
    assert list(vinfo) == keys + ["_" + k for k in keys] + ["estimator", "_estimator"]
    _, _, _, _, vinfo = venv.step(np.zeros((2, 4), np.float32))
    assert list(vinfo) == keys + ["_" + k for k in keys]
    assert vinfo["nees"].shape == (2,) and vinfo["state"].shape == (2, 6)
    assert list(vinfo["reward_terms"]) == list(REWARD_TERMS) == list(info["reward_terms"])


def test_the_schema_checks_the_names_against_the_c_enums() -> None:
    with pytest.raises(ValueError, match="term_names must name the 5 reward terms"):
        _ftc_core.Schema(REWARD_TERMS[:4], END_NAMES)
    with pytest.raises(ValueError, match="end_names must name the 4 episode ends"):
        _ftc_core.Schema(REWARD_TERMS, (*END_NAMES, "extra"))


A = np.array([0.5, 0.3, 0.4, 0.6], dtype=np.float32)


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_copied_vector_env_continues_as_the_original(how: str) -> None:
    v = FTCMecanumVectorEnv(4)
    v.reset(seed=0)
    for _ in range(5):
        v.step(np.tile(A, (4, 1)))
    c = copy.deepcopy(v) if how == "deepcopy" else pickle.loads(pickle.dumps(v))
    for _ in range(10):
        a, b = v.step(np.tile(A, (4, 1))), c.step(np.tile(A, (4, 1)))
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_array_equal(v.reset(seed=3)[0], c.reset(seed=3)[0])


def test_bad_seed_list_leaves_vector_env_unchanged() -> None:
    v = FTCMecanumVectorEnv(4)
    v.reset(seed=0)
    for _ in range(10):
        v.step(np.tile(A, (4, 1)))
    states, est = v.states, v.estimates
    for bad in ([5, 6, -1, 7], [5, 6, 1.5, 7], [5, 6, True, 7], [5, 6, 7], 3.2):
        with pytest.raises(ValueError, match="seed"):
            v.reset(seed=bad)
        np.testing.assert_array_equal(v.states, states)
        np.testing.assert_array_equal(v.estimates, est)
    with pytest.raises(ValueError, match="options\\['state'\\]"):
        v.reset(seed=1, options={"state": np.full((4, 6), np.nan)})
    np.testing.assert_array_equal(v.states, states)
    # and stepping goes on as if nothing happened
    ref = FTCMecanumVectorEnv(4)
    ref.reset(seed=0)
    for _ in range(10):
        ref.step(np.tile(A, (4, 1)))
    np.testing.assert_array_equal(v.step(np.tile(A, (4, 1)))[0], ref.step(np.tile(A, (4, 1)))[0])
