"""An estimator in front of a :class:`~ftc_gym.core.CoreSimulator`'s N robots, with the
scoring and policy features the envs report: what the wrapper (N = 1) and the vector env
(N) both run, the same calls at any N.

Per control step: ``estimator.step(sim.packets)`` (the estimator sees the packets only),
then one C call (:class:`ftc_gym._ftc_core.Assessor`) that scores the estimate against
the truth (error, NEES, NIS, the episode's accumulators: :mod:`ftc_gym.estimation.metrics`)
and computes the policy observation (:data:`ftc_gym.observations.OBS_NAMES`) from
the estimate (or, for the oracle, the truth). A built-in estimator
(:class:`~ftc_gym.estimation.builtin.CoreEstimator`: the paper's EKF, the UKF, the PF) is
assessed on its own C arrays; any other :class:`~ftc_gym.estimation.base.Estimator` has
its mean and covariance copied into an array of the same layout first.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ftc_gym import _ftc_core
from ftc_gym.config import FilterConfig
from ftc_gym.core import (
    EKF_DTYPE,
    FEATURES_DTYPE,
    SCORE_DTYPE,
    CoreFilterModel,
    CoreSimulator,
    check_threads,
)
from ftc_gym.estimation.base import Estimator, check_estimator
from ftc_gym.estimation.builtin import CoreEstimator, make_estimator
from ftc_gym.estimation.checks import first_fault, read_outputs

__all__ = ["Localization"]


class Localization:
    """``estimator`` (default: the paper's EKF in ``localization`` mode) on ``sim``'s
    robots, scored, with the policy features.

    Args:
        sim: the simulator whose packets the estimator reads and whose truth scoring sees.
        filter_config: the built-in filter's noise model, and the look-ahead of the
            policy features (``FilterConfig.lookahead``, in).
        localization: the built-in filter's mode (:data:`ftc_gym.estimation.modes.MODES`).
        truth_observation: the policy features from the true state (the oracle).
        estimator: a built-in estimator's name (:data:`~ftc_gym.estimation.builtin.ESTIMATORS`:
            ``"ekf"``, ``"ukf"``, ``"pf"``, in ``localization`` mode with
            ``filter_config``), an :class:`~ftc_gym.estimation.base.Estimator` for
            ``sim.n`` robots, or a factory ``(config, n[, filter_config=]) -> Estimator``
            (given ``filter_config`` when it takes that keyword); None: ``"ekf"``.

    ``ekf`` (:data:`~ftc_gym.core.EKF_DTYPE`: ``mean``, ``cov``, ``nis``, ``fused`` ...),
    ``score`` (:data:`~ftc_gym.core.SCORE_DTYPE`) and ``features``
    (:data:`~ftc_gym.core.FEATURES_DTYPE`: ``obs``, ``progress``) are ``(N,)`` arrays.
    """

    def __init__(
        self,
        sim: CoreSimulator,
        filter_config: FilterConfig,
        localization: str = "model+odometry+camera",
        truth_observation: bool = False,
        estimator: Estimator | Any = None,
    ) -> None:
        self.sim = sim
        self.n = sim.n
        self.model = CoreFilterModel.from_config(
            sim.config, filter_config, localization, truth_observation
        )
        if estimator is None or isinstance(estimator, str):
            estimator = make_estimator(
                "ekf" if estimator is None else estimator,
                sim.config,
                self.n,
                localization,
                filter_config,
            )
        self.estimator = check_estimator(estimator, sim.config, self.n, "estimator", filter_config)
        #: the estimator's name: a built-in's (ESTIMATORS), else its class's
        self.estimator_name = estimator_name_of(self.estimator)
        self.native = isinstance(self.estimator, CoreEstimator)
        self.ekf = self.estimator.ekf if self.native else np.zeros(self.n, dtype=EKF_DTYPE)
        self.score = np.zeros(self.n, dtype=SCORE_DTYPE)
        self.features = np.zeros(self.n, dtype=FEATURES_DTYPE)
        self._initial_variance = np.asarray(filter_config.initial_variance, dtype=np.float64)
        self._bind()

    def _bind(self) -> None:
        m = self.model
        self._assess = _ftc_core.Assessor(
            m.feature_params, m.path, self.ekf, self.sim.robots, self.score, self.features
        )
        self._assess.threads = getattr(self, "_threads", 1)

    @property
    def threads(self) -> int:
        """OpenMP threads of scoring and features, and of the paper's EKF (1: none)."""
        return getattr(self, "_threads", 1)

    @threads.setter
    def threads(self, value: int) -> None:
        self._threads = check_threads(value)
        self._assess.threads = self._threads
        if self.native:
            self.estimator.threads = self._threads

    def __getstate__(self) -> dict[str, Any]:
        """Pickling and ``copy.deepcopy`` (with its simulator and estimator): the binding
        is rebuilt on the copy's arrays."""
        return {k: v for k, v in self.__dict__.items() if k not in ("_assess", "_pipe")}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if self.native:  # the copied estimator's array, not the original's
            self.ekf = self.estimator.ekf
        self._bind()

    def attach(self, sim: CoreSimulator) -> None:
        """Read ``sim`` (a copy of the simulator this was built on, same world and N)
        from now on: what a copied env's copied localization does."""
        self.sim = sim
        self._bind()

    def reset(
        self,
        select: np.ndarray | None = None,
        mean0: np.ndarray | None = None,
        cov0: np.ndarray | None = None,
        progress0: np.ndarray | None = None,
        rngs: list[Any] | None = None,
    ) -> None:
        """Start the robots where ``select`` (``(N,)`` bool; all by default): the estimator
        at ``mean0`` (``(N, 6)``; default: the true states) with ``cov0`` (``(N, 6, 6)``;
        default: ``FilterConfig.initial_variance`` on the diagonal), the scores cleared,
        the features' progress at ``progress0`` (``(N,)`` in; default: the task's).
        ``rngs``: the N robots' generators (the envs' ``np_random``), which seed an
        estimator with a ``seed(rows, rngs)`` method (the particle filter's own streams:
        :meth:`~ftc_gym.estimation.builtin.CoreEstimator.seed`) before it starts."""
        seed = getattr(self.estimator, "seed", None)
        if rngs is not None and callable(seed):
            picked = np.arange(self.n) if select is None else np.flatnonzero(select)
            seed(picked, [rngs[i] for i in picked.tolist()])
        if self.native and mean0 is None and cov0 is None and progress0 is None:
            # the defaults with the paper's EKF: one call for the filter and the assessor
            mask = np.ones(self.n, dtype=np.bool_) if select is None else select
            self.pipeline().reset(
                np.ascontiguousarray(mask, dtype=np.bool_), self._initial_variance
            )
            return
        rows = np.arange(self.n) if select is None else np.flatnonzero(select)
        k = rows.shape[0]
        if mean0 is None:
            m0 = self.sim.robots["state"][rows]
        else:
            m0 = np.ascontiguousarray(np.asarray(mean0, dtype=np.float64)[rows])
        if cov0 is None:
            c0 = np.zeros((k, 6, 6))
            c0[:, range(6), range(6)] = self._initial_variance
        else:
            c0 = np.ascontiguousarray(np.asarray(cov0, dtype=np.float64)[rows])
        src = self.sim.tasks["progress"] if progress0 is None else progress0
        p0 = np.ascontiguousarray(np.asarray(src, dtype=np.float64)[rows])
        self.estimator.reset(rows, m0, c0)
        if not self.native:
            self._copy_in(rows, stepped=False)
        self._assess.reset(rows, p0)

    def step(self) -> None:
        """The estimator's step on the simulator's packets, then scoring and features.
        Raises :class:`~ftc_gym.estimation.base.NonFiniteEstimate` naming the first robot
        whose estimate became non-finite, :class:`~ftc_gym.estimation.base.DegenerateEstimate`
        for a finite but unusable output (no NaN goes on silently); a user's estimator
        reads the packets through a read-only view."""
        if self.native:
            try:
                self.estimator.step(self.sim.packets)
            finally:  # the robots whose estimate is finite are scored even so
                self._assess.step()
            return
        # a user's estimator gets a read-only view: it cannot change what the env reports
        packets = self.sim.packets.view()
        packets.flags.writeable = False
        try:
            self.estimator.step(packets)
            self._copy_in(np.arange(self.n), stepped=True)
        finally:
            self._assess.step()

    def advance(
        self,
        actions: Any,
        pending: np.ndarray | None = None,
        outputs: Any = None,
        convert: Any = None,
    ) -> int:
        """The simulator's control step from ``actions`` (``(N, 4)``; anything but a
        C-contiguous float32/float64 array goes through ``convert`` first), the rows where
        ``pending`` (``(N,)`` bool) is set held at 0, then :meth:`step`; each robot's
        share of the return written into ``outputs`` (an :class:`ftc_gym._ftc_core.Outputs`,
        or None). With the paper's EKF one C call for both (each robot simulated, sensed,
        filtered, scored in one pass; one parallel region with threads), else the two
        steps and the outputs filled after. Returns the pending count. Raises
        :class:`~ftc_gym.errors.NonFiniteAction` (then nothing changed) and
        :class:`~ftc_gym.estimation.base.NonFiniteEstimate` as :meth:`step`."""
        if self.native:
            pipe = self.pipeline()
            pipe.threads = max(self.sim.threads, self.threads)
            return pipe.step_actions(actions, pending, outputs, convert)
        count = self.sim.batch.step_actions(actions, pending, outputs, convert)
        self.step()
        if outputs is not None:
            outputs.fill(self.sim.batch, self._assess)
        return count

    @property
    def initial_variance(self) -> np.ndarray:
        """The filter's covariance diagonal at a reset (``(6,)``, the state's units squared;
        ``FilterConfig.initial_variance``)."""
        return self._initial_variance

    @property
    def assessor(self) -> Any:
        """The scoring and features binding (:class:`ftc_gym._ftc_core.Assessor`)."""
        return self._assess

    def pipeline(self) -> Any:
        """The one-call step of the simulator and the paper's EKF
        (:class:`ftc_gym._ftc_core.Pipeline`), bound to the current arrays."""
        sim = self.sim
        flt = self.estimator.binding(sim.packets)
        pipe = getattr(self, "_pipe", None)
        if (
            pipe is None
            or pipe.batch is not sim.batch
            or pipe.flt is not flt
            or pipe.assessor is not self._assess
        ):
            pipe = self._pipe = _ftc_core.Pipeline(sim.batch, flt, self._assess)
        return pipe

    def _copy_in(self, rows: np.ndarray, stepped: bool) -> None:
        """A Python estimator's mean and covariance (and its optional diagnostics) of
        robots ``rows`` into ``ekf``, checked (:mod:`ftc_gym.estimation.checks`): a wrong
        shape or kind raises ``ValueError`` before anything is copied; robots whose values
        fail are marked ``bad`` (not scored), then the first is named."""
        est = self.estimator
        mean, cov, optional = outputs = read_outputs(est, self.n)
        bad, error = first_fault(est, outputs, rows, stepped)
        e = self.ekf
        e["bad"][rows] = bad  # scoring skips these robots
        e["mean"][rows] = mean[rows]
        e["cov"][rows] = cov[rows]
        for name, v in optional.items():
            e[name][rows] = v[rows]
        if error is not None:
            raise error


def estimator_name_of(estimator: Any) -> str:
    """What ``info["estimator"]`` and ``.estimator_name`` say: a built-in's name
    (``kind``), a peer's (``name``), else the estimator's class name."""
    for attr in ("kind", "name"):
        v = getattr(estimator, attr, None)
        if isinstance(v, str) and v:
            return v
    return type(estimator).__name__
