"""The seam's guarantees to a user's estimator and to the env: the factory's arguments,
a start off the truth, read-only packets, and degenerate outputs named."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import ftc_gym  # noqa: F401
from ftc_gym.config import EnvConfig, FilterConfig
from ftc_gym.env import FTCMecanumEnv
from ftc_gym.estimation.base import DegenerateEstimate, NonFiniteEstimate
from ftc_gym.estimation.wrapper import LocalizationWrapper
from ftc_gym.vector import FTCMecanumVectorEnv

_FC = FilterConfig(velocity_var=0.7, encoder_floor=0.01, initial_variance=(2.0,) * 6)


class _Simple:
    """A minimal estimator: holds its reset, adds nothing per step."""

    def __init__(self, config: EnvConfig, n: int) -> None:
        self.num_robots = n
        self.mean = np.zeros((n, 6))
        self.covariance = np.tile(np.eye(6), (n, 1, 1))

    def reset(self, rows: np.ndarray, mean0: np.ndarray, cov0: np.ndarray) -> None:
        self.mean[rows], self.covariance[rows] = mean0, cov0

    def step(self, packets: np.ndarray) -> None:
        pass


# -- the factory's arguments ---------------------------------------------------------------


def test_a_factory_with_filter_config_receives_the_filter_settings() -> None:
    got: list[Any] = []

    def three(config: EnvConfig, n: int, filter_config: FilterConfig) -> _Simple:
        got.append(filter_config)
        return _Simple(config, n)

    def keyword(config: EnvConfig, n: int, **kw: Any) -> _Simple:
        got.append(kw["filter_config"])
        return _Simple(config, n)

    def two(config: EnvConfig, n: int) -> _Simple:
        got.append(None)
        return _Simple(config, n)

    for factory in (three, keyword, two):
        gym.make("FTCMecanum-v0", estimator=factory, filter_config=_FC).reset(seed=0)
        FTCMecanumVectorEnv(2, estimator=factory, filter_config=_FC).reset(seed=0)
    assert got == [_FC, _FC, _FC, _FC, None, None]


# -- a start off the truth -----------------------------------------------------------------


def test_estimator_start_truth_is_the_default_and_a_mean_starts_off_it() -> None:
    a, b = gym.make("FTCMecanum-v0"), gym.make("FTCMecanum-v0")
    oa, ia = a.reset(seed=4)
    ob, ib = b.reset(seed=4, options={"estimator_start": "truth"})
    np.testing.assert_array_equal(oa, ob)
    np.testing.assert_array_equal(ia["estimate"], ib["estimate"])
    off = ia["state"] + np.array([3.0, -2.0, 0.1, 0.0, 0.0, 0.0])
    for est in (None, _Simple):
        env = gym.make("FTCMecanum-v0", filter_config=_FC, estimator=est)
        _, info = env.reset(seed=4, options={"estimator_start": off})
        np.testing.assert_allclose(info["estimate"], off)
        np.testing.assert_array_equal(info["covariance_diag"], _FC.initial_variance)
        np.testing.assert_array_equal(info["state"], ia["state"])  # the truth is as before


def test_the_vector_env_starts_each_estimator_off_the_truth() -> None:
    venv = FTCMecanumVectorEnv(3)
    _, info = venv.reset(seed=1)
    off = info["state"] + np.arange(18.0).reshape(3, 6) * 0.01
    _, info2 = venv.reset(seed=1, options={"estimator_start": off})
    np.testing.assert_allclose(venv.estimates, off)
    np.testing.assert_array_equal(info2["state"], info["state"])


@pytest.mark.parametrize("bad", ["wrong", [1.0, 2.0], [np.nan] * 6, ["a"] * 6])
def test_a_bad_estimator_start_is_named_and_changes_nothing(bad: Any) -> None:
    env = gym.make("FTCMecanum-v0")
    env.reset(seed=2)
    env.step(np.full(4, 0.5, np.float32))
    before = env.unwrapped.sim.robots.copy()
    with pytest.raises(ValueError, match=r"options\['estimator_start'\] must be 'truth' or"):
        env.reset(seed=3, options={"estimator_start": bad})
    assert env.unwrapped.sim.robots.tobytes() == before.tobytes()


# -- the packets are read-only ---------------------------------------------------------------


def test_an_estimator_cannot_write_the_simulators_packets() -> None:
    class Writer(_Simple):
        def step(self, packets: np.ndarray) -> None:
            packets["image"][:] = 3

    env = gym.make("FTCMecanum-v0", estimator=Writer)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="read-only"):
        env.step(np.zeros(4, np.float32))
    assert env.unwrapped.packet["image"] != 3  # the write did not reach the env


# -- degenerate outputs ----------------------------------------------------------------------


def _spoiled(attribute: str, value: Any, robot: int = 1) -> type:
    class Spoiled(_Simple):
        def step(self, packets: np.ndarray) -> None:
            if attribute in ("mean", "covariance"):
                getattr(self, attribute)[robot] = value
            else:
                setattr(self, attribute, value)

    return Spoiled


_DIAG = np.diag([1.0, 1.0, 0.0, 1.0, 1.0, 1.0])


@pytest.mark.parametrize(
    ("attribute", "value", "message"),
    [
        ("covariance", _DIAG, r"estimator.covariance of robot 1 .*diagonal.*> 0"),
        ("covariance", -np.eye(6), r"estimator.covariance of robot 1 .*diagonal.*> 0"),
        ("mean", np.full(6, 1e9), r"estimator.mean of robot 1 .*\[-1e\+06, 1e\+06\]"),
        ("nis", np.array([0.0, np.nan, 0.0]), r"estimator.nis of robot 1 .*finite and >= 0"),
        ("nis", np.array([0.0, -1.0, 0.0]), r"estimator.nis of robot 1 .*finite and >= 0"),
        ("rows", np.array([0, 9, 0]), r"estimator.rows of robot 1 .*\[0, 6\]"),
        ("fused", np.array([0, 2, 0]), r"estimator.fused of robot 1 .*0 or 1"),
        ("rejected", np.array([0, -1, 0]), r"estimator.rejected of robot 1 .*>= 0"),
    ],
)
def test_a_degenerate_output_is_named_with_its_robot(
    attribute: str, value: Any, message: str
) -> None:
    venv = FTCMecanumVectorEnv(3, estimator=_spoiled(attribute, value))
    venv.reset(seed=0)
    with pytest.raises(DegenerateEstimate, match=message) as err:
        venv.step(np.zeros((3, 4), np.float32))
    assert err.value.robot == 1
    assert isinstance(err.value, NonFiniteEstimate)  # caught where a NaN estimate is
    # the robot at fault is not scored, the others are
    np.testing.assert_array_equal(venv._loc.score["steps"], [1, 0, 1])  # noqa: SLF001
    assert np.isfinite(venv._loc.score["nees_sum"]).all()  # noqa: SLF001


@pytest.mark.parametrize(
    ("attribute", "value", "message"),
    [
        ("nis", np.zeros(2), r"estimator.nis must be a \(1,\) array, got shape \(2,\)"),
        ("rows", np.array(["a"]), r"estimator.rows must be a \(1,\) array of numbers"),
        ("fused", np.array([0.5]), r"estimator.fused must be a \(1,\) array of integers"),
        ("mean", np.zeros((1, 5)), r"estimator.mean must have shape \(1, 6\)"),
    ],
)
def test_a_wrong_size_or_non_numeric_attribute_is_named(
    attribute: str, value: Any, message: str
) -> None:
    class Wrong(_Simple):
        def step(self, packets: np.ndarray) -> None:
            setattr(self, attribute, value)

    env = gym.make("FTCMecanum-v0", estimator=Wrong)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(np.zeros(4, np.float32))


def test_a_zero_start_covariance_is_accepted_at_reset() -> None:
    """``initial_variance`` may be 0 (the reference code's P0): only a step must give a
    positive variance."""
    fc = FilterConfig(initial_variance=(0.0,) * 6)
    env = LocalizationWrapper(FTCMecanumEnv(), filter_config=fc, estimator=_Simple)
    env.reset(seed=0)
    np.testing.assert_array_equal(env.covariance, np.zeros((6, 6)))
    with pytest.raises(DegenerateEstimate, match="estimator.covariance of robot 0"):
        env.step(np.zeros(4, np.float32))


def test_the_angle_wrap_helpers_are_public() -> None:
    from ftc_gym.estimation import wrap_angle, wrap_angle_array

    assert wrap_angle(3 * np.pi) == pytest.approx(np.pi)
    np.testing.assert_allclose(wrap_angle_array(np.array([-np.pi, 4.0])), [np.pi, 4 - 2 * np.pi])
