"""Matplotlib renderer of the FTC field, the robot, its camera and (optionally) the filter.

Draws on an off-screen Agg canvas (object-oriented API, no pyplot state) and returns
RGB ``uint8`` frames of a fixed size (600 x 600). The field, path, labels and legend are
drawn once; each frame restores that background and draws only the moving artists
(blitting, ~5x faster than redrawing the figure). In ``human`` mode the frame is also
shown in a pyplot window. Where matplotlib cannot open one (no display, e.g. a headless
CI machine or a container, where matplotlib falls back to Agg), ``human`` mode warns once
(:class:`HeadlessRenderWarning`) and shows nothing: use ``render_mode="rgb_array"`` or
``gymnasium.wrappers.RecordVideo`` there (``examples/record_video.py``). Units: inches,
radians, seconds.
"""

from __future__ import annotations

import math
import os
import sys
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.artist import Artist
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Polygon, Rectangle

from ftc_gym.config import EnvConfig
from ftc_gym.field import CircleObstacle, Field, RectObstacle
from ftc_gym.state import S

__all__ = ["Renderer", "HeadlessRenderWarning", "FIGSIZE", "DPI", "IMAGE_COLOR", "HIGHLIGHT_COLOR"]

#: Figure size (inches) and resolution (dots per inch): frames are 600 x 600 pixels.
FIGSIZE = (6.0, 6.0)
DPI = 100
#: Colour of a wall image, and of the image the camera sees now (no other artist uses it).
IMAGE_COLOR = "#17becf"
HIGHLIGHT_COLOR = "#ff00ff"
TRUE_COLOR = "#d62728"
ESTIMATE_COLOR = "#1f77b4"
WEDGE_COLOR = "#ffbf00"
GOAL_COLOR = "#2ca02c"
#: The true robot's heading line (from its centre out past its front edge) and its legend.
HEADING_COLOR = "black"
HEADING_LW = 1.5

_ARC_POINTS = 24  # points on the far arc of the camera's FOV wedge

Trail = Sequence[tuple[float, float]] | np.ndarray | None


def landmark_segments(f: Field) -> list[tuple[tuple[float, float], tuple[float, float], str]]:
    """What the camera localizes on, as segments to draw, in the order the camera indexes
    them (``info["camera_image"]``): the field's wall images, or, on a field with
    AprilTags, each tag with a field pose as a 4 in (or its size, if larger) bar across
    its face."""
    if not f.landmark_tags:
        return [(im.p1, im.p2, im.name) for im in f.images]
    out = []
    for t in f.landmark_tags:
        n = t.normal
        h = math.hypot(n[0], n[1]) or 1.0
        tx, ty, half = -n[1] / h, n[0] / h, max(t.size, 4.0) / 2.0
        x, y = t.position[0], t.position[1]
        out.append(((x - half * tx, y - half * ty), (x + half * tx, y + half * ty), f"tag {t.id}"))
    return out


class HeadlessRenderWarning(UserWarning):
    """``render_mode="human"`` where matplotlib cannot open a window: nothing is shown."""


def _headless_message(backend: str) -> str:
    """What went wrong in ``human`` mode without a window, and what to use instead."""
    no_display = sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    )
    why = "no display: $DISPLAY is not set" if no_display else "a non-interactive backend"
    return (
        f"render_mode='human' cannot show frames here: matplotlib's backend is {backend!r} "
        f"({why}), so no window opens and nothing is shown (the frames are still drawn, "
        "which takes time). Use render_mode='rgb_array' and env.render() for frames as "
        "arrays, or gymnasium.wrappers.RecordVideo(env, folder) to write an mp4 (needs "
        "moviepy; see examples/record_video.py). On a machine with a display, choose an "
        "interactive backend, e.g. MPLBACKEND=TkAgg or MPLBACKEND=QtAgg."
    )


def _transform(x: float, y: float, theta: float, local: np.ndarray) -> np.ndarray:
    """Body-frame points ``(n, 2)`` (inches) placed at the pose ``(x, y, theta)``."""
    c, s = math.cos(theta), math.sin(theta)
    out = np.empty_like(local)
    out[:, 0] = x + c * local[:, 0] - s * local[:, 1]
    out[:, 1] = y + s * local[:, 0] + c * local[:, 1]
    return out


def _pose(name: str, v: Any) -> np.ndarray:
    """``v`` as a float64 6-vector ``[x, y, theta, xdot, ydot, thetadot]`` with a finite pose."""
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (6,) or not np.isfinite(a[:3]).all():
        raise ValueError(
            f"{name} must be a 6-vector [x, y, theta, xdot, ydot, thetadot] (in, rad, in/s, "
            f"rad/s) with a finite pose, got {v!r}"
        )
    return a


def _xy(trail: Trail) -> tuple[np.ndarray, np.ndarray]:
    """A trail of ``(x, y)`` points (inches) as two arrays (empty for ``None``)."""
    if trail is None or len(trail) == 0:
        return np.empty(0), np.empty(0)
    a = np.asarray(trail, dtype=np.float64).reshape(-1, 2)
    return a[:, 0], a[:, 1]


class Renderer:
    """Draws frames of one env's world: field, path, robot, camera wedge, trails, time.

    ``config``: the env's :class:`~ftc_gym.config.EnvConfig` (field, path, robot footprint,
    camera). ``human=True`` also shows each frame in a pyplot window (made on the first
    :meth:`draw`, remade if the user closes it); where matplotlib cannot open a window
    (no display, a non-interactive backend such as Agg) the first :meth:`draw` warns
    once (:class:`HeadlessRenderWarning`) and no window is made, and a backend that fails
    to open one raises ``RuntimeError`` saying what to use instead. ``blit=False`` redraws
    the whole figure every frame (slower, the same picture).
    """

    def __init__(self, config: EnvConfig, human: bool = False, blit: bool = True) -> None:
        self.config = config
        self.human = bool(human)
        self.blit = bool(blit)
        g, cam, f = config.geometry, config.camera, config.field
        hl, hw = g.length / 2.0, g.width / 2.0
        self._corners = np.array([(hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw)])
        self._arrow = np.array([(hl, 0.0), (0.4 * hl, 0.5 * hw), (0.4 * hl, -0.5 * hw)])
        self._heading_tip = 1.35 * hl  # the heading line pokes out of the footprint (in)
        self._camera_on = bool(cam.enabled)
        self._fov_angles = np.linspace(-cam.half_fov, cam.half_fov, _ARC_POINTS)
        # long enough to reach every wall from anywhere (the wedge is clipped to the walls)
        self._reach = 2.0 * math.hypot(f.xmax - f.xmin, f.ymax - f.ymin)
        self._landmarks = landmark_segments(f)
        self._n_images = len(self._landmarks)
        self._highlighted = -1
        self._background: Any = None
        self._plt: Any = None
        self._human_fig: Any = None
        self._human_im: Any = None
        self._no_window = False  # human mode, but matplotlib cannot open a window
        self._closed = False

        self.fig = Figure(figsize=FIGSIZE, dpi=DPI)
        self.canvas = FigureCanvasAgg(self.fig)
        self.ax = self.fig.add_subplot(1, 1, 1)
        self._draw_static()
        self._dynamic: list[tuple[Any, Artist]] = self._make_dynamic()
        self.fig.tight_layout(rect=(0.0, 0.09, 1.0, 0.91))
        for _, artist in self._dynamic:
            artist.set_animated(self.blit)

    # -- construction --------------------------------------------------------------------
    def _draw_static(self) -> None:
        """Walls, obstacles, path, goal, labels and legend: drawn once, never updated."""
        ax, fig = self.ax, self.fig
        f, p = self.config.field, self.config.path
        w, h = f.xmax - f.xmin, f.ymax - f.ymin
        margin = 0.04 * max(w, h)
        ax.set_xlim(f.xmin - margin, f.xmax + margin)
        ax.set_ylim(f.ymin - margin, f.ymax + margin)
        ax.set_aspect("equal", adjustable="box")
        ax.set_autoscale_on(False)
        ax.set_xlabel("x (in)")
        ax.set_ylabel("y (in)")
        ax.tick_params(labelsize=8)

        self._walls = Rectangle(
            (f.xmin, f.ymin), w, h, facecolor="#f4f4f4", edgecolor="black", lw=2.0, zorder=0
        )
        ax.add_patch(self._walls)
        for ob in f.obstacles:
            if isinstance(ob, CircleObstacle):
                patch: Patch = Circle(
                    ob.centre, ob.radius, facecolor="#c8a165", edgecolor="#6b4f2a", zorder=1
                )
            elif isinstance(ob, RectObstacle):
                patch = Rectangle(
                    (ob.xmin, ob.ymin),
                    ob.xmax - ob.xmin,
                    ob.ymax - ob.ymin,
                    facecolor="#8c8c8c",
                    edgecolor="#404040",
                    zorder=1,
                )
            else:  # pragma: no cover - Field validates its obstacles
                continue
            ax.add_patch(patch)

        pts = p.points
        ax.plot(pts[:, 0], pts[:, 1], color="0.45", lw=1.2, marker="o", ms=3.5, zorder=2)
        ax.plot(
            *p.end, marker="*", ms=12, color=GOAL_COLOR, mec="black", mew=0.6, ls="none", zorder=2
        )

        fig.text(
            0.02,
            0.975,
            f"FTC mecanum  |  field {f.name!r}  |  path {p.name!r}",
            ha="left",
            va="top",
            fontsize=10,
        )
        handles: list[Artist] = [
            Line2D([], [], color="0.45", lw=1.2, marker="o", ms=3.5, label="path"),
            Line2D(
                [],
                [],
                color=GOAL_COLOR,
                marker="*",
                ms=10,
                mec="black",
                mew=0.6,
                ls="none",
                label="goal",
            ),
            Patch(facecolor=TRUE_COLOR, alpha=0.5, edgecolor=TRUE_COLOR, label="robot (true)"),
            Line2D([], [], color=HEADING_COLOR, lw=HEADING_LW, label="heading"),
            Line2D([], [], color=ESTIMATE_COLOR, lw=1.4, ls="--", label="estimate"),
            Line2D([], [], color=IMAGE_COLOR, lw=4, label="image"),
            Line2D([], [], color=HIGHLIGHT_COLOR, lw=4, label="image in view"),
        ]
        if self._camera_on:
            handles.append(Patch(facecolor=WEDGE_COLOR, alpha=0.35, label="camera FOV"))
        fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=8, frameon=False)

    def _make_dynamic(self) -> list[tuple[Any, Artist]]:
        """The artists :meth:`draw` updates, as ``(parent, artist)`` in drawing order."""
        ax, fig = self.ax, self.fig
        tri, quad = np.zeros((3, 2)), np.zeros((4, 2))
        self._wedge = Polygon(
            tri,
            closed=True,
            facecolor=WEDGE_COLOR,
            edgecolor=WEDGE_COLOR,
            alpha=0.25,
            lw=0.8,
            zorder=3,
            visible=False,
        )
        ax.add_patch(self._wedge)
        self._wedge.set_clip_path(self._walls)
        (self._trail_line,) = ax.plot([], [], color=TRUE_COLOR, lw=1.2, alpha=0.8, zorder=4)
        (self._est_trail_line,) = ax.plot(
            [], [], color=ESTIMATE_COLOR, lw=1.2, ls="--", alpha=0.8, zorder=4.5, visible=False
        )
        # images sit above the wedge and trails so their colour stays exact
        self._image_lines: list[Line2D] = []
        for p1, p2, _ in self._landmarks:
            (line,) = ax.plot(
                [p1[0], p2[0]],
                [p1[1], p2[1]],
                color=IMAGE_COLOR,
                lw=6.0,
                solid_capstyle="butt",
                zorder=5,
            )
            self._image_lines.append(line)
        self._body = Polygon(
            quad, closed=True, facecolor=TRUE_COLOR, alpha=0.3, edgecolor="none", zorder=6
        )
        self._body_edge = Polygon(
            quad, closed=True, fill=False, edgecolor=TRUE_COLOR, lw=1.8, zorder=6.5
        )
        self._head = Polygon(tri, closed=True, facecolor=TRUE_COLOR, edgecolor="none", zorder=7.5)
        (self._heading_line,) = ax.plot([], [], color=HEADING_COLOR, lw=HEADING_LW, zorder=7)
        self._est_body = Polygon(
            quad,
            closed=True,
            fill=False,
            edgecolor=ESTIMATE_COLOR,
            lw=1.6,
            ls="--",
            zorder=8,
            visible=False,
        )
        (self._est_heading,) = ax.plot(
            [], [], color=ESTIMATE_COLOR, lw=1.4, ls="--", zorder=8.5, visible=False
        )
        for patch in (self._body, self._body_edge, self._head, self._est_body):
            ax.add_patch(patch)
        self._status = fig.text(
            0.02, 0.935, "", ha="left", va="top", fontsize=9, family="monospace"
        )
        in_axes: list[Artist] = [
            self._wedge,
            self._trail_line,
            self._est_trail_line,
            *self._image_lines,
            self._body,
            self._body_edge,
            self._head,
            self._heading_line,
            self._est_body,
            self._est_heading,
        ]
        # distinct zorders, so this order is also the one a full redraw uses
        in_axes.sort(key=lambda a: a.get_zorder())
        return [(ax, a) for a in in_axes] + [(fig, self._status)]

    # -- per frame -----------------------------------------------------------------------
    def draw(
        self,
        state: Any,
        camera_image: int = -1,
        trail: Trail = None,
        sim_time: float = 0.0,
        *,
        estimate: Any = None,
        estimate_trail: Trail = None,
        half_fov: float | None = None,
    ) -> np.ndarray:
        """Draw one frame; return it as a new RGB ``uint8`` array ``(600, 600, 3)``.

        ``state``: the true state ``[x, y, theta, xdot, ydot, thetadot]`` (in, rad, in/s,
        rad/s; ``theta`` may be unwrapped); ``camera_image``: index into the field's
        landmarks (:func:`landmark_segments`: its images, or its tags with a field pose)
        of the one in view (highlighted), or -1; ``trail``: the
        true ``(x, y)`` positions so far (in); ``sim_time``: time since reset (s).
        ``estimate``: the filter's state (same layout), drawn as a dashed outline, with
        its own ``estimate_trail`` of ``(x, y)`` (in) when given. ``half_fov`` (rad): the
        camera wedge's half angle when it is not the config's (a randomized episode).
        """
        if self._closed:
            raise RuntimeError("this Renderer is closed; make a new one")
        s = _pose("state", state)
        k = int(camera_image)
        if k != -1 and not 0 <= k < self._n_images:
            raise ValueError(
                f"camera_image must be -1 or an index into the field's {self._n_images} "
                f"images, got {camera_image!r}"
            )
        e = None if estimate is None else _pose("estimate", estimate)
        self._draw_robot(s, half_fov)
        if k != self._highlighted:
            if self._highlighted >= 0:
                self._image_lines[self._highlighted].set_color(IMAGE_COLOR)
            if k >= 0:
                self._image_lines[k].set_color(HIGHLIGHT_COLOR)
            self._highlighted = k
        self._trail_line.set_data(*_xy(trail))
        self._draw_estimate(e, estimate_trail)
        status = [f"t = {float(sim_time):.2f} s"]
        status.append(f"camera: {(self._landmarks[k][2] or f'#{k}') if k >= 0 else '-'}")
        if e is not None:
            status.append(f"estimate error: {math.hypot(e[S.X] - s[S.X], e[S.Y] - s[S.Y]):.2f} in")
        self._status.set_text("   ".join(status))

        frame = self._render()
        if self.human:
            self._show(frame)
        return frame

    def _draw_robot(self, s: np.ndarray, half_fov: float | None) -> None:
        """Place the true robot's body, heading and camera wedge at the state ``s``."""
        x, y, th = float(s[S.X]), float(s[S.Y]), float(s[S.THETA])
        tip = self._heading_tip
        corners = _transform(x, y, th, self._corners)
        self._body.set_xy(corners)
        self._body_edge.set_xy(corners)
        self._head.set_xy(_transform(x, y, th, self._arrow))
        self._heading_line.set_data([x, x + tip * math.cos(th)], [y, y + tip * math.sin(th)])
        if self._camera_on:
            fov = (
                self._fov_angles
                if half_fov is None
                else np.linspace(-half_fov, half_fov, _ARC_POINTS)
            )
            a = th + fov
            wedge = np.empty((_ARC_POINTS + 1, 2))
            wedge[0] = (x, y)
            wedge[1:, 0] = x + self._reach * np.cos(a)
            wedge[1:, 1] = y + self._reach * np.sin(a)
            self._wedge.set_xy(wedge)
            self._wedge.set_visible(True)

    def _draw_estimate(self, e: np.ndarray | None, trail: Trail) -> None:
        """Place the estimate's outline and heading at ``e`` (hidden for None) and its
        trail of ``(x, y)`` points (in; hidden when empty)."""
        if e is not None:
            ex, ey, eth = float(e[S.X]), float(e[S.Y]), float(e[S.THETA])
            tip = self._heading_tip
            self._est_body.set_xy(_transform(ex, ey, eth, self._corners))
            self._est_heading.set_data(
                [ex, ex + tip * math.cos(eth)], [ey, ey + tip * math.sin(eth)]
            )
        self._est_body.set_visible(e is not None)
        self._est_heading.set_visible(e is not None)
        ext, eyt = _xy(trail)
        self._est_trail_line.set_data(ext, eyt)
        self._est_trail_line.set_visible(ext.size > 0)

    def _render(self) -> np.ndarray:
        """Rasterise: the saved background plus the moving artists (or the whole figure)."""
        canvas = self.canvas
        if not self.blit:
            canvas.draw()
        else:
            if self._background is None:
                canvas.draw()  # animated artists are skipped: this is the static background
                self._background = canvas.copy_from_bbox(self.fig.bbox)
            else:
                canvas.restore_region(self._background)
            for parent, artist in self._dynamic:
                if artist.get_visible():
                    parent.draw_artist(artist)
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def _show(self, frame: np.ndarray) -> None:
        """Show ``frame`` in a pyplot window; without one possible, warn once (no window)."""
        if self._no_window:
            return
        if self._plt is None:
            import matplotlib.pyplot as plt

            self._plt = plt
        plt = self._plt
        if self._human_fig is None or not plt.fignum_exists(self._human_fig.number):
            try:
                fig = plt.figure(figsize=FIGSIZE, dpi=DPI)
            except Exception as e:  # e.g. a GUI toolkit that cannot reach a display
                raise RuntimeError(
                    f"render_mode='human' could not open a matplotlib window ({e}). "
                    + _headless_message(plt.get_backend())
                ) from e
            if fig.canvas.required_interactive_framework is None:
                # e.g. Agg, which matplotlib picks on a machine without a display
                plt.close(fig)
                self._no_window = True
                warnings.warn(
                    _headless_message(plt.get_backend()), HeadlessRenderWarning, stacklevel=3
                )
                return
            self._human_fig = fig
            ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
            ax.set_axis_off()
            self._human_im = ax.imshow(frame, interpolation="nearest")
        else:
            self._human_im.set_data(frame)
        self._human_fig.canvas.draw_idle()
        plt.pause(1e-3)

    def close(self) -> None:
        """Release the figures (the pyplot window too); calling it again does nothing."""
        if self._human_fig is not None:
            self._plt.close(self._human_fig)
        self._human_fig = None
        self._human_im = None
        if not self._closed:
            self._background = None
            self.fig.clear()
            self._closed = True
