"""``LocalizationWrapper``: runs the paper's EKF every control step in front of the raw env."""

from __future__ import annotations

import dataclasses
import json
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ftc_gym import _ftc_core
from ftc_gym.config import EnvConfig, FilterConfig, filter_config_of
from ftc_gym.env import FTCMecanumEnv
from ftc_gym.estimation.base import Estimator, EstimatorFactory, NonFiniteEstimate
from ftc_gym.estimation.checks import parse_estimator_start
from ftc_gym.estimation.localization import Localization
from ftc_gym.estimation.metrics import COUNT_FLAGS, METRIC_NAMES
from ftc_gym.estimation.modes import MODES, mode_id
from ftc_gym.regimes import REGIMES, feature_space
from ftc_gym.schema import SCHEMA

__all__ = ["LocalizationWrapper", "OBSERVATION_MODES", "observation_space"]

_ONE = np.ones(1, dtype=np.bool_)  # the single env's one robot, selected

#: Observation regimes of the wrapper: those that run an estimator
#: (:data:`ftc_gym.regimes.REGIMES`; ``"raw"`` means: no wrapper).
OBSERVATION_MODES = tuple(name for name, r in REGIMES.items() if r.estimator)


def observation_space(config: EnvConfig) -> spaces.Box:
    """The ``(16,)`` float32 space of :data:`~ftc_gym.observations.OBS_NAMES`:
    finite bounds, where the observation saturates (:func:`ftc_gym.regimes.feature_space`)."""
    return feature_space(config)


class LocalizationWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Run an estimator (default: the paper's EKF, eq. 15-18, 27, 33) on the raw env's
    sensor packets.

    Every control step the estimator reads the raw env's packet
    (``env.unwrapped.packet``: the applied wheel speeds, the encoder readings and the
    camera fix; :mod:`ftc_gym.estimation.base`) and nothing else. The paper's EKF predicts
    with the wheel speeds and updates with the encoders, and with the camera when it
    reported an image, as the localization mode says (:mod:`ftc_gym.estimation.modes`).

    Observation (``observation="estimate"``, ``(16,)`` float32,
    :data:`~ftc_gym.observations.OBS_NAMES`): the estimated state (heading wrapped to (-pi, pi]),
    the log of the covariance's diagonal, the point ``lookahead`` inches further along the
    path in the body frame (in), the progress along the path (fraction) and the distance
    to the path's end (in) -- all from the estimate only. With ``observation="truth"``
    the same layout is computed from the true state (an oracle, for ablations; the
    log-variances are still the estimator's); ``"estimate_no_var"`` drops the six
    log-variances (10 entries); ``"raw_features"`` is the raw env's readings followed by
    the four task features of the estimator, by default the paper's EKF in
    ``"model+odometry"`` mode whatever ``localization`` says (camera-free; the policy
    never sees that estimate, only the features; ``info`` reports it as with any
    regime). See :mod:`ftc_gym.regimes`; ``obs_names`` names each entry.

    ``info`` adds ``estimate``, ``covariance_diag``, ``error`` (estimate minus truth,
    heading wrapped), ``nees``, ``nis``, ``camera_fused``, ``rejected_readings`` (the last
    three from the estimator when it has them, else 0), and on the step that ends an
    episode ``localization`` (:func:`ftc_gym.estimation.metrics.summarize`).

    Args:
        env: an env whose ``unwrapped`` is :class:`~ftc_gym.env.FTCMecanumEnv`.
        localization: the paper's EKF's mode, one of :data:`~ftc_gym.estimation.modes.MODES`
            (``raw_features`` fixes it to ``"model+odometry"``).
        observation: one of :data:`OBSERVATION_MODES`: ``"estimate"``,
            ``"estimate_no_var"``, ``"truth"`` or ``"raw_features"``.
        filter_config: the paper's EKF's noise model (default: the paper's), and the
            observation's look-ahead distance.
        estimator: your own :class:`~ftc_gym.estimation.base.Estimator` for one robot, or a
            factory ``(config, n[, filter_config=]) -> Estimator``
            (:func:`~ftc_gym.estimation.base.check_estimator`), instead of the paper's EKF.
    """

    def __init__(
        self,
        env: gym.Env,
        localization: str = "model+odometry+camera",
        observation: str = "estimate",
        filter_config: FilterConfig | dict[str, Any] | None = None,
        estimator: Estimator | EstimatorFactory | None = None,
    ) -> None:
        fc = filter_config_of(filter_config)
        # recorded as JSON data (None for the default), so that a spec's JSON recreates
        # this wrapper with equal arguments
        recorded = None if fc == FilterConfig() else json.loads(json.dumps(dataclasses.asdict(fc)))
        gym.utils.RecordConstructorArgs.__init__(
            self,
            localization=localization,
            observation=observation,
            filter_config=recorded,
            **({} if estimator is None else {"estimator": estimator}),
        )
        gym.Wrapper.__init__(self, env)
        mode_id(localization)
        if observation not in OBSERVATION_MODES:
            raise ValueError(
                f"observation must be one of {OBSERVATION_MODES} (or 'raw' without this "
                f"wrapper), got {observation!r}"
            )
        base = env.unwrapped
        if not isinstance(base, FTCMecanumEnv):
            raise ValueError(
                f"LocalizationWrapper needs an FTCMecanumEnv underneath, got {type(base).__name__}"
            )
        regime = REGIMES[observation]
        #: the mode of the estimator behind the observation
        self.localization = regime.localization(localization)
        self.observation = observation
        self.regime = regime
        self.filter_config = fc
        self._loc = Localization(base.sim, fc, self.localization, regime.truth, estimator)
        #: the estimator behind the observation (default: a PaperEKF for one robot)
        self.estimator = self._loc.estimator
        #: its name: a built-in's (``"ekf"``, ``"ukf"``, ``"pf"``), else its class's
        self.estimator_name = self._loc.estimator_name
        self.observation_space = regime.space(base.config)
        #: the name of each entry of the observation
        self.obs_names = regime.names
        self._full = not regime.readings and regime.dim == self._loc.features["obs"].shape[1]
        self._rendering = base.render_mode is not None
        self._bind_views()
        self._est_trail: list[tuple[float, float]] = []

    _VIEWS = ("_mean_view", "_cov_view", "_obs_view", "_stages")

    def _bind_views(self) -> None:
        loc = self._loc
        self._mean_view = loc.ekf["mean"][0]
        self._cov_view = loc.ekf["cov"][0]
        self._obs_view = loc.features["obs"][0]
        # the raw env itself beneath and the paper's EKF: the env's step runs the filter,
        # scoring and features in the same C call (step_estimated)
        direct = type(self.env) is FTCMecanumEnv and loc.native
        self._stages = loc.pipeline() if direct else None

    def __getstate__(self) -> dict[str, Any]:
        """Pickling and ``copy.deepcopy``: the views are rebuilt on the copy's arrays."""
        return {k: v for k, v in self.__dict__.items() if k not in self._VIEWS}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        # the copied raw env has its own simulator: the copied Localization must read it
        self._loc.attach(self.env.unwrapped.sim)
        self._bind_views()

    @property
    def modes(self) -> tuple[str, ...]:
        """The localization modes this wrapper accepts."""
        return MODES

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the env, start the estimator with the configured initial covariance at
        the true start state (its heading continuous), clear the metrics.

        ``options={"estimator_start": mean}`` starts the estimator at ``mean`` instead
        (``(6,)``, in, rad, in/s, rad/s; e.g. the truth plus an offset, read from
        ``info["state"]`` of an earlier reset); ``"truth"`` is the default. The other
        options go to the env."""
        opts = dict(options or {})
        mean0 = parse_estimator_start(opts.pop("estimator_start", None))
        raw, info = self.env.reset(seed=seed, options=opts if options is not None else None)
        self._loc.reset(mean0=mean0, rngs=[self.env.unwrapped.np_random])
        _ftc_core.estimate_info(SCHEMA, info, self._loc.assessor)
        info["estimator"] = self._loc.estimator_name
        if self._rendering:
            self._est_trail = []
            self._overlay()
        return self.regime.observe(raw, self._obs_view), info

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step the env, run one estimator step on its packet, return the observation."""
        try:
            if self._stages is not None:  # one C call
                raw, reward, terminated, truncated, info = self.env.step_estimated(
                    action, self._stages, self._full
                )
            else:  # a wrapper between or a user's estimator: the env's step, then its
                raw, reward, terminated, truncated, info = self.env.step(action)
                self._loc.step()
                _ftc_core.estimate_info(SCHEMA, info, self._loc.assessor)
        except NonFiniteEstimate as e:
            readings = self.env.unwrapped.sim.readings[0]
            raise type(e)(f"{e} (raw observation {readings!r})", e.robot) from None
        if self._rendering:
            self._overlay()
        # (step_estimated returned the policy features themselves when they are all of it)
        direct_full = self._full and self._stages is not None
        obs = raw if direct_full else self.regime.observe(raw, self._obs_view)
        if terminated or truncated:
            info["localization"] = self.metrics()
        return obs, reward, terminated, truncated, info

    def _overlay(self) -> None:
        """Hand the estimate to the raw env's renderer (only when rendering)."""
        x = self._mean_view
        self._est_trail.append((float(x[0]), float(x[1])))
        self.env.unwrapped.set_render_overlay(estimate=x.copy(), estimate_trail=self._est_trail)

    def metrics(self) -> dict[str, Any]:
        """The episode's localization metrics so far (``info["localization"]``'s dict)."""
        return _ftc_core.localization_info(self._loc.assessor, _ONE, METRIC_NAMES, COUNT_FLAGS, 0)

    @property
    def estimate(self) -> np.ndarray:
        """A copy of the estimator's current state ``[x, y, theta, xdot, ydot, thetadot]``
        (its heading continuous, as integrated; ``info["estimate"]``'s is wrapped)."""
        return self._mean_view.copy()

    @property
    def covariance(self) -> np.ndarray:
        """A copy of the current 6x6 covariance."""
        return self._cov_view.copy()
