"""The estimator seam: what turns the simulator's packets into a mean and a covariance.

An :class:`Estimator` is batched over N robots. The envs (the single env through
:class:`~ftc_gym.estimation.wrapper.LocalizationWrapper` at N = 1, the vector env at N)
call it the same way every control step::

    estimator.reset(rows, mean0, cov0)   # robots `rows` start an episode
    estimator.step(packets)              # one control step's packets, (N,) PACKET_DTYPE
    estimator.mean, estimator.covariance # (N, 6) and (N, 6, 6), read right after

The packet (:data:`ftc_gym.core.PACKET_DTYPE`) is the estimator's only input: ``time``
(s), ``wheels`` (the applied wheel speeds, rad/s), ``encoders`` (E_L, E_R, E_a in in/s,
eq. 30-32), ``camera`` (a pose fix x, y in, theta rad), ``camera_valid`` (1 when the fix
is a reading), ``image`` (the image seen, -1 for none) and ``camera_time`` (s, the fix's
capture time). An estimator never sees the truth, the path or the env; scoring (error,
NEES, the episode's RMSE) and the policy features are computed from its mean and
covariance by the env, the same for every estimator.

The state order is ``[x, y, theta, xdot, ydot, thetadot]`` (eq. 19): field-frame position
(in, rad), body-frame velocity (in/s, rad/s). The heading may be continuous (unwrapped);
the envs wrap it where they report it.

The paper's EKF (:class:`ftc_gym.estimation.paper_ekf.PaperEKF`) runs in C behind this
protocol. A filter of your own in plain numpy plugs into the same places
(``examples/numpy_estimator.py``; the README's "Adding an estimator").
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from ftc_gym.config import EnvConfig

__all__ = ["Estimator", "EstimatorFactory", "check_estimator", "NonFiniteEstimate"]


@runtime_checkable
class Estimator(Protocol):
    """A state estimator for N robots (see the module docstring for the call order).

    Optional attributes the envs read when present (``(N,)`` arrays, for scoring and
    ``info``): ``nis`` (the normalised innovation squared of the last update, 0 without
    one), ``rows`` (the measurement rows it used), ``fused`` (1 when the last step used a
    camera fix), ``rejected`` (readings dropped as non-finite).
    """

    #: N, the robots this estimator tracks
    num_robots: int

    def reset(self, rows: np.ndarray, mean0: np.ndarray, cov0: np.ndarray) -> None:
        """Start robots ``rows`` (int64 indices, ``(k,)``) at ``mean0`` (``(k, 6)``) with
        covariance ``cov0`` (``(k, 6, 6)``); the other robots are untouched."""
        ...

    def step(self, packets: np.ndarray) -> None:
        """One control step of all N robots from ``packets`` (``(N,)``,
        :data:`ftc_gym.core.PACKET_DTYPE`): predict, then update with what they carry."""
        ...

    @property
    def mean(self) -> np.ndarray:
        """``(N, 6)``: the estimates (a view or a copy, read right after :meth:`step`)."""
        ...

    @property
    def covariance(self) -> np.ndarray:
        """``(N, 6, 6)``: their covariances (units of the state's, squared)."""
        ...


#: Builds an estimator for a world and a number of robots: ``factory(config, n)``. What
#: ``gymnasium.make(..., estimator=...)`` and the vector env take besides an instance.
EstimatorFactory = Callable[["EnvConfig", int], Estimator]


class NonFiniteEstimate(RuntimeError):
    """An estimator's mean or covariance became NaN or infinite (``robot``: the first)."""

    def __init__(self, message: str, robot: int) -> None:
        super().__init__(message)
        self.robot = robot


def check_estimator(estimator: Any, config: EnvConfig, n: int, where: str) -> Estimator:
    """``estimator`` (an :class:`Estimator` for ``n`` robots, or a factory
    ``(config, n) -> Estimator``) as a checked instance; ``ValueError`` naming ``where``
    otherwise."""
    est = estimator
    if not isinstance(est, Estimator) and callable(est):
        est = est(config, n)
    if not isinstance(est, Estimator):
        raise ValueError(
            f"{where}: estimator must implement ftc_gym.estimation.Estimator (num_robots, "
            f"reset, step, mean, covariance) or be a factory (config, n) -> Estimator, "
            f"got {estimator!r}"
        )
    if est.num_robots != n:
        robots = {k: f"{k} robot" + "s" * (k != 1) for k in (est.num_robots, n)}
        raise ValueError(
            f"{where}: the estimator tracks {robots[est.num_robots]}, this env "
            f"needs {robots[n]} (estimator.num_robots must be {n})"
        )
    return est
