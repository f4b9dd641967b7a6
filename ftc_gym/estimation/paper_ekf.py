"""The paper's Extended Kalman Filter as an :class:`~ftc_gym.estimation.base.Estimator`,
run by the C core (``ftc_gym/_core/ekf.c``) over N robots in one call per control step.

Predict with the packet's applied wheel speeds (eq. 15, 9, 17 with the model of eq. 25,
its Jacobian eq. 27 and Q of eq. 26), update with its encoder readings and camera fix
(eq. 10-12, 16, 18 with H of eq. 33 and R of eq. 32), as the localization mode says
(:mod:`ftc_gym.estimation.modes`: ``model``, ``odometry``, ``model+odometry``,
``model+odometry+camera``). Readable versions of the same equations, in numpy, are in
:mod:`ftc_gym.estimation.ekf` and :mod:`ftc_gym.estimation.models`.
"""

from __future__ import annotations

import numpy as np

from ftc_gym import _ftc_core
from ftc_gym.config import EnvConfig, FilterConfig, filter_config_of
from ftc_gym.core import EKF_DTYPE, PACKET_DTYPE, CoreFilterModel, Threaded

__all__ = ["PaperEKF"]


class PaperEKF(Threaded):
    """The paper's EKF for ``num_robots`` robots of the world ``config``.

    Args:
        config: the world (its geometry, camera images and control period).
        num_robots: N.
        localization: one of :data:`ftc_gym.estimation.modes.MODES`.
        filter_config: the filter's noise model and options (default: the paper's).
        readings_float32: read the packet's encoder and camera readings rounded to float32
            first, as the envs' float32 raw observation carries them (the envs set it, so
            a filter on the observation and one on the packet agree bit for bit).

    ``ekf`` is the ``(N,)`` :data:`~ftc_gym.core.EKF_DTYPE` array the core updates:
    ``mean``, ``cov``, the last ``innovation`` / ``innovation_cov`` (compacted to the
    rows used), ``nis``, ``rows``, ``fused``, ``rejected``, ``bad``.
    """

    def __init__(
        self,
        config: EnvConfig,
        num_robots: int = 1,
        localization: str = "model+odometry+camera",
        filter_config: FilterConfig | dict | None = None,
        *,
        readings_float32: bool = True,
    ) -> None:
        if (
            isinstance(num_robots, bool)
            or not isinstance(num_robots, (int, np.integer))
            or num_robots < 1
        ):
            raise ValueError(f"num_robots must be an int >= 1, got {num_robots!r}")
        self.config = config
        self.num_robots = int(num_robots)
        self.localization = localization
        self.filter_config = filter_config_of(filter_config)
        self.model = CoreFilterModel.from_config(
            config, self.filter_config, localization, False, readings_float32
        )
        self.ekf = np.zeros(self.num_robots, dtype=EKF_DTYPE)
        self._threads = 1
        self._bind(np.zeros(self.num_robots, dtype=PACKET_DTYPE))

    def _bind(self, packets: np.ndarray) -> None:
        m = self.model
        self._filter = _ftc_core.Filter(m.filter_params, m.images, packets, self.ekf)
        self._filter.threads = self._threads
        self._packets = packets

    def _binding(self) -> _ftc_core.Filter:
        return self._filter

    def __getstate__(self) -> dict:
        """Pickling and ``copy.deepcopy``: the binding is rebuilt on the copy's arrays."""
        d = {k: v for k, v in self.__dict__.items() if k != "_filter"}
        return d

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind(self._packets)

    # -- the Estimator protocol ------------------------------------------------------
    def reset(self, rows: np.ndarray, mean0: np.ndarray, cov0: np.ndarray) -> None:
        """Start robots ``rows`` at ``mean0`` (``(k, 6)``) with covariance ``cov0``."""
        # the binding checks the shapes ((k,), (k, 6), (k, 6, 6)) and names a wrong one
        self._filter.reset(
            np.ascontiguousarray(rows, dtype=np.int64),
            np.ascontiguousarray(mean0, dtype=np.float64),
            np.ascontiguousarray(cov0, dtype=np.float64),
        )

    def step(self, packets: np.ndarray) -> None:
        """One filter step of the N robots from ``packets`` (``(N,)`` PACKET_DTYPE).
        Raises :class:`~ftc_gym.estimation.base.NonFiniteEstimate` naming the first robot
        whose estimate became non-finite (its ``ekf["bad"]`` is 1; the others are
        stepped)."""
        self.binding(packets).step()

    def binding(self, packets: np.ndarray) -> _ftc_core.Filter:
        """The C filter of :attr:`ekf` reading ``packets`` (``(N,)`` PACKET_DTYPE):
        :class:`ftc_gym._ftc_core.Filter`, checked once per packets array (the same array
        again costs nothing), for the layers that step it with the simulation."""
        if packets is not self._packets:
            self._bind(packets)
        return self._filter

    @property
    def mean(self) -> np.ndarray:
        """``(N, 6)`` view of the estimates (heading continuous, as integrated)."""
        return self.ekf["mean"]

    @property
    def covariance(self) -> np.ndarray:
        """``(N, 6, 6)`` view of the covariances P."""
        return self.ekf["cov"]

    @property
    def nis(self) -> np.ndarray:
        """``(N,)``: the last update's normalised innovation squared (0 without one)."""
        return self.ekf["nis"]

    def initial_covariance(self, k: int) -> np.ndarray:
        """``(k, 6, 6)``: the filter's start covariance (``FilterConfig.initial_variance``
        on the diagonal), for :meth:`reset`."""
        cov = np.zeros((k, 6, 6))
        cov[:, range(6), range(6)] = self.filter_config.initial_variance
        return cov

    def __repr__(self) -> str:
        return f"PaperEKF(num_robots={self.num_robots}, localization={self.localization!r})"
