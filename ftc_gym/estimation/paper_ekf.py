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

from ftc_gym.config import EnvConfig, FilterConfig
from ftc_gym.estimation.builtin import CoreEstimator

__all__ = ["PaperEKF"]


class PaperEKF(CoreEstimator):
    """The paper's EKF for ``num_robots`` robots of the world ``config``: the built-in
    estimator ``"ekf"`` (:class:`~ftc_gym.estimation.builtin.CoreEstimator`).

    Args:
        config: the world (its geometry, camera images and control period).
        num_robots: N.
        localization: one of :data:`ftc_gym.estimation.modes.MODES`.
        filter_config: the filter's noise model and options (default: the paper's).
        readings_float32: read the packet's encoder and camera readings rounded to float32
            first, as the envs' float32 raw observation carries them.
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
        super().__init__(
            config,
            num_robots,
            localization,
            filter_config,
            kind="ekf",
            readings_float32=readings_float32,
        )

    def __repr__(self) -> str:
        return f"PaperEKF(num_robots={self.num_robots}, localization={self.localization!r})"
