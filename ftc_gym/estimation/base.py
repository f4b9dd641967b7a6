"""The estimator seam: what turns the simulator's packets into a mean and a covariance.

An :class:`Estimator` is batched over N robots. The envs (the single env through
:class:`~ftc_gym.estimation.wrapper.LocalizationWrapper` at N = 1, the vector env at N)
call it the same way every control step::

    estimator.reset(rows, mean0, cov0)   # robots `rows` start an episode (at the truth,
                                         # or at reset(options={"estimator_start": m}))
    estimator.step(packets)              # one control step's packets, (N,) PACKET_DTYPE
    estimator.mean, estimator.covariance # (N, 6) and (N, 6, 6), read right after

The packet (:data:`ftc_gym.core.PACKET_DTYPE`) is the estimator's only input: ``time``
(s), ``wheels`` (the applied wheel speeds, rad/s), ``encoders`` (E_L, E_R, E_a in in/s,
eq. 30-32), ``camera`` (a pose fix x, y in, theta rad), ``camera_valid`` (1 when the fix
is a reading), ``image`` (the image seen, -1 for none) and ``camera_time`` (s, the fix's
capture time). The packets of a step are read at the step's end: the wheels applied
during it, the encoders and the camera at its last millisecond (the step order:
:mod:`ftc_gym.core`). The reset's packet is not passed to :meth:`Estimator.step`: the
first step's are those after the first control step. A user's estimator gets a
read-only view (the simulator's own array with the paper's EKF). An estimator never sees
the truth, the path or the env; scoring (error, NEES, the episode's RMSE) and the policy
features are computed from its mean and covariance by the env, the same for every
estimator.

The state order is ``[x, y, theta, xdot, ydot, thetadot]`` (eq. 19): field-frame position
(in, rad), body-frame velocity (in/s, rad/s). The heading may be continuous (unwrapped);
the envs wrap it where they report it. Wrap a heading difference (an innovation) with
:func:`ftc_gym.estimation.wrap_angle_array` (to (-pi, pi], rad; ``wrap_angle`` for one).

The paper's EKF (:class:`ftc_gym.estimation.paper_ekf.PaperEKF`) runs in C behind this
protocol. A filter of your own in plain numpy plugs into the same places
(``examples/numpy_estimator.py``; docs/estimators.md, "Adding an estimator").
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from ftc_gym.config import FilterConfig

if TYPE_CHECKING:
    from ftc_gym.config import EnvConfig

__all__ = [
    "Estimator",
    "EstimatorFactory",
    "check_estimator",
    "NonFiniteEstimate",
    "DegenerateEstimate",
]


@runtime_checkable
class Estimator(Protocol):
    """A state estimator for N robots (see the module docstring for the call order).

    Optional attributes the envs read right after :meth:`step` when present, each an
    ``(N,)`` array of numbers (any shape of N entries is flattened):

    - ``nis`` (float, finite, >= 0): the normalised innovation squared of the last
      update (0 without one); summed into the episode's NIS over the steps with
      ``rows > 0``; ``info["nis"]``.
    - ``rows`` (int in [0, 6]): the measurement rows the last update used (the NIS's
      degrees of freedom).
    - ``fused`` (int, 0 or 1): 1 when the last step used a camera fix;
      ``info["camera_fused"]`` and the episode's ``camera_fixes``.
    - ``rejected`` (int >= 0): readings dropped (e.g. as non-finite);
      ``info["rejected_readings"]``.

    Absent attributes read as 0. A wrong shape or a non-numeric value raises
    ``ValueError`` naming the attribute; a value out of its range raises
    :class:`DegenerateEstimate` naming it and the robot.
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


#: Builds an estimator for a world and a number of robots: ``factory(config, n)``, or
#: ``factory(config, n, filter_config=fc)`` when it accepts a ``filter_config`` keyword
#: (a parameter of that name, or ``**kwargs``; see :func:`check_estimator`). What
#: ``gymnasium.make(..., estimator=...)`` and the vector env take besides an instance.
EstimatorFactory = Callable[..., Estimator]


class NonFiniteEstimate(RuntimeError):
    """An estimator's mean or covariance became NaN or infinite (``robot``: the first)."""

    def __init__(self, message: str, robot: int) -> None:
        super().__init__(message)
        self.robot = robot


class DegenerateEstimate(NonFiniteEstimate):
    """An estimator's output is finite but unusable: a covariance diagonal <= 0, a mean
    beyond :data:`ftc_gym.env.STATE_LIMITS`, a NaN or negative ``nis``, an
    optional count out of range (``robot``: the first). Caught where a NaN estimate is."""


def _takes_filter_config(factory: Callable[..., Any]) -> bool:
    """Whether ``factory`` accepts a ``filter_config`` keyword."""
    try:
        params = inspect.signature(factory).parameters.values()
    except (TypeError, ValueError):  # no signature (some builtins): the two arguments
        return False
    return any(
        (p.name == "filter_config" and p.kind is not p.POSITIONAL_ONLY) or p.kind is p.VAR_KEYWORD
        for p in params
    )


def check_estimator(
    estimator: Any,
    config: EnvConfig,
    n: int,
    where: str,
    filter_config: FilterConfig | None = None,
) -> Estimator:
    """``estimator`` (an :class:`Estimator` for ``n`` robots, or a factory) as a checked
    instance; ``ValueError`` naming ``where`` otherwise.

    A factory is called ``factory(config, n, filter_config=filter_config)`` when it
    accepts a ``filter_config`` keyword (a parameter of that name or ``**kwargs``), else
    ``factory(config, n)``: ``config`` the world's :class:`~ftc_gym.config.EnvConfig`,
    ``n`` the number of robots, ``filter_config`` the env's
    :class:`~ftc_gym.config.FilterConfig` (the ``filter_config=`` given to the env, or the
    paper's defaults)."""
    est = estimator
    if not isinstance(est, Estimator) and callable(est):
        if _takes_filter_config(est):
            est = est(config, n, filter_config=filter_config or FilterConfig())
        else:
            est = est(config, n)
    if not isinstance(est, Estimator):
        raise ValueError(
            f"{where}: estimator must implement ftc_gym.estimation.Estimator (num_robots, "
            f"reset, step, mean, covariance) or be a factory (config, n[, filter_config=]) "
            f"-> Estimator, got {estimator!r}"
        )
    if est.num_robots != n:
        robots = {k: f"{k} robot" + "s" * (k != 1) for k in (est.num_robots, n)}
        raise ValueError(
            f"{where}: the estimator tracks {robots[est.num_robots]}, this env "
            f"needs {robots[n]} (estimator.num_robots must be {n})"
        )
    return est
