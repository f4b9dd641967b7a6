"""Training ``FTCMecanum-v0`` policies with Stable-Baselines3 (PPO, SAC and sb3-contrib's
RecurrentPPO, ``ppo_lstm``).

Training runs on the native vector env (:mod:`ftc_gym.agents.sb3_vec`) or on SB3's
``SubprocVecEnv`` / ``DummyVecEnv`` over the registered id ``ftc_gym:FTCMecanum-v0``;
observations (and, for PPO, rewards) are normalised with ``VecNormalize``. A run's folder
(:mod:`ftc_gym.agents.run_folder`) holds the SB3 model and statistics, its Monitor CSVs,
``training.json`` (every setting as JSON data) and the policy in the project's
pickle-free format (:func:`~ftc_gym.agents.policy_files.save_policy`).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

from ftc_gym.agents.hyperparams import (
    ENV_ID,
    _algo_class,
    _Plan,
    _plan,
    conf_file_for,
    load_hyperparams,
    planned_timesteps,
)
from ftc_gym.agents.policy_files import save_policy
from ftc_gym.agents.run_folder import check_run_folder, run_folder
from ftc_gym.agents.settings import (
    ENV_KWARGS_FORMAT,
    _description,
    _env_kwargs,
    evaluation_env_kwargs,
    merge_settings,
    settings_as_data,
)
from ftc_gym.agents.training_callbacks import _callbacks, _episode_stats, _eval_callback

__all__ = ["VEC_KINDS", "EVAL_SEED", "make_vec_env_for", "TrainResult", "train"]

VEC_KINDS = ("native", "subproc", "dummy")
#: First seed of the periodic evaluation's episodes (episode k: ``EVAL_SEED + k``): held
#: out from training (seeds ``seed .. seed + n_envs - 1``) and from ``ftc-gym evaluate``'s
#: default 100000.., so picking the best model does not look at the test episodes.
EVAL_SEED = 200_000


def make_vec_env_for(
    n_envs: int,
    seed: int,
    vec: str = "native",
    observation: str = "estimate",
    env_kwargs: dict[str, Any] | None = None,
    monitor_dir: str | FsPath | None = None,
) -> Any:
    """A monitored SB3 ``VecEnv`` of ``n_envs`` robots (``vec``: native, subproc, dummy),
    sub-env i seeded ``seed + i``. With ``monitor_dir`` the episodes (return, length,
    time, ``is_success``) go to Monitor CSVs there: ``monitor.csv`` (native: all robots)
    or ``<i>.monitor.csv`` (one per env); SB3's ``load_results`` reads both."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    if vec not in VEC_KINDS:
        raise ValueError(f"vec must be one of {VEC_KINDS}, got {vec!r}")
    kw = dict(env_kwargs or {})
    kw["observation"] = observation
    if vec == "native":
        from ftc_gym.agents.sb3_vec import FTCSB3VecEnv

        fn = None if monitor_dir is None else str(FsPath(monitor_dir) / "monitor.csv")
        env = VecMonitor(FTCSB3VecEnv(n_envs, **kw), filename=fn, info_keywords=("is_success",))
        env.seed(seed)
        return env
    cls = SubprocVecEnv if vec == "subproc" else DummyVecEnv
    vkw = {"start_method": "fork"} if vec == "subproc" else None
    return make_vec_env(
        f"ftc_gym:{ENV_ID}",
        n_envs=n_envs,
        seed=seed,
        env_kwargs=kw,
        vec_env_cls=cls,
        vec_env_kwargs=vkw,
        monitor_dir=None if monitor_dir is None else str(monitor_dir),
        monitor_kwargs={"info_keywords": ("is_success",)},
    )


@dataclass(frozen=True)
class TrainResult:
    """Where a training run saved its files, and what it cost.

    ``timesteps`` is the true count (``model.num_timesteps``), ``timesteps_requested``
    the count asked for (see :func:`~ftc_gym.agents.hyperparams.planned_timesteps`);
    ``mean_return`` and ``success_rate`` are over the last (up to) 100 training episodes
    (None if none ended); ``best_path`` is the best evaluated policy's folder ("" without
    periodic evaluation).
    """

    model_path: str
    stats_path: str
    wall_time_s: float
    timesteps: int
    fps: float
    timesteps_requested: int
    mean_return: float | None
    success_rate: float | None
    best_path: str


def train(
    algo: str = "ppo",
    timesteps: int | None = None,
    seed: int = 0,
    out: str | FsPath = "runs/ppo",
    vec: str = "native",
    observation: str = "estimate",
    n_envs: int | None = None,
    checkpoint_freq: int = 100_000,
    progress_bar: bool = True,
    hyperparams: dict[str, Any] | None = None,
    env_kwargs: dict[str, Any] | None = None,
    conf_file: str | FsPath | None = None,
    tensorboard_log: str | FsPath | None = None,
    eval_freq: int = 0,
    eval_episodes: int = 10,
    eval_seed: int = EVAL_SEED,
    verbose: bool = True,
    overwrite: bool = False,
) -> TrainResult:
    """Train ``algo`` on ``FTCMecanum-v0``; save ``model.zip`` + ``vecnormalize.pkl`` (SB3),
    ``policy.json`` + ``policy.pt`` (pickle-free), ``training.json`` and Monitor CSVs in
    ``out``.

    Hyperparameters: ``hyperparams`` (a zoo entry as a dict) or the zoo file
    ``conf_file`` (default ``agents/zoo/<algo>.yml``). ``env_kwargs`` merge on top of its
    ``env_kwargs`` (nested dicts key by key). ``timesteps`` (env steps; default the
    entry's ``n_timesteps``) is rounded up to whole collections (:func:`planned_timesteps`,
    announced before training when it differs). ``tensorboard_log``: a folder for SB3's
    TensorBoard logs (``<folder>/<ALGO>_<k>``). ``eval_freq`` (env steps, 0 = off):
    every so often the deterministic policy runs ``eval_episodes`` episodes seeded
    ``eval_seed + k`` on a separate env (the training settings without the curriculum,
    normalisation synced from training); the best so far is saved in ``out/best``
    (``policy.json`` + ``policy.pt``, and SB3's ``best_model.zip`` + ``vecnormalize.pkl``),
    the results in ``out/evaluations.npz``. ``verbose``: print the plan and, without the
    progress bar, a line per tenth of the run. ``out`` must be new or empty; a previous
    run there is refused unless ``overwrite``, which replaces it whole when the new run is
    done (:func:`~ftc_gym.agents.run_folder.run_folder`). A failed run removes what it
    wrote, except its checkpoints.
    """
    import torch

    _algo_class(algo)
    _check_counts(eval_freq, eval_episodes, checkpoint_freq, seed, eval_seed)
    conf, raw_hp, where = _entry(algo, hyperparams, conf_file)
    plan = _plan(algo, raw_hp, where)
    total, n = _total_and_envs(plan, timesteps, n_envs, where)
    if eval_freq and eval_seed < seed + n and seed < eval_seed + eval_episodes:
        raise ValueError(
            f"eval_seed {eval_seed}..{eval_seed + eval_episodes - 1} overlaps "
            f"the training seeds {seed}..{seed + n - 1}: choose another"
        )
    kw = merge_settings(_env_kwargs(plan.env_kwargs), settings_as_data(env_kwargs or {}))
    if "observation" in kw:
        raise ValueError(
            "env_kwargs must not set observation: pass observation= (ftc-gym train --observation)"
        )
    final = check_run_folder(out, overwrite)
    torch.set_num_threads(1)  # measured faster here (4 756 vs 751 steps/s), no thread contention
    meta = _meta(algo, total, seed, vec, n, observation, kw, conf, raw_hp)
    run = _Run(algo, plan, total, n, vec, observation, kw, meta)
    opts = _Options(
        checkpoint_freq, progress_bar, tensorboard_log, eval_freq, eval_episodes, eval_seed
    )
    with run_folder(final, overwrite) as work:
        res = _learn(run, opts, seed, work, verbose)
    return dataclasses.replace(
        res,
        model_path=str(final / "model.zip"),
        stats_path=str(final / "vecnormalize.pkl") if res.stats_path else "",
        best_path=str(final / "best") if res.best_path else "",
    )


def _meta(
    algo: str,
    total: int,
    seed: int,
    vec: str,
    n: int,
    observation: str,
    kw: dict[str, Any],
    conf: FsPath | None,
    raw_hp: dict[str, Any],
) -> dict[str, Any]:
    """``training.json`` before the run (its counts and costs filled in after)."""
    return {
        "algo": algo,
        "timesteps": None,
        "timesteps_requested": total,
        "seed": seed,
        "vec": vec,
        "n_envs": n,
        "observation": observation,
        "wall_time_s": None,
        "fps": None,
        "policy_period": kw.get("policy_period"),
        "env_kwargs": kw,
        "env_kwargs_format": ENV_KWARGS_FORMAT,
        "conf_file": None if conf is None else str(conf),
        "hyperparams": _description(raw_hp),
    }


def _check_counts(
    eval_freq: int, eval_episodes: int, checkpoint_freq: int, seed: int, eval_seed: int
) -> None:
    for name, v, low in (
        ("eval_freq", eval_freq, 0),
        ("eval_episodes", eval_episodes, 1),
        ("checkpoint_freq", checkpoint_freq, 0),
        ("seed", seed, 0),
        ("eval_seed", eval_seed, 0),
    ):
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {v!r}")


def _entry(
    algo: str, hyperparams: dict[str, Any] | None, conf_file: str | FsPath | None
) -> tuple[FsPath | None, dict[str, Any], str]:
    """``(conf file or None, the zoo entry, where for messages)``."""
    if hyperparams is not None:
        return None, copy.deepcopy(dict(hyperparams)), "hyperparams: "
    conf = FsPath(conf_file) if conf_file is not None else conf_file_for(algo)
    return conf, load_hyperparams(algo, conf), f"{conf}: "


def _total_and_envs(
    plan: _Plan, timesteps: int | None, n_envs: int | None, where: str
) -> tuple[int, int]:
    """The env steps asked for and the number of envs (the zoo's default: 1)."""
    total = timesteps if timesteps is not None else plan.n_timesteps
    if total is None:
        raise ValueError(f"{where}no n_timesteps: pass timesteps (--timesteps)")
    if isinstance(total, bool) or not isinstance(total, int) or total < 1:
        raise ValueError(f"timesteps must be an integer >= 1, got {total!r}")
    n = n_envs if n_envs is not None else (plan.n_envs or 1)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n_envs must be an integer >= 1, got {n!r}")
    return total, n


@dataclass(frozen=True)
class _Run:
    """What a run trains: the algorithm, its zoo entry and the training env."""

    algo: str
    plan: _Plan
    total: int
    n: int
    vec: str
    observation: str
    kw: dict[str, Any]
    meta: dict[str, Any]


@dataclass(frozen=True)
class _Options:
    """How a run reports and saves as it goes (all env steps)."""

    checkpoint_freq: int
    progress_bar: bool
    tensorboard_log: str | FsPath | None
    eval_freq: int
    eval_episodes: int
    eval_seed: int


def _learn(run: _Run, opts: _Options, seed: int, outdir: FsPath, verbose: bool) -> TrainResult:
    """Build the envs and the model in ``outdir``, learn, save; the result's paths are
    in ``outdir``."""
    from stable_baselines3.common.vec_env import VecNormalize

    plan, n = run.plan, run.n
    planned, why = planned_timesteps(run.algo, run.total, n, plan.algo_kwargs)
    env = make_vec_env_for(n, seed, run.vec, run.observation, run.kw, monitor_dir=outdir)
    if verbose and planned != run.total:  # the settings are valid: the env was built
        print(f"{why}: {run.total:,d} steps asked, {planned:,d} will be done", flush=True)
    gamma = plan.algo_kwargs.get("gamma", 0.99)
    if plan.normalize is not None:
        env = VecNormalize(env, **{"gamma": gamma, **plan.normalize})
    model = _model(run, env, seed, opts.tensorboard_log)
    eval_info: dict[str, Any] = {}
    progress = _callbacks(planned, opts.progress_bar, verbose, eval_info)
    callbacks: list[Any] = [progress, *_checkpoints(run, opts, outdir)]
    eval_env = None
    if opts.eval_freq:
        eval_env, cb = _evaluation(run, opts, outdir, gamma, progress, eval_info)
        callbacks.append(cb)
    t0 = time.perf_counter()
    model.learn(run.total, callback=callbacks, progress_bar=False, tb_log_name=run.algo.upper())
    wall = time.perf_counter() - t0
    done = int(model.num_timesteps)
    ret, succ = _episode_stats(model)
    model.save(outdir / "model.zip")
    if plan.normalize is not None:
        env.save(str(outdir / "vecnormalize.pkl"))
    meta = run.meta
    meta.update(
        timesteps=done, wall_time_s=wall, fps=done / wall, mean_return=ret, success_rate=succ
    )
    if opts.eval_freq:
        meta["eval"] = _eval_record(run, opts, eval_info)
    _save_run(outdir, model.policy, model.get_vec_normalize_env(), meta)
    env.close()
    if eval_env is not None:
        eval_env.close()
    if verbose:
        print(
            f"{done:,d} steps (asked {run.total:,d}); last 100 training episodes: "
            + progress.summary(),
            flush=True,
        )
    stats = str(outdir / "vecnormalize.pkl") if plan.normalize is not None else ""
    best = eval_info.get("best_path", "")
    return TrainResult(
        str(outdir / "model.zip"), stats, wall, done, done / wall, run.total, ret, succ, best
    )


def _model(run: _Run, env: Any, seed: int, tensorboard_log: str | FsPath | None) -> Any:
    policy: Any = run.plan.policy
    if run.algo == "ppo_lstm" and policy == "MlpLstmPolicy":  # the same policy, 10x faster
        from ftc_gym.agents.recurrent import SequenceLstmPolicy

        policy = SequenceLstmPolicy
    return _algo_class(run.algo)(
        policy,
        env,
        seed=seed,
        device="cpu",
        verbose=0,
        tensorboard_log=None if tensorboard_log is None else str(tensorboard_log),
        **run.plan.algo_kwargs,
    )


def _checkpoints(run: _Run, opts: _Options, outdir: FsPath) -> list[Any]:
    """SB3's checkpoint callback (none when ``checkpoint_freq`` is 0)."""
    from stable_baselines3.common.callbacks import CheckpointCallback

    if not opts.checkpoint_freq:
        return []
    return [
        CheckpointCallback(
            max(opts.checkpoint_freq // run.n, 1),
            str(outdir / "checkpoints"),
            name_prefix=run.algo,
            save_vecnormalize=run.plan.normalize is not None,
        )
    ]


def _evaluation(
    run: _Run,
    opts: _Options,
    outdir: FsPath,
    gamma: float,
    progress: Any,
    eval_info: dict[str, Any],
) -> tuple[Any, Any]:
    """The periodic evaluation's env and callback; the best policy goes to ``outdir/best``."""
    from stable_baselines3.common.vec_env import VecNormalize

    ekw = evaluation_env_kwargs(run.kw, keep_reward=True)
    vec = "dummy" if run.vec == "subproc" else run.vec
    eval_env = make_vec_env_for(opts.eval_episodes, opts.eval_seed, vec, run.observation, ekw)
    if run.plan.normalize is not None:
        eval_env = VecNormalize(
            eval_env,
            training=False,
            **{"gamma": gamma, **run.plan.normalize, "norm_reward": False},
        )

    def save_best(m: Any, parent: Any) -> None:
        best = outdir / "best"
        venv = m.get_vec_normalize_env()
        bmeta = {
            **run.meta,
            "timesteps": int(m.num_timesteps),
            "eval": {
                "mean_return": float(parent.best_mean_reward),
                "episodes": opts.eval_episodes,
                "seed": opts.eval_seed,
                "env_kwargs": ekw,
            },
        }
        _save_run(best, m.policy, venv, bmeta)
        if venv is not None:
            venv.save(str(best / "vecnormalize.pkl"))
        eval_info["best_path"] = str(best)

    cb = _eval_callback(
        eval_env,
        run.n,
        opts.eval_freq,
        opts.eval_episodes,
        opts.eval_seed,
        outdir,
        save_best,
        progress,
        eval_info,
    )
    return eval_env, cb


def _eval_record(run: _Run, opts: _Options, eval_info: dict[str, Any]) -> dict[str, Any]:
    """``training.json``'s record of the periodic evaluation."""
    return {
        "freq": opts.eval_freq,
        "episodes": opts.eval_episodes,
        "seed": opts.eval_seed,
        "env_kwargs": evaluation_env_kwargs(run.kw, keep_reward=True),
        "best_mean_return": eval_info.get("best_mean_return"),
        "evaluations": eval_info.get("evaluations", 0),
    }


def _save_run(folder: FsPath, policy: Any, venv: Any, meta: dict[str, Any]) -> None:
    """``policy.json`` + ``policy.pt`` (and ``training.json``) for a policy trained with
    the VecNormalize ``venv`` (None: no normalisation)."""
    rms = venv.obs_rms if venv is not None and venv.norm_obs else None
    save_policy(
        folder,
        policy,
        rms,
        venv.clip_obs if rms is not None else 10.0,
        venv.epsilon if rms is not None else 1e-8,
        meta,
    )
    (folder / "training.json").write_text(json.dumps(meta, indent=2, allow_nan=False) + "\n")
