"""Latency compensation (history.c, ``FilterConfig(latency_compensation=True)``): a fix
that arrives late is fused at the step that holds its capture and the estimate is run
again to now, so it changes the estimate exactly as the same fix fused at once would."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.config import EnvConfig, FilterConfig
from ftc_gym.core import PACKET_DTYPE
from ftc_gym.estimation.builtin import CoreEstimator

ENV_ID = "FTCMecanum-v0"
ON = FilterConfig(latency_compensation=True)


def recorded_packets(steps: int = 80, seed: int = 0, field: str = "accuracy") -> np.ndarray:
    """The packets of a raw-env episode under random actions (the paper's camera: a fix
    at most steps, captured at the step's end; on an AprilTag field, with its sds)."""
    env = gym.make(ENV_ID, observation="raw", field=field)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [env.unwrapped.packet]
    for _ in range(steps):
        env.step(rng.uniform(-0.6, 0.6, 4).astype(np.float32))
        out.append(env.unwrapped.packet)
    env.close()
    return np.array(out, dtype=PACKET_DTYPE)


CAMERA_FIELDS = ("camera", "camera_time", "camera_valid", "image", "camera_sd")


def copy_fix(dst: np.ndarray, src: np.ndarray) -> None:
    for f in CAMERA_FIELDS:
        dst[f] = src[f]


def no_fix(p: np.ndarray) -> None:
    p["camera"], p["camera_time"], p["camera_valid"], p["image"] = 0.0, 0.0, 0, -1
    p["camera_sd"] = 0.0


def run(
    packets: np.ndarray, kind: str = "ekf", cfg: FilterConfig | None = None, field: str = "accuracy"
) -> list[Any]:
    """Per packet after the first: the estimator's ``ekf`` row after that step."""
    est = CoreEstimator(EnvConfig(field=field), 1, filter_config=cfg, kind=kind)
    est.seed(np.array([0]), [np.random.default_rng(7)])  # the particle filter's stream
    start = np.array([[packets[0]["camera"][0], packets[0]["camera"][1], 0, 0, 0, 0]])
    est.reset(np.array([0]), start * 0.0, est.initial_covariance(1))
    rows = []
    for p in packets[1:]:
        est.step(np.array([p], dtype=PACKET_DTYPE))
        rows.append(est.ekf[0].copy())
    return rows


def moved_fix(packets: np.ndarray, j: int, delay: int) -> tuple[np.ndarray, np.ndarray]:
    """(A, B): A keeps only packet j's fix among j .. j + delay; B carries that same fix
    (its capture time unchanged) in packet j + delay instead."""
    assert packets[j]["camera_valid"] == 1
    a = packets.copy()
    for k in range(j + 1, j + delay + 1):
        no_fix(a[k])
    b = a.copy()
    copy_fix(b[j + delay], a[j])
    no_fix(b[j])
    return a, b


def first_fix(packets: np.ndarray, after: int) -> int:
    return int(np.flatnonzero(packets["camera_valid"][after:] == 1)[0]) + after


@pytest.mark.parametrize("kind", ["ekf", "ukf", "pf"])
@pytest.mark.parametrize("delay", [1, 3, 7])
@pytest.mark.parametrize("field", ["accuracy", "decode"])
def test_a_late_fix_changes_the_estimate_exactly_as_at_its_capture(
    kind: str, delay: int, field: str
) -> None:
    packets = recorded_packets(field=field)
    j = first_fix(packets, 20)
    assert (packets[j]["camera_sd"][0] > 0) == (field == "decode")  # a tag fix's own sds
    a, b = moved_fix(packets, j, delay)
    at_once = run(a, kind, field=field)  # no compensation needed: the fix arrives in its step
    late = run(b, kind, ON, field)
    naive = run(b, kind, field=field)
    for k in range(j + delay - 1, len(at_once)):
        assert at_once[k]["mean"].tobytes() == late[k]["mean"].tobytes(), k
        assert at_once[k]["cov"].tobytes() == late[k]["cov"].tobytes(), k
    # the step the fix arrives in ran the steps since its capture again and says so
    arrived = late[j + delay - 1]
    assert arrived["late"] == 1 and arrived["fused"] == 1 and arrived["stale"] == 0
    assert arrived["replayed"] == delay
    assert sum(int(r["late"]) for r in late) == 1
    # the naive filter fuses it as current: a different estimate
    assert not np.array_equal(naive[j + delay - 1]["mean"], at_once[j + delay - 1]["mean"])


def test_compensation_without_late_fixes_changes_nothing() -> None:
    packets = recorded_packets(seed=3)
    plain, comp = run(packets), run(packets, cfg=ON)
    assert packets["camera_valid"].sum() > 20
    for k, (x, y) in enumerate(zip(plain, comp, strict=True)):
        assert x["mean"].tobytes() == y["mean"].tobytes(), k
        assert x["cov"].tobytes() == y["cov"].tobytes(), k
        assert y["replayed"] == 0 and y["late"] == 0 and y["stale"] == 0


def test_a_fix_older_than_the_history_is_dropped_and_counted() -> None:
    packets = recorded_packets(seed=1)
    j = first_fix(packets, 20)
    a, b = moved_fix(packets, j, 8)
    no_fix(a[j])  # the reference: the fix never came
    short = FilterConfig(latency_compensation=True, history=0.05)  # 5 filter steps
    dropped = run(b, cfg=short)
    without = run(a)
    arrived = dropped[j + 7]
    assert arrived["stale"] == 1 and arrived["late"] == 0 and arrived["fused"] == 0
    for k in range(len(without)):
        assert without[k]["mean"].tobytes() == dropped[k]["mean"].tobytes(), k
    # a history long enough takes it
    assert run(b, cfg=FilterConfig(latency_compensation=True, history=0.09))[j + 7]["late"] == 1


def test_a_fix_captured_before_one_already_received_is_dropped() -> None:
    packets = recorded_packets(seed=2)
    j = first_fix(packets, 20)
    k = first_fix(packets, j + 1)
    b = packets.copy()
    copy_fix(b[k + 2], packets[j])  # fix j again, after fix k arrived
    no_fix(b[k + 1])
    rows = run(b, cfg=ON)
    assert rows[k + 1]["stale"] == 1 and rows[k + 1]["replayed"] == 0
    ref = packets.copy()
    no_fix(ref[k + 1])
    no_fix(ref[k + 2])
    expect = run(ref)
    assert rows[k + 1]["mean"].tobytes() == expect[k + 1]["mean"].tobytes()


def test_the_particle_filters_ring_holds_its_particles() -> None:
    est = CoreEstimator(EnvConfig(), 2, filter_config=ON, kind="pf")
    assert est.history is not None and est.history_particles is not None
    assert est.history_particles.shape == (2 * 150 * 512,)
    assert CoreEstimator(EnvConfig(), 2, filter_config=ON).history_particles is None


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"latency_compensation": 1}, r"FilterConfig\.latency_compensation must be a bool"),
        ({"history": 0.0}, r"FilterConfig\.history must be in \(0, 10\] s, got 0\.0"),
        ({"history": math.inf}, r"FilterConfig\.history must be finite and in \(0, 10\] s"),
    ],
)
def test_bad_settings_name_the_parameter_range_and_unit(kw: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        FilterConfig(**kw)


def test_history_steps_round_up_over_the_filter_period() -> None:
    assert FilterConfig().history_steps(0.01) == 0
    assert ON.history_steps(0.01) == 150
    assert FilterConfig(latency_compensation=True, history=0.015).history_steps(0.01) == 2
    est = CoreEstimator(EnvConfig(), 3, filter_config=ON)
    assert est.history is not None and est.history.shape == (450,)
    assert CoreEstimator(EnvConfig(), 3).history is None


def episode_summary(latency: float, cfg: FilterConfig | None, seed: int = 0) -> dict[str, Any]:
    env = gym.make(
        ENV_ID,
        camera={"rate": 30.0, "latency": latency},
        filter_config=cfg,
        path="accuracy",
    )
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(rng.uniform(-0.4, 0.4, 4).astype(np.float32))
        done = term or trunc
    env.close()
    return info["localization"]


def test_the_env_reports_late_and_stale_fixes() -> None:
    on = episode_summary(0.06, ON)
    # frame 0, captured at the reset itself, precedes the first remembered step
    assert on["late_fixes"] > 100 and on["stale_fixes"] == 1
    short = episode_summary(0.06, FilterConfig(latency_compensation=True, history=0.03))
    assert short["stale_fixes"] > 100 and short["late_fixes"] == 0
    off = episode_summary(0.06, None)
    assert off["late_fixes"] == 0 and off["stale_fixes"] == 0
    assert off["camera_fixes"] > 100
