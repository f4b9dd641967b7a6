"""The paper's pure-pursuit path follower (section 5) with the reference gains.

It reads the pose ``(x, y, theta)`` from the observation it is given (by default the
first three entries: the EKF wrapper's estimate, or the truth with
``observation="truth"``), chases the furthest intersection of a look-ahead circle with
the path, and turns the PID outputs (a body-frame velocity) into wheel commands with the
pseudo-inverse of the env's wheel matrix (:func:`ftc_gym.kinematics.wheel_mix`); the
heading PID's output is a wheel-rim speed (the paper's units, see :class:`PurePursuitConfig`).
``predict`` has Stable-Baselines3's signature, so SB3's ``evaluate_policy`` and our own
evaluation treat it like a learned policy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from ftc_gym import _ftc_core
from ftc_gym._validate import check_range
from ftc_gym.agents.pid import PID_STATE, PIDGains, pid_step
from ftc_gym.config import RobotGeometry
from ftc_gym.kinematics import turn_rate_per_rim_speed, wheel_mix
from ftc_gym.paths import Path, get_path, project_on_path
from ftc_gym.state import wrap_angle

__all__ = ["PurePursuitConfig", "PurePursuit", "PARAMS_DTYPE", "CTRL_DTYPE", "pursuit_params",
           "pure_pursuit_step"]

#: The C kernel's structs (``ftc_gym/_core/pursuit.h``) as numpy dtypes, from the offsets
#: the compiled module reports: the controller's constants (``ftc_pursuit_params``) and a
#: robot's controller state (``ftc_pursuit``: ``segment``, ``hold``, ``target_s`` in, and
#: the x, y, heading PIDs' ``pid_integral``, ``pid_prev``, ``pid_has_prev``).
PARAMS_DTYPE: np.dtype = _ftc_core.DTYPES["ftc_pursuit_params"]
CTRL_DTYPE: np.dtype = _ftc_core.DTYPES["ftc_pursuit"]
_PATH_POINT: np.dtype = _ftc_core.DTYPES["ftc_path_point"]
_FRESH = np.zeros((), dtype=CTRL_DTYPE)  # a robot's state at a (re)start


@dataclass(frozen=True)
class PurePursuitConfig:
    """Look-ahead radius (in), the PID gains, the heading wrap and the look-ahead's reach.

    The gains are the paper's (P = 5, 5, 15) in the paper's units:

    - ``x_gains`` / ``y_gains``: their output is a body velocity, in/s per inch of
      body-frame position error;
    - ``theta_gains``: its output is a wheel-rim speed, in/s per radian of heading error,
      added to every wheel in the turning pattern (the reference mix
      ``m1 = x - y - t, m2 = x + y + t, m3 = x + y - t, m4 = x - y + t``). The robot turns
      at ``P r / (L + l)`` rad/s per radian (15 / 11.5 = 1.30 with the reference
      geometry, :func:`ftc_gym.kinematics.turn_rate_per_rim_speed`), not ``P``.

    ``wrap_heading``: wrap the heading error to (-pi, pi] (the reference code does not).
    ``segments_ahead``: how many segments ahead of the current one the look-ahead circle
    may reach (and the target advances at most one circle diameter of arc length per
    step). ``reference_search``: the reference code's target search instead: every
    segment from the path's end backwards, the first one the circle crosses wins, with
    no limit on how far the target jumps; the heading target comes from the furthest
    segment reached so far; the controller holds the end pose once the target lies
    within 0.1 in of the path's end.
    """

    follow_radius: float = 4.0
    x_gains: PIDGains = field(default_factory=lambda: PIDGains(5.0, 0.0, 0.0))
    y_gains: PIDGains = field(default_factory=lambda: PIDGains(5.0, 0.0, 0.0))
    theta_gains: PIDGains = field(default_factory=lambda: PIDGains(15.0, 0.0, 0.0))
    wrap_heading: bool = True
    segments_ahead: int = 2
    reference_search: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "follow_radius",
            check_range("PurePursuitConfig.follow_radius", self.follow_radius, 0.0,
                        low_open=True, unit="in"),
        )  # fmt: skip
        for k in ("x_gains", "y_gains", "theta_gains"):
            if not isinstance(getattr(self, k), PIDGains):
                raise ValueError(
                    f"PurePursuitConfig.{k} must be PIDGains, got {getattr(self, k)!r}"
                )
        for k in ("wrap_heading", "reference_search"):
            if not isinstance(getattr(self, k), bool):
                raise ValueError(
                    f"PurePursuitConfig.{k} must be a bool, got {getattr(self, k)!r}"
                )
        if (
            isinstance(self.segments_ahead, bool)
            or not isinstance(self.segments_ahead, int)
            or (self.segments_ahead < 0)
        ):
            raise ValueError(
                f"PurePursuitConfig.segments_ahead must be an int >= 0, got {self.segments_ahead!r}"
            )


#: Back at the path's start (within 1 in) from farther than this (in) at the last call: a
#: new episode; the controller resets itself, also when the caller forgot ``reset()`` /
#: ``episode_start``.
NEW_EPISODE_JUMP = 24.0

# Per-robot controller state: [segment, holding, target arc length, 3 PIDs x PID_STATE]
C_SEG, C_HOLD, C_S, C_PID = 0, 1, 2, 3
CTRL_DIM = C_PID + 3 * PID_STATE


@nb.njit(cache=True, inline="always")
def _circle_hit(ax: float, ay: float, bx: float, by: float, px: float, py: float, r: float,
                ray: bool) -> float:  # fmt: skip
    """Largest t (in [0, 1], or [0, inf) for a ray) where a + t (b - a) is at distance r
    from p; -1 when there is none."""
    dx = bx - ax
    dy = by - ay
    fx = ax - px
    fy = ay - py
    a = dx * dx + dy * dy
    b = 2.0 * (fx * dx + fy * dy)
    c = fx * fx + fy * fy - r * r
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        return -1.0
    sq = math.sqrt(disc)
    t2 = (-b + sq) / (2.0 * a)
    t1 = (-b - sq) / (2.0 * a)
    hi = np.inf if ray else 1.0
    if 0.0 <= t2 <= hi:
        return t2
    if 0.0 <= t1 <= hi:
        return t1
    return -1.0


@nb.njit(cache=True)
def pure_pursuit_step(
    poses: np.ndarray, ctrl: np.ndarray, pts: np.ndarray, cum: np.ndarray,
    headings: np.ndarray, params: np.ndarray, mix: np.ndarray, out: np.ndarray,
) -> None:  # fmt: skip
    """Wheel commands ``out`` (N, 4, fractions of the max wheel speed) for poses (N, 3).

    ``ctrl`` (N, CTRL_DIM) holds each robot's segment, hold flag, target arc length and
    PID states. The target may advance at most one circle diameter of arc length per
    step, so on a path that doubles back (the cycle path) the circle cannot latch onto a
    later leg that passes nearby; while the circle crosses no segment in reach (the pose
    more than ``radius`` off the path) the target heads for the current segment's end and
    its arc length follows the pose's nearest path point, so the window moves with the
    robot. ``cum`` (n,) is the path's cumulative length.
    ``headings`` (n,) waypoint headings, NaN for "face the direction of travel".
    ``params``: [radius, kx(P, I, D), ky(P, I, D), kth(P, I, D), wrap, ahead, max_wheel,
    turn, reference search]: ``turn`` (rad/s per in/s) converts the heading PID's
    wheel-rim speed into the body turn rate that goes through the wheel mix.
    Non-finite poses give zero commands (and do not touch the controller state).
    """
    r = params[0]
    wrap = params[10] > 0.0
    ahead = int(params[11])
    maxw = params[12]
    turn = params[13]
    ref = params[14] > 0.0
    nseg = pts.shape[0] - 1
    wheels = np.empty(4)
    for i in range(poses.shape[0]):
        px = poses[i, 0]
        py = poses[i, 1]
        th = poses[i, 2]
        c = ctrl[i]
        if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(th)):
            for j in range(4):
                out[i, j] = 0.0
            continue
        cur = int(c[C_SEG])
        tx = pts[nseg, 0]
        ty = pts[nseg, 1]
        seg_t = nseg - 1
        if c[C_HOLD] == 0.0 and ref:
            # the reference code: from the last segment backwards, the first crossed wins
            seg_t = -1
            best_t = 0.0
            for sgi in range(nseg - 1, -1, -1):
                t = _circle_hit(pts[sgi, 0], pts[sgi, 1], pts[sgi + 1, 0], pts[sgi + 1, 1],
                                px, py, r, sgi == nseg - 1)  # fmt: skip
                if t >= 0.0:
                    seg_t = sgi
                    best_t = min(t, 1.0)  # beyond the end of the last segment: the end
                    break
            if seg_t >= 0:
                c[C_SEG] = max(c[C_SEG], seg_t)
                tx = pts[seg_t, 0] + best_t * (pts[seg_t + 1, 0] - pts[seg_t, 0])
                ty = pts[seg_t, 1] + best_t * (pts[seg_t + 1, 1] - pts[seg_t, 1])
            else:
                tx = pts[cur + 1, 0]
                ty = pts[cur + 1, 1]
            ex0 = tx - pts[nseg, 0]
            ey0 = ty - pts[nseg, 1]
            if ex0 * ex0 + ey0 * ey0 < 0.01:
                c[C_HOLD] = 1.0
                tx = pts[nseg, 0]
                ty = pts[nseg, 1]
            seg_t = int(c[C_SEG])
        elif c[C_HOLD] == 0.0:
            found = False
            last = min(cur + ahead, nseg - 1)
            s_max = c[C_S] + 2.0 * r
            best_s = -1.0
            best_t = 0.0
            for sgi in range(cur, last + 1):
                t = _circle_hit(pts[sgi, 0], pts[sgi, 1], pts[sgi + 1, 0], pts[sgi + 1, 1],
                                px, py, r, sgi == nseg - 1)  # fmt: skip
                if t >= 0.0:
                    s_c = cum[sgi] + t * (cum[sgi + 1] - cum[sgi])
                    if s_c <= s_max and s_c >= best_s:
                        found = True
                        best_s = s_c
                        best_t = t
                        seg_t = sgi
            if found:
                c[C_SEG] = seg_t
                c[C_S] = max(c[C_S], best_s)
                if seg_t == nseg - 1 and best_t >= 1.0:
                    c[C_HOLD] = 1.0
                else:
                    tx = pts[seg_t, 0] + best_t * (pts[seg_t + 1, 0] - pts[seg_t, 0])
                    ty = pts[seg_t, 1] + best_t * (pts[seg_t + 1, 1] - pts[seg_t, 1])
            else:
                # No crossing in the window: the pose is more than r off the path (e.g. a
                # camera fix moved the estimate sideways). Head for the current segment's
                # end (the reference rule) and keep the window with the robot: the target
                # arc length follows the pose's nearest path point (at most 2 r further per
                # step). Otherwise the robot travels on while the window stays behind, and
                # back on the path every crossing lies beyond it: the target stays at the
                # segment's end and the robot stops there, turning on the spot.
                s_p, _, seg_p = project_on_path(pts, cum, px, py, c[C_S], 0.0, 2.0 * r)
                c[C_S] = max(c[C_S], s_p)
                cur = min(max(cur, seg_p), nseg - 1)
                c[C_SEG] = cur
                seg_t = cur
                tx = pts[cur + 1, 0]
                ty = pts[cur + 1, 1]
        hd = headings[seg_t + 1]
        if c[C_HOLD] > 0.0:
            hd = headings[nseg]
            if not math.isfinite(hd):
                hd = math.atan2(pts[nseg, 1] - pts[nseg - 1, 1], pts[nseg, 0] - pts[nseg - 1, 0])
        elif not math.isfinite(hd):
            hd = math.atan2(ty - py, tx - px)
        # errors in the body frame (global error rotated by -theta)
        ex = tx - px
        ey = ty - py
        cs = math.cos(th)
        sn = math.sin(th)
        bx = cs * ex + sn * ey
        by = -sn * ex + cs * ey
        eth = hd - th
        if wrap:
            eth = wrap_angle(eth)
        vx = pid_step(c[C_PID : C_PID + 3], bx, params[1], params[2], params[3])
        vy = pid_step(c[C_PID + 3 : C_PID + 6], by, params[4], params[5], params[6])
        w = turn * pid_step(c[C_PID + 6 : C_PID + 9], eth, params[7], params[8], params[9])
        peak = 0.0
        for j in range(4):
            wheels[j] = mix[j, 0] * vx + mix[j, 1] * vy + mix[j, 2] * w
            peak = max(peak, abs(wheels[j]))
        scale = 1.0 / maxw
        if peak > maxw:
            scale = 1.0 / peak  # desaturate: all wheels down together
        for j in range(4):
            out[i, j] = wheels[j] * scale


def pursuit_params(path: Path | str, config: PurePursuitConfig, geometry: RobotGeometry
                   ) -> np.ndarray:  # fmt: skip
    """The C kernel's constants (a 0-d ``PARAMS_DTYPE`` array) for ``config`` on ``path``
    with ``geometry``'s wheel mix (:func:`ftc_gym.kinematics.wheel_mix`) and turn rate per
    rim speed (:func:`ftc_gym.kinematics.turn_rate_per_rim_speed`)."""
    c = config
    p = np.zeros((), dtype=PARAMS_DTYPE)
    p["n_path_points"] = get_path(path).points.shape[0]
    p["segments_ahead"] = c.segments_ahead
    p["wrap_heading"] = 1 if c.wrap_heading else 0
    p["reference_search"] = 1 if c.reference_search else 0
    p["radius"] = c.follow_radius
    p["gains"] = [[g.P, g.I, g.D] for g in (c.x_gains, c.y_gains, c.theta_gains)]
    p["max_wheel_speed"] = geometry.max_wheel_speed
    p["turn_rate"] = turn_rate_per_rim_speed(geometry)
    p["wheel_mix"] = wheel_mix(geometry)
    return p


class PurePursuit:
    """Pure pursuit over a path (paper section 5), for one or N robots at once.

    Args:
        path: a :class:`~ftc_gym.paths.Path` or preset name (the env's path).
        config: look-ahead and gains (:class:`PurePursuitConfig`).
        geometry: the robot's geometry (its wheel matrix gives the wheel mix).
        pose_slice: where ``(x, y, theta)`` sits in the observation (default ``0:3``).
        n_envs: how many robots ``predict`` controls (observations ``(n_envs, d)``).
    """

    def __init__(
        self,
        path: Path | str = "accuracy",
        config: PurePursuitConfig | None = None,
        geometry: RobotGeometry | None = None,
        pose_slice: slice = slice(0, 3),
        n_envs: int = 1,
    ) -> None:
        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs must be an int >= 1, got {n_envs!r}")
        self.path = get_path(path)
        self.config = PurePursuitConfig() if config is None else config
        if not isinstance(self.config, PurePursuitConfig):
            raise ValueError(f"config must be a PurePursuitConfig, got {self.config!r}")
        self.geometry = RobotGeometry() if geometry is None else geometry
        self.pose_slice = pose_slice
        self._params = pursuit_params(self.path, self.config, self.geometry)
        pts = self.path.points
        self._path = np.zeros(pts.shape[0], dtype=_PATH_POINT)
        self._path["x"], self._path["y"] = pts.T
        self._path["s"] = self.path.cumulative_length
        self._headings = np.ascontiguousarray(self.path.headings)
        for a in (self._params, self._path, self._headings):
            a.setflags(write=False)
        n = int(n_envs)
        self._ctrl = np.zeros(n, dtype=CTRL_DTYPE)  # per robot (ftc_pursuit); never reallocated
        self._poses = np.zeros((n, 3))  # the kernel's input and output buffers
        self._out = np.zeros((n, 4))
        self._kernel = _ftc_core.Pursuit(self._params, self._path, self._headings, self._ctrl,
                                         self._poses, self._out)  # fmt: skip
        self._last = np.full((n, 2), np.nan)  # the last position acted on (in)

    @classmethod
    def for_env(cls, env: object, config: PurePursuitConfig | None = None, n_envs: int = 1
                ) -> PurePursuit:  # fmt: skip
        """A controller for ``env``'s path and geometry (``env.unwrapped.config``)."""
        cfg = env.unwrapped.config  # type: ignore[attr-defined]
        return cls(cfg.path, config, cfg.geometry, n_envs=n_envs)

    def reset(self, index: int | None = None) -> None:
        """Forget the progress and PID states (all robots, or robot ``index``)."""
        if index is None:
            self._ctrl[:] = _FRESH
            self._last[:] = np.nan
        else:
            self._ctrl[index] = _FRESH
            self._last[index] = np.nan

    def act(self, poses: np.ndarray) -> np.ndarray:
        """Wheel commands ``(N, 4)`` in [-1, 1] for poses ``(N, 3)`` (in, in, rad)."""
        poses = np.ascontiguousarray(poses, dtype=np.float64).reshape(-1, 3)
        if poses.shape[0] != self._ctrl.shape[0]:
            raise ValueError(f"expected {self._ctrl.shape[0]} poses (n_envs), got {poses.shape[0]}")
        # a new episode without reset() / episode_start: the robot is back at the path's
        # start, from more than NEW_EPISODE_JUMP away at the last call (at top speed it
        # covers 0.3 in per 10 ms step)
        start = np.asarray(self.path.start[:2])
        at_start = np.hypot(*(poses[:, :2] - start).T) <= 1.0
        was_away = np.hypot(*(self._last - start).T) > NEW_EPISODE_JUMP
        for i in np.flatnonzero(at_start & was_away):
            self._ctrl[i] = _FRESH
        self._last[:] = poses[:, :2]
        self._poses[:] = poses
        self._kernel.step()
        return self._out.copy()

    def predict(
        self,
        observation: np.ndarray,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3's ``predict``: actions (float32) for one observation or a batch.

        ``episode_start[i]`` True resets robot i's controller before acting (and it resets
        itself when the robot is back at the path's start, :data:`NEW_EPISODE_JUMP`). A single
        observation ``(d,)`` gives a ``(4,)`` action, a batch ``(N, d)`` gives ``(N, 4)``.
        """
        obs = np.asarray(observation)
        single = obs.ndim == 1
        batch = obs.reshape(1, -1) if single else obs
        if episode_start is not None:
            for i in np.flatnonzero(np.asarray(episode_start).reshape(-1)):
                self.reset(int(i))
        poses = batch[:, self.pose_slice]
        act = self.act(poses).astype(np.float32)
        return (act[0] if single else act), state

    @property
    def holding(self) -> np.ndarray:
        """Per robot: True once the target reached the path's end (holding the final pose)."""
        return self._ctrl["hold"] > 0
