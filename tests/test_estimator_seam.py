"""The estimator seam: a numpy estimator (examples/numpy_estimator.py) through the
wrapper, ``gymnasium.make`` and the vector env, and what the seam refuses."""

from __future__ import annotations

import importlib.util
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import ftc_gym  # noqa: F401
from ftc_gym.config import EnvConfig, FilterConfig
from ftc_gym.core import PACKET_DTYPE
from ftc_gym.env import FTCMecanumEnv
from ftc_gym.errors import NonFiniteAction
from ftc_gym.estimation.base import Estimator, NonFiniteEstimate
from ftc_gym.estimation.paper_ekf import PaperEKF
from ftc_gym.estimation.wrapper import LocalizationWrapper
from ftc_gym.vector import FTCMecanumVectorEnv

_spec = importlib.util.spec_from_file_location(
    "numpy_estimator", Path(__file__).parents[1] / "examples" / "numpy_estimator.py"
)
assert _spec is not None and _spec.loader is not None
numpy_estimator = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(numpy_estimator)
NumpyEKF = numpy_estimator.NumpyEKF


def _factory(config: EnvConfig, n: int) -> Estimator:
    return NumpyEKF(config, n)


def _actions(k: int) -> np.ndarray:
    return (0.5 + 0.3 * np.sin(0.01 * k + np.arange(4))).astype(np.float32)


def _run(env: gym.Env, steps: int) -> tuple[list[np.ndarray], list[np.ndarray], dict]:
    obs, info = env.reset(seed=11)
    obs_l, est_l = [obs], [info["estimate"]]
    for k in range(steps):
        obs, _, term, trunc, info = env.step(_actions(k))
        obs_l.append(obs)
        est_l.append(info["estimate"])
        if term or trunc:
            break
    return obs_l, est_l, info


def test_the_example_is_an_estimator() -> None:
    est = NumpyEKF(EnvConfig(), 3)
    assert isinstance(est, Estimator)
    assert isinstance(PaperEKF(EnvConfig(), 3), Estimator)
    # the class itself is a factory (config, n) -> Estimator, as the README writes it
    env = gym.make("FTCMecanum-v0", estimator=NumpyEKF)
    env.reset(seed=1)
    _, _, _, _, info = env.step(_actions(0))
    assert type(env.get_wrapper_attr("estimator")) is NumpyEKF
    assert np.isfinite(info["estimate"]).all()


def test_the_example_reads_its_noise_model_from_the_filter_settings() -> None:
    fc = FilterConfig(velocity_var=0.7, encoder_floor=0.01)
    env = gym.make("FTCMecanum-v0", estimator=NumpyEKF, filter_config=fc)
    est = env.get_wrapper_attr("estimator")
    assert est.fc == fc
    assert est.Q[3, 3] == 0.7
    # the same settings in the built-in filter: the two still agree (the default's
    # noise model would not: its estimates differ by more than 1e-3 in)
    ref = gym.make("FTCMecanum-v0", filter_config=fc)
    default = gym.make("FTCMecanum-v0")
    e1, e2, e3 = (np.array(_run(e, 300)[1]) for e in (env, ref, default))
    assert np.abs(e1 - e2)[:, :2].max() < 1e-3
    assert np.abs(e1 - e3)[:, :2].max() > 1e-3


def test_numpy_ekf_through_make_tracks_the_builtin_filter() -> None:
    """The same equations in numpy and in C, on the same packets: the estimates agree to
    float32 rounding of the readings (the C filter reads them rounded) over a whole
    episode; the episode's scores come from the numpy filter's mean and covariance."""
    ours = gym.make("FTCMecanum-v0", estimator=_factory)
    ref = gym.make("FTCMecanum-v0")
    o1, e1, i1 = _run(ours, 1500)
    o2, e2, i2 = _run(ref, 1500)
    assert len(e1) == len(e2) > 800
    diff = np.abs(np.array(e1) - np.array(e2)).max(axis=0)
    assert diff[:2].max() < 1e-3 and diff[2] < 1e-4, diff
    assert np.abs(np.array(o1) - np.array(o2)).max() < 1e-2
    m1, m2 = i1["localization"], i2["localization"]
    assert m1["camera_fixes"] == m2["camera_fixes"] > 100
    assert m1["steps"] == m2["steps"]
    assert m1["rmse_xy"] == pytest.approx(m2["rmse_xy"], rel=1e-3)
    assert m1["mean_nees"] == pytest.approx(m2["mean_nees"], rel=1e-2)
    assert i1["camera_fused"] == i2["camera_fused"]
    # the estimator's own diagnostics reach info
    assert i1["nis"] == pytest.approx(i2["nis"], rel=1e-2, abs=1e-6)


def test_wrapper_takes_an_instance_and_reads_only_packets() -> None:
    seen: list[np.ndarray] = []

    class Spy(NumpyEKF):
        def step(self, packets: np.ndarray) -> None:
            seen.append(packets.copy())
            super().step(packets)

    base = FTCMecanumEnv()
    env = LocalizationWrapper(base, estimator=Spy(base.config, 1))
    env.reset(seed=2)
    for k in range(20):
        env.step(_actions(k))
    assert len(seen) == 20
    assert all(p.dtype == PACKET_DTYPE and p.shape == (1,) for p in seen)
    np.testing.assert_array_equal(seen[-1], base.packet[None])  # the raw env's packet
    assert env.estimator is env._loc.estimator  # noqa: SLF001
    np.testing.assert_array_equal(env.estimate, env.estimator.mean[0])


def test_vector_env_runs_a_numpy_estimator_like_single_envs() -> None:
    """Sub-env i of the vector env with the numpy estimator equals a single env seeded
    s + i with it, through autoresets (robots driving off the field)."""
    n, steps = 4, 900
    venv = FTCMecanumVectorEnv(n, estimator=_factory)
    obs, _ = venv.reset(seed=20)
    singles = [gym.make("FTCMecanum-v0", estimator=_factory) for _ in range(n)]
    sobs = [e.reset(seed=20 + i)[0] for i, e in enumerate(singles)]
    acts = np.tile(np.array([0.9, 0.9, 0.9, 0.9], np.float32), (n, 1))
    acts[0] = [0.4, 0.5, 0.4, 0.5]
    ends = 0
    pending = [False] * n
    for k in range(steps):
        obs, _, term, trunc, info = venv.step(acts)
        for i, e in enumerate(singles):
            if pending[i]:  # NEXT_STEP autoreset: the vector env reset this sub-env now
                sobs[i], _ = e.reset()
                pending[i] = False
            else:
                sobs[i], _, t, tr, _ = e.step(acts[i])
                pending[i] = t or tr
            np.testing.assert_allclose(
                obs[i], sobs[i], rtol=1e-6, atol=1e-6, err_msg=f"sub-env {i}, step {k}"
            )
        ends += int((term | trunc).sum())
    assert ends >= 3
    assert venv.estimator.num_robots == n


def test_seam_refuses_what_it_cannot_use() -> None:
    with pytest.raises(ValueError, match="num_robots must be 1"):
        gym.make("FTCMecanum-v0", estimator=NumpyEKF(EnvConfig(), 2))
    with pytest.raises(ValueError, match="must implement ftc_gym.estimation.Estimator"):
        gym.make("FTCMecanum-v0", estimator=object())
    with pytest.raises(ValueError, match="estimator needs an observation that runs one"):
        gym.make("FTCMecanum-v0", observation="raw", estimator=_factory)
    with pytest.raises(ValueError, match="estimator needs an observation that runs one"):
        FTCMecanumVectorEnv(2, observation="raw", estimator=_factory)
    with pytest.raises(ValueError, match="policy_period"):
        FTCMecanumVectorEnv(2, estimator=_factory, policy_period=0.05)


def test_a_non_finite_estimate_raises_naming_the_robot() -> None:
    class Diverges(NumpyEKF):
        def step(self, packets: np.ndarray) -> None:
            super().step(packets)
            self._x[1, 0] = np.nan

    venv = FTCMecanumVectorEnv(3, estimator=lambda c, n: Diverges(c, n))
    venv.reset(seed=0)
    with pytest.raises(NonFiniteEstimate, match="sub-env 1") as err:
        venv.step(np.zeros((3, 4), np.float32))
    assert err.value.robot == 1

    class WrongShape(NumpyEKF):
        @property
        def mean(self) -> np.ndarray:
            return self._x[:, :3]

    env = gym.make("FTCMecanum-v0", estimator=lambda c, n: WrongShape(c, n))
    with pytest.raises(ValueError, match=r"estimator.mean must have shape \(1, 6\)"):
        env.reset(seed=0)


def test_builtin_filter_is_the_default_estimator_and_pickles() -> None:
    env = gym.make("FTCMecanum-v0", localization="model+odometry")
    wrapper = env.env
    while not isinstance(wrapper, LocalizationWrapper):
        wrapper = wrapper.env
    assert isinstance(wrapper.estimator, PaperEKF)
    assert wrapper.estimator.localization == "model+odometry"
    env.reset(seed=5)
    for k in range(30):
        env.step(_actions(k))
    copy = pickle.loads(pickle.dumps(wrapper))
    a = [wrapper.step(_actions(k))[0] for k in range(30)]
    b = [copy.step(_actions(k))[0] for k in range(30)]
    np.testing.assert_array_equal(np.array(a), np.array(b))


def test_single_env_stepper_errors_and_its_refusals() -> None:
    """The single env's one-call step (``_ftc_core.Stepper``) raises instead of returning
    codes: a step before a reset (``ResetNeeded``), an action that is not a ``(4,)``
    float32/float64 ndarray of native byte order without a converter (``TypeError``) or
    that its converter refuses (``ValueError``), a non-finite one (``NonFiniteAction``,
    nothing changed); a batch of more robots or one without readings and outcomes cannot
    be stepped by it."""
    from ftc_gym import _ftc_core
    from ftc_gym.core import CoreSimulator
    from ftc_gym.errors import NonFiniteAction, ResetNeeded
    from ftc_gym.schema import SCHEMA

    env = FTCMecanumEnv()
    st = _ftc_core.Stepper(SCHEMA, env.sim.batch, 0.001)  # no converter
    with pytest.raises(ResetNeeded, match="reset"):
        st.step(np.zeros(4))  # no reset yet
    env.reset(seed=4)
    st.started()
    for bad in (np.zeros(3), np.zeros(4, np.int64), [0.0] * 4, np.zeros((4, 2))[:, 0]):
        with pytest.raises(TypeError, match=r"shape \(4,\)"):
            st.step(bad)
    st.convert = lambda a: np.ascontiguousarray(np.asarray(a, dtype=np.float64))
    assert type(st.step([0.0] * 4)) is tuple  # converted, then stepped
    with pytest.raises(ValueError, match="action must have shape"):
        env.step(np.zeros(3))  # the env's converter names what is wrong
    before = env.sim.robots.copy()
    with pytest.raises(NonFiniteAction, match="action must be finite") as err:
        env.step(np.array([0, np.nan, 0, 0]))
    assert err.value.robot == 0
    np.testing.assert_array_equal(env.sim.robots, before)  # nothing changed
    out = env.step(_actions(0))
    assert type(out) is tuple and len(out) == 5
    two = CoreSimulator(EnvConfig(), 2)
    with pytest.raises(ValueError, match="one robot"):
        _ftc_core.Stepper(SCHEMA, two.batch, 0.001)
    m = env.sim.model
    bare = _ftc_core.Batch(
        m.params,
        m.images,
        m.path,
        env.sim.robots.copy(),
        env.sim.packets.copy(),
        env.sim.tasks.copy(),
        np.zeros((1, 4)),
    )
    with pytest.raises(ValueError, match="readings and outcomes"):
        _ftc_core.Stepper(SCHEMA, bare, 0.001)
    with pytest.raises(ValueError, match="dt must be > 0"):
        _ftc_core.Stepper(SCHEMA, env.sim.batch, 0.0)


def test_one_call_pipeline_equals_the_separate_steps_and_names_a_bad_estimate() -> None:
    """``Localization.advance`` (the vector env's one C call with the paper's EKF) gives
    the numbers of the simulator's step followed by the filter, scoring and features; a
    non-finite estimate names its robot and the others are still scored."""
    from ftc_gym.core import CoreSimulator
    from ftc_gym.estimation.localization import Localization

    n = 6
    pair = []
    for _ in range(2):
        sim = CoreSimulator(EnvConfig(), n)
        rng = np.random.default_rng(3)
        for i in range(n):
            sim.start_robot(i, np.array([10.0 * i, 5.0, 0.3 * i, 0, 0, 0]), 0.0, rng)
        sim.reset()
        loc = Localization(sim, FilterConfig())
        loc.reset()
        pair.append((sim, loc))
    (s1, l1), (s2, l2) = pair
    act = np.random.default_rng(1)
    for _ in range(50):
        a = act.uniform(-1, 1, (n, 4))
        assert l1.advance(a) == 0  # no pending robot
        s2.step(a)
        l2.step()
    for x, y in (
        (s1.robots, s2.robots),
        (s1.packets, s2.packets),
        (l1.ekf, l2.ekf),
        (l1.score, l2.score),
        (l1.features, l2.features),
    ):
        assert x.tobytes() == y.tobytes()
    l1.ekf["mean"][4, 0] = np.inf
    before = l1.score.copy()
    with pytest.raises(NonFiniteEstimate, match="robot 4") as err:
        l1.advance(np.zeros((n, 4)))
    assert err.value.robot == 4
    assert l1.score[4].tobytes() == before[4].tobytes()  # not scored
    assert (l1.score["steps"][[0, 1, 2, 3, 5]] == before["steps"][[0, 1, 2, 3, 5]] + 1).all()
    l1.ekf["mean"][[5, 3], 1] = np.nan  # several: the first is named
    with pytest.raises(NonFiniteEstimate, match="robot 3") as err:
        l1.advance(np.zeros((n, 4)))
    assert err.value.robot == 3
    bad = np.zeros((n, 4))
    bad[2, 1] = np.nan
    state = s1.robots.copy()
    with pytest.raises(NonFiniteAction, match=r"actions\[2\]") as e:
        l1.advance(bad)  # a non-finite action: nothing changed
    assert e.value.robot == 2
    assert s1.robots.tobytes() == state.tobytes()


@pytest.mark.parametrize("threads", [False, True])
def test_the_fused_vector_step_names_the_first_non_finite_estimate(threads: bool) -> None:
    n = 300  # enough robots for the threads to start
    venv = FTCMecanumVectorEnv(n, threads=threads)
    venv.reset(seed=0)
    assert venv._loc.native  # the paper's EKF: stepped in the one C call
    venv.estimator.ekf["mean"][[290, 17, 200], 2] = np.inf
    with pytest.raises(NonFiniteEstimate, match="sub-env 17") as err:
        venv.step(np.zeros((n, 4), np.float32))
    assert err.value.robot == 17


class _Passthrough(gym.Wrapper):
    """A wrapper between the raw env and the filter: the wrapper's general path."""


@pytest.mark.parametrize("between", [False, True])
def test_single_env_paths_agree_and_name_a_non_finite_estimate(between: bool) -> None:
    """The wrapper's one-call step (the raw env directly beneath) and its general path (a
    wrapper between) return the same steps; an estimate made infinite is named by
    both, with the packet and the raw observation."""

    def make(b: bool) -> LocalizationWrapper:
        raw = FTCMecanumEnv()
        return LocalizationWrapper(_Passthrough(raw) if b else raw)

    env, ref = make(between), make(not between)
    assert (env._stages is None) == between  # noqa: SLF001
    for e in (env, ref):
        e.reset(seed=8)
    for k in range(60):
        a, b = env.step(_actions(k)), ref.step(_actions(k))
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:4] == b[1:4]
        assert a[4].keys() == b[4].keys()
        for key, v in a[4].items():
            np.testing.assert_array_equal(v, b[4][key], err_msg=key)
    env._loc.ekf["mean"][0, 0] = np.inf  # noqa: SLF001
    with pytest.raises(
        NonFiniteEstimate,
        match=r"(?s)robot 0 became non-finite.*packet.*raw "
        r"observation",
    ) as err:
        env.step(_actions(0))
    assert err.value.robot == 0
