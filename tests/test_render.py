"""Tests of ``ftc_gym.render``: frames, the highlighted image, the FOV wedge, the legend,
modes (``human`` without a display), close."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import warnings

import gymnasium
import matplotlib
import numpy as np
import pytest
from matplotlib.colors import to_rgb

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.config import Camera, EnvConfig, RobotGeometry, Timing
from ftc_gym.render import (
    DPI,
    ESTIMATE_COLOR,
    FIGSIZE,
    HIGHLIGHT_COLOR,
    HeadlessRenderWarning,
    Renderer,
)

SHAPE = (round(FIGSIZE[1] * DPI), round(FIGSIZE[0] * DPI), 3)
FORWARD = np.array([0.6, 0.6, 0.6, 0.6], dtype=np.float32)


def _rgb(color: str) -> np.ndarray:
    return np.round(np.array(to_rgb(color)) * 255).astype(np.uint8)


def _field_area(r: Renderer, frame: np.ndarray) -> np.ndarray:
    """The part of the frame inside the axes (the legend below holds every colour)."""
    x0, y0, x1, y1 = (int(round(v)) for v in r.ax.bbox.extents)
    h = frame.shape[0]
    return frame[h - y1 : h - y0, x0:x1]


def _count(r: Renderer, frame: np.ndarray, color: str) -> int:
    """Pixels of exactly ``color`` inside the axes."""
    return int(np.all(_field_area(r, frame) == _rgb(color), axis=-1).sum())


def _pixel(r: Renderer, frame: np.ndarray, x: float, y: float) -> np.ndarray:
    """The frame's pixel at field point ``(x, y)`` (inches)."""
    px, py = r.ax.transData.transform((x, y))
    return frame[frame.shape[0] - 1 - int(py), int(px)]


def _pose(x: float, y: float, theta: float) -> np.ndarray:
    return np.array([x, y, theta, 0.0, 0.0, 0.0])


@pytest.fixture
def renderer():
    r = Renderer(EnvConfig())
    yield r
    r.close()


def test_rgb_array_frames_have_a_fixed_shape_and_follow_the_robot():
    env = gymnasium.make("FTCMecanum-v0", render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    for _ in range(30):
        env.step(FORWARD)
    later = env.render()
    env.close()
    for f in (first, later):
        assert isinstance(f, np.ndarray)
        assert f.dtype == np.uint8 and f.ndim == 3 and f.shape[-1] == 3
    assert first.shape == later.shape == SHAPE
    # the field itself changed (not just the status text above it): the robot moved
    r = env.unwrapped._renderer if env.unwrapped._renderer is not None else Renderer(EnvConfig())
    assert not np.array_equal(_field_area(r, first), _field_area(r, later))


def test_the_image_in_view_is_highlighted(renderer):
    env = gymnasium.make("FTCMecanum-v0", render_mode="rgb_array")
    _, info = env.reset(seed=0)
    assert info["camera_image"] == 0
    frame = env.render()
    assert _count(env.unwrapped._renderer, frame, HIGHLIGHT_COLOR) > 50
    env.close()

    s = _pose(40.0, 40.0, 0.3)
    assert _count(renderer, renderer.draw(s, -1, [], 0.0), HIGHLIGHT_COLOR) == 0
    rows = {}
    for k in (0, 1):
        f = renderer.draw(s, k, [], 0.0)
        assert _count(renderer, f, HIGHLIGHT_COLOR) > 50
        area = _field_area(renderer, f)
        rows[k] = np.nonzero(np.all(area == _rgb(HIGHLIGHT_COLOR), axis=-1))[0].mean()
    # image 0 is on the bottom wall, image 1 on the top wall (rows count downwards)
    assert rows[0] > area.shape[0] / 2 > rows[1]
    # and the highlight goes away again
    assert _count(renderer, renderer.draw(s, -1, [], 0.0), HIGHLIGHT_COLOR) == 0


def test_the_fov_wedge_reaches_the_wall_and_stops_there():
    on, off = Renderer(EnvConfig()), Renderer(EnvConfig(camera=Camera(enabled=False)))
    s = _pose(0.0, 40.0, 0.0)  # facing +x, towards the wall at x = 130
    f_on, f_off = on.draw(s, -1, [], 0.0), off.draw(s, -1, [], 0.0)
    # ahead near the far wall: tinted; behind the robot and outside the walls: not
    assert not np.array_equal(_pixel(on, f_on, 125.0, 40.0), _pixel(off, f_off, 125.0, 40.0))
    assert np.array_equal(_pixel(on, f_on, -5.0, 80.0), _pixel(off, f_off, -5.0, 80.0))
    assert np.array_equal(_pixel(on, f_on, 134.0, 40.0), _pixel(off, f_off, 134.0, 40.0))
    # the half angle is 35 deg: a point 30 deg off the heading is inside, 40 deg is not
    for deg, inside in ((30.0, True), (-30.0, True), (40.0, False), (-40.0, False)):
        a = math.radians(deg)
        p = (60.0 * math.cos(a), 40.0 + 60.0 * math.sin(a))
        same = np.array_equal(_pixel(on, f_on, *p), _pixel(off, f_off, *p))
        assert same != inside, deg
    on.close()
    off.close()


def test_unwrapped_heading_draws_the_same_frame(renderer):
    a = renderer.draw(_pose(30.0, 20.0, 0.4), 0, [(0.0, 0.0), (30.0, 20.0)], 1.0)
    b = renderer.draw(_pose(30.0, 20.0, 0.4 + 6 * math.pi), 0, [(0.0, 0.0), (30.0, 20.0)], 1.0)
    assert np.array_equal(a, b)
    c = renderer.draw(_pose(30.0, 20.0, 0.4 + math.pi / 2), 0, [(0.0, 0.0), (30.0, 20.0)], 1.0)
    assert not np.array_equal(a, c)


def test_the_footprint_is_a_rectangle_with_its_length_along_the_heading():
    cfg = EnvConfig(geometry=RobotGeometry(length=24.0, width=10.0), camera=Camera(enabled=False))
    r = Renderer(cfg)

    def reddish(frame: np.ndarray, x: float, y: float) -> bool:
        px = _pixel(r, frame, x, y).astype(int)
        return px[0] - px[1] > 40

    p = (39.0, 22.5)  # 9 in ahead and 2.5 in left of (30, 20) when facing +x
    assert reddish(r.draw(_pose(30.0, 20.0, 0.0), -1, [], 0.0), *p)
    assert not reddish(r.draw(_pose(30.0, 20.0, math.pi / 2), -1, [], 0.0), *p)
    assert reddish(r.draw(_pose(30.0, 20.0, 2 * math.pi), -1, [], 0.0), *p)
    q = (30.0 + 9.0 * math.cos(math.pi / 4), 20.0 + 9.0 * math.sin(math.pi / 4))
    assert reddish(r.draw(_pose(30.0, 20.0, math.pi / 4), -1, [], 0.0), *q)
    assert not reddish(r.draw(_pose(30.0, 20.0, -math.pi / 4), -1, [], 0.0), *q)
    r.close()


def test_the_trail_is_drawn(renderer):
    s = _pose(30.0, 20.0, 0.5)
    none = renderer.draw(s, -1, [], 1.0)
    line = renderer.draw(s, -1, [(0.0, 80.0), (120.0, 80.0)], 1.0)
    assert not np.array_equal(_pixel(renderer, none, 100.0, 80.0), _pixel(renderer, line, 100, 80))
    assert np.array_equal(_pixel(renderer, none, 100.0, 60.0), _pixel(renderer, line, 100, 60))


def test_blitting_gives_the_same_picture_as_a_full_redraw():
    cfg = EnvConfig()
    blit, full = Renderer(cfg), Renderer(cfg, blit=False)
    trail = [(0.0, 0.0), (10.0, 5.0), (30.0, 20.0)]
    est = _pose(32.0, 21.0, 7.1)
    poses = ((0, _pose(30.0, 20.0, 7.0)), (-1, _pose(60.0, 50.0, 2.0)), (1, _pose(60, 40, 1.5)))
    for k, s in poses:
        a = blit.draw(s, k, trail, 1.5, estimate=est, estimate_trail=trail)
        b = full.draw(s, k, trail, 1.5, estimate=est, estimate_trail=trail)
        assert np.array_equal(a, b)
    blit.close()
    full.close()


def test_the_estimate_is_drawn_and_unknown_keywords_are_refused(renderer):
    s, trail = _pose(30.0, 20.0, 0.5), [(0.0, 0.0), (30.0, 20.0)]
    plain = renderer.draw(s, 0, trail, 1.0)
    with_est = renderer.draw(s, 0, trail, 1.0, estimate=_pose(36.0, 15.0, 0.9))
    with_trail = renderer.draw(
        s,
        0,
        trail,
        1.0,
        estimate=_pose(36.0, 15.0, 0.9),
        estimate_trail=[(0.0, 0.0), (20.0, 50.0), (36.0, 15.0)],
    )
    assert not np.array_equal(plain, with_est)
    assert not np.array_equal(with_est, with_trail)
    # the dashed outline: the rear edge of an estimate at (80, 60) facing +x is at x = 71,
    # away from its heading line and from the true robot
    far = renderer.draw(s, 0, trail, 1.0, estimate=_pose(80.0, 60.0, 0.0))
    edge = [(71.0, y) for y in np.linspace(53.0, 67.0, 15)]
    assert any(
        not np.array_equal(_pixel(renderer, far, *p), _pixel(renderer, plain, *p)) for p in edge
    )
    # without the estimate the frame is the plain one again (nothing left behind)
    assert np.array_equal(renderer.draw(s, 0, trail, 1.0), plain)
    with pytest.raises(TypeError):
        renderer.draw(s, 0, trail, 1.0, estimat=s)
    with pytest.raises(ValueError, match="6-vector"):
        renderer.draw(s[:3], 0, trail, 1.0)
    with pytest.raises(ValueError, match="camera_image"):
        renderer.draw(s, 2, trail, 1.0)


def test_the_env_passes_the_estimate_through_render_extra():
    env = gymnasium.make("FTCMecanum-v0", render_mode="rgb_array", observation="raw")
    env.reset(seed=0)
    plain = env.render()
    env.unwrapped.set_render_overlay(estimate=_pose(10.0, 10.0, 1.0))
    drawn = env.render()
    r = env.unwrapped._renderer
    # the estimate's outline is drawn in the field (its colour appears there), nothing else
    assert _count(r, drawn, ESTIMATE_COLOR) > 20 and _count(r, plain, ESTIMATE_COLOR) == 0
    env.unwrapped.set_render_overlay(nonsense=1)
    with pytest.raises(TypeError):
        env.render()
    env.close()


def test_render_without_a_render_mode_warns_and_returns_none():
    env = gymnasium.make("FTCMecanum-v0")
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None
    env.close()


def test_close_twice_and_render_after_close():
    env = gymnasium.make("FTCMecanum-v0", render_mode="rgb_array")
    env.reset(seed=0)
    before = env.render()
    env.close()
    env.close()
    assert env.unwrapped._renderer is None
    after = env.render()
    assert np.array_equal(before, after)
    env.close()
    r = Renderer(EnvConfig())
    r.close()
    r.close()
    with pytest.raises(RuntimeError, match="closed"):
        r.draw(_pose(0.0, 0.0, 0.0), -1, [], 0.0)


def test_render_fps_follows_the_control_period():
    env = gymnasium.make("FTCMecanum-v0", render_mode="rgb_array")
    assert env.metadata["render_fps"] == 100
    env.close()
    slow = gymnasium.make("FTCMecanum-v0", timing=Timing(control_period=0.02))
    assert slow.metadata["render_fps"] == 50
    slow.close()


def test_freight_frenzy_cycle_renders_its_obstacles():
    hub = "#c8a165"
    env = gymnasium.make(
        "FTCMecanum-v0", render_mode="rgb_array", field="freight_frenzy", path="cycle"
    )
    env.reset(seed=0)
    for _ in range(10):
        env.step(-FORWARD)
    frame = env.render()
    assert frame.shape == SHAPE and frame.dtype == np.uint8
    assert _count(env.unwrapped._renderer, frame, hub) > 200  # the shipping hub is drawn
    env.close()
    r = Renderer(EnvConfig())
    assert _count(r, r.draw(_pose(0.0, 0.0, 0.0), -1, [], 0.0), hub) == 0  # none here
    r.close()


@pytest.fixture
def headless(monkeypatch):
    """matplotlib's Agg backend and no display, as on a headless CI machine."""
    import matplotlib.pyplot as plt

    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    old = matplotlib.get_backend()
    plt.switch_backend("Agg")
    yield plt
    plt.switch_backend(old)


def _headless_warnings(record: list[warnings.WarningMessage]) -> list[str]:
    return [str(w.message) for w in record if issubclass(w.category, HeadlessRenderWarning)]


def test_human_mode_without_a_display_warns_once_and_opens_no_window(headless):
    plt = headless
    figs = set(plt.get_fignums())
    r = Renderer(EnvConfig(), human=True)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")  # count every warning, not once per location
        frame = r.draw(_pose(10.0, 5.0, 0.2), 0, [(0.0, 0.0), (10.0, 5.0)], 0.1)
        r.draw(_pose(12.0, 5.0, 0.2), 0, [(0.0, 0.0), (12.0, 5.0)], 0.2)
    assert frame.shape == SHAPE and frame.dtype == np.uint8  # the frame is still made
    (msg,) = _headless_warnings(record)  # once, not once per frame
    # it says what is wrong and what to do instead
    for words in (
        "render_mode='human'",
        "backend is 'Agg'",
        "$DISPLAY is not set",
        "nothing is shown",
        "render_mode='rgb_array'",
        "RecordVideo",
        "examples/record_video.py",
        "MPLBACKEND",
    ):
        assert words in msg, words
    assert set(plt.get_fignums()) == figs  # no (invisible) pyplot figure is left behind
    r.close()
    r.close()

    env = gymnasium.make("FTCMecanum-v0", render_mode="human")
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        env.reset(seed=0)
        for _ in range(3):
            env.step(FORWARD)  # renders inside step
        assert env.render() is None  # Gymnasium: human mode shows, returns nothing
    assert len(_headless_warnings(record)) == 1
    assert set(plt.get_fignums()) == figs
    env.close()
    env.close()


def test_human_mode_whose_window_cannot_open_says_what_to_do(headless, monkeypatch):
    def no_window(*args, **kwargs):
        raise RuntimeError("cannot connect to X server")

    monkeypatch.setattr(headless, "figure", no_window)
    r = Renderer(EnvConfig(), human=True)
    with pytest.raises(RuntimeError, match="could not open a matplotlib window") as e:
        r.draw(_pose(10.0, 5.0, 0.2), 0, [], 0.1)
    assert "cannot connect to X server" in str(e.value)
    assert "render_mode='rgb_array'" in str(e.value) and "RecordVideo" in str(e.value)
    r.close()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="$DISPLAY is X11/Wayland's")
def test_human_mode_in_a_headless_process_warns(tmp_path):
    """A fresh process without a display and without MPLBACKEND: matplotlib picks Agg by
    itself, and the env says so once."""
    code = (
        "import warnings, gymnasium, numpy as np, ftc_gym\n"
        "warnings.simplefilter('always')\n"
        "env = gymnasium.make('FTCMecanum-v0', render_mode='human')\n"
        "env.reset(seed=0)\n"
        "for _ in range(3):\n"
        "    env.step(np.full(4, 0.5, dtype=np.float32))\n"
        "env.close()\n"
    )
    environ = {
        k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MPLBACKEND")
    }
    environ["MPLCONFIGDIR"] = str(tmp_path)  # no user matplotlibrc choosing a backend
    out = subprocess.run(
        [sys.executable, "-c", code], env=environ, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    assert out.stderr.count("HeadlessRenderWarning") == 1, out.stderr
    assert "render_mode='rgb_array'" in out.stderr


def test_the_legend_names_every_kind_of_line(renderer):
    (legend,) = renderer.fig.legends
    labels = [t.get_text() for t in legend.get_texts()]
    assert labels == [
        "path",
        "goal",
        "robot (true)",
        "heading",
        "estimate",
        "image",
        "image in view",
        "camera FOV",
    ]
    # the heading entry looks like the heading line drawn on the robot
    handle = legend.legend_handles[labels.index("heading")]
    line = renderer._heading_line
    assert to_rgb(handle.get_color()) == to_rgb(line.get_color())
    assert handle.get_linewidth() == line.get_linewidth()
    assert handle.get_linestyle() == line.get_linestyle()
    # without a camera there is no FOV entry, the rest stays
    r = Renderer(EnvConfig(camera=Camera(enabled=False)))
    assert [t.get_text() for t in r.fig.legends[0].get_texts()] == labels[:-1]
    r.close()


def test_the_localization_wrapper_draws_its_estimate():
    """The wrapped env's frames carry the filter's estimate, the raw env's do not."""
    wrapped = gymnasium.make("FTCMecanum-v0", render_mode="rgb_array")
    raw = gymnasium.make("FTCMecanum-v0", render_mode="rgb_array", observation="raw")
    wrapped.reset(seed=3)
    raw.reset(seed=3)
    a = np.full(4, 0.4, dtype=np.float32)
    for _ in range(30):
        wrapped.step(a)
        raw.step(a)
    base = wrapped.unwrapped
    assert base._render_extra["estimate"].shape == (6,)
    assert len(base._render_extra["estimate_trail"]) == 31  # reset + 30 steps
    fw, fr = wrapped.render(), raw.render()
    r = base._renderer
    assert _count(r, fw, ESTIMATE_COLOR) > 20  # the estimate and its trail are drawn
    assert _count(r, fr, ESTIMATE_COLOR) == 0  # the raw env has no estimate to draw
    wrapped.close()
    raw.close()
