"""``LocalizationWrapper``: runs the paper's EKF every control step in front of the raw env."""

from __future__ import annotations

import dataclasses
import json
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ftc_gym.config import EnvConfig, FilterConfig, filter_config_of
from ftc_gym.env import FTCMecanumEnv
from ftc_gym.estimation.localizer import (
    F_ACC,
    F_ERR,
    F_OUT,
    F_P,
    F_X,
    FW_DIM,
    OBS_DIM,
    OBS_NAMES,
    OUT_DIM,
    FilterModel,
    localize_reset,
    localize_step,
    observation_bounds,
)
from ftc_gym.estimation.metrics import ACC_DIM, summarize
from ftc_gym.estimation.modes import MODES, mode_id
from ftc_gym.state import wrap_angle

__all__ = ["LocalizationWrapper", "OBSERVATION_MODES", "observation_space"]

#: Observation modes of the wrapper (``"raw"`` means: no wrapper).
OBSERVATION_MODES = ("estimate", "truth")


def observation_space(config: EnvConfig) -> spaces.Box:
    """The ``(16,)`` float32 space of :data:`~ftc_gym.estimation.localizer.OBS_NAMES`:
    finite bounds, where the observation saturates (:func:`observation_bounds`)."""
    lo, hi = observation_bounds(config)
    # float32 rounding must not push an in-range float64 value outside the box
    low = np.nextafter(lo.astype(np.float32), np.float32(-np.inf))
    high = np.nextafter(hi.astype(np.float32), np.float32(np.inf))
    low[14], high[14] = 0.0, 1.0
    low[15] = 0.0
    return spaces.Box(low, high, dtype=np.float32)


class LocalizationWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Run the paper's EKF (eq. 15-18, 27, 33) on the raw env's sensor packets.

    Every control step the filter predicts with the applied wheel speeds
    (``info["wheel_speeds"]``) and updates with the encoders, and with the camera when it
    reported an image, as the localization mode says (:mod:`ftc_gym.estimation.modes`).

    Observation (``(16,)`` float32, :data:`OBS_NAMES`): the estimated state (heading
    wrapped to (-pi, pi]), the log of P's diagonal, the point ``lookahead`` inches further
    along the path in the body frame (in), the progress along the path (fraction) and the
    distance to the path's end (in) -- all from the estimate only. With
    ``observation="truth"`` the same layout is computed from the true state (an oracle,
    for ablations; the log-variances are still the filter's).

    ``info`` adds ``estimate``, ``covariance_diag``, ``error`` (estimate minus truth,
    heading wrapped), ``nees``, ``nis``, ``camera_fused``, ``rejected_readings``, and on
    the step that ends an episode ``localization`` (:func:`ftc_gym.estimation.metrics.summarize`).

    Args:
        env: an env whose ``unwrapped`` is :class:`~ftc_gym.env.FTCMecanumEnv`.
        localization: one of :data:`~ftc_gym.estimation.modes.MODES`.
        observation: ``"estimate"`` or ``"truth"``.
        filter_config: the filter's noise model (default: the paper's).
    """

    def __init__(
        self,
        env: gym.Env,
        localization: str = "model+odometry+camera",
        observation: str = "estimate",
        filter_config: FilterConfig | dict[str, Any] | None = None,
    ) -> None:
        fc = filter_config_of(filter_config)
        # recorded as JSON data (None for the default), so that a spec's JSON recreates
        # this wrapper with equal arguments
        recorded = None if fc == FilterConfig() else json.loads(json.dumps(dataclasses.asdict(fc)))
        gym.utils.RecordConstructorArgs.__init__(
            self, localization=localization, observation=observation, filter_config=recorded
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
        self.localization = localization
        self.observation = observation
        self.filter_config = fc
        self.filter_model = FilterModel.from_config(base.config, fc, localization,
                                                    observation == "truth")  # fmt: skip
        self.observation_space = observation_space(base.config)
        self.obs_names = OBS_NAMES
        self._fw = np.zeros((1, FW_DIM))
        self._obs = np.zeros((1, OBS_DIM))
        self._cam = np.full(1, -1, dtype=np.int64)
        self._bind_views()
        self._packed = self.filter_model.packed
        self._rendering = base.render_mode is not None
        self._est_trail: list[tuple[float, float]] = []

    _VIEWS = ("_row", "_x_view", "_err_view", "_out_view", "_acc_view", "_obs_view")

    def _bind_views(self) -> None:
        row = self._fw[0]
        self._row = row
        self._x_view = row[F_X : F_X + 6]
        self._err_view = row[F_ERR : F_ERR + 6]
        self._out_view = row[F_OUT : F_OUT + OUT_DIM]
        self._acc_view = row[F_ACC : F_ACC + ACC_DIM]
        self._obs_view = self._obs[0]

    def __getstate__(self) -> dict[str, Any]:
        """Pickling and ``copy.deepcopy``: the views are rebuilt on the copy's arrays."""
        return {k: v for k, v in self.__dict__.items() if k not in self._VIEWS}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._bind_views()

    @property
    def modes(self) -> tuple[str, ...]:
        """The localization modes this wrapper accepts."""
        return MODES

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the env, start the filter at the true start state, clear the metrics."""
        _, info = self.env.reset(seed=seed, options=options)
        base = self.env.unwrapped
        # the continuous truth (info's heading is wrapped), exactly as the vector env
        localize_reset(self._fw, 0, base._state_view, self._packed, self._obs, info["progress"])
        self._add_info(info)
        if self._rendering:
            self._est_trail = []
            self._overlay()
        return self._obs_view.astype(np.float32), info

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step the env, run one filter step, return the filter's observation."""
        raw, reward, terminated, truncated, info = self.env.step(action)
        self._cam[0] = info["camera_image"]
        bad = localize_step(self._fw, info["wheel_speeds"], raw, self._cam,
                            self.env.unwrapped._state_view, self._packed, self._obs)  # fmt: skip
        if bad >= 0:
            raise RuntimeError(
                f"the EKF estimate became non-finite: {self._x_view!r} (raw packet {raw!r})"
            )
        self._add_info(info)
        if self._rendering:
            self._overlay()
        if terminated or truncated:
            info["localization"] = self.metrics()
        return self._obs_view.astype(np.float32), reward, terminated, truncated, info

    def _add_info(self, info: dict[str, Any]) -> None:
        # one fresh copy of the kernel's summary block; the info arrays are views of it
        out = self._out_view.copy()
        out[2] = wrap_angle(out[2])  # info headings wrapped (the filter's own is continuous)
        nees, nis, fused, rejected = out[18:22].tolist()
        info["estimate"] = out[0:6]
        info["covariance_diag"] = out[6:12]
        info["error"] = out[12:18]
        info["nees"] = nees
        info["nis"] = nis
        info["camera_fused"] = fused > 0.0
        info["rejected_readings"] = int(rejected)

    def _overlay(self) -> None:
        """Hand the estimate to the raw env's renderer (only when rendering)."""
        x = self._x_view
        self._est_trail.append((float(x[0]), float(x[1])))
        self.env.unwrapped.set_render_overlay(estimate=x.copy(), estimate_trail=self._est_trail)

    def metrics(self) -> dict[str, Any]:
        """The episode's localization metrics so far (``info["localization"]``'s dict)."""
        return summarize(self._acc_view, self._err_view)

    @property
    def estimate(self) -> np.ndarray:
        """A copy of the filter's current state ``[x, y, theta, xdot, ydot, thetadot]``
        (its heading continuous, as integrated; ``info["estimate"]``'s is wrapped)."""
        return self._x_view.copy()

    @property
    def covariance(self) -> np.ndarray:
        """A copy of the current 6x6 covariance P."""
        return self._row[F_P : F_P + 36].reshape(6, 6).copy()
