"""Run episodes of a policy on ``FTCMecanum-v0`` and Monte Carlo trials over seeds.

One evaluation path for every policy with SB3's ``predict`` (pure pursuit or learned).
Trials are independent (trial ``i`` uses seed ``seed + i``), so the results do not depend
on the number of worker processes, nor on where they run: ``backend="local"`` (a process
pool on this machine) or ``backend="ray"`` (Ray core tasks on a local Ray instance or an
existing cluster, the ``ray`` extra: ``pip install ftc_gym[ray]``).
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.agents.pure_pursuit import PurePursuit, PurePursuitConfig
from ftc_gym.config import FilterConfig

__all__ = [
    "Trial",
    "EpisodeLog",
    "run_episode",
    "run_episodes",
    "run_trial",
    "run_trials",
    "mean_sem",
    "progress_wrap",
    "BACKENDS",
    "RAY_INSTALL_HINT",
    "check_backend",
    "import_ray",
    "ray_session",
    "ray_cpus",
]

#: Where :func:`run_trials` runs its batches: ``"local"`` (a process pool here) or
#: ``"ray"`` (Ray core tasks).
BACKENDS = ("local", "ray")
#: How to install what ``backend="ray"`` needs.
RAY_INSTALL_HINT = "pip install 'ftc_gym[ray]'"


@dataclass
class EpisodeLog:
    """Per-step arrays of one recorded episode (truth, estimate, raw packets, time)."""

    time: list[float] = field(default_factory=list)
    state: list[np.ndarray] = field(default_factory=list)
    estimate: list[np.ndarray] = field(default_factory=list)
    raw: list[np.ndarray] = field(default_factory=list)
    camera_fused: list[bool] = field(default_factory=list)
    camera_visible: list[bool] = field(default_factory=list)
    cross_track: list[float] = field(default_factory=list)
    progress: list[float] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        """The log as numpy arrays."""
        return {k: np.asarray(v) for k, v in self.__dict__.items()}


#: The estimate logged where no estimator runs (the ``raw`` regime): not a number.
_NO_ESTIMATE = np.full(6, np.nan)


class _RawRecorder(gym.Wrapper):
    """Keeps the last raw sensor packet (sits between the raw env and the EKF wrapper)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.last_raw: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.last_raw = obs
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, Any, bool, bool, dict[str, Any]]:
        out = self.env.step(action)
        self.last_raw = out[0]
        return out


@dataclass(frozen=True)
class Trial:
    """One Monte Carlo trial: a localization mode, a seed, the env's keyword overrides, the
    controller's and the filter's configuration, the estimator (a built-in's name:
    :data:`ftc_gym.estimation.builtin.ESTIMATORS`)."""

    mode: str
    seed: int
    env_kwargs: tuple[tuple[str, Any], ...] = ()
    controller: PurePursuitConfig = field(default_factory=PurePursuitConfig)
    label: str = ""
    record: bool = False
    observation: str = "estimate"
    filter_config: FilterConfig | None = None
    estimator: str = "ekf"

    @property
    def batch_key(self) -> tuple[Any, ...]:
        """Trials with equal keys can run as one batch of robots."""
        return (
            self.mode,
            self.env_kwargs,
            self.controller,
            self.observation,
            self.filter_config,
            self.estimator,
        )


def make_env(
    mode: str,
    env_kwargs: dict[str, Any],
    record_raw: bool = False,
    observation: str = "estimate",
    filter_config: FilterConfig | None = None,
    estimator: str = "ekf",
) -> gym.Env:
    """The wrapped env in a localization mode (optionally recording the raw packets);
    ``observation="truth"`` lets the controller drive on the true pose while the filter
    (the built-in ``estimator``) runs alongside and is scored."""
    from ftc_gym.env import FTCMecanumEnv
    from ftc_gym.estimation.wrapper import LocalizationWrapper

    base: gym.Env = FTCMecanumEnv(**env_kwargs)
    if record_raw:
        base = _RawRecorder(base)
    return LocalizationWrapper(
        base,
        localization=mode,
        observation=observation,
        filter_config=filter_config,
        estimator=estimator,
    )


def run_episode(
    env: gym.Env,
    policy: Any,
    seed: int,
    log: EpisodeLog | None = None,
    raw_source: _RawRecorder | None = None,
) -> dict[str, Any]:
    """Run one episode of ``policy`` (SB3 ``predict``) from ``reset(seed=seed)``.

    Returns the end-of-episode ``info["localization"]`` metrics plus ``success`` (reached
    the path's end at some step: ``info["is_success"]``), ``time_s`` (the episode's
    length), ``goal_time_s`` (when it reached the end, from the goal reward term: NaN if
    never, or if the goal's reward weight is 0), ``mean_cross_track`` (in, |error| of the true
    position), ``ghost_fixes`` (camera readings fused while no image was in view of the
    true pose: only with ``FilterConfig(camera_gating="predicted")``) and ``left_field``
    (the robot left the field at some step).
    """
    obs, info = env.reset(seed=seed)
    start = np.ones(1, dtype=bool)
    state = None  # a recurrent policy's memory (SB3's predict carries it)
    ct_sum = 0.0
    n = 0
    goal_time = math.nan
    ghosts = 0
    left = False
    while True:
        action, state = policy.predict(obs, state=state, episode_start=start)
        start[0] = False
        obs, _, terminated, truncated, info = env.step(action)
        ct_sum += abs(info["cross_track"])
        n += 1
        if info["reward_terms"]["goal"] > 0.0 and not math.isfinite(goal_time):
            goal_time = float(info["time"])
        ghosts += bool(info.get("camera_fused", False) and not info["camera_visible"])
        left |= info["reward_terms"]["off_field"] < 0.0
        if log is not None:
            log.time.append(info["time"])
            log.state.append(info["state"])
            log.estimate.append(info.get("estimate", _NO_ESTIMATE))  # raw: none
            log.camera_fused.append(info.get("camera_fused", False))
            log.camera_visible.append(info["camera_visible"])
            log.cross_track.append(info["cross_track"])
            log.progress.append(info["progress"])
            if raw_source is not None and raw_source.last_raw is not None:
                log.raw.append(np.asarray(raw_source.last_raw, dtype=np.float64))
        if terminated or truncated:
            break
    # (no estimator runs in the raw regime: no localization metrics)
    out = dict(info.get("localization", {}))
    out["success"] = bool(info["is_success"])  # the env's own judgement (any reward weights)
    out["time_s"] = float(info["time"])
    out["goal_time_s"] = goal_time
    out["mean_cross_track"] = ct_sum / max(n, 1)
    out["ghost_fixes"] = ghosts
    out["left_field"] = bool(left)
    return out


def run_trial(trial: Trial) -> dict[str, Any]:
    """Run one :class:`Trial` with the pure-pursuit baseline; a flat result row."""
    kwargs = dict(trial.env_kwargs)
    env = make_env(
        trial.mode,
        kwargs,
        record_raw=trial.record,
        observation=trial.observation,
        filter_config=trial.filter_config,
        estimator=trial.estimator,
    )
    pp = PurePursuit.for_env(env, trial.controller)
    log = EpisodeLog() if trial.record else None
    raw = env.env if trial.record else None
    res = run_episode(env, pp, trial.seed, log, raw)  # type: ignore[arg-type]
    env.close()
    row: dict[str, Any] = {
        "label": trial.label or trial.mode,
        "mode": trial.mode,
        "seed": trial.seed,
        **res,
    }
    if log is not None:
        row["log"] = log.arrays()
    return row


def run_batch(trials: Sequence[Trial]) -> list[dict[str, Any]]:
    """Run trials that share mode, env kwargs and controller as ONE batch of robots.

    The native vector env steps all of them through the same kernels, and the batched
    pure pursuit acts for all; sub-env i is seeded like the single env of trial i, so
    the rows equal :func:`run_trial`'s exactly (tested). Each robot's first episode is
    scored; robots that finish early idle through autoreset until the last one ends.
    """
    from ftc_gym.vector import FTCMecanumVectorEnv

    t0 = trials[0]
    if any(t.batch_key != t0.batch_key or t.record for t in trials):
        raise ValueError("run_batch needs unrecorded trials with one mode, env and controller")
    n = len(trials)
    venv = FTCMecanumVectorEnv(
        n,
        localization=t0.mode,
        observation=t0.observation,
        filter_config=t0.filter_config,
        estimator=t0.estimator,
        **dict(t0.env_kwargs),
    )
    cfg = venv.config
    pp = PurePursuit(cfg.path, t0.controller, cfg.geometry, n_envs=n)
    rows = run_episodes(venv, pp, [t.seed for t in trials])
    return [
        {"label": t.label or t.mode, "mode": t.mode, "seed": t.seed, **res}
        for t, res in zip(trials, rows, strict=True)
    ]


def run_episodes(venv: Any, policy: Any, seeds: Sequence[int]) -> list[dict[str, Any]]:
    """One episode per sub-env of the native vector env ``venv`` (an
    :class:`~ftc_gym.vector.FTCMecanumVectorEnv` of ``len(seeds)`` robots, autoreset
    ``NEXT_STEP``), sub-env i from ``reset(seed=seeds[i])``, all acted for at once by
    ``policy`` (SB3's ``predict`` on the batch, its recurrent state carried).

    Returns :func:`run_episode`'s rows, robot for robot: sub-env i is seeded like a single
    env, so with a policy that acts on each row alone the rows are the same (tested). Each
    robot's first episode is scored; robots that finish early idle through autoreset
    until the last one ends. Without an estimator (the ``raw`` regime) the rows carry no
    localization metrics.
    """
    n = venv.num_envs
    if len(seeds) != n:
        raise ValueError(f"seeds must have num_envs={n} entries, got {len(seeds)}")
    obs, _ = venv.reset(seed=list(seeds))
    start = np.ones(n, dtype=bool)
    state = None
    done = np.zeros(n, dtype=bool)
    ct_sum = np.zeros(n)
    steps = np.zeros(n, dtype=np.int64)
    goal_time = np.full(n, np.nan)
    ghosts = np.zeros(n, dtype=np.int64)
    left = np.zeros(n, dtype=bool)
    rows: list[dict[str, Any]] = [{} for _ in range(n)]
    while not done.all():
        action, state = policy.predict(obs, state=state, episode_start=start)
        obs, _, terminated, truncated, info = venv.step(action)
        live = ~done
        # a sub-env that ended was reset by this step (NEXT_STEP): its memory starts anew
        start = ~live
        ct_sum[live] += np.abs(info["cross_track"][live])
        steps[live] += 1
        first = live & (info["reward_terms"]["goal"] > 0.0) & np.isnan(goal_time)
        goal_time[first] = info["time"][first]
        if "camera_fused" in info:
            ghosts += live & info["camera_fused"] & ~info["camera_visible"]
        left |= live & (info["reward_terms"]["off_field"] < 0.0)
        ended = (terminated | truncated) & live
        loc = info.get("localization", {})
        for i in np.flatnonzero(ended):
            res = {k: v[i].item() for k, v in loc.items()}
            res["success"] = bool(info["is_success"][i])
            res["time_s"] = float(info["time"][i])
            res["goal_time_s"] = float(goal_time[i])
            res["mean_cross_track"] = float(ct_sum[i] / max(steps[i], 1))
            res["ghost_fixes"] = int(ghosts[i])
            res["left_field"] = bool(left[i])
            rows[i] = res
        done |= ended
    return rows


def run_trials(
    trials: Sequence[Trial],
    workers: int | None = 1,
    progress: Callable[[Iterable[Any], int], Iterable[Any]] | None = None,
    batch: bool = True,
    backend: str = "local",
    address: str | None = None,
) -> list[dict[str, Any]]:
    """Run trials (rows in the order of the input) on ``workers`` processes.

    With ``batch`` (default) trials that share mode, env and controller and are not
    recorded run together on the native vector env (:func:`run_batch`); recorded ones
    run alone (:func:`run_trial`). Each trial is independent and seeded, so the rows are
    identical for any ``workers``, either way and on either backend. ``progress(iterable,
    total)`` wraps the stream of rows (e.g. a tqdm bar).

    ``backend="local"`` (default) runs the batches on a process pool of ``workers``
    processes (``None``: one per core). ``backend="ray"`` sends the same batches out as
    Ray core tasks (one CPU each; the ``ray`` extra) and streams the rows of each batch as
    it completes (the bar advances in completion order; the rows come back in trial
    order). It uses the Ray connection already open in this process (``ray.init`` or
    :func:`ray_session`), else connects to the cluster at ``address`` (``"auto"``,
    ``"HOST:6379"``, ``"ray://HOST:10001"``) or, without one, starts a local Ray
    instance of ``workers`` CPUs for the call. There ``workers`` is the number of batches
    each group of trials is split into (``None``: the cluster's CPUs).
    """
    check_backend(backend, address)
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
    ):
        raise ValueError(f"workers must be an int >= 1 or None (all cores), got {workers!r}")
    if backend == "ray":
        with ray_session(address, workers):
            return _run_trials(trials, workers or ray_cpus(), progress, batch, "ray")
    return _run_trials(trials, workers or os.cpu_count() or 1, progress, batch, "local")


def _run_trials(
    trials: Sequence[Trial],
    workers: int,
    progress: Callable[[Iterable[Any], int], Iterable[Any]] | None,
    batch: bool,
    backend: str,
) -> list[dict[str, Any]]:
    """:func:`run_trials` once its arguments are checked (and Ray is connected)."""
    wrap = progress or (lambda it, total: it)
    jobs: list[list[int]] = []
    if batch:
        groups: dict[Any, list[int]] = {}
        for k, t in enumerate(trials):
            if t.record:
                jobs.append([k])
            else:
                groups.setdefault(t.batch_key, []).append(k)
        # split each group so that every worker gets a share of it
        for idx in groups.values():
            parts = min(workers, len(idx))
            jobs += [idx[p * len(idx) // parts : (p + 1) * len(idx) // parts] for p in range(parts)]
    else:
        jobs = [[k] for k in range(len(trials))]
    job_trials = [[trials[k] for k in job] for job in jobs]

    out: list[dict[str, Any] | None] = [None] * len(trials)

    def stream(results: Iterable[tuple[int, list[dict[str, Any]]]]) -> Iterable[dict[str, Any]]:
        for j, rows in results:
            for k, row in zip(jobs[j], rows, strict=True):
                out[k] = row
                yield row

    if backend == "ray":
        for _ in wrap(stream(_ray_results(job_trials)), len(trials)):
            pass
    elif workers == 1 or len(jobs) < 2:
        for _ in wrap(stream(enumerate(map(_run_jobs, job_trials))), len(trials)):
            pass
    else:
        ctx = _pool_context()
        if ctx is not None and ctx.get_start_method() == "fork":
            _warm_up(trials[0])  # load everything once here; forked workers inherit it
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            for _ in wrap(stream(enumerate(pool.map(_run_jobs, job_trials))), len(trials)):
                pass
    return [r for r in out if r is not None]


def _pool_context() -> Any:
    """The local pool's start method: fork where there is one, unless this process is
    connected to Ray (a forked child would share Ray's sockets and crash its raylet):
    then a fork server, started afresh, with the runner loaded once."""
    methods = mp.get_all_start_methods()
    ray = sys.modules.get("ray")
    if ray is not None and getattr(ray, "is_initialized", lambda: False)():
        if "forkserver" in methods:
            ctx = mp.get_context("forkserver")
            ctx.set_forkserver_preload([__name__])
            return ctx
        return mp.get_context("spawn")
    return mp.get_context("fork") if "fork" in methods else None


def check_backend(backend: str, address: str | None = None) -> None:
    """Raise ``ValueError`` naming the parameter unless ``backend`` is one of
    :data:`BACKENDS` and ``address`` is None or (with ``backend="ray"``) a non-empty
    string."""
    if not isinstance(backend, str) or backend not in BACKENDS:
        raise ValueError(
            f"backend must be one of {', '.join(map(repr, BACKENDS))}, got {backend!r}"
        )
    if address is None:
        return
    if backend != "ray":
        raise ValueError(
            f"address (a Ray cluster's address) needs backend='ray', got "
            f"address={address!r} with backend={backend!r}"
        )
    if not isinstance(address, str) or not address.strip():
        raise ValueError(
            "address must be a Ray cluster's address, a non-empty string "
            "('auto', 'HOST:6379' or 'ray://HOST:10001'), or None to start a "
            f"local Ray instance; got {address!r}"
        )


def import_ray(what: str = "backend='ray'") -> Any:
    """The ``ray`` module; ``ImportError`` saying how to install it (``what`` names the
    option that needs it) if it is not installed."""
    try:
        import ray
    except ImportError as exc:
        raise ImportError(f"{what} needs Ray, which is not installed: {RAY_INSTALL_HINT}") from exc
    return ray


@contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None) -> Iterator[Any]:
    """Ray, connected for the block; yields the ``ray`` module.

    A connection already open in this process (``ray.init`` called before) is used as it
    is and left open. Otherwise this connects to the cluster at ``address`` or, with
    ``address=None``, starts a new local Ray instance with ``num_cpus`` CPUs (None: one
    per core; never joining a cluster that happens to run here), and shuts the connection
    down at the end of the block.
    """
    check_backend("ray", address)
    if num_cpus is not None and (
        isinstance(num_cpus, bool) or not isinstance(num_cpus, int) or num_cpus < 1
    ):
        raise ValueError(f"num_cpus must be an int >= 1 or None (all cores), got {num_cpus!r}")
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    if address is None:
        ray.init(address="local", num_cpus=num_cpus, include_dashboard=False)
    else:
        try:
            ray.init(address=address)
        except (ConnectionError, RuntimeError) as exc:
            raise ConnectionError(
                f"address={address!r}: cannot connect to a Ray cluster there ({exc}). Start "
                "one with `ray start --head` (a cluster with token authentication also "
                "needs RAY_AUTH_MODE=token and its token here: ~/.ray/auth_token or "
                "RAY_AUTH_TOKEN), or leave address unset for a local Ray instance"
            ) from exc
    try:
        yield ray
    finally:
        ray.shutdown()


def ray_cpus() -> int:
    """The CPUs of the connected Ray cluster (at least 1)."""
    ray = import_ray()
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


def _ray_results(job_trials: list[list[Trial]]) -> Iterator[tuple[int, list[dict[str, Any]]]]:
    """``(job index, rows)`` of every job, run as Ray tasks (one CPU each), in the order
    they complete; tasks not yet finished are cancelled if the caller stops early."""
    ray = import_ray()
    task = ray.remote(num_cpus=1)(_ray_job)
    refs = [task.remote(jt, ftc_gym.__version__) for jt in job_trials]
    index = {ref: j for j, ref in enumerate(refs)}
    pending = list(refs)
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                yield index[ref], ray.get(ref)
    finally:
        for ref in pending:
            ray.cancel(ref)


def _ray_job(jt: list[Trial], version: str) -> list[dict[str, Any]]:
    """A Ray task: :func:`_run_jobs` on a worker that runs the driver's ftc_gym version."""
    if ftc_gym.__version__ != version:
        raise RuntimeError(
            f"this Ray worker has ftc_gym {ftc_gym.__version__}, the driver "
            f"{version}: install the same ftc_gym on every node"
        )
    return _run_jobs(jt)


def _run_jobs(jt: list[Trial]) -> list[dict[str, Any]]:
    """A pool job: one recorded trial alone, or a batch."""
    return [run_trial(jt[0])] if len(jt) == 1 else run_batch(jt)


def _warm_up(trial: Trial) -> None:
    """One step of the trial's env and controller in this process before the timed work."""
    env = make_env(trial.mode, dict(trial.env_kwargs), filter_config=trial.filter_config)
    pp = PurePursuit.for_env(env, trial.controller)
    obs, _ = env.reset(seed=0)
    env.step(pp.predict(obs)[0])
    env.close()


def progress_wrap(enabled: bool, desc: str) -> Callable[[Iterable[Any], int], Iterable[Any]]:
    """A ``progress`` argument of :func:`run_trials`: a bar named ``desc`` over the rows
    (trials, "ep"), or the rows unchanged when not ``enabled``."""

    def wrap(it: Iterable[Any], total: int) -> Iterable[Any]:
        if not enabled:
            return it
        from ftc_gym.progress import progress_bar

        return progress_bar(it, total=total, desc=desc, unit="ep", leave=True, dynamic_ncols=True)

    return wrap


def mean_sem(values: Sequence[float]) -> dict[str, float]:
    """``{"mean", "sem"}`` of the values (sem: sample std / sqrt(n); 0 for one value)."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        raise ValueError("mean_sem needs at least one value")
    sem = float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else 0.0
    return {"mean": float(v.mean()), "sem": sem}
