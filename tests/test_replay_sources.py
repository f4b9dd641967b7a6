"""ftc_gym.replay.sources: a Road Runner log built byte by byte (both versions) replays
through ``load_log`` and ``ftc-gym replay`` with the geometry of its parameter channels."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_roadrunner import quickstart_log

from ftc_gym.cli import main
from ftc_gym.replay import load_log, replay
from ftc_gym.replay.format import LogError

IN_PER_TICK = 0.002
RR_PODS = (3000.0, -2500.0, -750.0)  # par0YTicks, par1YTicks, perpXTicks
V, W = 20.0, 0.5  # in/s forward, rad/s: an arc


def _arc_log(version: int, seconds: float = 3.0, seed: int = 0) -> tuple[bytes, np.ndarray]:
    """A Road Runner log of a robot on an arc (v forward, w turning) with uneven loops;
    its encoder ticks from our model with the pods in our convention, its ESTIMATED_POSE
    the true pose. Returns the bytes and the true (x, y, heading) at each reading."""
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.008, 0.025, int(seconds / 0.008)))])
    t = t[t <= seconds]
    left, right, perp = (
        -RR_PODS[0] * IN_PER_TICK,
        -RR_PODS[1] * IN_PER_TICK,
        RR_PODS[2] * IN_PER_TICK,
    )
    theta = W * t
    x = V / W * np.sin(theta)
    y = V / W * (1.0 - np.cos(theta))
    s = V * t  # body-frame distance, forward; none sideways
    ticks = [
        np.rint((s - left * theta) / IN_PER_TICK),
        np.rint((s - right * theta) / IN_PER_TICK),
        np.rint((perp * theta) / IN_PER_TICK),
    ]
    ns = np.rint(1e6 + t * 1e9).astype(np.int64)
    samples = [(int(ns[k]), *(int(a[k]) for a in ticks)) for k in range(t.shape[0])]
    poses = [
        {
            "timestamp": int(ns[k]) + 1000,
            "x": float(x[k]),
            "y": float(y[k]),
            "heading": float(theta[k]),
        }
        for k in range(t.shape[0])
    ]
    wheel = RR_PODS
    from test_roadrunner import mecanum_params

    params = mecanum_params(inPerTick=IN_PER_TICK, trackWidthTicks=5750.0)
    data = quickstart_log(version, params=params, wheel=wheel, samples=samples, poses=poses)
    return data, np.column_stack([x, y, theta])


@pytest.mark.parametrize("version", [0, 1])
def test_a_road_runner_log_replays_with_its_own_geometry(tmp_path, version):
    data, truth = _arc_log(version)
    path = tmp_path / "Auto.log"
    path.write_bytes(data)
    log = load_log(path)
    g = log.meta.geometry
    assert g.pods == pytest.approx((-6.0, 5.0, -1.5))
    assert g.L + g.l == pytest.approx(5750.0 * IN_PER_TICK)
    assert log.wheels is None and log.reference is not None
    res = replay(log, localization="odometry")
    end = truth[-1]  # 60 in of arc; the first loop is lost (the log starts at rest) and
    # eq. 25 moves each loop along the heading at its start: under 1 in off at the end
    assert res.mean[-1, 0] == pytest.approx(end[0], abs=1.0)
    assert res.mean[-1, 1] == pytest.approx(end[1], abs=1.0)
    assert res.mean[-1, 2] == pytest.approx(end[2], abs=0.03)
    wrong = replay(log, localization="odometry", geometry={"pods": (6.0, -5.0, 1.5)})
    assert abs(wrong.mean[-1, 2] - end[2]) > 0.5  # Road Runner's signs taken as ours


def test_both_versions_give_the_same_estimates(tmp_path):
    means = []
    for version in (0, 1):
        data, _ = _arc_log(version)
        (tmp_path / f"v{version}.log").write_bytes(data)
        means.append(replay(load_log(tmp_path / f"v{version}.log")).mean)
    np.testing.assert_array_equal(means[0], means[1])


def test_ftc_gym_replay_takes_a_road_runner_log(tmp_path, capsys):
    data, _ = _arc_log(1)
    path = tmp_path / "Auto.log"
    path.write_bytes(data)
    out = tmp_path / "rr"
    assert main(["replay", str(path), "--out", str(out), "--no-figure"]) == 0
    summary = json.loads((out / "replay.json").read_text())
    assert summary["truth"] is False and summary["wheel_speeds"] is False
    assert "SAMPLES" in summary["source"] and "ignored" in summary["source"]
    assert not (out / "metrics.json").exists()
    rows = (out / "estimates.csv").read_text().splitlines()
    assert rows[0].startswith("t,x,y,theta") and len(rows) == summary["rows"] + 1


def test_a_road_runner_log_index_out_of_range_is_named(tmp_path):
    data, _ = _arc_log(1)
    path = tmp_path / "two.log"
    path.write_bytes(data + data)
    assert len(load_log(path, index=1)) == len(load_log(path))
    with pytest.raises(LogError, match="has 2 log"):
        load_log(path, index=2)


def test_untuned_pods_too_close_are_refused_with_the_reason(tmp_path):
    from test_roadrunner import SAMPLES_BASIC, mecanum_params

    data = quickstart_log(
        1, params=mecanum_params(inPerTick=0.002), wheel=(0.0, 1.0, 0.0), samples=SAMPLES_BASIC
    )
    (tmp_path / "x.log").write_bytes(data)
    with pytest.raises(ValueError, match="0.1 in apart"):
        load_log(tmp_path / "x.log")
