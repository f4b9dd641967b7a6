"""``FTCMecanumEnv``: the simulated FTC mecanum robot as a Gymnasium environment."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ftc_gym import _ftc_core
from ftc_gym._validate import check_range
from ftc_gym.config import EnvConfig, make_config
from ftc_gym.core import CoreSimulator
from ftc_gym.errors import ResetNeeded
from ftc_gym.observations import RAW_OBS_NAMES
from ftc_gym.regimes import raw_space
from ftc_gym.schema import SCHEMA
from ftc_gym.state import STATE_DIM

__all__ = [
    "FTCMecanumEnv",
    "ResetNeeded",
    "validate_action",
    "start_state",
    "parse_reset_options",
    "check_seed",
    "randomization_info",
    "STATE_LIMITS",
]

#: Bounds of an accepted start state (``reset(options={"state": ...})``): |x|, |y| in
#: inches, |xdot|, |ydot| in in/s, |thetadot| in rad/s (the heading may be any finite
#: angle). Beyond them the 1 ms integration of a single step could overflow.
STATE_LIMITS = (1e6, 1e6, None, 1e4, 1e4, 1e3)


def _real_array(name: str, value: Any, what: str) -> np.ndarray:
    """``value`` as a float64 array if it holds real numbers (no bools, strings or complex
    numbers), else ``ValueError`` naming ``name``."""
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):
        raw = np.asarray(None)
    if raw.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be real numbers ({what}), got {value!r}")
    return raw.astype(np.float64)


def check_seed(seed: Any, name: str = "seed") -> int | None:
    """``seed`` as an int >= 0 or None, else ``ValueError`` (what ``np_random`` accepts)."""
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"{name} must be None or an int >= 0, got {seed!r}")
    return int(seed)


def check_state(name: str, value: Any, n: int | None = None, alternative: str = "") -> np.ndarray:
    """``value`` as a finite state ``[x, y, theta, xdot, ydot, thetadot]`` (in, rad, in/s,
    rad/s) inside :data:`STATE_LIMITS`: shape ``(6,)``, or ``(n, 6)`` for a batch of
    ``n``. ``ValueError`` naming ``name`` (and ``alternative``, what else it may be)."""
    shapes = ((STATE_DIM,),) if n is None else ((STATE_DIM,), (n, STATE_DIM))
    want = "shape (6,)" if n is None else f"shape (6,) or ({n}, 6)"
    what = (
        f"{alternative}a finite {want} [x, y, theta, xdot, ydot, thetadot] (in, rad, in/s, rad/s)"
    )
    s = _real_array(name, value, what)
    if s.shape not in shapes or not np.isfinite(s).all():
        raise ValueError(f"{name} must be {what}, got {value!r}")
    for j, lim in enumerate(STATE_LIMITS):
        if lim is not None and np.abs(s[..., j]).max() > lim:
            raise ValueError(
                f"{name}[{j}] must be in [-{lim:g}, {lim:g}] "
                f"({('in', 'in', 'rad', 'in/s', 'in/s', 'rad/s')[j]}), got {value!r}"
            )
    return s


def parse_reset_options(
    config: EnvConfig,
    options: dict[str, Any] | None,
    n: int | None = None,
    extra: tuple[str, ...] = (),
) -> tuple[np.ndarray | None, float | None]:
    """Validate ``reset``'s options before anything changes; returns ``(state, progress)``.

    ``state``: a finite 6-vector ``[x, y, theta, xdot, ydot, thetadot]`` (in, rad, in/s,
    rad/s) inside :data:`STATE_LIMITS` (or ``(n, 6)`` for a batch of ``n``); ``progress``:
    an arc length in [0, path length] (in). Other keys (beyond ``extra``) raise.
    """
    opts = dict(options or {})
    known = ("state", "progress", *extra)
    unknown = sorted(set(opts) - set(known))
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; accepted: {list(known)}")
    state = None
    if opts.get("state") is not None:
        state = check_state("options['state']", opts["state"], n)
    progress = None
    if opts.get("progress") is not None:
        progress = check_range(
            "options['progress']", opts["progress"], 0.0, config.path.length, unit="in"
        )
    return state, progress


_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))


def validate_action(action: Any, shape: tuple[int, ...] = (4,)) -> np.ndarray:
    """``action`` as a float64 array of ``shape``, or ``ValueError`` saying what is wrong.

    Finiteness is checked by the C core (cheaper there); this checks type and shape:
    real numbers only (no bools, strings or complex numbers). A float32/float64 ndarray
    is passed through without a copy.
    """
    if type(action) is np.ndarray and action.dtype in _FLOATS:
        if action.shape != shape:
            raise ValueError(f"action must have shape {shape}, got shape {action.shape}")
        return action
    a = _real_array("action", action, f"shape {shape}, wheel commands in [-1, 1]")
    if a.shape != shape:
        raise ValueError(f"action must have shape {shape}, got shape {a.shape}")
    return a


def _checked_action(action: Any) -> np.ndarray:
    # the one-call step's conversion of any other action (validated first)
    return np.ascontiguousarray(validate_action(action), dtype=np.float64)


def start_state(
    config: EnvConfig,
    rng: np.random.Generator | None,
    state: np.ndarray | None = None,
    progress: float | None = None,
) -> tuple[np.ndarray, float]:
    """The start state of an episode and its arc length along the path (in).

    ``state`` (a validated 6-vector, :func:`parse_reset_options`) and ``progress`` (arc
    length) override; otherwise the path's start at rest, or with
    ``config.random_start`` a point drawn from ``rng`` (uniform arc length in the first
    ``random_start_fraction`` of the path, uniform heading; ``rng`` None is allowed only
    without random starts: nothing is drawn).
    """
    path = config.path
    start = np.zeros(STATE_DIM)
    start[:3] = path.start
    s0 = 0.0
    if state is not None:
        start = np.array(state, dtype=np.float64)
    elif config.random_start:
        if rng is None:
            raise ValueError("config.random_start draws the start from rng: rng is None")
        s0 = float(rng.uniform(0.0, config.random_start_fraction * path.length))
        start[0], start[1] = path.point_at(s0)
        start[2] = float(rng.uniform(-np.pi, np.pi))
    if progress is not None:
        s0 = progress
    return start, s0


def start_episode(
    sim: CoreSimulator,
    i: int,
    config: EnvConfig,
    rng: np.random.Generator,
    state: np.ndarray | None = None,
    progress: float | None = None,
) -> np.ndarray:
    """Put robot ``i`` of ``sim`` at its episode's start (:func:`start_state`, drawn from
    ``rng``, then its noise streams' states from the same ``rng``, then, with
    ``config.randomization``, its episode's world: noise scale and camera field of view,
    :meth:`ftc_gym.config.Randomization.draw`): the reset sequence the single and the
    vector env share. Returns the start state; call ``sim.reset`` after."""
    start, s0 = start_state(config, rng, state, progress)
    sim.start_robot(i, start, s0, rng)
    rz = config.randomization
    if rz.enabled:  # drawn last: with randomization off every seed keeps its episode
        world = rz.draw(rng, config)
        sim.set_world(i, **world)
    return start


def randomization_info(sim: CoreSimulator, i: int | None = None) -> dict[str, Any]:
    """``info["randomization"]``: the episode's ``noise_scale`` (multiplies every noise
    variance), camera ``fov_deg`` (degrees), ``latency`` (s) and ``outlier_rate`` of
    robot ``i`` (floats), or of every robot (``i`` None: ``(N,)`` arrays)."""
    w = sim.worlds
    if i is None:
        return {name: w[name].copy() for name in w.dtype.names}
    return {name: w[name].item(i) for name in w.dtype.names}


class FTCMecanumEnv(gym.Env[np.ndarray, np.ndarray]):
    """A four-wheel mecanum FTC robot with dead-wheel odometry and a landmark camera.

    Kou & Haggenmiller, "Extended Kalman Filter State Estimation for Autonomous
    Competition Robots". This is the raw environment: the truth simulated at 1 ms (paper
    eq. 22-26), the encoders and the camera read every control step (eq. 30-32), and it
    returns the sensor packet. The registered ``FTCMecanum-v0`` puts the paper's EKF in
    front of it (:class:`ftc_gym.estimation.wrapper.LocalizationWrapper`) and chooses the
    observation regime (:mod:`ftc_gym.regimes`).

    The environment card (action and observation spaces, rewards, starting state, episode
    end, arguments, ``info``) is written once, in README.md, section "The environment
    card: FTCMecanum-v0". This env's own observation is the card's ``observation="raw"``:
    ``Box((7,), float32)``, the readings ``obs_names`` names (encoders in/s, the camera's
    fix in in and rad, ``camera_valid``), clipped at the sensors' saturation limits
    (:func:`ftc_gym.observations.sensor_limits`).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 100}

    def __init__(
        self, config: EnvConfig | None = None, render_mode: str | None = None, **overrides: Any
    ) -> None:
        self.config = make_config(config, **overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        self.render_mode = render_mode
        c = self.config
        self.metadata = {**self.metadata, "render_fps": round(1.0 / c.timing.control_period)}
        self.action_space = spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        self.observation_space = raw_space(c)
        self.raw_obs_names = RAW_OBS_NAMES
        #: the name of each entry of the (raw) observation
        self.obs_names = RAW_OBS_NAMES
        self._randomized = c.randomization.enabled
        self._dt = c.timing.dt
        #: the C core's one robot: ``sim.robots``, ``sim.packets``, ``sim.tasks`` (1,)
        self.sim = CoreSimulator(c, 1)
        self.model = self.sim.model
        self._bind_views()
        self._renderer: Any = None
        self._render_extra: dict[str, Any] = {}
        self._trail: list[tuple[float, float]] = []

    _VIEWS = ("_state_view", "_image_view", "_readings_view", "_stepper")

    def _bind_views(self, needs_reset: bool = True) -> None:
        # views of the one robot's structs, made once (indexing costs on the hot path), and
        # the binding that steps it and builds the step's return values
        sim = self.sim
        self._state_view = sim.robots["state"][0]
        self._image_view = sim.robots["in_view"]
        self._readings_view = sim.readings[0]
        self._stepper = _ftc_core.Stepper(SCHEMA, sim.batch, self._dt, _checked_action)
        self._stepper.needs_reset = needs_reset
        # info["randomization"]: the episode's world, held by the simulator's robot
        self._stepper.world = randomization_info(sim, 0) if self._randomized else None

    def __getstate__(self) -> dict[str, Any]:
        """Pickling and ``copy.deepcopy``: the views are rebuilt on the copy's own arrays
        (a copied env continues exactly as the original would); the renderer is not
        copied (the copy makes its own on ``render()``)."""
        d = {k: v for k, v in self.__dict__.items() if k not in self._VIEWS}
        d["_renderer"] = None
        d["_needs_reset"] = bool(self._stepper.needs_reset)
        return d

    def __setstate__(self, state: dict[str, Any]) -> None:
        needs_reset = state.pop("_needs_reset")
        self.__dict__.update(state)
        self._bind_views(needs_reset)

    # -- Gymnasium API -------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; ``options={"state": s, "progress": arc length}`` sets the start
        (see :func:`start_state`)."""
        # everything is validated before anything changes: a reset that raises leaves the
        # env exactly as it was (its generator included)
        seed = check_seed(seed)  # a numpy integer becomes the int Gymnasium accepts
        state, progress = parse_reset_options(self.config, options)
        super().reset(seed=seed)
        start = start_episode(self.sim, 0, self.config, self.np_random, state, progress)
        if self._randomized:
            self._stepper.world = randomization_info(self.sim, 0)
        self.sim.reset()
        self._stepper.started()
        self._trail = [(float(start[0]), float(start[1]))]
        return self._readings_view.copy(), self._stepper.reset_info()

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Advance one control step (10 truth steps of 1 ms by default)."""
        out = self._stepper.step(action)  # one C call; the return values built in the binding
        if self.render_mode is not None:
            self._after_step_render()
        return out

    def step_estimated(
        self, action: Any, stages: Any, features: bool
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """:meth:`step` with the paper's EKF, scoring and features in the same C call:
        ``stages`` is their :class:`ftc_gym._ftc_core.Pipeline` on this env's simulator
        (:meth:`ftc_gym.estimation.localization.Localization.pipeline`). ``info`` adds the
        estimate's entries; the observation is the policy features with ``features``, else
        the raw readings. What :class:`~ftc_gym.estimation.wrapper.LocalizationWrapper`
        calls when this env is directly beneath it; raises as :meth:`step`, and
        :class:`~ftc_gym.estimation.base.NonFiniteEstimate` after a step that made the
        estimate non-finite."""
        out = self._stepper.step(action, stages, features)
        if self.render_mode is not None:
            self._after_step_render()
        return out

    def kidnap(self, dx: float, dy: float, dtheta: float) -> None:
        """Teleport the true robot by ``(dx, dy)`` inches in the field frame and turn it by
        ``dtheta`` radians, its velocity kept, between two steps: the estimator is not
        told (the "kidnapped robot" test of a filter's recovery). The next step moves
        from the new pose; the task's progress follows it within its window. Raises
        ``ValueError`` naming an offset outside [-1000, 1000] (in or rad), and
        :class:`~ftc_gym.errors.ResetNeeded` outside an episode."""
        if self._stepper.needs_reset:
            raise ResetNeeded("kidnap needs a running episode: call reset() first")
        offset = [
            check_range(f"kidnap {n}", v, -1e3, 1e3, unit=u)
            for n, v, u in (("dx", dx, "in"), ("dy", dy, "in"), ("dtheta", dtheta, "rad"))
        ]
        self._state_view[:3] += offset

    def _after_step_render(self) -> None:
        self._trail.append((float(self._state_view[0]), float(self._state_view[1])))
        if self.render_mode == "human":
            self.render()

    # -- accessors used by wrappers, renderer and tests ------------------------------
    @property
    def state(self) -> np.ndarray:
        """A copy of the true state ``[x, y, theta, xdot, ydot, thetadot]``, its heading
        continuous (as integrated; ``info["state"]``'s is wrapped to (-pi, pi])."""
        return self._state_view.copy()

    @property
    def packet(self) -> np.ndarray:
        """A copy of this control step's sensor packet (a 0-d
        :data:`ftc_gym.core.PACKET_DTYPE` array): ``time`` (s), ``wheels`` (applied wheel
        speeds, rad/s), ``encoders`` (E_L, E_R, E_a in in/s), ``camera`` (the fix: x, y in,
        theta rad; zeros without one), ``camera_time`` (s), ``camera_valid``, ``image``
        (-1: none). What an estimator reads (:mod:`ftc_gym.estimation.base`); the raw
        observation holds the same readings as float32."""
        return self.sim.packets[0].copy()

    @property
    def camera_image(self) -> int:
        """Index of the image truly in view at the last step, or -1 (a dropped frame's
        too: the packet then says -1)."""
        return int(self._image_view[0])

    @property
    def sim_time(self) -> float:
        """Simulated time since reset (s)."""
        return int(self.sim.robots["tick"][0]) * self._dt

    # -- rendering -------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """An RGB ``uint8`` frame (``"rgb_array"``) or a matplotlib window (``"human"``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode=...")
            return None
        from ftc_gym.render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.config, human=self.render_mode == "human")
        extra = dict(self._render_extra)
        if self._randomized:  # the camera wedge of this episode's field of view
            extra["half_fov"] = float(self.sim.robots["half_fov"][0])
        frame = self._renderer.draw(
            self.state, self.camera_image, self._trail, self.sim_time, **extra
        )
        return None if self.render_mode == "human" else frame  # Gymnasium: human -> None

    def set_render_overlay(self, **overlay: Any) -> None:
        """What the next frames draw besides the truth, e.g. a filter's ``estimate``
        (6-vector) and ``estimate_trail`` (list of (x, y)); see :class:`ftc_gym.render.Renderer`."""
        self._render_extra = dict(overlay)

    def close(self) -> None:
        """Release the renderer's figure."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
