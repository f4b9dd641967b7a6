"""``FTCMecanumVectorEnv``: N robots per step through the C core.

``gymnasium.make_vec("FTCMecanum-v0", num_envs=N, vectorization_mode="vector_entry_point")``.
The physics, sensors and path tracking are one C call per control step
(:class:`ftc_gym.core.CoreSimulator`), the estimator one more (the paper's EKF,
:class:`ftc_gym.estimation.paper_ekf.PaperEKF`, or your own
:class:`~ftc_gym.estimation.base.Estimator`), scoring and the policy features a third
(:class:`ftc_gym.estimation.localization.Localization`): the same calls the single env
makes at N = 1. The noise of sub-env ``i`` comes from its own generator exactly as a
single env seeded with the same seed draws it, so sub-env ``i`` seeded ``s + i`` equals
``gymnasium.make("FTCMecanum-v0")`` reset with seed ``s + i``, step for step, through
resets.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ftc_gym import _ftc_core
from ftc_gym.config import EnvConfig, FilterConfig, filter_config_of, make_config
from ftc_gym.core import CoreSimulator
from ftc_gym.env import (
    FTCMecanumEnv,
    ResetNeeded,
    check_seed,
    parse_reset_options,
    randomization_info,
    start_episode,
    start_state,
)
from ftc_gym.estimation.base import Estimator, EstimatorFactory, NonFiniteEstimate
from ftc_gym.estimation.localization import Localization
from ftc_gym.estimation.metrics import COUNT_METRICS, METRIC_NAMES
from ftc_gym.estimation.modes import mode_id
from ftc_gym.regimes import regime_of
from ftc_gym.registration import OBSERVATIONS, episode_settings
from ftc_gym.state import STATE_DIM

__all__ = ["FTCMecanumVectorEnv"]

_AUTORESET_MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP, AutoresetMode.DISABLED)


class FTCMecanumVectorEnv(VectorEnv):
    """N ``FTCMecanum-v0`` robots stepped together (see :class:`ftc_gym.env.FTCMecanumEnv`
    for the task, and :class:`~ftc_gym.estimation.wrapper.LocalizationWrapper` for the
    estimate observation).

    Args:
        num_envs: number of robots N (>= 1).
        config: the world (:class:`~ftc_gym.config.EnvConfig`); keyword ``overrides`` as
            in ``gymnasium.make``.
        observation: the regime (:mod:`ftc_gym.regimes`): ``"estimate"`` (default),
            ``"estimate_no_var"``, ``"truth"``, ``"raw"`` or ``"raw_features"``; each
            sub-env's observation equals the single env's.
        localization: the filter's mode (:data:`ftc_gym.estimation.modes.MODES`;
            ``raw_features`` fixes it to ``"model+odometry"``).
        filter_config: the filter's noise model.
        autoreset_mode: Gymnasium 1.x autoreset: ``NEXT_STEP`` (default: a sub-env that
            ended is reset by the next ``step``, whose action for it is ignored, returning
            its first observation with reward 0), ``SAME_STEP`` (reset within the ending
            step; the final observation and info are in ``info["final_obs"]`` and
            ``info["final_info"]``) or ``DISABLED`` (reset with
            ``reset(options={"reset_mask": mask})``).
        threads: spread the robots over OpenMP threads, one per available core, for
            batches of 256 robots or more (opt-in; the results are identical to one
            thread's, robot for robot). On a loaded machine threads can be slower: each
            step waits for the thread that lost its core.
        policy_period: hold each action for this long (s, a whole multiple of the control
            period) while the EKF runs every control step, as ``gymnasium.make``'s
            ``policy_period`` (:class:`ftc_gym.wrappers.PolicyPeriod`): rewards and reward
            terms are summed over the held steps, a sub-env whose episode ends inside the
            period takes no further steps.
        max_episode_steps: the episode's length in (policy) steps, as ``gymnasium.make``'s
            (sets ``Timing.episode_time``).
        estimator: the estimator behind the observation: an
            :class:`~ftc_gym.estimation.base.Estimator` for ``num_envs`` robots or a factory
            ``(config, n) -> Estimator`` (default: the paper's EKF in ``localization``
            mode, :class:`~ftc_gym.estimation.paper_ekf.PaperEKF`). It reads the packets
            only; scoring and the policy features come from its mean and covariance.

    ``info`` is batched the Gymnasium way: every key holds an array over sub-envs with a
    boolean ``"_key"`` mask; ``info["localization"]`` (a dict of arrays, masked by
    ``info["_localization"]``) holds the end-of-episode metrics of the sub-envs that
    ended this step.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        config: EnvConfig | None = None,
        observation: str = "estimate",
        localization: str = "model+odometry+camera",
        filter_config: FilterConfig | dict[str, Any] | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        threads: bool = False,
        render_mode: str | None = None,
        policy_period: float | None = None,
        max_episode_steps: int | None = None,
        estimator: Estimator | EstimatorFactory | None = None,
        **overrides: Any,
    ) -> None:
        if (
            isinstance(num_envs, bool)
            or not isinstance(num_envs, (int, np.integer))
            or (num_envs < 1)
        ):
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        regime = regime_of(observation)
        mode_id(localization)
        try:
            autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(
                f"autoreset_mode must be one of {[m.value for m in _AUTORESET_MODES]}, "
                f"got {autoreset_mode!r}"
            ) from None
        if render_mode is not None:
            raise ValueError("FTCMecanumVectorEnv does not render; use the single env")
        if not isinstance(threads, bool):
            raise ValueError(f"threads must be a bool, got {threads!r}")
        fc = filter_config_of(filter_config)
        self.config, self._repeat = episode_settings(
            make_config(config, **overrides), policy_period, max_episode_steps
        )
        self.policy_period = policy_period
        self.num_envs = int(num_envs)
        self.observation = observation
        self.regime = regime
        #: the mode of the estimator behind the observation
        self.localization = regime.localization(localization)
        self.filter_config = fc
        self.render_mode = None
        self.metadata = {**self.metadata, "autoreset_mode": autoreset_mode}
        self.autoreset_mode = autoreset_mode
        self.threads = threads
        c = self.config
        n = self.num_envs
        self._filter = regime.estimator
        self._sim = CoreSimulator(c, n)
        self.model = self._sim.model
        if estimator is not None and not self._filter:
            raise ValueError(
                f"estimator needs an observation that runs one (one of "
                f"{tuple(o for o in OBSERVATIONS if o != 'raw')}); the raw "
                "observation runs no estimator"
            )
        self._loc = (
            Localization(self._sim, fc, self.localization, regime.truth, estimator)
            if self._filter
            else None
        )
        if self._repeat > 1 and self._loc is not None and not self._loc.native:
            # a sub-env whose episode ends inside a policy period is put back where it
            # stopped (_hold): the core's arrays can be, a Python estimator's state cannot
            raise ValueError(
                "policy_period > control period needs the built-in estimator in "
                "the vector env; with your own estimator, use the single env "
                "(gymnasium.make(..., policy_period=...)) or no policy_period"
            )
        if threads:
            nt = max(1, min(len(os.sched_getaffinity(0)), 256))
            self._sim.threads = nt
            if self._loc is not None:
                self._loc.threads = nt
        #: the estimator behind the observation (None with observation="raw")
        self.estimator = None if self._loc is None else self._loc.estimator
        # the observation is the whole policy feature vector (built in one binding pass)
        self._full = (
            self._loc is not None
            and not regime.readings
            and regime.dim == self._loc.features["obs"].shape[1]
        )
        proto = FTCMecanumEnv(c)  # the single env's spaces, built in one place
        self.single_action_space = proto.action_space
        self.single_observation_space = regime.space(self.config)
        #: the name of each entry of a sub-env's observation
        self.obs_names = regime.names
        self.action_space = batch_space(self.single_action_space, n)
        self.observation_space = batch_space(self.single_observation_space, n)
        self._dt = c.timing.dt
        self._randomized = c.randomization.enabled
        # the paper's EKF, one control step per policy step: the fused step (_step_fused)
        self._fused = self._loc is not None and self._loc.native and self._repeat == 1
        # ... and the NEXT_STEP restarts in one C call when nothing is drawn but the noise
        # streams (no random start, no randomization: start_episode's draws are its own)
        self._fast_restart = not c.random_start and not c.randomization.enabled
        if self._fast_restart:
            self._start, self._start_progress = start_state(c, None)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._seeds: list[int | None] = [None] * n
        self._autoreset = np.zeros(n, dtype=np.bool_)
        self._ready = False

    # -- reset -----------------------------------------------------------------------
    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all sub-envs (or those in ``options["reset_mask"]``).

        ``seed=s`` seeds sub-env i with ``s + i``; a list gives one seed per sub-env.
        ``options={"state": s}``: start states, ``(6,)`` for all or ``(N, 6)``.
        """
        n = self.num_envs
        # everything is validated before any sub-env changes: a reset that raises leaves
        # the vector env exactly as it was
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [check_seed(int(seed) + i) for i in range(n)]
        else:
            try:
                seeds = list(seed)
            except TypeError:
                raise ValueError(
                    f"seed must be None, an int >= 0 or a list of {n}, got {seed!r}"
                ) from None
            if len(seeds) != n:
                raise ValueError(f"seed list must have num_envs={n} entries, got {len(seeds)}")
            seeds = [check_seed(s, f"seed[{i}]") for i, s in enumerate(seeds)]
        opts = dict(options or {})
        mask = opts.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(n, dtype=np.bool_)
        else:
            m = np.asarray(mask)
            if m.shape != (n,) or m.dtype.kind not in "biu":
                raise ValueError(
                    f"options['reset_mask'] must be a boolean array of shape ({n},), got {mask!r}"
                )
            mask = m.astype(np.bool_)
        state, progress = parse_reset_options(self.config, opts, n)
        starts = None
        if state is not None:
            starts = np.zeros((n, STATE_DIM))
            starts[:] = state
        for i in np.flatnonzero(mask):
            st = None if starts is None else starts[i]
            # as gymnasium.Env.reset: seed None keeps the sub-env's generator
            self._reset_one(int(i), seeds[i], seeds[i] is not None, st, progress)
        self._finish_resets(mask)
        self._ready = True
        self._autoreset[mask] = False
        obs = self._observation()
        return obs, self._info(None)

    def _reset_one(
        self,
        i: int,
        seed: int | None,
        seeded: bool,
        state: np.ndarray | None,
        progress: float | None = None,
    ) -> None:
        # exactly as FTCMecanumEnv.reset: a seed (or the first reset) makes a new
        # np_random; the start is drawn from it, then the noise streams' states
        if seeded or self._rngs[i] is None:
            self._rngs[i], self._seeds[i] = seeding.np_random(seed)
        rng = self._rngs[i]
        assert rng is not None
        start_episode(self._sim, i, self.config, rng, state, progress)  # outcome cleared

    def _finish_resets(self, mask: np.ndarray) -> None:
        """Sense and start the filter of the sub-envs just reset (``mask``)."""
        self._sim.reset(mask)
        if self._loc is not None:
            self._loc.reset(mask)

    # -- step ------------------------------------------------------------------------
    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step all sub-envs (autoresetting those that ended, per ``autoreset_mode``)."""
        if not self._ready:
            raise ResetNeeded("call reset() before step()")
        pending = self._autoreset
        next_step = self.autoreset_mode == AutoresetMode.NEXT_STEP
        if self._fused and (next_step or not pending.any()):
            # (a pending sub-env under DISABLED raises, below; SAME_STEP leaves none)
            return self._step_fused(actions, pending if next_step else None)
        any_pending = bool(pending.any())
        disabled = self.autoreset_mode == AutoresetMode.DISABLED
        a = self._actions(actions)
        if next_step and any_pending:
            a[pending] = 0.0
        elif disabled and any_pending:
            raise RuntimeError(
                "sub-envs "
                f"{np.flatnonzero(pending).tolist()} ended: reset them with "
                "reset(options={'reset_mask': mask}) (autoreset_mode=DISABLED)"
            )
        rewards, terms, ends, terminated, truncated = self._advance(a)
        restart = None
        if next_step and any_pending:
            # the sub-envs that ended last step start their next episode now
            restart = pending
            idx = np.flatnonzero(pending)  # few: integer indexing is the cheap kind
            for i in idx.tolist():
                self._reset_one(i, None, False, None)
            self._finish_resets(pending)
            rewards[idx] = 0.0
            terminated[idx] = False
            truncated[idx] = False
            for k in terms:
                terms[k][idx] = 0.0
        if self._repeat > 1:
            rewards, terms, ends, terminated, truncated = self._hold(
                a, restart, rewards, terms, ends, terminated, truncated
            )
        return self._finish_step(rewards, terms, ends, terminated, truncated)

    def _actions(self, actions: Any) -> np.ndarray:
        """``actions`` as a new ``(N, 4)`` C-contiguous float64 array (its ignored rows get
        zeroed), or
        ``ValueError`` saying what is wrong."""
        n = self.num_envs
        try:
            raw = np.asarray(actions)
            if raw.dtype.kind not in "fiu":  # no strings, bools or complex numbers
                raise TypeError
            a = np.array(raw, dtype=np.float64, order="C")
        except (TypeError, ValueError):
            raise ValueError(
                f"actions must be numeric with shape ({n}, 4) (wheel commands in [-1, 1]), "
                f"got {actions!r}"
            ) from None
        if a.shape != (n, 4):
            raise ValueError(f"actions must have shape ({n}, 4), got shape {a.shape}")
        return a

    def _step_fused(
        self, actions: Any, pending: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """:meth:`step` with the paper's EKF and one control step per policy step: the C
        step writes every robot's share of the return as it goes (:class:`Outputs`), the
        NEXT_STEP restarts of ``pending`` sub-envs are one more call that rewrites theirs.
        The same numbers as the general path (``FTCMecanumVectorEnv(..., estimator=...)``
        or a policy period), which the tests hold it to."""
        loc = self._loc
        assert loc is not None
        pipe = loc.pipeline()
        pipe.threads = max(self._sim.threads, loc.threads)
        outs = _ftc_core.Outputs(self.num_envs, self._dt, True, True, True, self._full)
        bad, bad_est, n_pending = pipe.step_actions(actions, pending, outs)
        if bad == -2:  # not a C-contiguous (N, 4) float32/float64 array: convert it
            bad, bad_est, n_pending = pipe.step_actions(self._actions(actions), pending, outs)
            assert bad != -2
        if bad >= 0:
            raise ValueError(
                f"actions must be finite (wheel commands in [-1, 1]); sub-env "
                f"{bad} got {self._sim.actions[bad]!r}"
            )
        if bad_est >= 0:
            e = loc.estimator.non_finite(bad_est, self._sim.packets)
            raise NonFiniteEstimate(f"sub-env {bad_est}: {e}", bad_est)
        if n_pending:
            # the sub-envs that ended last step start their next episode now (their
            # outcome cleared: reward 0, not ended)
            assert pending is not None
            if self._fast_restart:
                pipe.restart(
                    pending,
                    self._rngs,
                    self._start,
                    self._start_progress,
                    loc.initial_variance,
                    outs,
                )
            else:
                idx = np.flatnonzero(pending)
                for i in idx.tolist():
                    self._reset_one(i, None, False, None)
                self._finish_resets(pending)
                outs.fill(self._sim._batch, loc.assessor, idx)
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            return self._finish_step(*outs.outcome(), outs)
        # the common step: the entries of _finish_step, built in one binding call
        info, ended = outs.finish(
            self._randomization(), self._sim._batch, loc.assessor, METRIC_NAMES, _COUNTS
        )
        self._autoreset = ended
        obs = outs.features if self._full else self._observation()
        return obs, outs.rewards, outs.flags[0], outs.flags[1], info

    def _finish_step(
        self,
        rewards: np.ndarray,
        terms: dict[str, np.ndarray],
        ends: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        outs: Any = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """The step's return from its outcome (``outs``: the :class:`Outputs` the fused
        step wrote, else the info and observation are read from the structs now)."""
        n = self.num_envs
        ended = terminated | truncated
        info = self._info(terms, outs)
        if ended.any():
            loc = self._loc
            _ftc_core.end_info(
                info,
                ended,
                ends,
                self._sim._batch,
                None if loc is None else loc.assessor,
                METRIC_NAMES,
                _COUNTS,
            )
        obs = self._observation(outs)
        if self.autoreset_mode == AutoresetMode.SAME_STEP and ended.any():
            final_obs = np.empty(n, dtype=object)  # Gymnasium: an object array of obs
            for i in np.flatnonzero(ended):
                final_obs[i] = obs[i]
            info["final_obs"] = final_obs
            info["_final_obs"] = ended.copy()
            info["final_info"] = _select(info, ended)
            info["_final_info"] = ended.copy()
            for i in np.flatnonzero(ended):
                self._reset_one(int(i), None, False, None)
            self._finish_resets(ended)
            obs = self._observation()
            # as Gymnasium's SAME_STEP: the returned info of a reset sub-env is its reset info
            fresh = self._info(None)
            for k, v in fresh.items():
                # (the reward terms stay the final step's, as the returned rewards)
                if not k.startswith("_") and not isinstance(v, dict):
                    info[k][ended] = v[ended]
                elif k == "randomization":  # the new episode's world
                    for kk, vv in v.items():
                        info[k][kk][ended] = vv[ended]
            self._autoreset[:] = False
        else:
            self._autoreset = ended
        return obs, rewards, terminated, truncated, info

    def _advance(
        self, a: np.ndarray
    ) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray]:
        """One control step of every sub-env: ``(rewards, terms, ends, terminated,
        truncated)`` (``ends``: the outcomes' end codes, :data:`ftc_gym.core.END_NAMES`)."""
        if self._loc is None:
            bad = self._sim.try_step(a)
        else:
            try:
                bad = self._loc.advance(a)  # one C call with the paper's EKF
            except NonFiniteEstimate as e:
                raise NonFiniteEstimate(f"sub-env {e.robot}: {e}", e.robot) from None
        if bad >= 0:
            raise ValueError(
                f"actions must be finite (wheel commands in [-1, 1]); sub-env {bad} got {a[bad]!r}"
            )
        # the outcomes (reward terms, paid-once rules, ends) the C step wrote (task.c)
        return _ftc_core.outcome_arrays(self._sim._batch)

    def _hold(
        self,
        a: np.ndarray,
        restart: np.ndarray | None,
        rewards: np.ndarray,
        terms: dict[str, np.ndarray],
        ends: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
    ) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray]:
        """The remaining ``repeat - 1`` control steps of a policy period, after the first.

        Every kernel step advances all robots, so a sub-env whose episode ended (or that
        just restarted, ``restart``) is saved when it stops and put back afterwards: each
        sub-env ends exactly where a single env under ``PolicyPeriod`` does, with the
        rewards and terms summed in the same order.
        """
        live = ~(terminated | truncated)
        if restart is not None:
            live &= ~restart
        rows = self._state_arrays()
        saved = [r.copy() for r in rows]
        for _ in range(self._repeat - 1):
            if not live.any():
                break
            r2, t2, e2, te2, tr2 = self._advance(a)
            rewards = np.where(live, rewards + r2, rewards)
            for k in terms:
                terms[k] = np.where(live, terms[k] + t2[k], terms[k])
            ends = np.where(live, e2, ends)
            terminated = np.where(live, te2, terminated)
            truncated = np.where(live, tr2, truncated)
            stop = live & (te2 | tr2)
            if stop.any():
                idx = np.flatnonzero(stop)
                for r, sv in zip(rows, saved, strict=True):
                    sv[idx] = r[idx]
                live &= ~stop
        frozen = np.flatnonzero(~live)
        for r, sv in zip(rows, saved, strict=True):
            r[frozen] = sv[frozen]
        return rewards, terms, ends, terminated, truncated

    def _observation(self, outs: Any = None) -> np.ndarray:
        # the regime's columns of the readings (RAW_OBS_NAMES, written by the core) and
        # of the policy features (OBS_NAMES), as the single env selects them
        if self._full:
            if outs is not None:
                return outs.features
            return _ftc_core.features_array(self._loc.assessor)
        feats = None if self._loc is None else self._loc.features["obs"]
        return self.regime.observe(self._sim.readings, feats)

    def _info(self, terms: dict[str, np.ndarray] | None, outs: Any = None) -> dict[str, Any]:
        # the per-robot entries (headings wrapped, as the single env's), in the single
        # env's order: written by the fused step (outs), else in one pass of the binding;
        # terms None: a reset's (the same keys as a step's, all zero)
        loc = self._loc
        if outs is None:
            outs = _ftc_core.Outputs(self.num_envs, self._dt, False, True, loc is not None)
            outs.fill(self._sim._batch, None if loc is None else loc.assessor)
        return outs.info(terms, self._randomization())

    def _randomization(self) -> dict[str, np.ndarray] | None:
        # info["randomization"]: each sub-env's episode's world, when randomized
        return randomization_info(self._sim) if self._randomized else None

    def _state_arrays(self) -> tuple[np.ndarray, ...]:
        """Every per-sub-env array a step changes (``(N,)`` each: the C core's robots,
        packets, tasks, outcomes (with the paid-once flags) and, with a filter, its EKF,
        score and features), for saving and restoring sub-envs (:meth:`_hold`) and tests."""
        sim, loc = self._sim, self._loc
        rows = [sim.robots, sim.packets, sim.tasks, sim.readings, sim.outcomes]
        if loc is not None:
            rows += [loc.ekf, loc.score, loc.features]
        return tuple(rows)

    # -- accessors -------------------------------------------------------------------
    @property
    def states(self) -> np.ndarray:
        """A copy of the N true states ``(N, 6)``."""
        return self._sim.robots["state"].copy()

    @property
    def estimates(self) -> np.ndarray:
        """A copy of the N filter estimates ``(N, 6)``."""
        if self._loc is None:  # observation="raw" runs no filter
            return np.zeros((self.num_envs, STATE_DIM))
        return self._loc.ekf["mean"].copy()

    @property
    def covariances(self) -> np.ndarray:
        """A copy of the N filter covariances ``(N, 6, 6)`` (units of the state's)."""
        if self._loc is None:  # observation="raw" runs no filter
            return np.zeros((self.num_envs, STATE_DIM, STATE_DIM))
        return self._loc.ekf["cov"].copy()

    @property
    def np_random_seeds(self) -> tuple[int | None, ...]:
        """The seed each sub-env's generator was made from (``None``: entropy)."""
        return tuple(self._seeds)


_COUNTS = tuple(name in COUNT_METRICS for name in METRIC_NAMES)  # int64 entries


def _select(info: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
    """A copy of a batched info dict with the mask keys restricted to ``mask``."""
    out: dict[str, Any] = {}
    for k, v in info.items():
        if k.startswith("_"):
            out[k] = np.asarray(v) & mask
        elif isinstance(v, dict):
            out[k] = {kk: np.array(vv, copy=True) for kk, vv in v.items()}
        else:
            out[k] = np.array(v, copy=True)
    return out
