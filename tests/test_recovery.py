"""Recovery from a lost estimate (recovery.c, ``FilterConfig(recovery=)``) and the
kidnapped robot (``FTCMecanumEnv.kidnap``, ``FTCMecanumVectorEnv.kidnap``)."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.config import EnvConfig, FilterConfig
from ftc_gym.core import PACKET_DTYPE
from ftc_gym.errors import ResetNeeded
from ftc_gym.estimation.builtin import CoreEstimator
from ftc_gym.vector import FTCMecanumVectorEnv

ENV_ID = "FTCMecanum-v0"
FACING_IMAGE = [60.0, -10.0, 1.5 * math.pi, 0.0, 0.0, 0.0]


def packets_at_rest(steps: int, seed: int = 0) -> np.ndarray:
    """Packets of a robot at rest facing an image from 10 in (a fix nearly every step)."""
    env = gym.make(ENV_ID, observation="raw", camera={"fov_deg": 160.0})
    env.reset(seed=seed, options={"state": FACING_IMAGE})
    out = []
    for _ in range(steps):
        env.step(np.zeros(4, np.float32))
        out.append(env.unwrapped.packet)
    env.close()
    return np.array(out, dtype=PACKET_DTYPE)


def estimator(cfg: FilterConfig, start: list[float], kind: str = "ekf") -> CoreEstimator:
    est = CoreEstimator(EnvConfig(camera={"fov_deg": 160.0}), 1, filter_config=cfg, kind=kind)
    if kind == "pf":
        est.seed(np.array([0]), [np.random.default_rng(0)])
    est.reset(np.array([0]), np.array([start]), est.initial_covariance(1))
    return est


GATED = FilterConfig(gate=0.999, recovery=3, initial_variance=(1e-2,) * 6)
OFF = [90.0, -10.0, 1.5 * math.pi, 0.0, 0.0, 0.0]  # 30 in from the truth


def test_agreeing_gated_fixes_restart_the_pose_at_the_camera() -> None:
    packets = packets_at_rest(12)
    assert packets["camera_valid"].all()
    est = estimator(GATED, OFF)
    rows = []
    for p in packets:
        before = est.ekf[0].copy()
        est.step(np.array([p], dtype=PACKET_DTYPE))
        rows.append((before, est.ekf[0].copy(), p))
    gated = [r[1]["gated"] for r in rows]
    assert gated[:3] == [1, 1, 1]
    assert [r[1]["recovered"] for r in rows[:4]] == [0, 0, 1, 0]
    before, after, p = rows[2]
    # position: the third fix's; heading: the estimate plus the run's mean heading innovation
    np.testing.assert_array_equal(after["mean"][:2], p["camera"][:2])
    # (the innovations are against each step's estimate; at rest it barely moves in a step)
    dth = [r[2]["camera"][2] - r[1]["mean"][2] for r in rows[:2]]
    dth.append(p["camera"][2] - before["mean"][2])
    mean_dth = math.atan2(sum(map(math.sin, dth)), sum(map(math.cos, dth)))
    assert after["mean"][2] == pytest.approx(before["mean"][2] + mean_dth, abs=0.01)
    cov = after["cov"]
    np.testing.assert_array_equal(np.diag(cov)[:3], [100.0, 100.0, 1.0])
    assert np.count_nonzero(cov[:3, :3] - np.diag(np.diag(cov)[:3])) == 0
    assert np.count_nonzero(cov[:3, 3:]) == 0
    # from then on the fixes pass the gate and are fused
    assert all(r[1]["fused"] == 1 and r[1]["gated"] == 0 for r in rows[3:])
    assert abs(est.mean[0, 0] - 60.0) < 1.0


def test_a_fix_that_passes_ends_the_run() -> None:
    packets = packets_at_rest(8, seed=1)
    est = estimator(GATED, OFF)
    good = est.ekf.copy()
    for k, p in enumerate(packets[:6]):
        if k == 2:  # the estimate briefly where the truth is: this fix passes the gate
            est.ekf["mean"][0] = FACING_IMAGE
            est.ekf["cov"][0] = np.eye(6)
        if k == 3:
            est.ekf["mean"][0] = OFF
            est.ekf["cov"][0] = good["cov"][0]
        est.step(np.array([p], dtype=PACKET_DTYPE))
        if k == 2:
            assert est.ekf["gated"][0] == 0 and est.ekf["gate_run"][0] == 0
        assert est.ekf["recovered"][0] == (1 if k == 5 else 0), k


def test_scattered_wild_fixes_do_not_trigger_it() -> None:
    """5 % outliers, gated: the wild fixes are refused one by one, none in a run of 5."""
    cfg = {"gate": 0.999, "recovery": 5}
    env = gym.make(ENV_ID, camera={"outlier_rate": 0.05}, filter_config=cfg)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    done = False
    while not done:
        _, _, term, trunc, info = env.step(rng.uniform(-0.4, 0.4, 4).astype(np.float32))
        done = term or trunc
    loc = info["localization"]
    assert loc["gated_fixes"] > 20 and loc["recoveries"] == 0
    env.close()


def run_kidnap(flt: dict[str, Any], estimator: str = "ekf") -> tuple[np.ndarray, dict]:
    """Position errors for 2 s after a kidnap of 30 in and 1 rad of a robot at rest that
    then faces the image from 10 in."""
    start = [60.0 - 30.0, -10.0, 1.5 * math.pi - 1.0, 0.0, 0.0, 0.0]
    env = gym.make(ENV_ID, camera={"fov_deg": 160.0}, filter_config=flt, estimator=estimator)
    env.reset(seed=2, options={"state": start})
    for _ in range(20):
        env.step(np.zeros(4, np.float32))
    env.unwrapped.kidnap(30.0, 0.0, 1.0)
    np.testing.assert_allclose(env.unwrapped.state[:3], FACING_IMAGE[:3], atol=0.5)
    errors = []
    for _ in range(200):
        _, _, _, _, info = env.step(np.zeros(4, np.float32))
        errors.append(math.hypot(*info["error"][:2]))
    return np.array(errors), info


@pytest.mark.parametrize("estimator", ["ekf", "ukf", "pf"])
def test_after_a_kidnap_recovery_brings_the_error_back(estimator: str) -> None:
    on, info = run_kidnap({"gate": 0.999, "recovery": 5}, estimator)
    off, _ = run_kidnap({"gate": 0.999}, estimator)
    assert on[:3].min() > 20.0  # the kidnap is 30 in
    assert np.all(on[20:] < 2.0)  # back within 0.2 s, and it stays
    assert np.all(off > 20.0)  # the gate alone locks it out


def test_kidnap_moves_the_truth_only() -> None:
    env = gym.make(ENV_ID)
    with pytest.raises(ResetNeeded, match="kidnap needs a running episode"):
        env.unwrapped.kidnap(1.0, 0.0, 0.0)
    env.reset(seed=0)
    env.step(np.zeros(4, np.float32))
    before, est = env.unwrapped.state, env.get_wrapper_attr("estimate").copy()
    env.unwrapped.kidnap(3.0, -4.0, 0.5)
    np.testing.assert_array_equal(env.unwrapped.state[:3], before[:3] + [3.0, -4.0, 0.5])
    np.testing.assert_array_equal(env.unwrapped.state[3:], before[3:])
    np.testing.assert_array_equal(env.get_wrapper_attr("estimate"), est)
    for bad, match in ((math.nan, "kidnap dx must be finite"), (2e3, r"kidnap dx .*\[-1000")):
        with pytest.raises(ValueError, match=match):
            env.unwrapped.kidnap(bad, 0.0, 0.0)
    with pytest.raises(ValueError, match=r"kidnap dtheta must be in \[-1000, 1000\] rad"):
        env.unwrapped.kidnap(0.0, 0.0, -1e4)
    env.close()


def test_the_vector_env_kidnaps_each_sub_env_by_its_row() -> None:
    venv = FTCMecanumVectorEnv(3)
    venv.reset(seed=0)
    before = venv.states
    off = np.array([[1.0, 2.0, 0.1], [0.0, 0.0, 0.0], [-5.0, 0.0, -1.0]])
    venv.kidnap(off)
    np.testing.assert_array_equal(venv.states[:, :3], before[:, :3] + off)
    with pytest.raises(ValueError, match=r"offsets must have shape \(3, 3\)"):
        venv.kidnap(np.zeros(3))
    with pytest.raises(ValueError, match="offsets must be finite"):
        venv.kidnap(np.full((3, 3), np.inf))
    venv.close()


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"recovery": 5}, r"FilterConfig\.recovery needs FilterConfig\.gate"),
        ({"gate": 0.99, "recovery": 0}, r"FilterConfig\.recovery must be an int in \[1, 1000\]"),
        ({"gate": 0.99, "recovery": 2.5}, r"FilterConfig\.recovery must be an int in \[1, 1000\]"),
        (
            {"recovery_tolerance": (6.0,)},
            r"FilterConfig\.recovery_tolerance must be \(position in, heading rad\)",
        ),
        ({"recovery_tolerance": (0.0, 1.0)}, r"recovery_tolerance\[0\] must be in \(0, 1000\] in"),
        ({"recovery_variance": (1.0, -1.0)}, r"recovery_variance\[1\] must be in \(0, 100\] rad"),
    ],
)
def test_bad_recovery_settings_name_the_parameter(kw: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        FilterConfig(**kw)
