"""The C core's simulation layer from Python: its structs as numpy dtypes, a world's
constants packed for it, and :class:`CoreSimulator` (N robots stepped by one C call).

The structs are declared once, in ``ftc_gym/_core/core.h``; their dtypes here are built
from the offsets and sizes the compiled module reports (:func:`ftc_gym._ftc_core.layout`),
so no offset is written in Python. Fields keep their C names:

- :data:`ROBOT_DTYPE`: ``state`` (6: x, y in, theta rad, xdot, ydot in/s, thetadot rad/s;
  indices :class:`ftc_gym.state.S`), ``wheels`` (4, rad/s), ``rng`` (3 streams x 4 uint64
  words: process, encoder, camera; :mod:`ftc_gym.noise`), ``tick`` (1 ms truth steps),
  and the robot's own noise model and camera (:data:`NOISE_FIELDS`, used when
  ``own_model`` is 1: a randomized episode, :meth:`CoreSimulator.set_world`).
- :data:`PACKET_DTYPE`: what the simulator hands to estimation: ``time`` (s), ``wheels``
  (4, applied, rad/s), ``encoders`` (E_L, E_R, E_a in in/s, eq. 30-32), ``camera``
  (x, y in, theta rad; eq. 32), ``camera_time`` (s), ``camera_valid``, ``image`` (-1: none).
  The step order of a control step of ``substeps`` 1 ms truth steps (``ftc_step``): the
  action is clipped to [-1, 1] and scaled to ``wheels`` (held for the whole step); the
  truth takes ``substeps`` steps of eq. 25-26, each moving the pose with the body
  velocity before it, then setting the velocity to ``M wheels`` (eq. 24) plus process
  noise; then the sensors read the state after the last of them: the encoders its body
  velocity (the step's last millisecond, noise of eq. 32), the camera its pose. ``time``
  and ``camera_time`` (when ``camera_valid``, else 0) are that instant, the step's end
  (ticks * 1 ms). A reset senses the start state (``time`` 0, ``wheels`` 0).
- :data:`TASK_DTYPE`: ``progress`` (arc length, in), ``progress_delta`` (in),
  ``cross_track`` (in, positive left), ``distance_to_goal`` (in), ``reached_goal``,
  ``off_field``.
- :data:`OUTCOME_DTYPE`: a robot's last control step's ``reward`` and its ``terms``
  (:data:`REWARD_TERMS`), ``reached`` / ``off`` (the goal reward / off-field penalty paid
  this step), ``terminated``, ``truncated``, ``end`` (why the episode ended:
  :data:`END_NAMES`), and the episode's ``goal_done`` (is_success)
  and ``off_done``; :data:`REWARD_PARAMS_DTYPE` its constants (:func:`reward_params`).
- :data:`PARAMS_DTYPE`, :data:`IMAGE_DTYPE`, :data:`PATH_POINT_DTYPE`: a world's constants.

Estimation, scoring and policy features (:class:`ftc_gym.estimation.paper_ekf.PaperEKF`,
:class:`ftc_gym.estimation.localization.Localization`):

- :data:`FILTER_PARAMS_DTYPE`: the EKF's constants (mode, options, Q of eq. 26, H of
  eq. 33, R's slopes and floors of eq. 32, the wheel and encoder matrices).
- :data:`EKF_DTYPE`: a robot's filter state: ``mean`` (6), ``cov`` (6x6), the last
  ``innovation`` and ``innovation_cov`` (compacted to the rows used), ``nis``, ``rows``,
  ``fused``, ``rejected``, ``bad``.
- :data:`SCORE_DTYPE`: ``error`` (estimate - truth, heading wrapped), ``nees`` and the
  episode accumulators of :mod:`ftc_gym.estimation.metrics` (:func:`score_accumulators`).
- :data:`FEATURE_PARAMS_DTYPE`, :data:`FEATURES_DTYPE`: the policy observation
  (:data:`ftc_gym.observations.OBS_NAMES`) and its progress tracker.

This layer reproduced the numba kernels it replaced bit for bit; the goldens they
recorded hold it there (``tests/test_golden.py``, ``tests/test_core.py``,
``tests/test_core_filter.py``).
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ftc_gym import _ftc_core
from ftc_gym.config import Camera, EnvConfig, FilterConfig, latency_ticks
from ftc_gym.estimation.metrics import ACC_DIM
from ftc_gym.estimation.models import landmark_array, measurement_jacobian, process_covariance
from ftc_gym.estimation.modes import mode_id
from ftc_gym.field import CircleObstacle, Field
from ftc_gym.kinematics import encoder_matrix, wheel_matrix
from ftc_gym.observations import OBS_DIM, RAW_OBS_NAMES, observation_bounds, sensor_limits
from ftc_gym.schema import END_NAMES, REWARD_TERMS

__all__ = [
    "PARAMS_DTYPE",
    "IMAGE_DTYPE",
    "PATH_POINT_DTYPE",
    "ROBOT_DTYPE",
    "PACKET_DTYPE",
    "TASK_DTYPE",
    "FILTER_PARAMS_DTYPE",
    "EKF_DTYPE",
    "PARTICLE_DTYPE",
    "PF_STATE_DTYPE",
    "HISTORY_DTYPE",
    "SCORE_DTYPE",
    "FEATURE_PARAMS_DTYPE",
    "FEATURES_DTYPE",
    "REWARD_PARAMS_DTYPE",
    "OUTCOME_DTYPE",
    "REWARD_TERMS",
    "END_NAMES",
    "reward_params",
    "CoreModel",
    "CoreSimulator",
    "NOISE_FIELDS",
    "noise_fields",
    "CoreFilterModel",
    "score_accumulators",
]

PARAMS_DTYPE: np.dtype = _ftc_core.DTYPES["ftc_params"]
IMAGE_DTYPE: np.dtype = _ftc_core.DTYPES["ftc_image"]
PATH_POINT_DTYPE: np.dtype = _ftc_core.DTYPES["ftc_path_point"]
ROBOT_DTYPE: np.dtype = _ftc_core.DTYPES["ftc_robot"]
PACKET_DTYPE: np.dtype = _ftc_core.DTYPES["ftc_packet"]
TASK_DTYPE: np.dtype = _ftc_core.DTYPES["ftc_task"]
FILTER_PARAMS_DTYPE: np.dtype = _ftc_core.DTYPES["ftc_filter_params"]
PARTICLE_DTYPE: np.dtype = _ftc_core.DTYPES["ftc_particle"]
PF_STATE_DTYPE: np.dtype = _ftc_core.DTYPES["ftc_pf_state"]
#: One remembered filter step of latency compensation: ``mean``, ``cov`` (the estimate
#: before the step) and the step's packet (``packet_time``, ``packet_camera``, ...).
HISTORY_DTYPE: np.dtype = _ftc_core.DTYPES["ftc_hist"]
EKF_DTYPE: np.dtype = _ftc_core.DTYPES["ftc_ekf"]
SCORE_DTYPE: np.dtype = _ftc_core.DTYPES["ftc_score"]
FEATURE_PARAMS_DTYPE: np.dtype = _ftc_core.DTYPES["ftc_feature_params"]
FEATURES_DTYPE: np.dtype = _ftc_core.DTYPES["ftc_features"]
REWARD_PARAMS_DTYPE: np.dtype = _ftc_core.DTYPES["ftc_reward_params"]
OUTCOME_DTYPE: np.dtype = _ftc_core.DTYPES["ftc_outcome"]


#: The score's accumulator fields in the order of :mod:`ftc_gym.estimation.metrics`
#: (``A_SQ`` .. ``A_NIS_N``), for :func:`ftc_gym.estimation.metrics.summarize_batch`.
ACCUMULATOR_FIELDS = (
    "sq_error",
    "distance",
    "nees_sum",
    "steps",
    "fixes",
    "nis_sum",
    "nis_dof",
    "nis_steps",
    "gated",
    "nees_inside",
    "late",
    "stale",
    "recoveries",
)

# the readings of sensor_limits() whose bounds the params carry
_LIMIT_NAMES = ("E_L", "camera_x", "camera_y", "camera_theta")


#: The fields of a world's noise model and camera that a robot can hold on its own
#: (:meth:`CoreSimulator.set_world`), in ``ftc_params`` and ``ftc_robot`` alike.
NOISE_FIELDS = (
    "std_pos",
    "std_vel",
    "encoder_slope",
    "encoder_floor",
    "camera_slope",
    "camera_floor",
    "half_fov",
    "tag_sd_position",
    "tag_sd_heading",
)


#: A robot's episode's world as :meth:`CoreSimulator.set_world` sets it (``worlds``).
WORLD_DTYPE = np.dtype(
    [
        ("noise_scale", np.float64),
        ("fov_deg", np.float64),
        ("latency", np.float64),
        ("outlier_rate", np.float64),
    ]
)


def noise_fields(config: EnvConfig, noise_scale: float, fov_deg: float) -> dict[str, float]:
    """The noise model and camera of a world with ``noise_scale`` (multiplies every noise
    variance) and a ``fov_deg`` (degrees) camera, as the C core reads them
    (:data:`NOISE_FIELDS`): the process noise's standard deviations per truth step
    (``std_pos`` in or rad, ``std_vel`` in/s or rad/s; eq. 26), the encoders' and the
    camera's variance slopes (1) and floors (in^2/s^2, in^2; eq. 32), half the field of
    view (rad). The world's params and a randomized robot are packed by this one
    function, so a robot with the world's values reproduces it bit for bit."""
    c, k = config, noise_scale
    dt = c.timing.dt
    return {
        "std_pos": math.sqrt(k * c.process_noise.position_var_rate * dt),  # eq. 26
        "std_vel": math.sqrt(k * c.process_noise.velocity_var),
        "encoder_slope": k * c.encoder_noise.slope,  # eq. 32
        "encoder_floor": k * c.encoder_noise.floor,
        "camera_slope": k * c.camera.slope,
        "camera_floor": k * c.camera.floor,
        "half_fov": math.radians(fov_deg) / 2.0,
        "tag_sd_position": math.sqrt(k) * c.camera.tag_noise[0],
        "tag_sd_heading": math.sqrt(k) * c.camera.tag_noise[1],
    }


def reward_params(config: EnvConfig) -> np.ndarray:
    """The task's reward weights (:class:`ftc_gym.config.RewardWeights`, in
    :data:`REWARD_TERMS` order), episode ends and time limit (truth steps) as one
    read-only ``ftc_reward_params`` (0-d array)."""
    rp = np.zeros((), dtype=REWARD_PARAMS_DTYPE)
    rp["weights"] = [getattr(config.reward, name) for name in REWARD_TERMS]
    rp["goal_ends_episode"] = 1 if config.goal_ends_episode else 0
    rp["off_field_ends_episode"] = 1 if config.off_field_ends_episode else 0
    rp["max_ticks"] = config.timing.episode_ticks
    rp.setflags(write=False)
    return rp


@dataclass(frozen=True)
class CoreModel:
    """A world's constants for the C core: one ``params`` struct (0-d array), the camera
    images ``(K,)`` and the path points ``(n,)`` with their arc lengths; read-only."""

    params: np.ndarray
    images: np.ndarray
    path: np.ndarray

    @classmethod
    def from_config(cls, config: EnvConfig) -> CoreModel:
        """Pack ``config``; the noise standard deviations include ``noise_scale`` (which
        multiplies variances)."""
        c = config
        k = c.noise_scale
        p = np.zeros((), dtype=PARAMS_DTYPE)
        images = landmarks(c.field)
        pts = c.path.points
        p["n_images"] = images.shape[0]
        p["n_path_points"] = pts.shape[0]
        p["substeps"] = c.timing.substeps
        p["camera_enabled"] = 1 if c.camera.enabled else 0
        p["camera_always"] = 1 if c.camera.report == "always" else 0
        p["camera_dropout"] = c.camera.dropout
        p["camera_rate"] = 0.0 if c.camera.rate is None else c.camera.rate
        p["camera_latency"] = latency_ticks(c.camera, c.timing)
        p["camera_outlier"] = c.camera.outlier_rate
        p["outlier_position"], p["outlier_heading"] = c.camera.outlier_size
        p["camera_mounted"], p["camera_mount"] = mount_fields(c.camera)
        _tag_camera(p, c)
        _obstacles(p, c.field, occludes(c))
        p["max_wheel_speed"] = c.geometry.max_wheel_speed
        p["dt"] = c.timing.dt
        for name, value in noise_fields(c, k, c.camera.fov_deg).items():
            p[name] = value
        p["xmin"], p["xmax"], p["ymin"], p["ymax"] = c.field.bounds
        p["goal_tolerance"] = c.goal_tolerance
        p["progress_window"] = c.progress_window
        lo, hi = sensor_limits(c)
        enc, cam_x, cam_y, cam_th = (RAW_OBS_NAMES.index(f) for f in _LIMIT_NAMES)
        p["encoder_limit"] = hi[enc]
        p["camera_xlo"], p["camera_xhi"] = lo[cam_x], hi[cam_x]
        p["camera_ylo"], p["camera_yhi"] = lo[cam_y], hi[cam_y]
        p["camera_theta_limit"] = hi[cam_th]
        p["wheel_matrix"] = wheel_matrix(c.geometry)  # eq. 23
        p["encoder_matrix"] = encoder_matrix(c.geometry)  # eq. 30
        path = np.zeros(pts.shape[0], dtype=PATH_POINT_DTYPE)
        path["x"], path["y"] = pts.T
        path["s"] = c.path.cumulative_length
        for a in (p, images, path):
            a.setflags(write=False)
        return cls(p, images, path)


class Threaded(abc.ABC):
    """A ``threads`` property for an object whose C binding (:meth:`_binding`) steps N
    robots: the OpenMP threads its step spreads the robots over (1: none; the numbers do
    not depend on it). The subclass keeps ``_threads`` and applies it when it binds."""

    _threads: int = 1

    @abc.abstractmethod
    def _binding(self) -> Any:
        """The C binding whose ``threads`` this sets."""

    @property
    def threads(self) -> int:
        """OpenMP threads of a step (1: none; the numbers do not depend on it)."""
        return self._threads

    @threads.setter
    def threads(self, value: int) -> None:
        self._threads = check_threads(value)
        self._binding().threads = self._threads


class CoreSimulator(Threaded):
    """N robots of one world, stepped by the C core in one call per control step.

    ``robots``, ``packets``, ``tasks`` and ``outcomes`` are structured arrays
    (:data:`ROBOT_DTYPE`, :data:`PACKET_DTYPE`, :data:`TASK_DTYPE`, :data:`OUTCOME_DTYPE`)
    that the core updates in place.
    """

    def __init__(self, config: EnvConfig, n: int) -> None:
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n (robots) must be an int >= 1, got {n!r}")
        self.config = config
        self.model = CoreModel.from_config(config)
        self.n = int(n)
        self.robots = np.zeros(self.n, dtype=ROBOT_DTYPE)
        self.packets = np.zeros(self.n, dtype=PACKET_DTYPE)
        self.tasks = np.zeros(self.n, dtype=TASK_DTYPE)
        #: each robot's last step's reward, terms and ends, and its episode's flags
        self.outcomes = np.zeros(self.n, dtype=OUTCOME_DTYPE)
        self.reward_params = reward_params(config)
        self.actions = np.zeros((self.n, 4))
        #: ``(N, 7)`` float32: the packets' readings as the raw observation
        #: (:data:`ftc_gym.observations.RAW_OBS_NAMES`), written by every step and reset
        self.readings = np.zeros((self.n, len(RAW_OBS_NAMES)), dtype=np.float32)
        #: ``(N,)``: each robot's episode's ``noise_scale`` and camera ``fov_deg`` (degrees):
        #: the world's, or those :meth:`set_world` gave it (``info["randomization"]``)
        self.worlds = np.zeros(self.n, dtype=WORLD_DTYPE)
        self.worlds["noise_scale"] = config.noise_scale
        self.worlds["fov_deg"] = config.camera.fov_deg
        self.worlds["latency"] = config.camera.latency
        self.worlds["outlier_rate"] = config.camera.outlier_rate
        self._world0 = self.worlds[0].copy()  # the world's own (a 0-d WORLD_DTYPE)
        self._threads = 1
        self._bind()

    def _bind(self) -> None:
        m = self.model
        self._batch = _ftc_core.Batch(
            m.params,
            m.images,
            m.path,
            self.robots,
            self.packets,
            self.tasks,
            self.actions,
            self.readings,
            self.reward_params,
            self.outcomes,
        )
        self._batch.threads = self._threads

    def _binding(self) -> Any:
        return self._batch

    @property
    def batch(self) -> Any:
        """The C binding of these arrays (:class:`ftc_gym._ftc_core.Batch`), for the layers
        that step them together with their own (the paper's EKF, the envs' outputs)."""
        return self._batch

    def __getstate__(self) -> dict[str, Any]:
        """Pickling and ``copy.deepcopy``: the arrays are copied, the C binding is rebuilt
        on the copy's own arrays (a copy continues exactly as the original would)."""
        return {k: v for k, v in self.__dict__.items() if k != "_batch"}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._bind()

    def start_robot(
        self, i: int, state: np.ndarray, progress: float, rng: np.random.Generator
    ) -> None:
        """Put robot ``i`` at the true ``state`` (6, see :class:`ftc_gym.state.S`) with path
        progress ``progress`` (in), at rest (wheels 0, tick 0), its noise streams drawn
        from ``rng`` as :meth:`ftc_gym.noise.NoiseStreams.reset_robot` draws them. Call
        :meth:`reset` after to sense it."""
        # one call: the streams' words drawn from rng's bit generator, state, wheels 0,
        # tick 0, the world's noise model and camera (own_model 0; set_world gives it its
        # own), task state and outcome cleared
        self._batch.start_drawn(
            i, np.ascontiguousarray(state, dtype=np.float64), progress, rng.bit_generator
        )
        self.worlds[i] = self._world0

    def set_world(
        self,
        i: int,
        noise_scale: float,
        fov_deg: float,
        latency: float | None = None,
        outlier_rate: float | None = None,
    ) -> None:
        """Give robot ``i`` its own noise model and camera for its episode (per-episode
        randomization, :class:`ftc_gym.config.Randomization`): ``noise_scale`` multiplies
        every noise variance (the world's own scale is not applied on top), ``fov_deg``
        is the camera's field of view (degrees), ``latency`` (s, whole truth steps) and
        ``outlier_rate`` the camera's (None: the world's). Packed by :func:`noise_fields`,
        as the world's params are; :meth:`start_robot` returns the robot to the world's.
        Call it after :meth:`start_robot` and before :meth:`reset`."""
        r = self.robots[i]
        for name, value in noise_fields(self.config, noise_scale, fov_deg).items():
            r[name] = value
        r["own_model"] = 1
        cam = self.config.camera
        latency = cam.latency if latency is None else latency
        outlier_rate = cam.outlier_rate if outlier_rate is None else outlier_rate
        r["camera_latency"] = round(latency / self.config.timing.dt)
        r["camera_outlier"] = outlier_rate
        self.worlds[i] = (noise_scale, fov_deg, latency, outlier_rate)

    def reset(self, select: np.ndarray | None = None) -> None:
        """Sense the robots where ``select`` (``(N,)`` bool, all by default) at their
        current state without moving them, and set their task state (nothing gained)."""
        mask = np.ones(self.n, dtype=np.bool_) if select is None else select
        self._batch.reset(mask)

    def step(self, actions: np.ndarray) -> None:
        """One control step of all robots; ``actions``: ``(N, 4)`` wheel commands
        (fractions of the max wheel speed, clipped to [-1, 1]). Raises
        :class:`~ftc_gym.errors.NonFiniteAction` (a ``ValueError``) naming the first robot
        whose action is not finite (then nothing changed)."""
        np.copyto(self.actions, actions)
        self._batch.step()


def check_threads(value: object) -> int:
    """``value`` as a thread count in [1, 256], else ``ValueError`` naming it."""
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, np.integer))
        or not (1 <= value <= 256)
    ):
        raise ValueError(f"threads must be an int in [1, 256], got {value!r}")
    return int(value)


def score_accumulators(score: np.ndarray) -> np.ndarray:
    """The metric accumulators ``(N, ACC_DIM)`` of scores ``(N,)`` (:data:`SCORE_DTYPE`),
    laid out as :func:`ftc_gym.estimation.metrics.summarize_batch` reads them."""
    cols = [
        np.asarray(score[f], dtype=np.float64).reshape(score.shape[0], -1)
        for f in ACCUMULATOR_FIELDS
    ]
    out = np.concatenate(cols, axis=1)
    assert out.shape[1] == ACC_DIM
    return out


#: The built-in estimators by name, in the C core's order (enum ftc_estimator_kind).
ESTIMATOR_KINDS = ("ekf", "ukf", "pf")


def _prediction(fp: np.ndarray, env: EnvConfig, flt: FilterConfig) -> None:
    """The prediction's sub-steps, their length and Q of eq. 26 for one sub-step:
    ``FilterConfig.prediction`` "paper" takes one step of the filter period, "substep"
    the truth's steps (``TimingConfig.dt``) within it (at least one)."""
    period = flt.period_for(env.timing.control_period)
    substeps = 1
    if flt.prediction == "substep":
        substeps = max(1, round(period / env.timing.dt))
    dt = period / substeps
    fp["substeps"] = substeps
    fp["dt"] = dt
    # a fixed period integrates that period whatever the packets say (the reference
    # code's sweep); the default follows each packet's own time step (a log's loop)
    fp["packet_time"] = 1 if flt.period is None else 0
    q = np.zeros((6, 6))
    process_covariance(dt, flt.position_var_rate, flt.velocity_var, q)  # eq. 26
    fp["process_cov"] = q


def landmarks(fld: Field) -> np.ndarray:
    """What the camera localizes on, as the C core's ``ftc_image`` array: the field's
    AprilTags with a field pose when it has tags (centre, normal, size), else its wall
    images (segments)."""
    rows = landmark_array(fld)
    out = np.zeros(rows.shape[0], dtype=IMAGE_DTYPE)
    out["x1"], out["y1"], out["x2"], out["y2"] = rows.T
    for k, t in enumerate(fld.landmark_tags):
        out[k]["z"] = t.position[2]
        out[k]["nx"], out[k]["ny"], out[k]["nz"] = t.normal
        out[k]["size"] = t.size
    return out


def _tag_camera(p: np.ndarray, c: EnvConfig) -> None:
    """The AprilTag camera's params (ftc_gym.config.Camera): used on a field with tags."""
    cam = c.camera
    p["tag_camera"] = 1 if c.field.landmark_tags else 0
    p["camera_height"] = cam.height
    p["camera_pitch"] = cam.pitch
    p["half_vfov"] = math.radians(cam.vfov_deg) / 2.0
    p["tag_range"] = cam.tag_range
    p["tag_max_angle"] = math.radians(cam.max_view_angle_deg)
    p["tag_sd_distance"] = cam.tag_noise_distance


def occludes(c: EnvConfig) -> bool:
    """Whether the field's obstacles hide what lies behind them from the camera
    (``Camera.occlusion``; None: on a field with tags)."""
    if c.camera.occlusion is not None:
        return c.camera.occlusion
    return bool(c.field.landmark_tags)


def _obstacles(p: np.ndarray, fld: Field, on: bool) -> None:
    """The field's obstacles as the camera's occlusion test reads them (none when
    occlusion is off): kind 0 a rectangle (xmin, xmax, ymin, ymax), kind 1 a circle
    (cx, cy, r), inches."""
    if not on:
        return
    p["n_obstacles"] = len(fld.obstacles)
    for k, ob in enumerate(fld.obstacles):
        if isinstance(ob, CircleObstacle):
            p["obstacle_kind"][k] = 1
            p["obstacle"][k] = (*ob.centre, ob.radius, 0.0)
        else:
            p["obstacle"][k] = (ob.xmin, ob.xmax, ob.ymin, ob.ymax)


def mount_fields(camera: Camera) -> tuple[int, tuple[float, float, float]]:
    """The camera's mounting pose as the core's params carry it: (mounted, mount)."""
    return (1 if any(v != 0.0 for v in camera.mount) else 0), camera.mount


def _estimator_options(fp: np.ndarray, env: EnvConfig, flt: FilterConfig, estimator: str) -> None:
    """The estimator's kind, the camera gate's thresholds and the UKF's and PF's settings."""
    if estimator not in ESTIMATOR_KINDS:
        raise ValueError(f"estimator must be one of {ESTIMATOR_KINDS}, got {estimator!r}")
    fp["kind"] = ESTIMATOR_KINDS.index(estimator)
    if flt.gate is not None:
        from ftc_gym.estimation.consistency import chi2_quantile

        fp["gate"] = 1
        fp["gate_threshold"] = [0.0] + [chi2_quantile(flt.gate, k) for k in (1, 2, 3)]
    fp["ukf_alpha"] = flt.ukf_alpha
    fp["ukf_beta"] = flt.ukf_beta
    fp["ukf_kappa"] = flt.ukf_kappa
    fp["particles"] = flt.particles if estimator == "pf" else 0
    fp["resample_fraction"] = flt.resample_threshold
    fp["roughening"] = flt.roughening
    fp["history"] = flt.history_steps(env.timing.control_period)
    fp["recovery"] = 0 if flt.recovery is None else flt.recovery
    fp["recovery_tolerance"] = flt.recovery_tolerance
    fp["recovery_variance"] = flt.recovery_variance
    fp["camera_mounted"], fp["camera_mount"] = mount_fields(env.camera)


@dataclass(frozen=True)
class CoreFilterModel:
    """The estimator's and the task features' constants for the C core, read-only: one
    ``filter_params`` struct (the EKF: noise model of eq. 26 and 32, mode, options), the
    camera ``images`` (for ``camera_gating="predicted"``), one ``feature_params`` struct
    and the ``path`` (the policy observation's look-ahead and progress)."""

    filter_params: np.ndarray
    images: np.ndarray
    feature_params: np.ndarray
    path: np.ndarray

    @classmethod
    def from_config(
        cls,
        env: EnvConfig,
        flt: FilterConfig,
        mode: str,
        truth_observation: bool = False,
        readings_float32: bool = True,
        estimator: str = "ekf",
    ) -> CoreFilterModel:
        """The constants of a built-in estimator and of the policy features.

        ``mode``: one of :data:`ftc_gym.estimation.modes.MODES`. ``readings_float32``: the
        filter reads the packet's encoder and camera readings rounded to float32, as the
        envs' raw observation carries them (float32), so a filter on the observation
        and one on the packet agree bit for bit. ``estimator``: one of
        :data:`ESTIMATOR_KINDS` (the C filter that reads these constants).
        """
        world = CoreModel.from_config(env)
        fp = np.zeros((), dtype=FILTER_PARAMS_DTYPE)
        fp["mode"] = mode_id(mode)
        fp["n_images"] = world.images.shape[0]
        fp["gate_predicted"] = 1 if flt.camera_gating == "predicted" else 0
        fp["wrap_innovation"] = 1 if flt.wrap_innovation else 0
        fp["jacobian_predicted"] = 1 if flt.jacobian_at == "predicted" else 0
        fp["readings_float32"] = 1 if readings_float32 else 0
        fp["encoder_slope"] = flt.encoder_slope
        fp["encoder_floor"] = flt.encoder_floor
        fp["camera_slope"] = flt.camera_slope
        fp["camera_floor"] = flt.camera_floor
        fp["half_fov"] = env.camera.half_fov
        fp["initial_variance"] = np.asarray(flt.initial_variance, dtype=np.float64)
        _prediction(fp, env, flt)
        e = np.ascontiguousarray(encoder_matrix(env.geometry))
        h = np.zeros((6, 6))
        measurement_jacobian(e, h)  # eq. 33
        fp["measurement_jacobian"] = h
        fp["wheel_matrix"] = wheel_matrix(env.geometry)  # eq. 23
        fp["encoder_matrix"] = e  # eq. 30
        fp["encoder_inverse"] = np.linalg.inv(e)
        _estimator_options(fp, env, flt, estimator)
        tp = np.zeros((), dtype=FEATURE_PARAMS_DTYPE)
        tp["n_path_points"] = world.path.shape[0]
        tp["truth_observation"] = 1 if truth_observation else 0
        tp["lookahead"] = flt.lookahead
        tp["progress_window"] = env.progress_window
        tp["path_length"] = env.path.length
        lo, hi = observation_bounds(env)
        assert lo.shape == (OBS_DIM,)
        tp["obs_lo"], tp["obs_hi"] = lo, hi
        for a in (fp, tp):
            a.setflags(write=False)
        return cls(fp, world.images, tp, world.path)
