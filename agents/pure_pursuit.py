"""The paper's pure-pursuit path follower (section 5) with the reference gains.

It reads the pose ``(x, y, theta)`` from the observation it is given (by default the
first three entries: the EKF wrapper's estimate, or the truth with
``observation="truth"``), chases the furthest intersection of a look-ahead circle with
the path, and turns the PID outputs (eq. 34-37; a body-frame velocity) into wheel commands
with the pseudo-inverse of the env's wheel matrix (:func:`ftc_gym.kinematics.wheel_mix`),
all wheels scaled down together where one would exceed the max wheel speed; the
heading PID's output is a wheel-rim speed (the paper's units, see :class:`PurePursuitConfig`).
``predict`` has Stable-Baselines3's signature, so SB3's ``evaluate_policy`` and our own
evaluation treat it like a learned policy.

The controller runs in the C core (``ftc_gym/_core/pursuit.c`` through
:class:`ftc_gym._ftc_core.Pursuit`), all robots in one call. The target may advance at
most one circle diameter of arc length per step, so on a path that doubles back (the
cycle path) the circle cannot latch onto a later leg that passes nearby; while the circle
crosses no segment in reach (the pose more than the radius off the path) the target is
the current segment's end and its arc length follows the pose's nearest path point, so
the window moves with the robot. A non-finite pose gives zero commands and leaves that
robot's controller state alone. Each robot's state is one :data:`CTRL_DTYPE` record
(all zeros: a fresh start), the constants one :data:`PARAMS_DTYPE` record
(:func:`pursuit_params`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ftc_gym import _ftc_core
from ftc_gym._validate import check_range
from ftc_gym.agents.pid import PIDGains
from ftc_gym.config import RobotGeometry
from ftc_gym.kinematics import turn_rate_per_rim_speed, wheel_mix
from ftc_gym.paths import Path, get_path

__all__ = ["PurePursuitConfig", "PurePursuit", "PARAMS_DTYPE", "CTRL_DTYPE", "pursuit_params"]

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
            self,
            "follow_radius",
            check_range(
                "PurePursuitConfig.follow_radius", self.follow_radius, 0.0, low_open=True, unit="in"
            ),
        )
        for k in ("x_gains", "y_gains", "theta_gains"):
            if not isinstance(getattr(self, k), PIDGains):
                raise ValueError(
                    f"PurePursuitConfig.{k} must be PIDGains, got {getattr(self, k)!r}"
                )
        for k in ("wrap_heading", "reference_search"):
            if not isinstance(getattr(self, k), bool):
                raise ValueError(f"PurePursuitConfig.{k} must be a bool, got {getattr(self, k)!r}")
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


def pursuit_params(
    path: Path | str, config: PurePursuitConfig, geometry: RobotGeometry
) -> np.ndarray:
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
        self._kernel = _ftc_core.Pursuit(
            self._params, self._path, self._headings, self._ctrl, self._poses, self._out
        )
        self._last = np.full((n, 2), np.nan)  # the last position acted on (in)

    @classmethod
    def for_env(
        cls, env: object, config: PurePursuitConfig | None = None, n_envs: int | None = None
    ) -> PurePursuit:
        """A controller for ``env``'s path and geometry (``env.unwrapped.config``).

        ``n_envs`` defaults to a vector env's ``num_envs`` (1 for a single env); with a
        vector env an ``n_envs`` other than its ``num_envs`` raises ``ValueError``.
        """
        cfg = env.unwrapped.config  # type: ignore[attr-defined]
        num_envs = getattr(env, "num_envs", None)
        if n_envs is None:
            n_envs = 1 if num_envs is None else num_envs
        elif num_envs is not None and n_envs != num_envs:
            raise ValueError(
                f"n_envs={n_envs!r} disagrees with the env's num_envs ({num_envs}): "
                "leave n_envs out to control every robot of the vector env"
            )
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
