"""Fields and paths: the presets of reference-parameters.md, and the path projection."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from ftc_gym import EnvConfig, Timing, make_config
from ftc_gym.field import (
    CircleObstacle,
    Field,
    RectObstacle,
    accuracy_field,
    freight_frenzy_field,
    get_field,
)
from ftc_gym.paths import (
    GAP,
    HUB_DROP,
    WAREHOUSE,
    Path,
    Waypoint,
    accuracy_path,
    cycle_path,
    get_path,
    project_on_path,
)

H = math.pi
REFERENCE_ACCURACY_WAYPOINTS = [
    (0, 0, H / 2),
    (0, 25, H / 6),
    (50, 50, H / 6),
    (50, 75, H / 2),
    (75.3, 71.7, None),
    (87.4, 66.7, None),
    (95.2, 61.7, None),
    (100.7, 56.7, None),
    (104.5, 51.7, None),
    (107.2, 46.7, None),
    (108.7, 31.7, None),
    (107.2, 26.7, None),
    (104.5, 21.7, None),
    (100.7, 16.7, None),
    (95.2, 11.7, None),
    (87.4, 6.7, None),
    (75.3, 1.7, H),
]


def test_accuracy_path_matches_the_reference():
    p = accuracy_path()
    assert len(p.waypoints) == 17
    got = [(w.x, w.y, w.heading) for w in p.waypoints]
    for (x, y, h), (gx, gy, gh) in zip(REFERENCE_ACCURACY_WAYPOINTS, got, strict=True):
        assert (gx, gy) == (x, y)
        if h is None:
            assert gh is None
        else:
            assert gh == pytest.approx(h, abs=1e-15)
    assert p.end == (75.3, 1.7)
    assert p.start == (0.0, 0.0, 0.0)
    np.testing.assert_array_equal(p.points, [(x, y) for x, y, _ in REFERENCE_ACCURACY_WAYPOINTS])
    hd = p.headings
    assert np.isnan(hd[4:16]).all() and not np.isnan(hd[[0, 1, 2, 3, 16]]).any()
    seg = np.hypot(*np.diff(p.points, axis=0).T)
    np.testing.assert_allclose(p.cumulative_length, np.concatenate([[0], np.cumsum(seg)]))
    assert p.length == pytest.approx(seg.sum())
    assert get_path("accuracy") == p


def test_accuracy_field_matches_the_reference():
    f = accuracy_field()
    assert f.bounds == (-10.0, 130.0, -20.0, 100.0)
    np.testing.assert_array_equal(f.images_array, [[55, -20, 65, -20], [55, 100, 65, 100]])
    assert f.obstacles == ()
    assert get_field("accuracy") == f
    # the whole accuracy path lies inside it
    p = accuracy_path()
    assert all(f.contains(x, y) for x, y in p.points)


def test_freight_frenzy_field_matches_the_reference():
    f = freight_frenzy_field()
    assert f.bounds == (0.0, 72.0, 0.0, 144.0)
    np.testing.assert_array_equal(f.images_array, [[30.5, 0, 41.5, 0], [0, 78.5, 0, 89.5]])
    hub, bar_h, bar_v = f.obstacles
    assert isinstance(hub, CircleObstacle) and hub.centre == (48.0, 60.0) and hub.radius == 9.0
    assert isinstance(bar_h, RectObstacle) and isinstance(bar_v, RectObstacle)
    assert (bar_h.xmin, bar_h.xmax) == (13.7, 72.0)
    assert (bar_h.ymin, bar_h.ymax) == pytest.approx((96 - 2.78, 96 + 2.78))
    assert (bar_v.xmin, bar_v.xmax) == pytest.approx((48 - 2.78, 48 + 2.78))
    assert (bar_v.ymin, bar_v.ymax) == pytest.approx((96 + 2.78, 144 - 13.75))


def test_obstacle_and_clearance_distances():
    hub = CircleObstacle((48.0, 60.0), 9.0)
    assert hub.distance(48.0, 75.0) == pytest.approx(6.0)
    assert hub.distance(48.0, 60.0) == pytest.approx(-9.0)
    box = RectObstacle(0.0, 10.0, 0.0, 4.0)
    assert box.distance(13.0, 8.0) == pytest.approx(5.0)  # corner: hypot(3, 4)
    assert box.distance(5.0, 6.0) == pytest.approx(2.0)
    assert box.distance(5.0, 1.0) == pytest.approx(-1.0)  # inside: minus the depth
    f = Field(0.0, 100.0, 0.0, 50.0, obstacles=(hub, box))
    assert f.clearance(50.0, 25.0) == pytest.approx(min(25.0, hub.distance(50.0, 25.0)))
    assert f.clearance(95.0, 25.0) == pytest.approx(5.0)  # the right wall
    assert f.clearance(-1.0, 25.0) == pytest.approx(-1.0)  # outside the walls


def test_cycle_path_default():
    p = cycle_path()
    assert p == cycle_path(5)
    assert p.start == pytest.approx((6.875, 130.0, math.pi / 2))
    assert WAREHOUSE == (6.875, 130.0)
    pts = [tuple(q) for q in p.points]
    assert len(pts) == 1 + 4 * 5
    assert pts.count(HUB_DROP) == 5  # 5 cycles: 5 visits to the hub
    assert pts[0] == WAREHOUSE and pts[-1] == WAREHOUSE
    assert pts.count(WAREHOUSE) == 6 and pts.count(GAP) == 10
    assert p.waypoints[-1].heading == pytest.approx(math.pi / 2)
    assert len(cycle_path(2).waypoints) == 1 + 4 * 2
    assert get_path("cycle") == p


def test_cycle_path_stays_in_the_field_with_clearance():
    f = freight_frenzy_field()
    p = cycle_path()
    ss = np.arange(0.0, p.length + 1e-9, 0.5)
    assert ss.size > 1000
    for s in ss:
        x, y = p.point_at(s)
        assert f.contains(x, y), (s, x, y)
        assert f.clearance(x, y) >= 6.0, (s, x, y, f.clearance(x, y))
        for ob in f.obstacles:
            assert ob.distance(x, y) >= 6.0, (s, ob.name)
    assert p.point_at(p.length) == WAREHOUSE


@pytest.mark.parametrize("bad", [0, -1, 2.0, True, "5"])
def test_cycle_path_bad_count_raises(bad):
    with pytest.raises(ValueError, match="cycles"):
        cycle_path(bad)


def test_point_at_interpolates_and_clamps():
    p = Path((Waypoint(0, 0), Waypoint(10, 0), Waypoint(10, 5)))
    assert p.point_at(0.0) == (0.0, 0.0)
    assert p.point_at(4.0) == pytest.approx((4.0, 0.0))
    assert p.point_at(10.0) == pytest.approx((10.0, 0.0))
    assert p.point_at(12.5) == pytest.approx((10.0, 2.5))
    assert p.point_at(-3.0) == (0.0, 0.0)
    assert p.point_at(99.0) == pytest.approx((10.0, 5.0))
    assert p.start == (0.0, 0.0, 0.0)  # default: the first waypoint, heading 0


def project(path, x, y, s_prev, window=12.0):
    s, ct, seg = project_on_path(
        path.points, path.cumulative_length, float(x), float(y), float(s_prev), window, window
    )
    return float(s), float(ct), int(seg)


def test_projection_windowing_on_the_doubling_back_cycle_path():
    p = cycle_path()
    cum = p.cumulative_length
    # segments: 0 warehouse -> gap, 1 gap -> hub, 2 hub -> gap, 3 gap -> warehouse, ...
    mid = ((GAP[0] + HUB_DROP[0]) / 2, (GAP[1] + HUB_DROP[1]) / 2)
    half = (cum[2] - cum[1]) / 2
    s_out, s_ret = cum[1] + half, cum[2] + half
    # the same point is on the outbound (segment 1) and on the return leg (segment 2)
    s, ct, seg = project(p, *mid, s_prev=s_ret - 1.0)
    assert (s, seg) == (pytest.approx(s_ret), 2) and ct == pytest.approx(0.0, abs=1e-12)
    s, ct, seg = project(p, *mid, s_prev=s_out + 1.0)
    assert (s, seg) == (pytest.approx(s_out), 1)
    # the vertical leg: down (segment 0) and back up (segment 3), then the next cycle's
    q = (WAREHOUSE[0], 100.0)
    assert project(p, *q, s_prev=25.0)[::2] == (pytest.approx(30.0), 0)
    assert project(p, *q, s_prev=cum[4] - 25.0)[::2] == (pytest.approx(cum[4] - 30.0), 3)
    assert project(p, *q, s_prev=cum[4] + 25.0)[::2] == (pytest.approx(cum[4] + 30.0), 4)
    # a far point cannot pull the projection out of the window
    s, _, _ = project(p, *HUB_DROP, s_prev=10.0, window=12.0)
    assert -2.0 <= s <= 22.0 and s == pytest.approx(22.0)


def test_projection_does_not_jump_backwards_beyond_the_window():
    # on the way back up, the same point of the first leg (segment 0) is as near, but it
    # is 100+ in behind: the window [s_prev - 12, s_prev + 12] excludes it (and the next
    # cycle's leg down, which starts at cum[4])
    p = cycle_path()
    cum = p.cumulative_length
    s, _, seg = project(p, WAREHOUSE[0], 115.0, s_prev=cum[4] - 16.0)
    assert seg == 3 and s == pytest.approx(cum[4] - 15.0)


def test_cross_track_sign_is_positive_left_of_travel():
    east = Path((Waypoint(0, 0), Waypoint(10, 0)))
    assert project(east, 5.0, 2.0, 5.0) == (pytest.approx(5.0), pytest.approx(2.0), 0)
    assert project(east, 5.0, -3.0, 5.0) == (pytest.approx(5.0), pytest.approx(-3.0), 0)
    west = Path((Waypoint(10, 0), Waypoint(0, 0)))
    assert project(west, 5.0, 2.0, 5.0)[1] == pytest.approx(-2.0)  # right of travel
    # the cycle path's first leg runs down (-y): its left is +x
    p = cycle_path()
    assert project(p, WAREHOUSE[0] + 2.0, 110.0, 20.0)[1] == pytest.approx(2.0)
    assert project(p, WAREHOUSE[0] - 1.5, 110.0, 20.0)[1] == pytest.approx(-1.5)
    # and on the way back up (segment 3) the same offset is on the other side
    cum = p.cumulative_length
    s, ct, seg = project(p, WAREHOUSE[0] + 2.0, 110.0, cum[4] - 20.0)
    assert seg == 3 and ct == pytest.approx(-2.0)


def test_path_and_field_validation():
    with pytest.raises(ValueError, match="waypoints"):
        Path((Waypoint(0, 0),))
    with pytest.raises(ValueError, match="waypoints"):
        Path((Waypoint(0, 0), Waypoint(0, 0)))
    with pytest.raises(ValueError, match="waypoints"):
        Path(((0, 0), ("a", 1)))
    # tuples are accepted as waypoints
    assert Path(((0, 0), (3, 4, 0.5))).length == pytest.approx(5.0)
    with pytest.raises(ValueError, match="field"):
        get_field("mars")
    with pytest.raises(ValueError, match="path"):
        get_path("nope")
    with pytest.raises(ValueError, match="Field.images"):
        Field(0, 1, 0, 1, images=("not an image",))
    with pytest.raises(ValueError, match="CircleObstacle.radius"):
        CircleObstacle((0, 0), 0.0)


ENV_ID = "FTCMecanum-v0"


def test_cycle_preset_implies_its_field_and_episode_time() -> None:
    cfg = make_config(path="cycle")
    assert cfg.field.name == "freight_frenzy" and cfg.timing.episode_time == 60.0
    assert make_config(field="freight_frenzy").path.name == "cycle5"
    assert make_config(field="freight_frenzy").timing.episode_time == 60.0
    # replacing the path of a default config keeps what the default left to presets
    assert make_config(EnvConfig(), path="cycle").field.name == "freight_frenzy"
    # the preset's episode time fills a partial timing dict; explicit values win
    assert make_config(path="cycle", timing={"control_period": 0.02}).timing.episode_time == 60
    assert make_config(path="cycle", timing=Timing()).timing.episode_time == 15.0
    env = gym.make(ENV_ID, path="cycle")
    env.reset(seed=0)
    _, _, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
    assert not (terminated or truncated) and info["reward_terms"]["off_field"] == 0.0


def test_path_outside_its_field_raises_naming_the_fix() -> None:
    with pytest.raises(
        ValueError,
        match=r"'cycle5' does not fit field 'accuracy'.*start.*"
        r"outside the walls.*'freight_frenzy'",
    ):
        make_config(path="cycle", field="accuracy")
    with pytest.raises(ValueError, match=r"'accuracy' does not fit field 'freight_frenzy'"):
        make_config(path="accuracy", field="freight_frenzy")


def test_path_through_an_obstacle_raises() -> None:
    into_hub = [(10.0, 60.0), (48.0, 60.0)]  # ends at the shipping hub's centre
    with pytest.raises(
        ValueError,
        match=r"waypoint 1 \(48, 60\) is inside the obstacle "
        r"'shipping hub'",
    ):
        make_config(field="freight_frenzy", path=into_hub)
    across_barrier = [(30.0, 80.0), (30.0, 110.0)]  # both ends clear, crosses the barrier
    with pytest.raises(
        ValueError,
        match=r"segment from waypoint 0 to 1, at \(30, 9[34]\).*"
        r"barrier \(horizontal\)",
    ):
        make_config(field="freight_frenzy", path=across_barrier)


def test_path_accepts_a_plain_list_of_waypoints() -> None:
    cfg = make_config(path=[(0, 0), (20, 0), (20, 20, np.pi / 2)])
    assert len(cfg.path.waypoints) == 3 and cfg.path.start == (0.0, 0.0, 0.0)
    assert cfg.path.waypoints[2].heading == pytest.approx(np.pi / 2)
