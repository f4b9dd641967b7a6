"""``FTCMecanumVectorEnv``: N robots per step through the C core.

``gymnasium.make_vec("FTCMecanum-v0", num_envs=N, vectorization_mode="vector_entry_point")``.
A step is one C call for every robot (``ftc_pipeline_step``: the physics, sensors and path
tracking of :class:`ftc_gym.core.CoreSimulator`, with the paper's EKF
:class:`ftc_gym.estimation.paper_ekf.PaperEKF` its scoring and policy features too), which
writes each robot's share of the return (:mod:`ftc_gym.schema`); your own
:class:`~ftc_gym.estimation.base.Estimator` runs after it, then scoring and features
(:class:`ftc_gym.estimation.localization.Localization`): the stages the single env runs
at N = 1. The noise of sub-env ``i`` comes from its own generator exactly as a single
env seeded with the same seed draws it, so sub-env ``i`` seeded ``s + i`` equals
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
    check_seed,
    parse_reset_options,
    randomization_info,
    start_episode,
    start_state,
)
from ftc_gym.errors import NonFiniteAction, ResetNeeded
from ftc_gym.estimation.base import Estimator, EstimatorFactory, NonFiniteEstimate
from ftc_gym.estimation.checks import parse_estimator_start
from ftc_gym.estimation.localization import Localization
from ftc_gym.estimation.metrics import COUNT_FLAGS, METRIC_NAMES
from ftc_gym.estimation.modes import mode_id
from ftc_gym.regimes import Regime, regime_of
from ftc_gym.registration import OBSERVATIONS, episode_settings
from ftc_gym.schema import SCHEMA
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
            ``(config, n[, filter_config=]) -> Estimator`` (given ``filter_config`` when it
            takes that keyword; default: the paper's EKF in ``localization``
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
        regime, autoreset_mode = _check_arguments(
            num_envs, observation, localization, autoreset_mode, render_mode, threads, estimator
        )
        self.config, self._repeat = episode_settings(
            make_config(config, **overrides), policy_period, max_episode_steps
        )
        self.policy_period = policy_period
        self.num_envs = n = int(num_envs)
        self.observation = observation
        self.regime = regime
        #: the mode of the estimator behind the observation
        self.localization = regime.localization(localization)
        self.filter_config = filter_config_of(filter_config)
        self.render_mode = None
        self.metadata = {**self.metadata, "autoreset_mode": autoreset_mode}
        self.autoreset_mode = autoreset_mode
        self.threads = threads
        c = self.config
        self._sim = CoreSimulator(c, n)
        self.model = self._sim.model
        self._loc = self._localization(estimator)
        if threads:
            nt = max(1, min(len(os.sched_getaffinity(0)), 256))
            self._sim.threads = nt
            if self._loc is not None:
                self._loc.threads = nt
        #: the estimator behind the observation (None with observation="raw")
        self.estimator = None if self._loc is None else self._loc.estimator
        #: its name: a built-in's (``"ekf"``, ``"ukf"``, ``"pf"``), else its class's
        self.estimator_name = None if self._loc is None else self._loc.estimator_name
        # the observation is the whole policy feature vector (built in one binding pass)
        self._full = (
            self._loc is not None
            and not regime.readings
            and regime.dim == self._loc.features["obs"].shape[1]
        )
        self.single_action_space = FTCMecanumEnv(c).action_space  # the single env's
        self.single_observation_space = regime.space(c)
        #: the name of each entry of a sub-env's observation
        self.obs_names = regime.names
        self.action_space = batch_space(self.single_action_space, n)
        self.observation_space = batch_space(self.single_observation_space, n)
        self._dt = c.timing.dt
        self._randomized = c.randomization.enabled
        # the NEXT_STEP restarts in one C call when nothing is drawn but the noise streams
        # (no random start, no randomization: start_episode's draws are its own)
        self._fast_restart = not c.random_start and not c.randomization.enabled
        self._start = start_state(c, None) if self._fast_restart else None
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._seeds: list[int | None] = [None] * n
        self._autoreset = np.zeros(n, dtype=np.bool_)
        self._ready = False

    def _localization(self, estimator: Estimator | EstimatorFactory | None) -> Any:
        """The estimator, scoring and features behind the observation (None for the raw
        observation)."""
        if not self.regime.estimator:
            return None
        loc = Localization(
            self._sim, self.filter_config, self.localization, self.regime.truth, estimator
        )
        if self._repeat > 1 and not loc.native:
            # a sub-env whose episode ends inside a policy period is put back where it
            # stopped (_hold): the core's arrays can be, a Python estimator's state cannot
            raise ValueError(
                "policy_period > control period needs the built-in estimator in "
                "the vector env; with your own estimator, use the single env "
                "(gymnasium.make(..., policy_period=...)) or no policy_period"
            )
        return loc

    # -- reset -----------------------------------------------------------------------
    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all sub-envs (or those in ``options["reset_mask"]``).

        ``seed=s`` seeds sub-env i with ``s + i``; a list gives one seed per sub-env.
        ``options={"state": s}``: start states, ``(6,)`` for all or ``(N, 6)``;
        ``options={"estimator_start": m}``: the estimators' start means instead of the
        true start states (``(6,)`` or ``(N, 6)``, in, rad, in/s, rad/s; ``"truth"``: the
        default), with the configured initial covariance.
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
        mean0 = self._estimator_start(opts.pop("estimator_start", None))
        state, progress = parse_reset_options(self.config, opts, n)
        starts = None
        if state is not None:
            starts = np.zeros((n, STATE_DIM))
            starts[:] = state
        for i in np.flatnonzero(mask):
            st = None if starts is None else starts[i]
            # as gymnasium.Env.reset: seed None keeps the sub-env's generator
            self._reset_one(int(i), seeds[i], seeds[i] is not None, st, progress)
        self._finish_resets(mask, mean0)
        self._ready = True
        self._autoreset[mask] = False
        obs = self._observation()
        info = self._info()
        if self._loc is not None:  # which estimator runs, per sub-env as every entry
            info["estimator"] = np.full(n, self._loc.estimator_name, dtype=object)
            info["_estimator"] = np.ones(n, dtype=np.bool_)
        return obs, info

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

    def _estimator_start(self, value: Any) -> np.ndarray | None:
        """``options["estimator_start"]`` as ``(N, 6)`` means, or None for the truth."""
        mean0 = parse_estimator_start(value, self.num_envs)
        if mean0 is not None and self._loc is None:
            raise ValueError(
                "options['estimator_start'] needs an observation that runs an estimator "
                f"(observation={self.observation!r} runs none)"
            )
        return mean0

    def _finish_resets(self, mask: np.ndarray, mean0: np.ndarray | None = None) -> None:
        """Sense and start the filter of the sub-envs just reset (``mask``), at
        ``mean0`` (``(N, 6)``; None: the truth)."""
        self._sim.reset(mask)
        if self._loc is not None:
            self._loc.reset(mask, mean0, rngs=self._rngs)

    # -- step ------------------------------------------------------------------------
    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step all sub-envs (autoresetting those that ended, per ``autoreset_mode``).

        One sequence whatever the options: the control step of every sub-env, its share of
        the return written by the C step as it goes (:class:`ftc_gym._ftc_core.Outputs`;
        the paper's EKF in the same call, a user's estimator after it); the NEXT_STEP
        restarts of the sub-envs that ended last step (their action ignored); the rest of
        a policy period (:meth:`_hold`); then the return (SAME_STEP: with the resets)."""
        if not self._ready:
            raise ResetNeeded("call reset() before step()")
        pending = self._autoreset
        mode = self.autoreset_mode
        if mode == AutoresetMode.DISABLED and pending.any():
            raise RuntimeError(
                "sub-envs "
                f"{np.flatnonzero(pending).tolist()} ended: reset them with "
                "reset(options={'reset_mask': mask}) (autoreset_mode=DISABLED)"
            )
        outs = self._outputs(outcome=True)
        restart = pending if mode == AutoresetMode.NEXT_STEP else None
        if self._advance(actions, restart, outs):
            # the sub-envs that ended last step start their next episode now (their
            # outcome cleared: reward 0, not ended)
            self._restart(pending, outs)
        else:
            restart = None
        if self._repeat > 1:
            self._hold(restart, outs)
        if mode == AutoresetMode.SAME_STEP:
            return self._same_step(outs)
        loc = self._loc
        info, ended = outs.finish(
            self._randomization(),
            self._sim.batch,
            None if loc is None else loc.assessor,
            METRIC_NAMES,
            COUNT_FLAGS,
        )
        self._autoreset = ended
        rewards, _, _, terminated, truncated = outs.outcome()
        return self._observation(outs), rewards, terminated, truncated, info

    def _outputs(self, outcome: bool) -> Any:
        """New arrays for a step's (``outcome``) or a reset's return."""
        has_estimate = self._loc is not None
        return _ftc_core.Outputs(
            SCHEMA, self.num_envs, self._dt, outcome, True, has_estimate, self._full
        )

    def _advance(self, actions: Any, pending: np.ndarray | None, outs: Any) -> int:
        """One control step of every sub-env (the rows where ``pending`` at 0), written into
        ``outs``: the pending count. The errors name the sub-env."""
        try:
            if self._loc is None:
                return self._sim.batch.step_actions(actions, pending, outs, self._actions)
            return self._loc.advance(actions, pending, outs, self._actions)
        except NonFiniteAction as e:
            raise NonFiniteAction(
                f"actions must be finite (wheel commands in [-1, 1]); sub-env {e.robot} got "
                f"{self._sim.actions[e.robot]!r}",
                e.robot,
            ) from None
        except NonFiniteEstimate as e:
            raise type(e)(f"sub-env {e.robot}: {e}", e.robot) from None

    def _restart(self, select: np.ndarray, outs: Any) -> None:
        """Start the next episode of the sub-envs where ``select``, their entries rewritten
        in ``outs``: one C call when nothing is drawn but the noise streams."""
        loc = self._loc
        if self._fast_restart and loc is not None and loc.native:
            start, progress = self._start
            pipe = loc.pipeline()
            seed = getattr(loc.estimator, "seed", None)
            if seed is not None:
                rows = np.flatnonzero(select)
                seed(rows, [self._rngs[i] for i in rows.tolist()])
            pipe.restart(select, self._rngs, start, progress, loc.initial_variance, outs)
            return
        idx = np.flatnonzero(select)  # few: integer indexing is the cheap kind
        for i in idx.tolist():
            self._reset_one(i, None, False, None)
        self._finish_resets(select)
        outs.fill(self._sim.batch, None if loc is None else loc.assessor, idx)

    def _actions(self, actions: Any) -> np.ndarray:
        """``actions`` as a new ``(N, 4)`` C-contiguous float64 array, or ``ValueError``
        saying what is wrong."""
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

    def _same_step(
        self, outs: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """The SAME_STEP return: the sub-envs that ended are reset within the step; their
        final observation and info go to ``info["final_obs"]`` / ``info["final_info"]``."""
        rewards, terms, ends, terminated, truncated = outs.outcome()
        ended = terminated | truncated
        info = outs.info(self._randomization())
        obs = self._observation(outs)
        if not ended.any():
            return obs, rewards, terminated, truncated, info
        loc = self._loc
        assessor = None if loc is None else loc.assessor
        _ftc_core.end_info(
            info, ended, ends, self._sim.batch, assessor, METRIC_NAMES, COUNT_FLAGS, SCHEMA
        )
        final_obs = np.empty(self.num_envs, dtype=object)  # Gymnasium: an object array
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
        for k, v in self._info().items():
            # (the reward terms stay the final step's, as the returned rewards)
            if not k.startswith("_") and not isinstance(v, dict):
                info[k][ended] = v[ended]
            elif k == "randomization":  # the new episode's world
                for kk, vv in v.items():
                    info[k][kk][ended] = vv[ended]
        self._autoreset[:] = False
        return obs, rewards, terminated, truncated, info

    def _hold(self, restart: np.ndarray | None, outs: Any) -> None:
        """The remaining ``repeat - 1`` control steps of a policy period, after the first,
        with the same actions; the rewards and terms summed into ``outs``.

        Every kernel step advances all robots, so a sub-env whose episode ended (or that
        just restarted, ``restart``) is saved when it stops and put back afterwards: each
        sub-env ends exactly where a single env under ``PolicyPeriod`` does, with the
        rewards and terms summed in the same order.
        """
        rewards, terms, ends, terminated, truncated = outs.outcome()
        live = ~(terminated | truncated)
        if restart is not None:
            live &= ~restart
        rows = self._state_arrays()
        saved = [r.copy() for r in rows]
        for _ in range(self._repeat - 1):
            if not live.any():
                break
            held = _ftc_core.Outputs(SCHEMA, self.num_envs, self._dt, True, False, False)
            self._advance(self._sim.actions, None, held)
            r2, t2, e2, te2, tr2 = held.outcome()
            rewards[:] = np.where(live, rewards + r2, rewards)
            for k in terms:
                terms[k][:] = np.where(live, terms[k] + t2[k], terms[k])
            ends[:] = np.where(live, e2, ends)
            terminated[:] = np.where(live, te2, terminated)
            truncated[:] = np.where(live, tr2, truncated)
            stop = live & (te2 | tr2)
            if stop.any():
                idx = np.flatnonzero(stop)
                for r, sv in zip(rows, saved, strict=True):
                    sv[idx] = r[idx]
                live &= ~stop
        frozen = np.flatnonzero(~live)
        for r, sv in zip(rows, saved, strict=True):
            r[frozen] = sv[frozen]
        loc = self._loc
        outs.fill(self._sim.batch, None if loc is None else loc.assessor, outcome=False)

    def _observation(self, outs: Any = None) -> np.ndarray:
        # the regime's columns of the readings (RAW_OBS_NAMES, written by the core) and
        # of the policy features (OBS_NAMES), as the single env selects them
        if self._full:
            if outs is not None:
                return outs["features"]
            return _ftc_core.features_array(SCHEMA, self._loc.assessor)
        feats = None if self._loc is None else self._loc.features["obs"]
        return self.regime.observe(self._sim.readings, feats)

    def _info(self) -> dict[str, Any]:
        # a reset's info: the per-robot entries (headings wrapped, as the single env's) in
        # one pass of the binding, the reward terms all zero
        loc = self._loc
        outs = self._outputs(outcome=False)
        outs.fill(self._sim.batch, None if loc is None else loc.assessor)
        return outs.info(self._randomization())

    def _randomization(self) -> dict[str, np.ndarray] | None:
        # info["randomization"]: each sub-env's episode's world, when randomized
        return randomization_info(self._sim) if self._randomized else None

    def _state_arrays(self) -> tuple[np.ndarray, ...]:
        """Every per-sub-env array a step changes (``(N,)`` each: the C core's robots,
        packets, tasks, outcomes (with the paid-once flags) and, with a filter, its EKF,
        score and features, the particle filter's particles, latency compensation's
        rings), for saving and restoring sub-envs (:meth:`_hold`) and tests."""
        sim, loc = self._sim, self._loc
        rows = [sim.robots, sim.packets, sim.tasks, sim.readings, sim.outcomes]
        if loc is not None:
            rows += [loc.ekf, loc.score, loc.features]
            pf = getattr(loc.estimator, "pf", None)
            if loc.native and pf is not None:  # the particle filter's own state
                rows += [pf, loc.estimator.particles.reshape(self.num_envs, -1)]
            for name in ("history", "history_particles"):  # latency compensation's rings
                ring = getattr(loc.estimator, name, None)
                if loc.native and ring is not None:
                    rows.append(ring.reshape(self.num_envs, -1))
        return tuple(rows)

    def kidnap(self, offsets: Any) -> None:
        """Teleport the true robots by ``offsets`` (``(N, 3)``: dx, dy in inches in the
        field frame and dtheta in radians, per sub-env; a row of zeros leaves one in
        place), velocities kept, between two steps; the estimator is not told (as
        :meth:`ftc_gym.env.FTCMecanumEnv.kidnap`). ``ValueError`` for another shape or an
        entry outside [-1000, 1000]."""
        off = np.asarray(offsets, dtype=np.float64)
        if off.shape != (self.num_envs, 3):
            raise ValueError(f"offsets must have shape ({self.num_envs}, 3), got {off.shape}")
        if not np.all(np.isfinite(off)) or np.abs(off).max() > 1e3:
            raise ValueError(
                "offsets must be finite and in [-1000, 1000] (dx, dy in, dtheta rad), got "
                f"{off[~(np.isfinite(off) & (np.abs(off) <= 1e3))][0]!r}"
            )
        self._sim.robots["state"][:, :3] += off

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


def _check_arguments(
    num_envs: Any,
    observation: str,
    localization: str,
    autoreset_mode: Any,
    render_mode: Any,
    threads: Any,
    estimator: Any,
) -> tuple[Regime, AutoresetMode]:
    """The vector env's arguments checked before anything is built: its regime and
    autoreset mode, else ``ValueError`` naming the argument."""
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
    regime = regime_of(observation)
    mode_id(localization)
    try:
        mode = AutoresetMode(autoreset_mode)
    except ValueError:
        raise ValueError(
            f"autoreset_mode must be one of {[m.value for m in _AUTORESET_MODES]}, "
            f"got {autoreset_mode!r}"
        ) from None
    if render_mode is not None:
        raise ValueError("FTCMecanumVectorEnv does not render; use the single env")
    if not isinstance(threads, bool):
        raise ValueError(f"threads must be a bool, got {threads!r}")
    if estimator is not None and not regime.estimator:
        raise ValueError(
            f"estimator needs an observation that runs one (one of "
            f"{tuple(o for o in OBSERVATIONS if o != 'raw')}); the raw "
            "observation runs no estimator"
        )
    return regime, mode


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
