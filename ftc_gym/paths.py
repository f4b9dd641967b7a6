"""Waypoint paths, their presets, and the projection of a point onto a path.

Units: inches and radians. A waypoint heading of ``None`` means "face the direction of
travel" (the authors' code writes 99999 for it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ftc_gym._validate import check_coord, check_real, from_dict

__all__ = [
    "Waypoint",
    "Path",
    "accuracy_path",
    "cycle_path",
    "PATH_PRESETS",
    "get_path",
    "project_on_path",
    "point_at_arclength",
]


@dataclass(frozen=True)
class Waypoint:
    """A path point ``(x, y)`` in inches with an optional heading in radians."""

    x: float
    y: float
    heading: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "x", check_coord("Waypoint.x", self.x))
        object.__setattr__(self, "y", check_coord("Waypoint.y", self.y))
        if self.heading is not None:
            object.__setattr__(self, "heading", check_real("Waypoint.heading", self.heading))


@dataclass(frozen=True)
class Path:
    """A polyline of waypoints, and the robot's start pose ``(x, y, theta)``.

    ``start`` defaults to the first waypoint (heading 0 where it has none).
    Consecutive waypoints must be distinct; the path needs at least two points.
    """

    waypoints: tuple[Waypoint, ...]
    start: tuple[float, float, float] | None = None
    name: str = "custom"

    def __post_init__(self) -> None:
        wps = []
        try:
            given = list(self.waypoints)
        except TypeError:
            raise ValueError(
                "Path.waypoints must be a sequence of at least 2 Waypoint or (x, y[, heading]) "
                f"(in, in, rad), got {self.waypoints!r}"
            ) from None
        for i, w in enumerate(given):
            if isinstance(w, Waypoint):
                wps.append(w)
            elif isinstance(w, dict):
                wps.append(from_dict(Waypoint, w, f"Path.waypoints[{i}]"))
            else:
                try:
                    wps.append(Waypoint(*w))
                except (TypeError, ValueError) as e:
                    raise ValueError(
                        f"Path.waypoints[{i}] must be a Waypoint or (x, y[, heading]), got {w!r}"
                    ) from e
        if len(wps) < 2:
            raise ValueError(f"Path needs at least 2 waypoints, got {len(wps)}")
        pts = np.array([[w.x, w.y] for w in wps], dtype=np.float64)
        seg = np.hypot(*np.diff(pts, axis=0).T)
        bad = np.flatnonzero(seg <= 1e-9)
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"Path waypoints {i} and {i + 1} are the same point {tuple(pts[i])}: "
                "consecutive waypoints must be distinct"
            )
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        if self.start is None:
            h0 = wps[0].heading
            start = (wps[0].x, wps[0].y, 0.0 if h0 is None else h0)
        else:
            try:
                sx, sy, sth = self.start
            except (TypeError, ValueError):
                raise ValueError(
                    f"Path.start must be (x, y, theta) in inches/radians, got {self.start!r}"
                ) from None
            start = (
                check_coord("Path.start[0]", sx),
                check_coord("Path.start[1]", sy),
                check_real("Path.start[2]", sth),
            )
        pts.setflags(write=False)
        cum.setflags(write=False)
        object.__setattr__(self, "waypoints", tuple(wps))
        object.__setattr__(self, "start", start)
        # plain attributes, not dataclass fields: asdict() (and a gymnasium spec's JSON)
        # holds the path's settings only
        object.__setattr__(self, "_points", pts)
        object.__setattr__(self, "_cumlen", cum)

    @property
    def points(self) -> np.ndarray:
        """Read-only ``(n, 2)`` array of the waypoint positions (inches)."""
        return self._points

    @property
    def cumulative_length(self) -> np.ndarray:
        """Read-only ``(n,)`` arc length (inches) from the start to each waypoint."""
        return self._cumlen

    @property
    def headings(self) -> np.ndarray:
        """``(n,)`` waypoint headings (radians), NaN where the heading is ``None``."""
        return np.array(
            [np.nan if w.heading is None else w.heading for w in self.waypoints], dtype=np.float64
        )

    @property
    def length(self) -> float:
        """Total arc length (inches)."""
        return float(self._cumlen[-1])

    @property
    def end(self) -> tuple[float, float]:
        """The last waypoint's position (inches)."""
        return (float(self._points[-1, 0]), float(self._points[-1, 1]))

    def point_at(self, s: float) -> tuple[float, float]:
        """The point (inches) at arc length ``s`` (clamped to the path)."""
        s = min(max(float(s), 0.0), self.length)
        i = int(
            np.clip(np.searchsorted(self._cumlen, s, side="right") - 1, 0, len(self._points) - 2)
        )
        t = (s - self._cumlen[i]) / (self._cumlen[i + 1] - self._cumlen[i])
        p = self._points[i] + t * (self._points[i + 1] - self._points[i])
        return (float(p[0]), float(p[1]))


def accuracy_path() -> Path:
    """The localization-test path of paper Figure 7; start state all zeros."""
    h = math.pi
    wps = (
        (0.0, 0.0, h / 2),
        (0.0, 25.0, h / 6),
        (50.0, 50.0, h / 6),
        (50.0, 75.0, h / 2),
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
        (75.3, 1.7, h),
    )
    return Path(tuple(Waypoint(*w) for w in wps), start=(0.0, 0.0, 0.0), name="accuracy")


#: Cycle-path geometry on the Freight Frenzy half field (inches), see :func:`cycle_path`.
WAREHOUSE = (13.75 / 2.0, 130.0)
GAP = (13.75 / 2.0, 80.0)
HUB_DROP = (30.0, 62.0)


def cycle_path(cycles: int = 5) -> Path:
    """A warehouse <-> shipping-hub cycle path on the Freight Frenzy half field.

    Paper Figure 11 draws such a path without numbers; this one is ours. Each cycle is
    warehouse ``(6.875, 130)`` -> below the barrier gap ``(6.875, 80)`` -> hub drop
    ``(30, 62)`` -> ``(6.875, 80)`` -> warehouse. The robot passes between the left wall
    and the horizontal barrier (its centre 6.9 in from the barrier's end, 6.9 in from the
    wall) and stops 18.1 in from the hub's centre (9.1 in from its edge). Headings are
    "face the direction of travel", so the camera sees the bottom image while driving
    down and the left image while returning from the hub; the last waypoint faces the
    warehouse (pi/2). Start: the authors' alternative pose ``(6.875, 130, pi/2)``.
    """
    if isinstance(cycles, bool) or not isinstance(cycles, int) or cycles < 1:
        raise ValueError(f"cycles must be an int >= 1, got {cycles!r}")
    wps: list[Waypoint] = [Waypoint(*WAREHOUSE, None)]
    for _ in range(cycles):
        wps += [Waypoint(*GAP), Waypoint(*HUB_DROP), Waypoint(*GAP), Waypoint(*WAREHOUSE)]
    wps[-1] = Waypoint(*WAREHOUSE, math.pi / 2)
    return Path(tuple(wps), start=(*WAREHOUSE, math.pi / 2), name=f"cycle{cycles}")


def decode_path() -> Path:
    """DECODE (2025-26, the FTC field frame): from the far launch zone at +X, facing the
    goals, to a shooting spot in front of the red goal (tag 24) and back. The camera
    sees the red goal's tag on the way in and at the goal; the way back faces +X, away
    from both goals, on odometry alone."""
    to_goal = math.atan2(55.6425 - 24.0, -58.3727 + 24.0)
    wps = (
        (60.0, 12.0, math.pi),
        (12.0, 12.0, None),
        (-24.0, 24.0, to_goal),
        (12.0, 12.0, None),
        (60.0, 12.0, 0.0),
    )
    return Path(tuple(Waypoint(*w) for w in wps), start=(60.0, 12.0, math.pi), name="decode")


def into_the_deep_path() -> Path:
    """INTO THE DEEP (2024-25): from the red alliance wall to the submersible, to the red
    net zone's corner facing the audience wall's tag 16, and across to the observation
    zone facing the rear wall's tag 14."""
    wps = (
        (12.0, -62.0, math.pi / 2),
        (0.0, -36.0, math.pi / 2),
        (-48.0, -48.0, math.pi),
        (0.0, -48.0, None),
        (48.0, -56.0, 0.0),
    )
    return Path(
        tuple(Waypoint(*w) for w in wps), start=(12.0, -62.0, math.pi / 2), name="into_the_deep"
    )


def centerstage_path() -> Path:
    """CENTERSTAGE (2023-24): from the red audience-side start to the red backdrop
    (tags 4-6) and back to the audience wall's red tags 7 and 8."""
    wps = (
        (-36.0, -62.0, math.pi / 2),
        (-36.0, -36.0, 0.0),
        (36.0, -36.0, 0.0),
        (-36.0, -36.0, math.pi),
        (-48.0, -36.0, math.pi),
    )
    return Path(
        tuple(Waypoint(*w) for w in wps), start=(-36.0, -62.0, math.pi / 2), name="centerstage"
    )


PATH_PRESETS = {
    "accuracy": accuracy_path,
    "cycle": cycle_path,
    "decode": decode_path,
    "into_the_deep": into_the_deep_path,
    "centerstage": centerstage_path,
}


def get_path(path_or_name: Path | str | dict[str, Any] | list[Any]) -> Path:
    """A :class:`Path` itself; the preset of that name (``"accuracy"``, ``"cycle"``); a
    plain list of waypoints ``[(x, y[, heading]), ...]`` (in, in, rad; the start is the
    first waypoint); or a dict of the path's settings (``waypoints``, ``start``, ``name``,
    as ``dataclasses.asdict`` and JSON give them)."""
    if isinstance(path_or_name, Path):
        return path_or_name
    if isinstance(path_or_name, dict):
        return from_dict(Path, path_or_name, "path")
    if isinstance(path_or_name, (list, tuple)):
        return Path(tuple(path_or_name))
    if isinstance(path_or_name, str) and path_or_name in PATH_PRESETS:
        return PATH_PRESETS[path_or_name]()
    raise ValueError(
        f"path must be a Path, a list of waypoints (x, y[, heading]), a dict of its settings "
        f"or one of {sorted(PATH_PRESETS)}, got {path_or_name!r}"
    )


def project_on_path(
    points: np.ndarray,
    cumlen: np.ndarray,
    px: float,
    py: float,
    s_prev: float,
    back: float,
    ahead: float,
) -> tuple[float, float, int]:
    """Nearest point of the path to ``(px, py)`` within the arc-length window
    ``[s_prev - back, s_prev + ahead]`` (inches).

    The window keeps the projection on the right leg of a path that doubles back on
    itself (the cycle path); where two legs are equally near, the later one wins.
    Returns ``(s, cross_track, segment)``: the arc length of the nearest point, the
    signed distance to it (positive: left of the direction of travel) and the index of
    its segment.
    """
    lo = s_prev - back
    hi = s_prev + ahead
    best_d2 = np.inf
    best_s = s_prev
    best_ct = 0.0
    best_i = 0
    for i in range(points.shape[0] - 1):
        s0 = cumlen[i]
        s1 = cumlen[i + 1]
        if s1 < lo or s0 > hi:
            continue
        ax = points[i, 0]
        ay = points[i, 1]
        dx = points[i + 1, 0] - ax
        dy = points[i + 1, 1] - ay
        seg_len = s1 - s0
        t = ((px - ax) * dx + (py - ay) * dy) / (seg_len * seg_len)
        # clamp to the part of this segment inside the window
        tmin = max(0.0, (lo - s0) / seg_len)
        tmax = min(1.0, (hi - s0) / seg_len)
        t = min(max(t, tmin), tmax)
        qx = ax + t * dx
        qy = ay + t * dy
        d2 = (px - qx) ** 2 + (py - qy) ** 2
        # ties (legs that overlap, e.g. a path doubling back) go to the later segment
        if d2 <= best_d2 + 1e-9:
            best_d2 = d2
            best_s = s0 + t * seg_len
            cross = (dx * (py - ay) - dy * (px - ax)) / seg_len
            best_ct = math.copysign(math.sqrt(d2), cross) if cross != 0.0 else math.sqrt(d2)
            best_i = i
    return best_s, best_ct, best_i


def point_at_arclength(points: np.ndarray, cumlen: np.ndarray, s: float) -> tuple[float, float]:
    """The path point ``(x, y)`` (inches) at arc length ``s``, clamped to the path."""
    n = points.shape[0]
    if s <= 0.0:
        return points[0, 0], points[0, 1]
    if s >= cumlen[n - 1]:
        return points[n - 1, 0], points[n - 1, 1]
    i = 0
    while i < n - 2 and cumlen[i + 1] <= s:
        i += 1
    t = (s - cumlen[i]) / (cumlen[i + 1] - cumlen[i])
    return (
        points[i, 0] + t * (points[i + 1, 0] - points[i, 0]),
        points[i, 1] + t * (points[i + 1, 1] - points[i, 1]),
    )
