"""Frozen, validated configuration of the simulated robot and its world.

Defaults are the reference parameters (``shared/spec/reference-parameters.md``).
Units: inches, radians, seconds. Every field is checked at construction and a bad
value raises ``ValueError`` naming the parameter and the accepted range.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ftc_gym._validate import check_int, check_parts, check_range, from_dict, ticks_of
from ftc_gym.field import CircleObstacle, Field, get_field
from ftc_gym.paths import Path, get_path

__all__ = [
    "RobotGeometry",
    "ProcessNoise",
    "EncoderNoise",
    "Camera",
    "Timing",
    "RewardWeights",
    "Randomization",
    "EnvConfig",
    "FilterConfig",
    "make_config",
    "filter_config_of",
    "CAMERA_PRESETS",
    "camera_preset",
]


#: Accepted values of :attr:`Camera.report`.
CAMERA_REPORTS = ("visible", "always")
#: Accepted values of :attr:`FilterConfig.camera_gating` and :attr:`FilterConfig.jacobian_at`.
CAMERA_GATINGS = ("true", "predicted")
JACOBIAN_POINTS = ("previous", "predicted")

#: What a preset name implies when the rest is not given: a path's field, a field's path,
#: and an episode long enough for the path (s).
SEASONS = ("decode", "into_the_deep", "centerstage")
PATH_FIELD = {"accuracy": "accuracy", "cycle": "freight_frenzy", **{s: s for s in SEASONS}}
FIELD_PATH = {"accuracy": "accuracy", "freight_frenzy": "cycle", **{s: s for s in SEASONS}}
PATH_EPISODE_TIME = {"accuracy": 15.0, "cycle": 60.0, **{s: 30.0 for s in SEASONS}}


def _positive(
    obj: Any, cls: str, *names: str, unit: str = "in", high: float = 1e6, low: float = 0.0
) -> None:
    """Each field in (low, high] (or [low, high] for low > 0), converted to float.

    The upper bounds keep every accepted value from overflowing anything downstream
    (observations, rewards, metrics stay finite).
    """
    for n in names:
        v = check_range(f"{cls}.{n}", getattr(obj, n), low, high, low_open=low == 0.0, unit=unit)
        object.__setattr__(obj, n, v)


def _nonnegative(obj: Any, cls: str, *names: str, high: float = 1e6, unit: str = "") -> None:
    for n in names:
        object.__setattr__(obj, n, check_range(f"{cls}.{n}", getattr(obj, n), 0.0, high, unit=unit))


@dataclass(frozen=True)
class RobotGeometry:
    """Drivetrain geometry (paper Figure 5), inches; wheel speed limit in rad/s.

    Body frame: x forward, y left. ``L``: centre horizontal axis to a wheel centre (half
    the wheelbase, the front-back wheel distance); ``l``: centre vertical axis to a wheel
    centre (half the track width, the left-right wheel distance); ``r``: mecanum wheel
    radius. The dead wheels (pods): ``W`` and ``D`` give the paper's symmetric layout,
    the vertical pods at y = +-W and the horizontal pod at x = -D (behind the centre);
    ``pods`` = (left_y, right_y, perp_x) places each pod at its own signed position
    instead (the first parallel pod at y = left_y, the second at y = right_y, the
    perpendicular pod at x = perp_x; a parallel pod at y reads xdot - y thetadot, the
    perpendicular pod at x reads ydot + x thetadot, eq. 30). ``length``/``width``: the
    footprint drawn by the renderer. :meth:`from_drivetrain` takes the terms teams use
    (track width, wheelbase, Road Runner's pod offsets).

    Bounds keep every reading finite: ``L``, ``l``, ``r`` in [0.1, 1000] in, pod
    positions within 100 in of the centre, the two parallel pods at least 0.1 in apart
    (else the encoders cannot tell a turn from a drive: the heading is unobservable).
    """

    L: float = 5.0
    l: float = 6.5
    r: float = 1.0
    W: float = 2.0
    D: float = 1.0
    max_wheel_speed: float = 30.0
    length: float = 18.0
    width: float = 16.0
    pods: tuple[float, float, float] | None = None

    #: What teams call a drivetrain's dimensions, and where each lives here (the hints of
    #: an unknown key).
    TEAM_TERMS: ClassVar[dict[str, str]] = {
        "track_width": "the left-right wheel distance is 2 l: give l = track_width / 2, "
        "or RobotGeometry.from_drivetrain(track_width=...)",
        "trackwidth": "the left-right wheel distance is 2 l: give l = track width / 2",
        "wheelbase": "the front-back wheel distance is 2 L: give L = wheelbase / 2, or "
        "RobotGeometry.from_drivetrain(wheelbase=...)",
        "wheel_diameter": "give the wheel radius r = wheel_diameter / 2",
        "par0_y": "the parallel pods' positions: pods=(par0_y, par1_y, perp_x) with "
        "Road Runner's signs flipped, or RobotGeometry.from_drivetrain(par0_y=...)",
        "par1_y": "see pods=(left_y, right_y, perp_x) or from_drivetrain(par1_y=...)",
        "perp_x": "see pods=(left_y, right_y, perp_x) or from_drivetrain(perp_x=...)",
    }

    def __post_init__(self) -> None:
        _positive(self, "RobotGeometry", "L", "l", "r", high=1e3, low=0.1)
        _positive(self, "RobotGeometry", "W", "length", "width", high=1e3)
        _nonnegative(self, "RobotGeometry", "D", high=1e3, unit="in")
        _positive(self, "RobotGeometry", "max_wheel_speed", unit="rad/s", high=1e4)
        if self.pods is not None:
            object.__setattr__(self, "pods", _check_pods(self.pods, self.W, self.D))

    @property
    def pod_positions(self) -> tuple[float, float, float]:
        """(left_y, right_y, perp_x), inches: ``pods``, or (W, -W, -D)."""
        return self.pods if self.pods is not None else (self.W, -self.W, -self.D)

    @classmethod
    def from_drivetrain(
        cls,
        *,
        track_width: float = 13.0,
        wheelbase: float = 10.0,
        wheel_diameter: float = 2.0,
        par0_y: float = -2.0,
        par1_y: float = 2.0,
        perp_x: float = -1.0,
        **other: Any,
    ) -> RobotGeometry:
        """The geometry in the terms teams use, inches: ``track_width`` (left-right wheel
        centre distance, 2 l), ``wheelbase`` (front-back, 2 L), ``wheel_diameter`` (2 r),
        and the dead-wheel pods as Road Runner's ``ThreeDeadWheelLocalizer`` places them
        (``par0YTicks``, ``par1YTicks``, ``perpXTicks`` times ``inPerTick``), converted to
        this model's signs: Road Runner's three-wheel twist implies a parallel pod reads
        xdot + par_y thetadot, so ``left_y = -par0_y`` and ``right_y = -par1_y``; its perp
        pod reads ydot + perp_x thetadot as here. ``other``: the remaining fields
        (``max_wheel_speed``, ``length``, ``width``). The defaults are the paper's robot
        (its pods in Road Runner's signs: par0 -2, par1 2, perp -1, i.e. pods (2, -2, -1))."""
        for name, v in (("track_width", track_width), ("wheelbase", wheelbase)):
            check_range(f"RobotGeometry.from_drivetrain {name}", v, 0.2, 2e3, unit="in")
        check_range(
            "RobotGeometry.from_drivetrain wheel_diameter", wheel_diameter, 0.2, 2e3, unit="in"
        )
        return cls(
            L=wheelbase / 2.0,
            l=track_width / 2.0,
            r=wheel_diameter / 2.0,
            pods=(-float(par0_y), -float(par1_y), float(perp_x)),
            **other,
        )


#: The farthest a dead-wheel pod may sit from the robot's centre (in).
MAX_POD_OFFSET = 100.0


def _check_pods(pods: Any, w: float, d: float) -> tuple[float, float, float]:
    """``pods`` as three floats within :data:`MAX_POD_OFFSET`, the parallel ones apart;
    ``ValueError`` naming what is wrong, or when W or D were changed too."""
    m = MAX_POD_OFFSET
    out = check_parts(
        "RobotGeometry.pods",
        pods,
        tuple((what, -m, m, "in") for what in ("left_y", "right_y", "perp_x")),
    )
    if abs(out[0] - out[1]) < 0.1:
        raise ValueError(
            "RobotGeometry.pods: the parallel pods (left_y, right_y) must be at least 0.1 in "
            f"apart, or the encoders cannot see a turn; got {out[0]!r} and {out[1]!r}"
        )
    if (w, d) != (2.0, 1.0):
        raise ValueError(
            "RobotGeometry: give the dead wheels either as W and D (the paper's symmetric "
            f"layout) or as pods, not both; got W={w!r}, D={d!r} and pods={pods!r}"
        )
    return out  # type: ignore[return-value]


@dataclass(frozen=True)
class ProcessNoise:
    """Process noise of the truth (paper eq. 26), added at every truth step of ``dt`` s.

    var(x), var(y), var(theta) = ``position_var_rate * dt`` (in^2, rad^2);
    var(xdot), var(ydot), var(thetadot) = ``velocity_var`` ((in/s)^2, (rad/s)^2), white
    at the truth step (the velocities are reset from the wheels every step, eq. 24).
    """

    position_var_rate: float = 0.002
    velocity_var: float = 0.45

    def __post_init__(self) -> None:
        _nonnegative(self, "ProcessNoise", "position_var_rate", "velocity_var")  # <= 1e6


@dataclass(frozen=True)
class EncoderNoise:
    """Dead-wheel encoder noise (paper eq. 32): var(E) = ``slope * E^2 + floor`` ((in/s)^2)."""

    slope: float = 0.002
    floor: float = 0.001

    def __post_init__(self) -> None:
        _nonnegative(self, "EncoderNoise", "slope", high=1e3)
        _nonnegative(self, "EncoderNoise", "floor")


@dataclass(frozen=True)
class Camera:
    """Landmark camera: horizontal field of view (degrees, centred on the heading) and the
    noise of each pose component (paper eq. 32): var = ``slope * d^2 + floor`` with ``d``
    the distance (inches) from the robot to the centre of the detected image.

    ``report``: ``"visible"`` (default, a real camera) delivers a pose fix only when an
    image lies wholly inside the field of view of the TRUE pose, with the heading wrapped
    to (-pi, pi]. ``"always"`` is the reference code's camera: a reading at every step,
    the true pose plus noise whose ``d`` is the distance to the centre of the image seen
    from the true pose, or to the field origin (0, 0) when none is seen; its heading is
    the true, unwrapped heading plus noise. ``camera_valid`` is then always 1, and
    ``info["camera_image"]`` still says which image (if any) is truly in view.

    ``dropout``: the probability, in [0, 1), that a frame which would deliver a reading
    (one with an image in view; with ``report="always"``, every frame) is lost, as a real
    camera drops frames. A lost frame's packet is that of a frame with no image seen
    (``camera_valid`` 0, the camera pose 0, ``image`` -1), while ``info["camera_image"]``
    still says which image is truly in view (the truth is in ``info`` only). Each frame
    is lost independently, decided by one uniform drawn from the robot's camera noise
    stream after the frame's three camera normals; with 0 (the default) nothing is
    drawn, so every seed keeps its episode.

    ``rate``: the camera's frame rate (Hz), or None (the default, the paper's camera: a
    frame at the end of every control step). With a rate, frame k is captured at the
    truth step (``Timing.dt``) nearest ``k / rate`` s after the reset (frame 0 at the
    reset), independent of the control period: 30 Hz gives frames 33 or 34 ms apart. A
    frame is seen, drawn and dropped as above at its own instant, from the true pose
    then, and the packet of the control step that holds its capture carries it, with
    ``camera_time`` its capture time; a step with several frames carries the last one
    delivered, a step with none no fix. At most one frame per truth step: ``rate``
    in (0, 1 / Timing.dt] Hz. A rate whose frames fall on the control steps' ends
    (100 Hz at the 10 ms period) is the paper's camera, draw for draw.

    ``latency`` (s): the time from a frame's capture to its arrival, as a real pipeline
    takes 20-100 ms to turn an image into a pose (``todays-robots.md``). A frame is still
    seen and drawn from the truth at its capture; it arrives ``latency`` later and goes in
    the first packet at or after its arrival, with ``camera_time`` its capture time, so
    an estimator can tell how old it is. A packet carries the last fix to arrive since
    the previous packet (a packet has one camera slot). A whole number of truth steps in
    [0, 31 control periods] (310 ms at the 10 ms period; 0, the default, arrives at once).

    ``outlier_rate``: the probability, in [0, 1], that a delivered fix is wrong, as a
    pipeline's occasional wild pose (a mis-detection, an ambiguous solve). The gross-error
    model is Huber's contaminated normal: a wrong fix is the reading plus a normal offset
    of ``outlier_size`` = (position sd per axis in inches, heading sd in radians; default
    (24, 0.5): a tile off, or more). Decided per delivered frame by one uniform from the
    camera stream after the frame's other draws, then the offset's three normals; with
    0 (the default) nothing is drawn, so every seed keeps its episode.

    ``mount``: the camera's pose on the robot, (forward, left) in inches from the robot's
    centre and yaw in radians from its heading (the FTC SDK's ``setCameraPose``, in the
    plane). What the camera sees, and the distance ``d`` of its noise, are the camera's;
    the fix is still the robot's pose (the pipeline removes the mount, as the SDK's
    ``robotPose`` does), and every built-in filter uses the same mount for ``d`` and
    its predicted gating. Default (0, 0, 0): the centre, facing forward; forward and
    left in [-36, 36] in, yaw in [-pi, pi].

    On a field with AprilTags (``Field.tags``: the ``"decode"``, ``"into_the_deep"`` and
    ``"centerstage"`` presets) the camera sees tags instead of wall images. A tag is seen
    when it lies within ``tag_range`` inches per inch of its size (24 by default: the FTC
    SDK sample's "a 2 in tag at 4 ft, a 5 in tag at 10 ft" at decimation 3, C920), faces
    the camera within ``max_view_angle_deg`` (60 by default: the angle between the tag's
    normal and the line to the camera), and its left and right edges lie in the
    horizontal field of view and its top and bottom edges in the vertical one
    (``vfov_deg``, 42 by default as the Limelight 3A's; the camera at ``height`` inches,
    8 by default, pitched up by ``pitch`` radians, 0 by default). A tag fix's standard
    deviations are ``tag_noise`` = (position in, heading rad; default (1, 0.02)) times
    ``(1 + (D / tag_noise_distance)^2) / cos(angle)``, D the camera's distance to the
    tag: PhotonVision's ``1 + d^2/30`` scaling with d in metres (so 215.6 in by default)
    and the foreshortening of an oblique view, which Abbas et al. 2019 (Sensors 19(24))
    find next to distance as an error source. The heading has its own sd, unlike the
    paper's camera (about 2 rad at 60 in there). Several tags seen give one fix whose
    sds combine the tags' as independent fixes (inverse-variance). The packet carries
    the fix's sds (``camera_sd``), as a pipeline reports them, and the built-in filters
    use them as the camera rows of R.

    ``occlusion``: whether the field's obstacles hide what lies behind them (the line of
    sight from the camera to an image's or a tag's centre, in the plane, through an
    obstacle's inside). None (the default): on a field with tags, off for wall images,
    which the paper's camera (and the reference code's) sees through obstacles, so the
    wall-picture fields keep every number; True or False sets it for either.
    """

    fov_deg: float = 70.0
    slope: float = 0.001
    floor: float = 0.001
    enabled: bool = True
    report: str = "visible"
    dropout: float = 0.0
    rate: float | None = None
    latency: float = 0.0
    outlier_rate: float = 0.0
    outlier_size: tuple[float, float] = (24.0, 0.5)
    mount: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vfov_deg: float = 42.0
    height: float = 8.0
    pitch: float = 0.0
    tag_range: float = 24.0
    max_view_angle_deg: float = 60.0
    tag_noise: tuple[float, float] = (1.0, 0.02)
    tag_noise_distance: float = 215.6
    occlusion: bool | None = None

    def __post_init__(self) -> None:
        object.__setattr__(
            self,
            "fov_deg",
            check_range(
                "Camera.fov_deg",
                self.fov_deg,
                0.0,
                180.0,
                low_open=True,
                high_open=True,
                unit="degrees",
            ),
        )
        _nonnegative(self, "Camera", "slope", high=1e3)
        _nonnegative(self, "Camera", "floor")
        if not isinstance(self.enabled, bool):
            raise ValueError(f"Camera.enabled must be a bool, got {self.enabled!r}")
        if self.report not in CAMERA_REPORTS:
            raise ValueError(f"Camera.report must be one of {CAMERA_REPORTS}, got {self.report!r}")
        object.__setattr__(
            self, "dropout", check_range("Camera.dropout", self.dropout, 0.0, 1.0, high_open=True)
        )
        if self.rate is not None:
            rate = check_range("Camera.rate", self.rate, 0.0, 1e6, low_open=True, unit="Hz")
            object.__setattr__(self, "rate", rate)
        object.__setattr__(
            self,
            "latency",
            check_range("Camera.latency", self.latency, 0.0, MAX_PERIOD, unit="s"),
        )
        object.__setattr__(
            self, "outlier_rate", check_range("Camera.outlier_rate", self.outlier_rate, 0.0, 1.0)
        )
        size = check_parts(
            "Camera.outlier_size",
            self.outlier_size,
            (("position sd", 0.0, 1e3, "in"), ("heading sd", 0.0, 10.0, "rad")),
        )
        object.__setattr__(self, "outlier_size", size)
        mount = check_parts(
            "Camera.mount",
            self.mount,
            (
                ("forward", -36.0, 36.0, "in"),
                ("left", -36.0, 36.0, "in"),
                ("yaw", -math.pi, math.pi, "rad"),
            ),
        )
        object.__setattr__(self, "mount", mount)
        self._check_tag_camera()

    def _check_tag_camera(self) -> None:
        """The AprilTag camera's settings."""
        for name, lo, hi, unit, lo_open in (
            ("vfov_deg", 0.0, 180.0, "degrees", True),
            ("height", 0.0, 100.0, "in", False),
            ("pitch", -math.pi / 2, math.pi / 2, "rad", False),
            ("tag_range", 0.0, 1e4, "in per in of tag size", True),
            ("max_view_angle_deg", 0.0, 90.0, "degrees", True),
            ("tag_noise_distance", 0.0, 1e6, "in", True),
        ):
            v = check_range(
                f"Camera.{name}", getattr(self, name), lo, hi, low_open=lo_open, unit=unit
            )
            object.__setattr__(self, name, v)
        if self.occlusion is not None and not isinstance(self.occlusion, bool):
            raise ValueError(f"Camera.occlusion must be None or a bool, got {self.occlusion!r}")
        noise = check_parts(
            "Camera.tag_noise",
            self.tag_noise,
            (("position sd", 0.0, 1e3, "in"), ("heading sd", 0.0, 10.0, "rad")),
            low_open=True,
        )
        object.__setattr__(self, "tag_noise", noise)

    @property
    def half_fov(self) -> float:
        """Half the field of view (radians)."""
        return math.radians(self.fov_deg) / 2.0


#: Bounds of :class:`Timing` (s): the truth step's floor keeps a control step's C loop
#: short, the ceilings keep an episode's truth steps (``tick``, int64 in the core) small.
MIN_DT = 1e-4
MAX_PERIOD = 10.0
MAX_EPISODE_TIME = 1e6
#: The most truth steps an episode can hold (at ``MIN_DT`` and ``MAX_EPISODE_TIME``).
MAX_EPISODE_TICKS = round(MAX_EPISODE_TIME / MIN_DT)


@dataclass(frozen=True)
class Timing:
    """Truth step ``dt``, control (and filter) period, and the episode's time limit (s).

    ``dt`` in [1e-4, 10] s (the paper's 1 ms by default); ``control_period`` in
    [``dt``, 10] s and ``episode_time`` in (0, 1e6] s, each a whole multiple of ``dt``,
    ``episode_time`` also of ``control_period``. So a control step is at most 1e5 truth
    steps and an episode at most :data:`MAX_EPISODE_TICKS` (1e10).
    """

    dt: float = 0.001
    control_period: float = 0.01
    episode_time: float = 15.0

    def __post_init__(self) -> None:
        _positive(self, "Timing", "dt", unit="s", low=MIN_DT, high=MAX_PERIOD)
        _positive(self, "Timing", "control_period", unit="s", high=MAX_PERIOD)
        _positive(self, "Timing", "episode_time", unit="s", high=MAX_EPISODE_TIME)
        ticks_of("Timing.control_period", self.control_period, self.dt)
        ticks_of("Timing.episode_time", self.episode_time, self.dt)
        if self.episode_ticks % self.substeps:
            raise ValueError(
                "Timing.episode_time must be a whole multiple of Timing.control_period "
                f"({self.control_period:g} s), got {self.episode_time!r}"
            )

    @property
    def substeps(self) -> int:
        """Truth steps per control step (10 by default)."""
        return ticks_of("Timing.control_period", self.control_period, self.dt)

    @property
    def episode_ticks(self) -> int:
        """Truth steps in an episode (15 000 by default)."""
        return ticks_of("Timing.episode_time", self.episode_time, self.dt)

    @property
    def max_control_steps(self) -> int:
        """Control steps in an episode (1500 by default)."""
        return self.episode_ticks // self.substeps


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the path-following reward's named terms (``info["reward_terms"]``).

    Per control step: ``progress * (arc length gained, in)``, ``- cross_track * |cross-track
    error| (in)``, ``- time``; once: ``+ goal`` on reaching the end, ``- off_field`` on
    leaving the field.
    """

    progress: float = 0.1
    cross_track: float = 0.01
    time: float = 0.01
    goal: float = 10.0
    off_field: float = 10.0

    def __post_init__(self) -> None:
        _nonnegative(self, "RewardWeights", "progress", "cross_track", "time", "goal", "off_field")


#: Upper bound of a world's noise scale (``EnvConfig.noise_scale``, and with randomization
#: ``EnvConfig.noise_scale`` times the largest draw).
MAX_NOISE_SCALE = 1e3


def _range(
    cls: str,
    name: str,
    value: Any,
    low: float,
    high: float,
    *,
    low_open: bool,
    high_open: bool,
    unit: str,
) -> tuple[float, float] | None:
    """``value`` as a ``(low, high)`` pair of floats with ``low <= high``, both inside the
    interval ``low``..``high`` (open where ``*_open``), or None; else ``ValueError`` naming
    ``cls.name`` and the accepted range."""
    if value is None:
        return None
    lb, hb = "(" if low_open else "[", ")" if high_open else "]"
    u = f" {unit}" if unit else ""
    what = (
        f"{cls}.{name} must be None or a pair (low, high) with low <= high, both in "
        f"{lb}{low:g}, {high:g}{hb}{u}"
    )
    if isinstance(value, (str, bytes, dict)):
        raise ValueError(f"{what}, got {value!r}")
    try:
        lo, hi = value
    except (TypeError, ValueError):
        raise ValueError(f"{what}, got {value!r}") from None
    lo = check_range(
        f"{cls}.{name}[0]", lo, low, high, low_open=low_open, high_open=high_open, unit=unit
    )
    hi = check_range(
        f"{cls}.{name}[1]", hi, low, high, low_open=low_open, high_open=high_open, unit=unit
    )
    if lo > hi:
        raise ValueError(f"{what}, got {value!r} (low > high)")
    return (lo, hi)


@dataclass(frozen=True)
class Randomization:
    """Per-episode randomization of the world (domain randomization): at every reset each
    robot (each sub-env of the vector env) draws its episode's values from these ranges,
    from its own ``np_random``, after the start state and the noise streams (so with
    randomization off every seed keeps its episode, bit for bit). None: not randomized
    (the default: nothing is drawn). The drawn values are in ``info["randomization"]``.

    - ``noise_scale``: ``(low, high)``, a factor on :attr:`EnvConfig.noise_scale` (which
      multiplies every noise variance of the world: process, encoders, camera); with the
      default ``EnvConfig.noise_scale = 1`` the draw is the episode's noise scale. Drawn
      log-uniformly (uniform in its logarithm; then ``low > 0``) with ``log_uniform``
      (default), else uniformly; in [0, 1000] (``EnvConfig.noise_scale`` times ``high``
      at most 1000).
    - ``fov_deg``: ``(low, high)`` degrees in (0, 180), the camera's horizontal field of
      view (replaces :attr:`Camera.fov_deg`), drawn uniformly.
    - ``latency``: ``(low, high)`` seconds, the camera's latency (replaces
      :attr:`Camera.latency`), drawn uniformly and rounded to whole truth steps; at most
      31 control periods, as ``Camera.latency``.
    - ``outlier_rate``: ``(low, high)`` in [0, 1], the camera's share of wrong fixes
      (replaces :attr:`Camera.outlier_rate`), drawn uniformly.

    The estimator keeps its own model (:class:`FilterConfig`: the paper's noise model, and
    the configured ``Camera.fov_deg`` for ``camera_gating="predicted"``), as a real
    robot's filter would. A range with ``low == high`` gives that value every episode (a
    draw is still made, so the other draws do not move).

    Extension point: a new randomized parameter is a range field here (validated in
    ``__post_init__``), drawn in :meth:`draw` after the existing ones (the order is fixed,
    so existing seeds keep their draws), reported in its result, and applied per robot by
    :meth:`ftc_gym.core.CoreSimulator.set_world` (a field of the C robot struct,
    ``ftc_robot``: read instead of the params' when ``own_model`` is 1, or, as the
    camera's latency and outlier rate, set from the params at every start).
    """

    noise_scale: tuple[float, float] | None = None
    fov_deg: tuple[float, float] | None = None
    log_uniform: bool = True
    latency: tuple[float, float] | None = None
    outlier_rate: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.log_uniform, bool):
            raise ValueError(f"Randomization.log_uniform must be a bool, got {self.log_uniform!r}")
        object.__setattr__(
            self,
            "noise_scale",
            _range(
                "Randomization",
                "noise_scale",
                self.noise_scale,
                0.0,
                MAX_NOISE_SCALE,
                low_open=self.log_uniform,
                high_open=False,
                unit="(log-uniform)" if self.log_uniform else "",
            ),
        )
        object.__setattr__(
            self,
            "fov_deg",
            _range(
                "Randomization",
                "fov_deg",
                self.fov_deg,
                0.0,
                180.0,
                low_open=True,
                high_open=True,
                unit="degrees",
            ),
        )

        for name, high, unit in (("latency", MAX_PERIOD, "s"), ("outlier_rate", 1.0, "")):
            value = getattr(self, name)
            checked = _range(
                "Randomization", name, value, 0.0, high, low_open=False, high_open=False, unit=unit
            )
            object.__setattr__(self, name, checked)

    #: the randomized parameters, in the order they are drawn
    PARAMETERS = ("noise_scale", "fov_deg", "latency", "outlier_rate")

    @property
    def enabled(self) -> bool:
        """Whether any parameter is randomized (else nothing is drawn)."""
        return any(getattr(self, n) is not None for n in self.PARAMETERS)

    def draw(self, rng: np.random.Generator, config: EnvConfig) -> dict[str, float]:
        """One episode's world, drawn from ``rng`` in the order of :attr:`PARAMETERS`
        (only the randomized ones draw): ``noise_scale`` (the episode's, i.e.
        ``config.noise_scale`` times the drawn factor), ``fov_deg`` (degrees),
        ``latency`` (s, whole truth steps) and ``outlier_rate``, each the config's value
        where it is not randomized."""
        scale = config.noise_scale
        if self.noise_scale is not None:
            lo, hi = self.noise_scale
            if self.log_uniform:
                u = float(rng.uniform(math.log(lo), math.log(hi)))
                f = lo if lo == hi else min(max(math.exp(u), lo), hi)
            else:
                f = float(rng.uniform(lo, hi))
            scale = scale * f
        fov = config.camera.fov_deg
        if self.fov_deg is not None:
            lo, hi = self.fov_deg
            fov = float(rng.uniform(lo, hi))
        latency = config.camera.latency
        if self.latency is not None:
            dt = config.timing.dt
            latency = round(float(rng.uniform(*self.latency)) / dt) * dt
        outliers = config.camera.outlier_rate
        if self.outlier_rate is not None:
            outliers = float(rng.uniform(*self.outlier_rate))
        return {"noise_scale": scale, "fov_deg": fov, "latency": latency, "outlier_rate": outliers}


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines an ``FTCMecanum-v0`` world.

    ``noise_scale`` multiplies every noise variance of the world (process, encoders,
    camera); 0 gives an exactly noise-free world. ``field`` and ``path`` take a
    :class:`~ftc_gym.field.Field` / :class:`~ftc_gym.paths.Path` or a preset name; the
    default pairs the accuracy-test field and path (paper Figure 7). ``goal_tolerance``
    (in) ends the episode at the path's end, ``progress_window`` (in) bounds how far along
    the path the projection may jump in one step. ``random_start``: each episode starts
    at rest at a uniformly drawn point of the first ``random_start_fraction`` of the path
    with a uniformly drawn heading (a training curriculum; evaluation uses the path's
    start). ``goal_ends_episode``: reaching the path's end terminates the episode
    (default); with False the goal reward is paid once and the episode runs on to its
    time limit, the robot holding the end pose (the paper's fixed 15 s trials).
    ``off_field_ends_episode``: leaving the field terminates the episode (default); with
    False the off-field penalty is paid once and the episode runs on (the reference code
    has no walls). ``randomization``: per-episode ranges of the noise scale and the
    camera's field of view (:class:`Randomization`; off by default).

    Presets carry what they need: ``path="cycle"`` alone implies
    ``field="freight_frenzy"`` and a 60 s episode, ``field="freight_frenzy"`` alone the
    cycle path; ``path`` also takes a plain list of waypoints ``[(x, y[, heading]), ...]``.
    The path's start, its waypoints and the segments between them must lie inside the
    field's walls and clear of its obstacles (a clear ``ValueError`` otherwise). Nested
    settings (``camera``, ``timing``, ...) take their dataclass or a plain dict of its
    fields (``camera={"fov_deg": 90}``), validated the same way, so configurations
    round-trip through JSON and YAML. ``camera`` also takes a preset name
    (:data:`CAMERA_PRESETS`: ``camera="limelight3a"``) or a dict with one
    (``camera={"preset": "c920", "latency": 0.05}``).
    """

    geometry: RobotGeometry = field(default_factory=RobotGeometry)
    process_noise: ProcessNoise = field(default_factory=ProcessNoise)
    encoder_noise: EncoderNoise = field(default_factory=EncoderNoise)
    camera: Camera = field(default_factory=Camera)
    timing: Timing = None  # type: ignore[assignment]  # None: Timing() with the path's episode time
    reward: RewardWeights = field(default_factory=RewardWeights)
    field: Field = None  # type: ignore[assignment]  # None: the path preset's field
    path: Path = None  # type: ignore[assignment]  # None: the field preset's path
    noise_scale: float = 1.0
    goal_tolerance: float = 3.0
    progress_window: float = 12.0
    random_start: bool = False
    random_start_fraction: float = 0.8
    goal_ends_episode: bool = True
    off_field_ends_episode: bool = True
    randomization: Randomization = dataclasses.field(default_factory=Randomization)

    def __post_init__(self) -> None:
        path, fld, timing = self.path, self.field, self.timing
        # which of path / field / timing were left to the presets (make_config keeps
        # them so when it replaces the others); a plain attribute, not a field
        object.__setattr__(
            self,
            "_implied",
            frozenset(
                k for k, v in (("path", path), ("field", fld), ("timing", timing)) if v is None
            ),
        )
        if path is None:
            path = FIELD_PATH.get(fld, "accuracy") if isinstance(fld, str) else "accuracy"
        if fld is None:
            fld = PATH_FIELD.get(path, "accuracy") if isinstance(path, str) else "accuracy"
        preset_time = PATH_EPISODE_TIME.get(path) if isinstance(path, str) else None
        if timing is None:
            timing = {}
        if isinstance(timing, dict) and preset_time is not None:
            timing = {"episode_time": preset_time, **timing}
        object.__setattr__(self, "timing", timing)
        if isinstance(self.camera, str) or (
            isinstance(self.camera, dict) and "preset" in self.camera
        ):
            object.__setattr__(self, "camera", camera_preset(self.camera))
        for name, cls in NESTED.items():
            v = getattr(self, name)
            if isinstance(v, dict):
                v = from_dict(cls, v, f"EnvConfig.{name}")
                object.__setattr__(self, name, v)
            if not isinstance(v, cls):
                raise ValueError(
                    f"EnvConfig.{name} must be a {cls.__name__} or a dict of its fields, got {v!r}"
                )
        object.__setattr__(self, "field", get_field(fld))
        object.__setattr__(self, "path", get_path(path))
        _check_path_fits(self.path, self.field)
        _nonnegative(self, "EnvConfig", "noise_scale", high=MAX_NOISE_SCALE)
        rz = self.randomization.noise_scale
        if rz is not None and self.noise_scale * rz[1] > MAX_NOISE_SCALE:
            raise ValueError(
                f"EnvConfig.noise_scale x Randomization.noise_scale[1] must be in [0, "
                f"{MAX_NOISE_SCALE:g}], got {self.noise_scale!r} x {rz[1]!r}"
            )
        _positive(self, "EnvConfig", "goal_tolerance", "progress_window")
        _check_camera_timing(self.camera, self.timing)
        if len(self.field.obstacles) > MAX_OBSTACLES:
            raise ValueError(
                f"Field.obstacles: at most {MAX_OBSTACLES} (the camera's occlusion test "
                f"holds that many), got {len(self.field.obstacles)}"
            )
        if self.randomization.latency is not None:
            high, most = self.randomization.latency[1], max_latency(self.timing)
            if high > most * (1 + 1e-12):
                raise ValueError(
                    f"Randomization.latency[1] must be at most {most:g} s "
                    f"({MAX_LATENCY_PERIODS} control periods), got {high!r}"
                )
        for name in ("random_start", "goal_ends_episode", "off_field_ends_episode"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"EnvConfig.{name} must be a bool, got {getattr(self, name)!r}")
        object.__setattr__(
            self,
            "random_start_fraction",
            check_range(
                "EnvConfig.random_start_fraction",
                self.random_start_fraction,
                0.0,
                1.0,
                low_open=True,
            ),
        )


#: The cameras FTC teams use, by name (``camera="limelight3a"``): horizontal field of view
#: and AprilTag frame rate as published (``../shared/spec/todays-robots.md``, section 2).
#: The Limelight 3A (docs.limelightvision.io, "Limelight 3A"): H 54.5 by V 42 degrees;
#: its AprilTag pipelines run at 50 fps at 640x480 and at 20 fps at 1280x960 (both 2x
#: downscaled). The webcams (ftc-docs, "VisionPortal webcams", which does not say whether
#: its fields of view are diagonal): Logitech C920 78 degrees, 30 fps; Arducam OV9281
#: 70 degrees, 120 fps. ``"paper"`` is the paper's camera (the defaults). None of these
#: documents gives a latency, so ``latency`` stays 0 until set; the noise is the paper's.
CAMERA_PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    "limelight3a": {"fov_deg": 54.5, "rate": 50.0},
    "limelight3a_1280": {"fov_deg": 54.5, "rate": 20.0},
    "c920": {"fov_deg": 78.0, "rate": 30.0},
    "ov9281": {"fov_deg": 70.0, "rate": 120.0},
}


def camera_preset(preset: str | dict[str, Any], **overrides: Any) -> Camera:
    """The :data:`CAMERA_PRESETS` camera ``preset`` (a name, or a dict with ``"preset"``
    and other :class:`Camera` fields) with ``overrides`` on top, e.g.
    ``camera_preset("limelight3a", latency=0.03)``. ``ValueError`` names an unknown
    preset and lists the known ones."""
    if isinstance(preset, dict):
        fields = dict(preset)
        name = fields.pop("preset")
        overrides = {**fields, **overrides}
    else:
        name = preset
    if name not in CAMERA_PRESETS:
        raise ValueError(f"camera preset must be one of {sorted(CAMERA_PRESETS)}, got {name!r}")
    return from_dict(Camera, {**CAMERA_PRESETS[name], **overrides}, f"camera {name!r}")


#: The most obstacles a field may have: the C core's occlusion test (``FTC_OBSTACLES``
#: in ``core.h``) holds that many.
MAX_OBSTACLES = 16

#: The longest camera latency in control periods: the C core's ring of fixes in flight
#: (``FTC_FIX_QUEUE`` in ``core.h``) holds one more.
MAX_LATENCY_PERIODS = 31


def _check_camera_timing(camera: Camera, timing: Timing) -> None:
    """``ValueError`` unless the camera takes at most one frame per truth step and its
    latency is a whole number of truth steps of at most ``MAX_LATENCY_PERIODS`` control
    periods."""
    if camera.rate is not None and camera.rate * timing.dt > 1.0 + 1e-9:
        raise ValueError(
            f"Camera.rate must be in (0, {1.0 / timing.dt:g}] Hz (at most one frame per truth "
            f"step of Timing.dt = {timing.dt:g} s), got {camera.rate!r}"
        )
    most = max_latency(timing)
    ticks = round(camera.latency / timing.dt)
    whole = abs(ticks * timing.dt - camera.latency) <= 1e-9 * max(1.0, camera.latency)
    if camera.latency > most * (1 + 1e-12) or not whole:
        raise ValueError(
            f"Camera.latency must be a whole number of {timing.dt:g} s truth steps in "
            f"[0, {most:g}] s ({MAX_LATENCY_PERIODS} control periods), got {camera.latency!r}"
        )


def max_latency(timing: Timing) -> float:
    """The longest camera latency (s): :data:`MAX_LATENCY_PERIODS` control periods."""
    return MAX_LATENCY_PERIODS * timing.control_period


def latency_ticks(camera: Camera, timing: Timing) -> int:
    """The camera's latency in truth steps."""
    return int(round(camera.latency / timing.dt))


def _check_path_fits(path: Path, fld: Field, step: float = 1.0) -> None:
    """``ValueError`` unless the path's start, waypoints and the segments between them
    (sampled every ``step`` in) lie inside the walls and clear of every obstacle."""
    pts = path.points
    seg = np.diff(pts, axis=0)
    n = np.maximum(np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / step), 1).astype(np.int64)
    idx = np.repeat(np.arange(len(seg)), n)
    frac = np.concatenate([np.arange(m) / m for m in n])
    samples = pts[idx] + frac[:, None] * seg[idx]
    checks = (
        (lambda k: "its start", np.array([path.start[:2]], dtype=np.float64)),
        (lambda k: f"its waypoint {k}", pts),
        (lambda k: f"its segment from waypoint {idx[k]} to {idx[k] + 1}, at", samples),
    )
    for label, xy in checks:
        k = fld.first_blocked(xy)
        if k < 0:
            continue
        x, y = float(xy[k, 0]), float(xy[k, 1])
        why = "is outside the walls"
        for ob in fld.obstacles if fld.contains(x, y) else ():
            if ob.distance(x, y) < 0.0:
                kind = "circle" if isinstance(ob, CircleObstacle) else "rectangle"
                why = f"is inside the obstacle {ob.name or kind!r}"
                break
        preset = path.name.rstrip("0123456789")
        hint = (
            f" (the {preset!r} path's field is {PATH_FIELD[preset]!r})"
            if preset in PATH_FIELD
            else ""
        )
        raise ValueError(
            f"path {path.name!r} does not fit field {fld.name!r}: {label(k)} "
            f"({x:g}, {y:g}) {why} (walls x in [{fld.xmin:g}, {fld.xmax:g}], y in "
            f"[{fld.ymin:g}, {fld.ymax:g}] in); pass a field that holds the path{hint}"
        )


#: The nested settings of :class:`EnvConfig`: field name -> its dataclass.
NESTED = {
    "geometry": RobotGeometry,
    "process_noise": ProcessNoise,
    "encoder_noise": EncoderNoise,
    "camera": Camera,
    "timing": Timing,
    "reward": RewardWeights,
    "randomization": Randomization,
}


def _hints(unknown: list[str], known: set[str]) -> str:
    """ " (did you mean ...)" for misspelt names, or where a nested setting lives."""
    import difflib

    out = []
    for name in unknown:
        owners = [
            k for k, cls in NESTED.items() if name in {f.name for f in dataclasses.fields(cls)}
        ]
        if owners:
            o = owners[0]
            out.append(
                f"{name} is a field of {NESTED[o].__name__}: pass "
                f"{o}={NESTED[o].__name__}({name}=...)"
            )
            continue
        close = difflib.get_close_matches(name, sorted(known), n=1)
        if close:
            out.append(f"{name}: did you mean {close[0]!r}?")
    return f" ({'; '.join(out)})" if out else ""


def make_config(config: EnvConfig | dict[str, Any] | None = None, **overrides: Any) -> EnvConfig:
    """``config`` (default :class:`EnvConfig`; or a dict of its fields, as a spec's JSON
    holds it) with top-level fields replaced by ``overrides``.

    Unknown names raise ``TypeError`` listing the accepted ones. What ``config`` left to
    the presets stays so: ``make_config(EnvConfig(), path="cycle")`` gets the cycle
    path's field and episode time.
    """
    if isinstance(config, dict):
        config = from_dict(EnvConfig, config, "config")
    base = EnvConfig() if config is None else config
    if not isinstance(base, EnvConfig):
        raise ValueError(f"config must be an EnvConfig or a dict, got {type(base).__name__}")
    if not overrides:
        return base
    known = {f.name for f in dataclasses.fields(EnvConfig)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise TypeError(
            f"unknown EnvConfig option(s) {unknown}{_hints(unknown, known)}; "
            f"accepted: {sorted(known)}"
        )
    implied = {k: None for k in getattr(base, "_implied", ()) if k not in overrides}
    return dataclasses.replace(base, **implied, **overrides)


@dataclass(frozen=True)
class FilterConfig:
    """The EKF's own noise model and start uncertainty (paper eq. 26, 32).

    The defaults equal the world's (reference-parameters.md): the filter uses Q of eq. 26
    with its own dt (the control period) and R of eq. 32 computed from the readings.
    ``initial_variance``: diagonal of P at reset (in^2, rad^2, (in/s)^2, (rad/s)^2, each
    >= 0; the reference code starts from P = 0); the estimate starts at the true start
    pose (the robot is placed there).
    ``lookahead`` (in): how far along the path the observation's look-ahead point lies.

    Options that reproduce the reference code (the defaults are the paper's equations
    and a physically sensible camera):

    - ``camera_gating``: ``"true"`` fuses a camera fix when the camera delivered one (an
      image in view of the true pose); ``"predicted"`` fuses the camera reading exactly
      when an image lies inside the field of view of the filter's *predicted* pose, with
      R from the predicted position's distance to that image (the reference code; it
      needs a camera that reports, ``Camera(report="always")``, to fuse readings a real
      camera would not deliver).
    - ``wrap_innovation``: wrap the heading innovation to (-pi, pi] (default); False
      subtracts headings as they are (the reference code).
    - ``jacobian_at``: evaluate eq. 17's A at the ``"previous"`` estimate's heading (the
      paper) or at the ``"predicted"`` heading (the reference code).
    - ``period`` (s): the filter's prediction step, for Q and eq. 25; None (default) is
      the control period. The reference code's period sweep advances the truth by whole
      milliseconds per filter step while its filter integrates over the nominal period.

    Options beyond the paper (the defaults keep every number of the paper's filter):

    - ``prediction``: ``"paper"`` moves the pose for the whole period with the previous
      step's velocity (eq. 25); ``"substep"`` predicts in the truth's own steps
      (``TimingConfig.dt``): the first with the previous velocity, the rest with the new
      wheel speeds' (eq. 24), Q of eq. 26 of one sub-step added at each. Every estimator.
    - ``gate``: None (default), or a quantile in (0, 1): a camera fix whose NIS exceeds
      that quantile of chi-square with its row count is not fused (counted in
      ``info["camera_gated"]`` and the summary's ``gated_fixes``). Every estimator.
    - ``ukf_alpha``, ``ukf_beta``, ``ukf_kappa``: the UKF's scaled sigma points (Van der
      Merwe 2004; the spread is ``alpha^2 (n + kappa) - n`` around n = 6).
    - ``particles`` (count), ``resample_threshold`` (fraction of the particles; systematic
      resampling when the effective sample size falls below it), ``roughening`` (the
      constant K of Gordon et al. 1993's roughening after a resampling, 0: none): the
      particle filter's.
    - ``latency_compensation`` (bool, default False) and ``history`` (s, in (0, 10],
      default 1.5): a camera fix captured before the current filter step
      (``Camera(latency=)``; the packet's ``camera_time``) is fused at the remembered
      step that holds its capture, and the steps since are run again to now, as WPILib's
      pose estimators did before 2024 and Pedro Pathing's ``FusionLocalizer`` does
      (todays-robots.md, section 3; WPILib keeps 1.5 s). A fix older than ``history`` or
      captured before a fix already received is dropped
      (``info["localization"]["stale_fixes"]``; those fused at their capture:
      ``late_fixes``). Off, a late fix is fused as if current, as a naive filter does.
      Every built-in estimator: the particle filter's ring holds its particles and its
      random stream too (56 bytes per particle per step, 4.3 MB per robot at 512
      particles and 1.5 s), so its replay draws as the on-time run would. A fix captured
      mid-step is fused at that step's end (at most one filter period minus a truth step
      early); one captured at the reset itself comes
      before the first remembered step and is dropped.
    - ``recovery`` (a count, or None: off, the default), ``recovery_tolerance`` (in, rad;
      default (6, pi)) and ``recovery_variance`` (in^2, rad^2; default (100, 1)): with
      a ``gate``, when ``recovery`` consecutive fixes fail the gate while agreeing with
      each other (each one's pose innovation, fix minus estimate, within the tolerance
      of the run's first in position and in heading), the estimator restarts at the
      last fix's pose with those variances, its velocity kept
      (``info["localization"]["recoveries"]``). The paper's camera reports its heading
      with the position's variance (about 2 rad of standard deviation at 60 in), so the
      default heading tolerance, pi, checks the position only; the restart takes the last
      fix's position and the run's circular mean heading. A gate alone locks a filter
      that is far off (a kidnapped robot, a wheel slip) out of the fixes that would
      correct it; agreeing fixes say the filter is wrong, scattered ones say the camera
      is. Every estimator (the particle filter redraws its particles).
    """

    position_var_rate: float = 0.002
    velocity_var: float = 0.45
    encoder_slope: float = 0.002
    encoder_floor: float = 0.001
    camera_slope: float = 0.001
    camera_floor: float = 0.001
    initial_variance: tuple[float, ...] = (1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4)
    lookahead: float = 12.0
    camera_gating: str = "true"
    wrap_innovation: bool = True
    jacobian_at: str = "previous"
    period: float | None = None
    prediction: str = "paper"
    gate: float | None = None
    ukf_alpha: float = 1e-3
    ukf_beta: float = 2.0
    ukf_kappa: float = 0.0
    particles: int = 512
    resample_threshold: float = 0.5
    roughening: float = 0.0
    latency_compensation: bool = False
    history: float = 1.5
    recovery: int | None = None
    recovery_tolerance: tuple[float, float] = (6.0, math.pi)
    recovery_variance: tuple[float, float] = (100.0, 1.0)

    def __post_init__(self) -> None:
        # Q's variances keep P positive definite (NEES defined) even with P0 = 0
        _positive(
            self, "FilterConfig", "position_var_rate", "velocity_var", unit="", high=1e12, low=1e-12
        )
        _nonnegative(self, "FilterConfig", "encoder_slope", "camera_slope", high=1e3)
        # R's floors keep S positive definite and well conditioned: at least 1e-12
        _positive(
            self, "FilterConfig", "encoder_floor", "camera_floor", unit="", high=1e12, low=1e-12
        )
        try:
            iv = tuple(self.initial_variance)
        except TypeError:
            raise ValueError(
                "FilterConfig.initial_variance must be 6 variances >= 0 (in^2, rad^2, "
                f"(in/s)^2, (rad/s)^2), got {self.initial_variance!r}"
            ) from None
        if len(iv) != 6:
            raise ValueError(f"FilterConfig.initial_variance needs 6 entries, got {len(iv)}")
        iv = tuple(
            check_range(f"FilterConfig.initial_variance[{i}]", v, 0.0, 1e12)
            for i, v in enumerate(iv)
        )
        object.__setattr__(self, "initial_variance", iv)
        _positive(self, "FilterConfig", "lookahead")
        if self.camera_gating not in CAMERA_GATINGS:
            raise ValueError(
                f"FilterConfig.camera_gating must be one of {CAMERA_GATINGS}, "
                f"got {self.camera_gating!r}"
            )
        if self.jacobian_at not in JACOBIAN_POINTS:
            raise ValueError(
                f"FilterConfig.jacobian_at must be one of {JACOBIAN_POINTS}, "
                f"got {self.jacobian_at!r}"
            )
        if not isinstance(self.wrap_innovation, bool):
            raise ValueError(
                f"FilterConfig.wrap_innovation must be a bool, got {self.wrap_innovation!r}"
            )
        if self.period is not None:
            _positive(self, "FilterConfig", "period", unit="s")
        self._check_options()

    def _check_options(self) -> None:
        """The options beyond the paper (prediction, gate, UKF, PF)."""
        if self.prediction not in PREDICTIONS:
            raise ValueError(
                f"FilterConfig.prediction must be one of {PREDICTIONS}, got {self.prediction!r}"
            )
        if self.gate is not None:
            g = check_range(
                "FilterConfig.gate (a chi-square quantile, or None)",
                self.gate,
                0.0,
                1.0,
                low_open=True,
                high_open=True,
            )
            object.__setattr__(self, "gate", g)
        object.__setattr__(
            self, "ukf_alpha", check_range("FilterConfig.ukf_alpha", self.ukf_alpha, 1e-6, 10.0)
        )
        object.__setattr__(
            self, "ukf_beta", check_range("FilterConfig.ukf_beta", self.ukf_beta, 0.0, 100.0)
        )
        kappa = check_range("FilterConfig.ukf_kappa", self.ukf_kappa, -5.9, 100.0)
        object.__setattr__(self, "ukf_kappa", kappa)
        n = check_int("FilterConfig.particles", self.particles, 1, 1_000_000, "particles per robot")
        object.__setattr__(self, "particles", n)
        frac = check_range(
            "FilterConfig.resample_threshold (fraction of the particles)",
            self.resample_threshold,
            0.0,
            1.0,
        )
        object.__setattr__(self, "resample_threshold", frac)
        object.__setattr__(
            self, "roughening", check_range("FilterConfig.roughening", self.roughening, 0.0, 10.0)
        )
        if not isinstance(self.latency_compensation, bool):
            raise ValueError(
                "FilterConfig.latency_compensation must be a bool, got "
                f"{self.latency_compensation!r}"
            )
        h = check_range("FilterConfig.history", self.history, 0.0, 10.0, low_open=True, unit="s")
        object.__setattr__(self, "history", h)
        self._check_recovery()

    def _check_recovery(self) -> None:
        """Recovery's count, tolerance and variances; it needs the gate."""
        if self.recovery is not None:
            n = check_int("FilterConfig.recovery", self.recovery, 1, 1000, "gated fixes in a row")
            if self.gate is None:
                raise ValueError(
                    "FilterConfig.recovery needs FilterConfig.gate (it counts fixes that "
                    "fail the gate): set gate, e.g. 0.999"
                )
            object.__setattr__(self, "recovery", n)
        for name, parts in (
            (
                "recovery_tolerance",
                (("position", 0.0, 1e3, "in"), ("heading", 0.0, math.pi, "rad")),
            ),
            (
                "recovery_variance",
                (("position", 0.0, 1e6, "in^2"), ("heading", 0.0, 100.0, "rad^2")),
            ),
        ):
            pair = check_parts(f"FilterConfig.{name}", getattr(self, name), parts, low_open=True)
            object.__setattr__(self, name, pair)

    def history_steps(self, control_period: float) -> int:
        """Filter steps latency compensation keeps (0 when off): :attr:`history` over the
        filter period, rounded up."""
        if not self.latency_compensation:
            return 0
        return max(1, math.ceil(self.history / self.period_for(control_period) - 1e-9))

    def period_for(self, control_period: float) -> float:
        """The filter's prediction step (s): :attr:`period`, or the control period."""
        return control_period if self.period is None else self.period


#: FilterConfig.prediction's choices: the paper's one-step prediction, or the truth's steps.
PREDICTIONS = ("paper", "substep")


def filter_config_presets() -> dict[str, FilterConfig]:
    """The named :class:`FilterConfig` presets ``filter_config=`` accepts:

    - ``"paper"``: the paper's filter as the paper tunes it (the defaults).
    - ``"consistent"``: the paper's noise model with the sub-stepped prediction
      (``prediction="substep"``): the filter then moves like the truth and adds its
      noise where the truth does, and its ANEES lies inside the 95 % band on the accuracy
      path (measured by ``ftc-gym compare-estimators``; docs/estimators.md).
    """
    return {"paper": FilterConfig(), "consistent": FilterConfig(prediction="substep")}


def filter_config_of(
    value: FilterConfig | dict[str, Any] | str | os.PathLike | None,
) -> FilterConfig:
    """A :class:`FilterConfig` from itself, a dict of its fields (a spec's JSON), a preset's
    name (:func:`filter_config_presets`), a JSON file of its fields (what ``ftc-gym tune``
    writes; a path ending in ``.json`` or naming a file: :func:`read_filter_config`) or
    None (the paper's)."""
    if value is None:
        return FilterConfig()
    if isinstance(value, dict):
        return from_dict(FilterConfig, value, "filter_config")
    if isinstance(value, (str, os.PathLike)):
        return _filter_config_named(value)
    if not isinstance(value, FilterConfig):
        raise ValueError(
            f"filter_config must be a FilterConfig, a dict, a preset name "
            f"{tuple(filter_config_presets())} or a JSON file, got {value!r}"
        )
    return value


def _filter_config_named(value: str | os.PathLike) -> FilterConfig:
    """The preset named ``value``, or the FilterConfig in the JSON file ``value``."""
    presets = filter_config_presets()
    if isinstance(value, str) and value in presets:
        return presets[value]
    path = pathlib.Path(value)
    if path.suffix != ".json" and not path.is_file():
        raise ValueError(
            f"filter_config {str(value)!r} is neither a preset {tuple(presets)} nor a JSON file"
        )
    return read_filter_config(path)


def read_filter_config(path: str | os.PathLike[str]) -> FilterConfig:
    """The :class:`FilterConfig` in a JSON file (an object of its fields, as
    ``ftc-gym tune`` writes ``filter_config.json``). ``FileNotFoundError`` for a missing
    file, ``ValueError`` naming the file for one that is not such an object."""
    p = pathlib.Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FileNotFoundError(f"filter config file {str(p)!r} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"filter config file {str(p)!r} cannot be read: {exc}") from None
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"filter config file {str(p)!r} is not JSON: {exc}") from None
    if not isinstance(value, dict):
        raise ValueError(
            f"filter config file {str(p)!r} must hold a JSON object of FilterConfig's "
            f"fields, got {type(value).__name__}"
        )
    try:
        return filter_config_of(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"filter config file {str(p)!r}: {exc}") from None
