"""The observation regimes of ``FTCMecanum-v0``: exactly what the policy sees.

``gymnasium.make("FTCMecanum-v0", observation=NAME)`` and the vector env
(``gymnasium.make_vec(..., observation=NAME)``) take one of :data:`OBSERVATIONS`. What
each regime holds (entries, units, shapes, what it is computed from) is the table of
README.md's environment card ("The environment card: FTCMecanum-v0", observation space),
written once there. Here, how they are built: each selects columns of two arrays the core
writes every control step (no regime has code of its own in C):

- the packet's readings (:data:`ftc_gym.observations.RAW_OBS_NAMES`, float32, written by the
  simulator), and
- the policy features of an estimator's mean and covariance (:data:`ftc_gym.observations.OBS_NAMES`,
  float64, written by :class:`ftc_gym.estimation.localization.Localization`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from ftc_gym.config import EnvConfig
from ftc_gym.observations import OBS_NAMES, RAW_OBS_NAMES, observation_bounds, sensor_limits

__all__ = [
    "Regime",
    "REGIMES",
    "OBSERVATIONS",
    "TASK_FEATURE_NAMES",
    "feature_space",
    "raw_space",
]

#: The task features: the columns of :data:`OBS_NAMES` that depend on the path. The point
#: ``FilterConfig.lookahead`` (12 in) further along the path in the body frame of the
#: estimated pose (in, in), the progress along the path (fraction, 0..1) and the distance
#: to the path's end (in).
TASK_FEATURE_NAMES = (
    "lookahead_x_body",
    "lookahead_y_body",
    "progress_fraction",
    "distance_to_goal",
)
_POSE = tuple(range(6))  # x, y, theta, xdot, ydot, thetadot
_TASK = tuple(OBS_NAMES.index(n) for n in TASK_FEATURE_NAMES)
_ALL = tuple(range(len(OBS_NAMES)))


def _f32_box(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """float32 bounds one float32 step outside ``lo``/``hi``: float32 rounding must not
    push an in-range float64 value outside the box."""
    low = np.nextafter(lo.astype(np.float32), np.float32(-np.inf))
    high = np.nextafter(hi.astype(np.float32), np.float32(np.inf))
    return low, high


def feature_space(config: EnvConfig) -> spaces.Box:
    """The ``(16,)`` float32 space of the policy features (:data:`OBS_NAMES`): finite
    bounds where they saturate (:func:`~ftc_gym.observations.observation_bounds`)."""
    low, high = _f32_box(*observation_bounds(config))
    low[14], high[14] = 0.0, 1.0  # progress_fraction
    low[15] = 0.0  # distance_to_goal
    return spaces.Box(low, high, dtype=np.float32)


def raw_space(config: EnvConfig) -> spaces.Box:
    """The ``(7,)`` float32 space of the readings (:data:`RAW_OBS_NAMES`): the sensors'
    saturation limits (:func:`~ftc_gym.observations.sensor_limits`); ``camera_valid`` in
    {0, 1}."""
    low, high = _f32_box(*sensor_limits(config))
    low[-1], high[-1] = 0.0, 1.0
    return spaces.Box(low, high, dtype=np.float32)


@dataclass(frozen=True)
class Regime:
    """One observation regime: the readings (``readings``) and/or the columns
    ``columns`` of the policy features (:data:`OBS_NAMES`), in that order.

    ``estimator``: whether an estimator runs (all but ``raw``); ``mode``: the localization
    mode its features come from when the regime fixes it (``raw_features``:
    ``"model+odometry"``), None for the env's ``localization`` argument; ``truth``: the
    features of the true state (the oracle).
    """

    name: str
    readings: bool
    columns: tuple[int, ...]
    estimator: bool
    mode: str | None = None
    truth: bool = False

    @property
    def names(self) -> tuple[str, ...]:
        """The name of each entry of the observation (``obs_names``)."""
        raw = RAW_OBS_NAMES if self.readings else ()
        return (*raw, *(OBS_NAMES[j] for j in self.columns))

    @property
    def dim(self) -> int:
        """The observation's length."""
        return len(self.names)

    def localization(self, requested: str) -> str:
        """The mode of the estimator behind the features, given the env's
        ``localization`` argument (``requested``)."""
        return requested if self.mode is None else self.mode

    def space(self, config: EnvConfig) -> spaces.Box:
        """The observation's float32 space in the world ``config``: the readings' and the
        features' bounds, selected the same way the observation is."""
        lows, highs = [], []
        if self.readings:
            r = raw_space(config)
            lows.append(r.low)
            highs.append(r.high)
        if self.columns:
            f = feature_space(config)
            cols = list(self.columns)
            lows.append(f.low[cols])
            highs.append(f.high[cols])
        return spaces.Box(np.concatenate(lows), np.concatenate(highs), dtype=np.float32)

    def __post_init__(self) -> None:
        # what observe() needs, made once (it runs every step)
        object.__setattr__(self, "_index", np.asarray(self.columns, dtype=np.intp))
        object.__setattr__(self, "_all", self.columns == _ALL)
        object.__setattr__(self, "_n_raw", len(RAW_OBS_NAMES) if self.readings else 0)
        object.__setattr__(self, "_dim", self._n_raw + len(self.columns))

    def observe(self, readings: np.ndarray | None, features: np.ndarray | None) -> np.ndarray:
        """The observation (a new float32 array) from ``readings`` (``(..., 7)`` float32)
        and ``features`` (``(..., 16)`` float64): one robot's or a batch's."""
        if not self.readings:
            assert features is not None
            if self._all:
                return features.astype(np.float32)
            return self._select(features).astype(np.float32)
        assert readings is not None
        if not self.columns:
            return np.array(readings, dtype=np.float32)  # a copy
        assert features is not None
        k = self._n_raw
        if features.ndim == 1:  # (plain indexing: ~0.5 us faster than with an Ellipsis)
            out = np.empty(self._dim, dtype=np.float32)
            out[:k] = readings
            out[k:] = features[self._index]
            return out
        out = np.empty((*features.shape[:-1], self._dim), dtype=np.float32)
        out[..., :k] = readings
        out[..., k:] = features[..., self._index]
        return out

    def _select(self, features: np.ndarray) -> np.ndarray:
        """The regime's columns of ``features`` (``(16,)`` or ``(..., 16)``), a new array."""
        if features.ndim == 1:
            return features[self._index]
        return features[..., self._index]


#: The regimes, by name (the ``observation=`` values), in the order of the env card.
REGIMES: dict[str, Regime] = {
    "estimate": Regime("estimate", False, _ALL, True),
    "estimate_no_var": Regime("estimate_no_var", False, _POSE + _TASK, True),
    "truth": Regime("truth", False, _ALL, True, truth=True),
    "raw": Regime("raw", True, (), False),
    "raw_features": Regime("raw_features", True, _TASK, True, mode="model+odometry"),
}
#: The accepted ``observation=`` values.
OBSERVATIONS = tuple(REGIMES)


def regime_of(observation: str) -> Regime:
    """The :class:`Regime` named ``observation``, else ``ValueError`` listing them."""
    try:
        return REGIMES[observation]
    except (KeyError, TypeError):
        raise ValueError(
            f"observation must be one of {OBSERVATIONS}, got {observation!r}"
        ) from None
