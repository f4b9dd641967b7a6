"""The built-in estimators, run by the C core over N robots in one call per control step:
the paper's EKF (``ekf.c``), the unscented Kalman filter (``ukf.c``) and the particle
filter (``pf.c``), each an :class:`~ftc_gym.estimation.base.Estimator`, chosen by name
(:data:`ESTIMATORS`; ``gymnasium.make("FTCMecanum-v0", estimator="ukf")``).

All three use the same f, h, Q and R (the paper's: eq. 25-27, 31-33; ``filter_model.h``)
and the same localization modes (:mod:`ftc_gym.estimation.modes`), with the options of
:class:`~ftc_gym.config.FilterConfig` (``prediction``, ``gate`` and each filter's own
settings). Readable numpy statements of each are in :mod:`ftc_gym.estimation.ekf`,
:mod:`ftc_gym.estimation.ukf` and :mod:`ftc_gym.estimation.pf`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ftc_gym import _ftc_core
from ftc_gym.config import EnvConfig, FilterConfig, filter_config_of
from ftc_gym.core import (
    EKF_DTYPE,
    ESTIMATOR_KINDS,
    HISTORY_DTYPE,
    PACKET_DTYPE,
    PARTICLE_DTYPE,
    PF_STATE_DTYPE,
    CoreFilterModel,
    Threaded,
)
from ftc_gym.estimation.base import NonFiniteEstimate

__all__ = [
    "CoreEstimator",
    "ESTIMATORS",
    "check_estimator_name",
    "make_estimator",
    "stream_words",
]

#: The built-in estimators' names: ``"ekf"`` (the paper's, the default), ``"ukf"``,
#: ``"pf"``.
ESTIMATORS = ESTIMATOR_KINDS


class CoreEstimator(Threaded):
    """A built-in estimator (``kind``, one of :data:`ESTIMATORS`) for ``num_robots``
    robots of the world ``config``.

    Args:
        config: the world (its geometry, camera images and control period).
        num_robots: N.
        localization: one of :data:`ftc_gym.estimation.modes.MODES`.
        filter_config: the filter's noise model and options (default: the paper's).
        kind: the filter, one of :data:`ESTIMATORS`.
        readings_float32: read the packet's encoder and camera readings rounded to float32
            first, as the envs' float32 raw observation carries them (the envs set it, so
            a filter on the observation and one on the packet agree bit for bit).

    ``ekf`` is the ``(N,)`` :data:`~ftc_gym.core.EKF_DTYPE` array the core updates:
    ``mean``, ``cov``, the last ``innovation`` / ``innovation_cov`` (compacted to the
    rows used; the EKF's and UKF's), ``nis``, ``rows``, ``fused``, ``rejected``, ``bad``,
    ``gated``. The particle filter's own arrays are ``particles`` (``(N, particles)``
    :data:`~ftc_gym.core.PARTICLE_DTYPE`) and ``pf`` (``(N,)``
    :data:`~ftc_gym.core.PF_STATE_DTYPE`: its random streams, ESS and resampling count).
    With ``FilterConfig(latency_compensation=True)``, ``history`` (``(N * steps,)``
    :data:`~ftc_gym.core.HISTORY_DTYPE`) holds each robot's ring of past steps, and for
    the particle filter ``history_particles`` (``(N * steps * particles,)``) its
    particles at each (56 bytes per particle per step: 4.3 MB per robot at 512 particles
    and 1.5 s).
    """

    def __init__(
        self,
        config: EnvConfig,
        num_robots: int = 1,
        localization: str = "model+odometry+camera",
        filter_config: FilterConfig | dict | None = None,
        *,
        kind: str = "ekf",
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
        self.kind = kind
        self.filter_config = filter_config_of(filter_config)
        self.model = CoreFilterModel.from_config(
            config, self.filter_config, localization, False, readings_float32, kind
        )
        self.ekf = np.zeros(self.num_robots, dtype=EKF_DTYPE)
        self.particles: np.ndarray | None = None
        self.pf: np.ndarray | None = None
        if kind == "pf":
            m = self.filter_config.particles
            self.particles = np.zeros(self.num_robots * m, dtype=PARTICLE_DTYPE)
            self.pf = np.zeros(self.num_robots, dtype=PF_STATE_DTYPE)
        self.history: np.ndarray | None = None
        self.history_particles: np.ndarray | None = None
        steps = int(self.model.filter_params["history"])
        if steps:
            self.history = np.zeros(self.num_robots * steps, dtype=HISTORY_DTYPE)
            if kind == "pf":
                m = self.filter_config.particles
                self.history_particles = np.zeros(self.num_robots * steps * m, PARTICLE_DTYPE)
        self._threads = 1
        self._bind(np.zeros(self.num_robots, dtype=PACKET_DTYPE))

    def _bind(self, packets: np.ndarray) -> None:
        m = self.model
        self._filter = _ftc_core.Filter(
            m.filter_params,
            m.images,
            packets,
            self.ekf,
            self.particles,
            self.pf,
            self.history,
            self.history_particles,
        )
        self._filter.threads = self._threads
        self._packets = packets

    def _binding(self) -> _ftc_core.Filter:
        return self._filter

    def __getstate__(self) -> dict:
        """Pickling and ``copy.deepcopy``: the binding is rebuilt on the copy's arrays."""
        return {k: v for k, v in self.__dict__.items() if k != "_filter"}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind(self._packets)

    # -- the Estimator protocol ------------------------------------------------------
    def reset(self, rows: np.ndarray, mean0: np.ndarray, cov0: np.ndarray) -> None:
        """Start robots ``rows`` at ``mean0`` (``(k, 6)``) with covariance ``cov0``; the
        particle filter draws its particles from N(mean0, cov0) with its robots' streams
        (:meth:`seed` them first: the envs do, from their generators)."""
        # the binding checks the shapes ((k,), (k, 6), (k, 6, 6)) and names a wrong one
        r = np.ascontiguousarray(rows, dtype=np.int64)
        self._filter.reset(
            r,
            np.ascontiguousarray(mean0, dtype=np.float64),
            np.ascontiguousarray(cov0, dtype=np.float64),
        )
        bad = np.flatnonzero(self.ekf["bad"][r])
        if bad.size:  # the particle filter cannot draw from a covariance that is not PSD
            raise ValueError(
                f"cov0 of robot {int(r[bad[0]])} is not positive semidefinite: the "
                f"{self.kind} cannot start from it"
            )

    def seed(self, rows: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """Seed the random streams of robots ``rows`` from ``rngs`` (one generator each;
        :func:`stream_words`), before their :meth:`reset`. Only the particle filter draws;
        the others ignore it."""
        if self.pf is None:
            return
        for i, rng in zip(np.asarray(rows).tolist(), rngs, strict=True):
            self.pf["rng"][i] = stream_words(rng)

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

    def series(self, packets: np.ndarray) -> np.ndarray:
        """Robot 0's filter over a log (replay; ``num_robots`` 1): one step per row of
        ``packets`` (``(T,)`` PACKET_DTYPE) in one C call, through the same step as
        :meth:`step`. Returns the filter's state after each row (``(T,)``
        :data:`~ftc_gym.core.EKF_DTYPE`); raises
        :class:`~ftc_gym.estimation.base.NonFiniteEstimate` naming the first row whose
        estimate became non-finite."""
        if self.num_robots != 1:
            raise ValueError(f"series replays one robot; this estimator has {self.num_robots}")
        pk = np.ascontiguousarray(packets, dtype=PACKET_DTYPE)
        steps = np.zeros(pk.shape[0], dtype=EKF_DTYPE)
        bad = self._filter.series(pk, steps)
        if bad >= 0:
            raise NonFiniteEstimate(
                f"the {self.kind} estimate became non-finite at row {bad + 1} (t = "
                f"{float(pk['time'][bad])!r} s): {steps['mean'][bad]!r}",
                0,
            )
        return steps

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
        return (
            f"{type(self).__name__}(kind={self.kind!r}, num_robots={self.num_robots}, "
            f"localization={self.localization!r})"
        )


def stream_words(rng: np.random.Generator) -> np.ndarray:
    """Four uint64 words for an estimator's own xoshiro256++ stream, from a child of
    ``rng`` (``Generator.spawn``: ``rng``'s own draws are untouched, so every existing
    seed keeps its episode; a generator without a seed sequence draws them itself)."""
    try:
        child = rng.spawn(1)[0]
    except (TypeError, ValueError, AttributeError):
        child = rng
    return child.integers(0, 2**64, size=4, dtype=np.uint64, endpoint=False)


def check_estimator_name(name: Any) -> str:
    """``name`` when it is one of :data:`ESTIMATORS`, else ``ValueError`` naming them."""
    if not isinstance(name, str) or name not in ESTIMATORS:
        raise ValueError(
            f"estimator must be one of {ESTIMATORS}, an Estimator or a factory, got {name!r}"
        )
    return name


def make_estimator(
    name: str,
    config: EnvConfig,
    n: int,
    localization: str = "model+odometry+camera",
    filter_config: FilterConfig | dict[str, Any] | None = None,
) -> CoreEstimator:
    """The built-in estimator ``name`` (:data:`ESTIMATORS`) for ``n`` robots of ``config``;
    ``ValueError`` naming the accepted names otherwise."""
    check_estimator_name(name)
    if name == "ekf":
        from ftc_gym.estimation.paper_ekf import PaperEKF

        return PaperEKF(config, n, localization, filter_config)
    return CoreEstimator(config, n, localization, filter_config, kind=name)
