"""Every built-in estimator ("ekf", "ukf", "pf") through every env, and the seam's promises
(issue 24, item 1).

Each estimator runs in the single env (``gymnasium.make``), the wrapper over a raw
``FTCMecanumEnv`` (direct and with a wrapper between) and the vector env, where sub-env i
seeded ``s`` equals the single env seeded ``s + i`` bit for bit through autoresets
(NEXT_STEP and SAME_STEP, with and without a policy period). The truth does not depend on
the estimator; the particle filter's draws are its own, seeded from the env's generator;
names, presets and filter files reach every entry point. The UKF is compared with itself
(and with the truth), not with the EKF.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import pickle
from pathlib import Path as FsPath
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from conftest import driving_actions
from gymnasium.envs.registration import EnvSpec
from gymnasium.vector import AutoresetMode
from test_vector import ENV_ID, ENV_KEYS, FILTER_KEYS, lockstep, make_vec, random_actions, same

from ftc_gym import Timing
from ftc_gym.agents.pure_pursuit import PurePursuit
from ftc_gym.cli import main
from ftc_gym.config import FilterConfig, filter_config_of, filter_config_presets, make_config
from ftc_gym.env import FTCMecanumEnv
from ftc_gym.estimation.builtin import ESTIMATORS
from ftc_gym.estimation.modes import MODES
from ftc_gym.estimation.peers import FilterpyEKF
from ftc_gym.estimation.wrapper import LocalizationWrapper

#: A few particles keep the PF fast; the gate makes ``camera_gated`` count something.
FAST = {"particles": 32, "gate": 0.95}
SHORT = Timing(episode_time=1.0)  # 100 control steps: autoresets come soon
#: What a trace records of each step's info (the filter's entries and the truth).
TRACE_KEYS = ("state", *FILTER_KEYS)


def short_kwargs(estimator: str, **extra: Any) -> dict[str, Any]:
    """``gymnasium.make`` / ``make_vec`` keywords: ``estimator``, few particles, 1 s."""
    return {"estimator": estimator, "filter_config": FAST, "timing": SHORT, **extra}


def trace(
    env: gym.Env,
    seed: int | None,
    episodes: int,
    steps: int = 10**6,
    keys: tuple[str, ...] = TRACE_KEYS,
) -> list[Any]:
    """Everything ``env`` returns over ``episodes`` episodes (``reset(seed=seed)`` first,
    then ``reset()`` without a seed), at most ``steps`` steps each, driven by
    :func:`conftest.driving_actions` (robot 0's, by step of the episode): of the infos the
    entries ``keys`` and the episode's ``localization`` summary."""
    out: list[Any] = []
    obs, info = env.reset(seed=seed)
    for _ in range(episodes):
        out.append((obs, {k: np.copy(info[k]) for k in keys}))
        for k in range(steps):
            obs, r, term, trunc, info = env.step(driving_actions(k, 1)[0])
            out.append((obs, r, term, trunc, {k: np.copy(info[k]) for k in keys}))
            if term or trunc:
                out.append(info.get("localization", {}))
                break
        obs, info = env.reset()
    return out


def assert_traces_equal(a: list[Any], b: list[Any]) -> None:
    """Two traces are equal bit for bit (NaN equals NaN), step for step."""
    assert len(a) == len(b)
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        if isinstance(x, dict):  # an info subset or an episode's localization summary
            assert x.keys() == y.keys(), k
            for key in x:
                assert same(x[key], y[key]), (k, key, x[key], y[key])
        else:
            assert len(x) == len(y), k
            for i, (u, v) in enumerate(zip(x, y, strict=True)):
                if isinstance(u, dict):
                    assert_traces_equal([u], [v])
                else:
                    assert same(u, v), (k, i, u, v)


def column(tr: list[Any], key: str) -> np.ndarray:
    """The info entry ``key`` of every step of a trace, stacked."""
    return np.array([step[-1][key] for step in tr if isinstance(step, tuple)])


# -- the vector env: sub-env i equals the single env seeded s + i ---------------------------
@pytest.mark.parametrize("policy_period", [None, 0.03], ids=["every-step", "held"])
@pytest.mark.parametrize("estimator", ["ekf", "ukf", "pf"])
def test_sub_env_i_equals_the_single_env_next_step(
    estimator: str, policy_period: float | None
) -> None:
    """NEXT_STEP: every info entry, the estimate's covariance, NEES, NIS, fused and gated
    fixes and the episode's ``localization`` metrics, through two autoresets. With the
    policy period the 1 s episode ends inside a period, where the vector env holds the
    ended sub-env's filter (the PF's particles too) while the others drive on."""
    held = {} if policy_period is None else {"policy_period": policy_period}
    steps = 230 if policy_period is None else 80
    c = lockstep(3, 21, steps, random_actions(3, seed=5), **short_kwargs(estimator, **held))
    assert c["resets"] >= 6 and c["localization"] == c["ends"] >= 6


def same_step_run(kwargs: dict[str, Any], steps: int) -> tuple[int, int]:
    """The vector env in SAME_STEP mode against Gymnasium's SyncVectorEnv over single envs
    (sub-env i seeded ``s + i``), every entry compared, the final infos too. Returns the
    episode ends and the gated camera fixes seen."""
    n, mode = 3, AutoresetMode.SAME_STEP
    venv = make_vec(n, autoreset_mode=mode, **kwargs)
    sync = gym.vector.SyncVectorEnv(
        [lambda: gym.make(ENV_ID, **kwargs) for _ in range(n)], autoreset_mode=mode
    )
    vo, _ = venv.reset(seed=13)
    so, _ = sync.reset(seed=13)
    assert same(vo, so)
    rng = np.random.default_rng(6)
    ends = gated = 0
    for k in range(steps):
        a = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
        vout, sout = venv.step(a), sync.step(a)
        for x, y in zip(vout[:4], sout[:4], strict=True):
            assert same(x, y), k
        vi, si = vout[4], sout[4]
        for key in ENV_KEYS + FILTER_KEYS:
            assert same(vi[key], si[key]), (k, key)
        gated += int(np.sum(si["camera_gated"]))
        ended = sout[2] | sout[3]
        for i in np.flatnonzero(ended):
            ends += 1
            assert same(vi["final_obs"][i], si["final_obs"][i]), k
            fi, sfi = vi["final_info"], si["final_info"]
            for key in FILTER_KEYS:
                assert same(fi[key][i], sfi[key][i]), (k, key)
            for key, v in sfi["localization"].items():
                if not key.startswith("_"):
                    assert same(fi["localization"][key][i], v[i]), (k, key)
    return ends, gated


@pytest.mark.parametrize("policy_period", [None, 0.03], ids=["every-step", "held"])
@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_sub_env_i_equals_the_single_env_same_step(
    estimator: str, policy_period: float | None
) -> None:
    held = {} if policy_period is None else {"policy_period": policy_period}
    steps = 230 if policy_period is None else 80
    ends, gated = same_step_run(short_kwargs(estimator, **held), steps)
    assert ends >= 6
    assert gated > 0  # the gated count is compared on fixes that were gated


def test_the_vector_env_holds_an_ended_pf_sub_env() -> None:
    """Actions held for 3 control steps: sub-env 0 leaves the field on the 4th control step
    (inside its 2nd period) while the others drive on; those run out of time inside their
    34th period while sub-env 0's next episode drives on. On the step each ends, its
    particles and PF state are what the single env's are when it stops."""
    n, kw = 3, short_kwargs("pf", policy_period=0.03)
    venv = make_vec(n, **kw)
    start = np.zeros((n, 6))
    start[0, 0] = -9.0  # next to the left wall: driving backwards leaves the field
    venv.reset(seed=30, options={"state": start})
    singles = [gym.make(ENV_ID, **kw) for _ in range(n)]
    for i, e in enumerate(singles):
        e.reset(seed=30 + i, options={"state": start[i]})
    rng = np.random.default_rng(3)
    live = np.ones(n, dtype=bool)
    ended_at = np.zeros(n, dtype=int)
    for k in range(40):
        a = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
        a[0] = -1.0
        _, _, term, trunc, _ = venv.step(a)
        for i in np.flatnonzero(live):  # each sub-env until its first episode ends
            _, _, t, tr, _ = singles[i].step(a[i])
            assert term[i] == t and trunc[i] == tr, (k, i)
            est = singles[i].get_wrapper_attr("estimator")
            mine = venv.estimator.particles.reshape(n, -1)[i]
            assert mine.tobytes() == est.particles.tobytes(), (k, i)
            assert venv.estimator.pf[i].tobytes() == est.pf[0].tobytes(), (k, i)
            live[i], ended_at[i] = not (t or tr), k
    assert not live.any() and ended_at[0] == 1 and (ended_at[1:] == 33).all(), ended_at


# -- the wrapper over a raw env ----------------------------------------------------------
@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_the_wrapper_over_a_raw_env_equals_make(estimator: str) -> None:
    """``LocalizationWrapper(FTCMecanumEnv(...), estimator=name)`` directly on the raw env
    (the one-call step) and with a wrapper between (the env's step, then the filter's)
    equal ``gymnasium.make(..., estimator=name)`` over two episodes."""
    config = make_config(None, timing=SHORT)

    def wrapped(between: bool) -> gym.Env:
        raw: gym.Env = FTCMecanumEnv(config)
        raw = gym.Wrapper(raw) if between else raw
        return LocalizationWrapper(raw, filter_config=FAST, estimator=estimator)

    ref = trace(gym.make(ENV_ID, **short_kwargs(estimator)), 8, 2)
    for between in (False, True):
        env = wrapped(between)
        assert env.estimator_name == estimator
        assert_traces_equal(trace(env, 8, 2), ref)


# -- the truth does not depend on the estimator ---------------------------------------------
def test_the_truth_does_not_depend_on_the_estimator() -> None:
    """The same seed: bit-identical true states with ekf, ukf, pf and without any filter
    (``observation="raw"``), over three episodes without a new seed (the PF's seeding
    spawns a child of the env's generator; it draws none of the env's numbers), in the
    single env and the vector env."""
    timing = {"timing": SHORT}
    raw_env = gym.make(ENV_ID, observation="raw", **timing)
    raw = column(trace(raw_env, 4, 3, keys=("state",)), "state")
    for estimator in ESTIMATORS:
        env = gym.make(ENV_ID, **short_kwargs(estimator))
        assert same(column(trace(env, 4, 3), "state"), raw), estimator
    states = {}
    for estimator in (*ESTIMATORS, None):
        kw = {"observation": "raw", **timing} if estimator is None else short_kwargs(estimator)
        venv = make_vec(3, **kw)
        _, info = venv.reset(seed=4)
        seq = [info["state"]]
        for k in range(330):  # three episodes each, through NEXT_STEP autoresets
            seq.append(venv.step(driving_actions(k, 3))[4]["state"])
        states[estimator] = np.array(seq)
    for estimator in ESTIMATORS:
        assert same(states[estimator], states[None]), estimator


# -- the particle filter's own random stream --------------------------------------------------
def test_the_pf_is_seeded_from_the_env_seed() -> None:
    """Noise-free, so the truth is the same whatever the seed: the PF's estimates repeat
    for the same seed, differ for another seed and in the next episode (a new stream from
    the env's generator), while the EKF's do not change with the seed at all."""
    kw = short_kwargs("pf", noise_scale=0.0)
    first = trace(gym.make(ENV_ID, **kw), 3, 2, steps=40)
    assert_traces_equal(trace(gym.make(ENV_ID, **kw), 3, 2, steps=40), first)
    other = trace(gym.make(ENV_ID, **kw), 4, 2, steps=40)
    assert same(column(other, "state"), column(first, "state"))
    assert not np.array_equal(column(other, "estimate"), column(first, "estimate"))
    one, two = np.split(column(first, "estimate"), 2)
    assert not np.array_equal(one, two)  # episode 2 draws a stream of its own
    ekf = {s: trace(gym.make(ENV_ID, **short_kwargs("ekf", noise_scale=0.0)), s, 1) for s in (3, 4)}
    assert_traces_equal(ekf[3], ekf[4])


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copied_pf_env_continues_identically(how: str) -> None:
    """A stepped single env and vector env with the PF, copied: the copy and the original
    continue bit for bit through the episode's end and the next (unseeded) episode."""
    dup = copy.deepcopy if how == "deepcopy" else lambda e: pickle.loads(pickle.dumps(e))
    env = gym.make(ENV_ID, **short_kwargs("pf"))
    env.reset(seed=2)
    for k in range(37):
        env.step(driving_actions(k, 1)[0])
    twin = dup(env)
    assert_traces_equal(trace(twin, None, 2), trace(env, None, 2))
    venv = make_vec(3, **short_kwargs("pf"))
    venv.reset(seed=2)
    act = random_actions(3, seed=1)
    for _ in range(37):
        venv.step(act(None, None))
    vtwin = dup(venv)
    for k in range(150):  # through an autoreset of every sub-env
        a = act(None, None)
        x, y = venv.step(a), vtwin.step(a)
        for key in FILTER_KEYS:
            assert same(x[4][key], y[4][key]), (k, key)
    for a, b in zip(venv._state_arrays(), vtwin._state_arrays(), strict=True):
        assert a.tobytes() == b.tobytes()


# -- the names in the spec --------------------------------------------------------------------
@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_the_spec_recreates_the_estimator(estimator: str) -> None:
    """``env.spec`` through its JSON and ``gymnasium.make(spec)``: the same estimator and
    filter settings, the same episode."""
    kw = {**short_kwargs(estimator), "timing": {"episode_time": 1.0}}
    env = gym.make(ENV_ID, **kw)
    spec = EnvSpec.from_json(env.spec.to_json())
    again = gym.make(spec)
    assert again.get_wrapper_attr("estimator_name") == estimator
    assert again.get_wrapper_attr("estimator").kind == estimator
    assert again.get_wrapper_attr("filter_config") == filter_config_of(FAST)
    assert_traces_equal(trace(again, 5, 1), trace(env, 5, 1))


@pytest.mark.parametrize(
    "name",
    [
        "kalman",
        "EKF",
        "",
    ],
)
def test_a_bad_estimator_name_lists_the_names(name: str) -> None:
    listed = r"\('ekf', 'ukf', 'pf'\)"
    with pytest.raises(ValueError, match=rf"estimator must be one of {listed}.*{name!r}"):
        gym.make(ENV_ID, estimator=name)
    with pytest.raises(ValueError, match=listed):
        make_vec(2, estimator=name)
    with pytest.raises(ValueError, match=listed):
        LocalizationWrapper(FTCMecanumEnv(), estimator=name)


# -- filter configurations by preset and by file ------------------------------------------
@pytest.fixture
def substep_file(tmp_path: FsPath) -> FsPath:
    """A JSON file of FilterConfig fields (what ``ftc-gym tune`` writes): the sub-stepped
    prediction, few particles."""
    f = tmp_path / "tuned.json"
    f.write_text(json.dumps({"prediction": "substep", "particles": 32}))
    return f


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_presets_and_a_file_reach_make_and_make_vec(estimator: str, substep_file: FsPath) -> None:
    """``"paper"`` is the default bit for bit; ``"consistent"`` is the sub-stepped
    prediction (it changes the estimates); a file's fields arrive in both envs."""
    presets = filter_config_presets()
    kw = {"estimator": estimator, "timing": SHORT}
    traces = {
        fc: trace(gym.make(ENV_ID, filter_config=fc, **kw), 6, 1, steps=50)
        for fc in (None, "paper", "consistent", str(substep_file))
    }
    assert_traces_equal(traces["paper"], traces[None])
    ref = gym.make(ENV_ID, filter_config=FilterConfig(prediction="substep"), **kw)
    assert_traces_equal(traces["consistent"], trace(ref, 6, 1, steps=50))
    assert not np.array_equal(
        column(traces["consistent"], "estimate"), column(traces[None], "estimate")
    )
    from_file = FilterConfig(prediction="substep", particles=32)
    venvs = {}
    for fc, want in (("consistent", presets["consistent"]), (substep_file, from_file)):
        env = gym.make(ENV_ID, filter_config=fc, **kw)
        assert env.get_wrapper_attr("filter_config") == want
        venv = make_vec(2, filter_config=fc, **kw)
        assert venv.filter_config == want
        venv.reset(seed=6)
        for k in range(50):
            venvs[fc] = venv.step(driving_actions(k, 2))[4]["estimate"]
    # sub-env 0 seeded 6 is the single env seeded 6 (driving_actions' robot 0 drives both)
    assert same(venvs["consistent"][0], column(traces["consistent"], "estimate")[-1])
    if estimator != "pf":  # the file's other field is the particle count
        assert same(venvs[substep_file], venvs["consistent"])


@pytest.mark.parametrize(
    ("content", "error", "match"),
    [
        (None, FileNotFoundError, "does not exist"),  # no such file
        ("{not json", ValueError, "is not JSON"),
        ('["prediction"]', ValueError, "must hold a JSON object"),
        (
            '{"partciles": 32}',
            ValueError,
            r"unknown key\(s\) 'partciles' \(did you mean 'particles'\?\)",
        ),
        ('{"particles": 0}', ValueError, r"FilterConfig.particles must be an int in \[1, "),
    ],
)
def test_a_bad_filter_file_is_named(
    tmp_path: FsPath, content: str | None, error: type[Exception], match: str
) -> None:
    f = tmp_path / "bad.json"
    if content is not None:
        f.write_text(content)
    named = rf"filter config file '{f}'.*{match}"
    for build in (
        lambda: gym.make(ENV_ID, filter_config=str(f)),
        lambda: make_vec(2, filter_config=f),
        lambda: LocalizationWrapper(FTCMecanumEnv(), filter_config=str(f)),
    ):
        with pytest.raises(error, match=named):
            build()


def test_a_bad_preset_is_named_with_the_presets(
    tmp_path: FsPath, capsys: pytest.CaptureFixture[str]
) -> None:
    said = r"filter_config 'consistant' is neither a preset \('paper', 'consistent'\)"
    with pytest.raises(ValueError, match=said):
        gym.make(ENV_ID, filter_config="consistant")
    with pytest.raises(ValueError, match=said):
        make_vec(2, filter_config="consistant")
    out = tmp_path / "o"
    argv = ["reproduce", "--quick", "--no-figures", "--no-progress", "--out", str(out)]
    assert main([*argv, "--filter-config", "consistant"]) == 2
    err = capsys.readouterr().err
    assert "--filter-config" in err and "'consistant' is neither a preset" in err
    assert not out.exists()  # refused before any trial ran


def test_reproduce_runs_the_ukf_with_a_filter_file(
    tmp_path: FsPath, substep_file: FsPath, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "rep"
    argv = ["reproduce", "--quick", "--estimator", "ukf", "--filter-config", str(substep_file)]
    assert main([*argv, "--no-figures", "--no-progress", "--workers", "1", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    run = summary["run"]
    assert run["estimator"] == "ukf"
    want = FilterConfig(prediction="substep", particles=32)
    assert run["filter_config"] == json.loads(json.dumps(dataclasses.asdict(want)))
    for mode in MODES:
        assert np.isfinite(summary[mode]["rmse_xy"]["mean"]), mode
    capsys.readouterr()


def test_evaluate_runs_pure_pursuit_on_the_pf(
    tmp_path: FsPath, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "ev"
    argv = ["evaluate", "--policy", "pure-pursuit", "--episodes", "2", "--estimator", "pf"]
    assert main([*argv, "--no-progress", "--out", str(out)]) == 0
    row = json.loads((out / "evaluation.json").read_text())["pure-pursuit"]
    assert row["episodes"] == 2 and row["env_kwargs"]["estimator"] == "pf"
    assert np.isfinite(row["rmse_xy"]) and row["rmse_xy"] < 20.0
    capsys.readouterr()


# -- a start off the truth ------------------------------------------------------------------
@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_estimator_start_starts_each_builtin_off_the_truth(estimator: str) -> None:
    """``reset(options={"estimator_start": mean})``: the estimate starts at ``mean`` (the
    PF at its particles' mean, drawn around it), the truth as without it; the offset is
    still there after a few steps; sub-env i of the vector env equals the single env."""
    off = np.array([[3.0, -2.0, 0.1, 0.0, 0.0, 0.0]]) + np.arange(3)[:, None] * 0.5
    plain = gym.make(ENV_ID, **short_kwargs(estimator))
    _, ref = plain.reset(seed=7)
    env = gym.make(ENV_ID, **short_kwargs(estimator))
    _, info = env.reset(seed=7, options={"estimator_start": off[0]})
    assert same(info["state"], ref["state"])
    atol = 0.02 if estimator == "pf" else 1e-12  # 32 draws of N(mean, 1e-4 I)
    np.testing.assert_allclose(info["estimate"], off[0], rtol=0, atol=atol)
    for k in range(5):
        info = env.step(driving_actions(k, 1)[0])[4]
    assert info["error"][0] > 2.0 and info["error"][1] < -1.0  # started off, not snapped
    venv = make_vec(3, **short_kwargs(estimator))
    _, vinfo = venv.reset(seed=7, options={"estimator_start": off})
    singles = [gym.make(ENV_ID, **short_kwargs(estimator)) for _ in range(3)]
    infos = [
        e.reset(seed=7 + i, options={"estimator_start": off[i]})[1] for i, e in enumerate(singles)
    ]
    for k in range(20):
        for i in range(3):
            for key in FILTER_KEYS:
                assert same(vinfo[key][i], infos[i][key]), (k, i, key)
        a = random_actions(3, seed=k)(None, None)
        vinfo = venv.step(a)[4]
        infos = [e.step(a[i])[4] for i, e in enumerate(singles)]


# -- finite through whole episodes ------------------------------------------------------------
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_three_full_episodes_stay_finite(estimator: str, mode: str) -> None:
    """Pure pursuit on the estimate, the default settings (the PF's 512 particles), three
    full episodes (sub-envs seeded 0, 1, 2): no ``NonFiniteEstimate``, every estimate and
    variance finite; with the camera the position RMSE over the three is below 5 in."""
    n = 3
    venv = make_vec(n, estimator=estimator, localization=mode)
    pp = PurePursuit(n_envs=n)
    obs, _ = venv.reset(seed=0)
    fresh = np.ones(n, dtype=bool)
    summaries: dict[int, dict[str, float]] = {}
    while len(summaries) < n:
        obs, _, term, trunc, info = venv.step(pp.predict(obs, episode_start=fresh)[0])
        fresh = term | trunc
        assert np.isfinite(info["estimate"]).all() and np.isfinite(info["covariance_diag"]).all()
        for i in np.flatnonzero(info.get("_localization", ())):
            loc = info["localization"]
            summaries.setdefault(int(i), {"rmse_xy": loc["rmse_xy"][i], "steps": loc["steps"][i]})
    steps = np.array([s["steps"] for s in summaries.values()])
    rmse = np.array([s["rmse_xy"] for s in summaries.values()])
    assert np.isfinite(rmse).all() and (steps >= 1000).all()  # whole 10-15 s episodes
    if mode == "model+odometry+camera":
        assert np.sqrt(np.sum(steps * rmse**2) / np.sum(steps)) < 5.0


@pytest.mark.parametrize("estimator", ["ekf", "pf"])
def test_the_oracle_observes_the_truth_at_reset(estimator: str) -> None:
    """``observation="truth"`` at reset is the true start, not the estimate: the particle
    filter's mean (drawn particles) and a given ``estimator_start`` are not the truth."""
    start = {"estimator_start": np.array([1.0, -2.0, 0.1, 0.0, 0.0, 0.0])}
    kw = {"estimator": estimator, "observation": "truth", "localization": "model+odometry"}
    env = gym.make(ENV_ID, **kw)
    venv = make_vec(2, **kw)
    for options in (None, start):
        obs, info = env.reset(seed=3, options=options)
        assert np.array_equal(obs[:6], info["state"].astype(np.float32))
        if estimator == "pf" or options is not None:  # else the estimate starts at the truth
            assert not np.array_equal(info["estimate"][:3], info["state"][:3])
        vobs, vinfo = venv.reset(seed=3, options=options)
        assert np.array_equal(vobs[:, :6], vinfo["state"].astype(np.float32))


def test_the_reset_info_names_the_estimator() -> None:
    """``info["estimator"]`` at reset: a built-in's name, a peer's, a user's class name;
    per sub-env in the vector env, as a sync vector env of single envs gives it."""
    _, info = gym.make(ENV_ID, estimator="ukf").reset(seed=0)
    assert info["estimator"] == "ukf"
    _, info = make_vec(3, estimator="pf").reset(seed=0)
    assert info["estimator"].tolist() == ["pf"] * 3 and info["_estimator"].all()
    sync = gym.make_vec(ENV_ID, 2, vectorization_mode="sync", estimator="pf")
    assert sync.reset(seed=0)[1]["estimator"].tolist() == ["pf", "pf"]
    from test_estimator_seam import NumpyEKF  # a user's estimator: its class's name

    assert gym.make(ENV_ID, estimator=NumpyEKF).reset(seed=0)[1]["estimator"] == "NumpyEKF"
    peer = gym.make(ENV_ID, estimator=FilterpyEKF)
    assert peer.reset(seed=0)[1]["estimator"] == "filterpy-ekf"
