"""ftc-gym: reproduce the paper's experiments, train and evaluate policies."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any

from ftc_gym.agents.rl import ALGOS
from ftc_gym.cli_env_kwargs import ENV_KWARGS_FORMS as _ENV_KWARGS_FORMS
from ftc_gym.cli_env_kwargs import evaluation_overrides, parse_env_kwargs
from ftc_gym.estimation.builtin import ESTIMATORS as ESTIMATOR_NAMES
from ftc_gym.experiments.benchmark_rl import ENTRY_NAMES
from ftc_gym.output import check_file, check_folder
from ftc_gym.progress import slow_start_notice
from ftc_gym.regimes import OBSERVATIONS

if TYPE_CHECKING:
    from ftc_gym.experiments.profiles import Profile

__all__ = [
    "main",
    "build_parser",
    "parse_env_kwargs",
    "evaluation_overrides",
    "benchmark_config_from_args",
    "COMMANDS",
]


def _finite_float(name: str):  # noqa: ANN202 - argparse type
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{name} must be finite, got {text!r}")
        return v

    return parse


def _positive_int(name: str, minimum: int = 1):  # noqa: ANN202 - argparse type
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"{name} must be >= {minimum}, got {v}")
        return v

    return parse


#: Profile option -> (flag, help): each reference-code behaviour on its own.
_PROFILE_FLAGS = {
    "wrap_heading": ("--no-wrap-heading", "do not wrap the controller's heading error"),
    "reference_search": (
        "--reference-search",
        "the reference controller's look-ahead search (all segments from the "
        "end, no limit on the target's jump)",
    ),
    "camera_every_step": (
        "--camera-every-step",
        "the reference camera: a reading at every step, even with no image in view",
    ),
    "predicted_gating": (
        "--predicted-gating",
        "fuse a camera reading when an image is in view of the filter's predicted pose",
    ),
    "raw_heading_innovation": (
        "--raw-heading-innovation",
        "do not wrap the filter's heading innovation",
    ),
    "jacobian_at_prediction": (
        "--jacobian-at-prediction",
        "evaluate the state Jacobian A at the predicted heading",
    ),
    "zero_initial_covariance": ("--zero-initial-covariance", "start the filter with P0 = 0"),
    "whole_ms_truth": (
        "--whole-ms-truth",
        "period sweep: advance the truth int(dt / 1 ms) ms per filter step",
    ),
    "no_walls": ("--no-walls", "a robot that leaves the field drives on (no walls)"),
    "full_episode": (
        "--stop-at-goal",
        "end a trial when the robot reaches the goal (default: the full 15 s)",
    ),
}


def profile_from_args(args: argparse.Namespace) -> Profile:
    """The reproduction profile the ``reproduce`` flags ask for."""
    from ftc_gym.experiments.profiles import Profile

    base = Profile.reference_code() if args.reference_code else Profile()
    changes = {}
    for name, (flag, _) in _PROFILE_FLAGS.items():
        if getattr(args, flag.lstrip("-").replace("-", "_")):
            changes[name] = not getattr(Profile(), name)
    return dataclasses.replace(base, **changes)


def benchmark_config_from_args(args: argparse.Namespace) -> Any:
    """The :class:`~ftc_gym.experiments.benchmark_rl.BenchmarkConfig` of ``benchmark-rl``'s
    flags (``--quick``'s settings, or the defaults, with the given flags on top)."""
    from ftc_gym.experiments.benchmark_rl import BenchmarkConfig

    kw: dict[str, Any] = {}
    for flag, key in (
        ("entries", "entries"),
        ("seeds", "seeds"),
        ("timesteps", "timesteps"),
        ("episodes", "episodes"),
        ("noise_scales", "noise_scales"),
        ("workers", "workers"),
        ("conf_dir", "conf_dir"),
    ):
        v = getattr(args, flag)
        if v is not None:
            kw[key] = tuple(v) if isinstance(v, list) else v
    if args.no_references:
        kw["references"] = ()
    return BenchmarkConfig.quick(**kw) if args.quick else BenchmarkConfig(**kw)


def _env_kwargs_flag(parser: argparse.ArgumentParser, what: str) -> None:
    parser.add_argument(
        "--env-kwargs",
        nargs="+",
        default=None,
        metavar="KEY=VALUE",
        help=f"{what}: {_ENV_KWARGS_FORMS}",
    )


def _fail(command: str, exc: BaseException) -> int:
    """Print ``exc`` as the command's error; the exit status of a refused command."""
    print(f"ftc-gym {command}: error: {exc}", file=sys.stderr)
    return 2


# -- reproduce -----------------------------------------------------------------------------
def add_reproduce(sub: Any) -> None:
    """``ftc-gym reproduce``: the paper's tables and figures."""
    r = sub.add_parser("reproduce", help="reproduce the paper's tables and figures")
    r.add_argument(
        "--trials",
        type=_positive_int("--trials", 2),
        default=100,
        help="trials per localization mode (default 100, as the paper)",
    )
    r.add_argument(
        "--seed",
        type=_positive_int("--seed", 0),
        default=0,
        help="trial i of every mode uses seed + i (default 0)",
    )
    r.add_argument(
        "--workers",
        type=_positive_int("--workers", 1),
        default=None,
        help="worker processes (default: all cores); with --backend ray the batches per "
        "group of trials and a local instance's CPUs (default: the cluster's CPUs); "
        "results do not depend on it",
    )
    r.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="where the trials run: local processes (default) or Ray tasks (needs the ray "
        "extra: pip install 'ftc_gym[ray]'); results are identical",
    )
    r.add_argument(
        "--address",
        default=None,
        help="with --backend ray: the Ray cluster to run on (auto, HOST:6379 or "
        "ray://HOST:10001; default: start a local Ray instance for the run)",
    )
    r.add_argument(
        "--out",
        default="results",
        help="output folder (default ./results); a previous run's files there are replaced "
        "when the run ends, anything else is left alone",
    )
    r.add_argument(
        "--reference-code",
        action="store_true",
        help="behave exactly like the paper's reference implementation: all of the "
        "options below (see ftc_gym/experiments/profiles.py)",
    )
    for flag, help_text in _PROFILE_FLAGS.values():
        r.add_argument(flag, action="store_true", help=help_text)
    _estimator_flags(r, "every trial")
    r.add_argument("--no-figures", action="store_true", help="the two tables only")
    r.add_argument("--quick", action="store_true", help="few trials, for a look in seconds")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.set_defaults(run=run_reproduce)


def _estimator_flags(p: Any, who: str) -> None:
    """``--estimator NAME`` and ``--filter-config FILE``, for ``who``."""
    p.add_argument(
        "--estimator",
        choices=ESTIMATOR_NAMES,
        default=None,
        help=f"the built-in estimator of {who} (default ekf, the paper's)",
    )
    p.add_argument(
        "--filter-config",
        default=None,
        metavar="FILE",
        help=f"the filter configuration of {who}: a JSON file of FilterConfig fields (what "
        "ftc-gym tune writes) or a preset (paper, consistent); default the paper's",
    )


def _estimator_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The env keywords of ``--estimator`` and ``--filter-config`` (the file read and
    checked here: a bad one is refused before anything runs)."""
    from ftc_gym.config import filter_config_of

    out: dict[str, Any] = {}
    if args.estimator is not None:
        out["estimator"] = args.estimator
    if args.filter_config is not None:
        try:
            fc = filter_config_of(args.filter_config)
        except (ValueError, FileNotFoundError) as exc:
            raise ValueError(f"--filter-config: {exc}") from None
        out["filter_config"] = json.loads(json.dumps(dataclasses.asdict(fc)))
    return out


def _check_backend(args: argparse.Namespace) -> None:
    if args.backend == "ray":
        from ftc_gym.experiments.runner import import_ray

        try:
            import_ray("--backend ray")
        except ImportError as exc:
            raise ValueError(str(exc)) from exc
    elif args.address is not None:
        raise ValueError(f"--address ({args.address!r}) needs --backend ray")


def run_reproduce(args: argparse.Namespace) -> int:
    """Run ``ftc-gym reproduce``; print where the results went and a line per mode."""
    from ftc_gym.experiments.reproduce import reproduce

    try:
        check_folder(args.out, "--out")
        _check_backend(args)
        est = _estimator_settings(args)
        start = (
            "starting Ray and its workers"
            if args.backend == "ray"
            else "starting the worker processes"
        )
        with slow_start_notice(f"ftc-gym reproduce: {start}", enabled=not args.no_progress):
            res = reproduce(
                out=args.out,
                trials=args.trials,
                seed=args.seed,
                workers=args.workers,
                figures_on=not args.no_figures,
                quick=args.quick,
                progress=not args.no_progress,
                profile=profile_from_args(args),
                backend=args.backend,
                address=args.address,
                estimator=est.get("estimator", "ekf"),
                filter_config=est.get("filter_config"),
            )
    except (ValueError, ConnectionError) as exc:  # ConnectionError: --address
        return _fail("reproduce", exc)
    print(f"wrote {res['out']}/report.md, trials.csv, summary.json in {res['elapsed_s']:.1f} s")
    for m, v in res["summary"].items():
        print(
            f"  {m:24s} paper_xy {v['paper_xy']['mean']:.3f}  rmse_xy "
            f"{v['rmse_xy']['mean']:.3f}  rmse_theta {v['rmse_theta']['mean']:.4f}  "
            f"rmse_xdot {v['rmse_xdot']['mean']:.4f}"
        )
    return 0


# -- reference-check -----------------------------------------------------------------------
def add_reference_check(sub: Any) -> None:
    """``ftc-gym reference-check``: the reference profile against the numpy transcription."""
    c = sub.add_parser(
        "reference-check",
        help="the --reference-code profile against a plain-numpy "
        "transcription of the reference loop, statistically",
    )
    c.add_argument(
        "--trials",
        type=_positive_int("--trials", 2),
        default=100,
        help="trials per localization mode (default 100)",
    )
    c.add_argument(
        "--sweep-trials",
        type=_positive_int("--sweep-trials", 2),
        default=10,
        help="trials per filter period of the sweep (default 10)",
    )
    c.add_argument(
        "--seed",
        type=_positive_int("--seed", 0),
        default=0,
        help="trial i of every mode (and of every period of the sweep) uses seed + i (default 0)",
    )
    c.add_argument(
        "--workers",
        type=_positive_int("--workers", 1),
        default=None,
        help="worker processes (default: all cores)",
    )
    c.add_argument(
        "--out", default=None, help="also write the report to this file (checked before the run)"
    )
    c.add_argument("--no-progress", action="store_true", help="no progress bar")
    c.set_defaults(run=run_reference_check)


def run_reference_check(args: argparse.Namespace) -> int:
    """Run ``ftc-gym reference-check``; print the report (and write it to ``--out``)."""
    import os

    from ftc_gym.experiments.reference_loop import reference_check

    if args.out is not None:
        try:
            check_file(args.out, "--out")
        except ValueError as exc:
            return _fail("reference-check", exc)
    text = reference_check(
        args.trials,
        args.sweep_trials,
        args.seed,
        args.workers or os.cpu_count() or 1,
        progress=not args.no_progress,
        out=args.out,  # written atomically
    )
    print(text)
    return 0


# -- train ---------------------------------------------------------------------------------
def add_train(sub: Any) -> None:
    """``ftc-gym train``: a Stable-Baselines3 policy."""
    t = sub.add_parser("train", help="train a Stable-Baselines3 policy (needs the rl extra)")
    t.add_argument(
        "--algo",
        choices=ALGOS,
        default="ppo",
        help="ppo, sac, or ppo_lstm (sb3-contrib's RecurrentPPO)",
    )
    t.add_argument(
        "--timesteps",
        type=_positive_int("--timesteps", 1),
        default=None,
        help="total env steps (default: the conf file's n_timesteps); rounded up to whole "
        "rollouts (PPO: n_envs x n_steps), announced before training",
    )
    t.add_argument(
        "--seed",
        type=_positive_int("--seed", 0),
        default=0,
        help="the model's seed; training env i starts from seed + i (default 0)",
    )
    t.add_argument(
        "--out",
        default="runs/ppo",
        help="run folder, new or empty: model.zip, vecnormalize.pkl, policy.json + "
        "policy.pt, training.json, Monitor CSVs (default runs/ppo)",
    )
    t.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a previous run in --out (all of it: best/, checkpoints/ and "
        "evaluations.npz too), once the new run is done",
    )
    t.add_argument(
        "--vec",
        choices=("native", "subproc", "dummy"),
        default="native",
        help="native vector env (default, fastest), SubprocVecEnv or DummyVecEnv",
    )
    t.add_argument(
        "--observation",
        choices=OBSERVATIONS,
        default="estimate",
        help="what the policy sees (the regimes of ftc_gym.regimes): estimate "
        "(default), estimate_no_var, truth (an oracle), raw (the sensor "
        "packet), raw_features (the packet and the path features)",
    )
    t.add_argument(
        "--n-envs",
        type=_positive_int("--n-envs", 1),
        default=None,
        help="envs stepped together (default: the conf file's n_envs)",
    )
    t.add_argument(
        "--conf-file",
        default=None,
        help="rl-baselines3-zoo hyperparameter file (default agents/zoo/<algo>.yml)",
    )
    _env_kwargs_flag(t, "training env settings on top of the conf file's env_kwargs")
    _add_train_logging(t)
    t.set_defaults(run=run_train)


def _add_train_logging(t: argparse.ArgumentParser) -> None:
    """``train``'s flags for TensorBoard, periodic evaluation, checkpoints and progress."""
    t.add_argument(
        "--tensorboard",
        metavar="DIR",
        default=None,
        help="write TensorBoard logs to DIR/<ALGO>_<k> (tensorboard --logdir DIR)",
    )
    t.add_argument(
        "--eval-freq",
        type=_positive_int("--eval-freq", 0),
        default=0,
        help="evaluate every N env steps on a separate env (default 0: never); "
        "the best policy goes to OUT/best",
    )
    t.add_argument(
        "--eval-episodes",
        type=_positive_int("--eval-episodes", 1),
        default=10,
        help="episodes per periodic evaluation (default 10)",
    )
    t.add_argument(
        "--eval-seed",
        type=_positive_int("--eval-seed", 0),
        default=200_000,
        help="periodic evaluation episode k uses seed EVAL_SEED + k (default "
        "200000: neither training's nor ftc-gym evaluate's seeds)",
    )
    t.add_argument(
        "--checkpoint-freq",
        type=_positive_int("--checkpoint-freq", 0),
        default=100_000,
        help="save SB3 checkpoints every N env steps (default 100000; 0: none)",
    )
    t.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress bar: a line per tenth of the run instead",
    )


def run_train(args: argparse.Namespace) -> int:
    """Run ``ftc-gym train``; print where the model went."""
    from ftc_gym.agents.rl import train

    try:
        check_folder(args.out, "--out")
        env_kwargs = parse_env_kwargs(args.env_kwargs)
        with slow_start_notice(
            "ftc-gym train: loading torch and stable-baselines3, building the envs",
            enabled=not args.no_progress,
        ):
            res = train(
                args.algo,
                args.timesteps,
                args.seed,
                args.out,
                args.vec,
                args.observation,
                args.n_envs,
                checkpoint_freq=args.checkpoint_freq,
                progress_bar=not args.no_progress,
                env_kwargs=env_kwargs,
                conf_file=args.conf_file,
                tensorboard_log=args.tensorboard,
                eval_freq=args.eval_freq,
                eval_episodes=args.eval_episodes,
                eval_seed=args.eval_seed,
                overwrite=args.overwrite,
            )
    except (ValueError, TypeError, FileNotFoundError) as exc:  # TypeError: unknown options
        return _fail("train", exc)
    except KeyboardInterrupt:
        print(
            "ftc-gym train: interrupted; the run's files are removed, except its checkpoints",
            file=sys.stderr,
        )
        return 130
    print(
        f"saved {res.model_path} after {res.timesteps} steps in {res.wall_time_s:.1f} s "
        f"({res.fps:.0f} steps/s)"
        + (f"; best evaluated policy in {res.best_path}" if res.best_path else "")
    )
    return 0


# -- evaluate ------------------------------------------------------------------------------
def add_evaluate(sub: Any) -> None:
    """``ftc-gym evaluate``: policies on the same held-out seeds."""
    e = sub.add_parser("evaluate", help="evaluate policies on the same held-out seeds")
    e.add_argument(
        "--policy",
        action="append",
        required=True,
        help="shipped (PPO on the estimate) | shipped-truth (the oracle) | robust (PPO on "
        "the estimate, trained under randomized noise) | pure-pursuit | PATH (repeatable)",
    )
    e.add_argument(
        "--episodes",
        type=_positive_int("--episodes", 1),
        default=100,
        help="episodes per policy, seeds SEED .. SEED + EPISODES - 1 (default 100)",
    )
    e.add_argument(
        "--seed",
        type=_positive_int("--seed", 0),
        default=100_000,
        help="first seed (default 100000: never used in training)",
    )
    e.add_argument(
        "--out",
        default="eval",
        help="output folder: evaluation.json, evaluation.md, evaluation.png (default ./eval)",
    )
    e.add_argument(
        "--trust-pickle",
        action="store_true",
        help="allow SB3 .zip / .pkl files: loading them RUNS CODE from the file "
        "(only for files you trust); the project's own format needs no trust",
    )
    e.add_argument(
        "--conf-file",
        default=None,
        help="evaluate every policy on this zoo file's env_kwargs (without its "
        "curriculum and reward weights)",
    )
    _env_kwargs_flag(e, "env settings for every policy, on top of what each was trained on")
    e.add_argument(
        "--env",
        action="append",
        default=None,
        metavar="KEY=VALUE",
        help="one env setting for every policy, on top of what each was trained "
        "on and of --env-kwargs (repeatable: --env camera.fov_deg=90 --env "
        "path=cycle); validated as gymnasium.make's keywords, an unknown key or a "
        "bad value is refused before any episode runs: " + _ENV_KWARGS_FORMS,
    )
    e.add_argument(
        "--noise-scale",
        type=_finite_float("--noise-scale"),
        default=None,
        metavar="X",
        help="evaluate at noise scale X: every noise variance of the "
        "world times X (0: noise-free; the same as --env noise_scale=X); the "
        "policies' filters keep their own noise model",
    )
    _estimator_flags(e, "every policy's env")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")
    e.set_defaults(run=run_evaluate)


def _evaluation_env_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """``evaluate``'s env settings: the conf file's, ``--env-kwargs``, ``--env`` and
    ``--noise-scale``, each on top of the one before."""
    from ftc_gym.agents.rl import merge_settings

    env_kwargs = parse_env_kwargs(args.env_kwargs)
    given = evaluation_overrides(args.env, args.noise_scale, env_kwargs)
    if args.conf_file is not None:
        from ftc_gym.agents.rl import conf_env_kwargs, evaluation_env_kwargs

        env_kwargs = merge_settings(
            evaluation_env_kwargs(conf_env_kwargs(args.conf_file)), env_kwargs
        )
    return merge_settings(env_kwargs, {**given, **_estimator_settings(args)})


def run_evaluate(args: argparse.Namespace) -> int:
    """Run ``ftc-gym evaluate``; print the table."""
    from ftc_gym.experiments.evaluation import evaluate, table

    try:
        check_folder(args.out, "--out")
        env_kwargs = _evaluation_env_kwargs(args)
        with slow_start_notice(
            "ftc-gym evaluate: loading the policies (torch)", enabled=not args.no_progress
        ):
            results = evaluate(
                args.policy,
                args.episodes,
                args.seed,
                args.out,
                progress=not args.no_progress,
                trust_pickle=args.trust_pickle,
                env_kwargs=env_kwargs,
            )
    except (ValueError, TypeError, FileNotFoundError) as exc:
        return _fail("evaluate", exc)
    print(table(results, args.seed, args.episodes))
    print(f"wrote {args.out}/evaluation.json, evaluation.md, evaluation.png")
    return 0


# -- benchmark-rl --------------------------------------------------------------------------
def add_benchmark_rl(sub: Any) -> None:
    """``ftc-gym benchmark-rl``: PPO in every observation regime, under noise and dropout."""
    b = sub.add_parser(
        "benchmark-rl",
        help="train PPO in every observation regime and a "
        "recurrent policy on raw sensors, evaluate all under noise and camera "
        "dropout (needs the rl extra; 36 min by default on a 2-core machine)",
    )
    b.add_argument(
        "--quick",
        action="store_true",
        help="2 seeds of 8192 steps, 10 episodes at noise 1 and 16 and with "
        "dropout: a look in a minute or two (what CI runs)",
    )
    b.add_argument(
        "--out",
        default="results/benchmark_rl",
        help="output folder (default results/benchmark_rl); finished runs found "
        "there with the same settings are reused",
    )
    b.add_argument(
        "--entries",
        nargs="+",
        default=None,
        metavar="ALGO/REGIME",
        help="policy families (default all: " + ", ".join(ENTRY_NAMES) + ")",
    )
    for flag, what in (
        ("--seeds", "training seeds per family (default 5)"),
        ("--timesteps", "env steps per training run (default 1000000)"),
        ("--episodes", "held-out evaluation episodes per condition (default 100)"),
    ):
        b.add_argument(flag, type=_positive_int(flag, 1), default=None, help=what)
    b.add_argument(
        "--noise-scales",
        nargs="+",
        type=_finite_float("--noise-scales"),
        default=None,
        metavar="X",
        help="noise-scale conditions (default 0.5 1 2 4 8 16)",
    )
    b.add_argument(
        "--workers",
        type=_positive_int("--workers", 1),
        default=None,
        help="training runs at a time, one core each (default 2)",
    )
    b.add_argument(
        "--conf-dir",
        default=None,
        metavar="DIR",
        help="a folder of zoo files (<algo>.yml: hyperparameters and training env "
        "settings; default the shipped agents/zoo)",
    )
    b.add_argument(
        "--no-references", action="store_true", help="skip pure pursuit and the shipped policies"
    )
    b.add_argument("--no-progress", action="store_true", help="no progress bar")
    b.set_defaults(run=run_benchmark_rl)


def run_benchmark_rl(args: argparse.Namespace) -> int:
    """Run ``ftc-gym benchmark-rl``; print its tables."""
    from ftc_gym.experiments.benchmark_rl import benchmark_rl

    try:
        check_folder(args.out, "--out")
        cfg = benchmark_config_from_args(args)
        with slow_start_notice(
            "ftc-gym benchmark-rl: loading torch, starting the training workers",
            enabled=not args.no_progress,
        ):
            doc = benchmark_rl(
                cfg,
                args.out,
                progress=not args.no_progress,
                log=lambda line: print(line, file=sys.stderr, flush=True),
            )
    except (ValueError, TypeError, FileNotFoundError) as exc:
        return _fail("benchmark-rl", exc)
    except KeyboardInterrupt:  # the workers are stopped; finished runs are on disk
        print(
            f"ftc-gym benchmark-rl: interrupted; the finished runs are in {args.out}/runs "
            "and the same command picks up from them",
            file=sys.stderr,
        )
        return 130
    print((FsPath(args.out) / "benchmark.md").read_text())
    print(
        f"wrote {args.out}/benchmark.json, benchmark.md, benchmark.png in "
        f"{doc['cost']['wall_time_s'] / 60:.1f} min"
    )
    return 0


# -- tune ----------------------------------------------------------------------------------
def add_tune(sub: Any) -> None:
    """``ftc-gym tune``: fit the filter's noise scales to consistency (needs the tune extra)."""
    from ftc_gym.estimation.modes import MODES
    from ftc_gym.experiments.tune import COSTS, DEFAULT_SCALES, SCALES

    t = sub.add_parser(
        "tune",
        help="fit the filter's Q and R scales by minimising a consistency cost over a "
        "batched Monte Carlo run (Optuna; needs the tune extra: pip install 'ftc_gym[tune]')",
    )
    t.add_argument(
        "--out",
        required=True,
        help="output folder: filter_config.json, trials.json, report.md, cost.png",
    )
    for flag, low, default, what in (
        ("--trials", 1, 50, "Optuna trials (default 50)"),
        ("--robots", 1, 100, "robots per trial's Monte Carlo run (default 100)"),
        ("--seed", 0, 0, "robot i uses seed + i in every trial, and the TPE sampler (default 0)"),
    ):
        t.add_argument(flag, type=_positive_int(flag, low), default=default, help=what)
    t.add_argument(
        "--start",
        default=None,
        metavar="FILE",
        help="a filter config JSON (or a preset: paper, consistent) to start from (the "
        "search is relative to it; default the paper's FilterConfig)",
    )
    t.add_argument(
        "--estimator",
        choices=ESTIMATOR_NAMES,
        default="ekf",
        help="the built-in estimator to tune (default ekf, the paper's)",
    )
    t.add_argument(
        "--cost",
        choices=COSTS,
        default="nees",
        help="nees: |log(ANEES/6)| (default); nis: |log(ANIS/rows per update)|, innovations "
        "only; nees+nis: their sum",
    )
    t.add_argument(
        "--mode", choices=MODES, default="model+odometry+camera", help="localization mode"
    )
    t.add_argument(
        "--scales",
        nargs="+",
        choices=sorted(SCALES),
        default=list(DEFAULT_SCALES),
        help=f"the scale factors searched (default {' '.join(DEFAULT_SCALES)})",
    )
    t.add_argument(
        "--episode-time",
        type=_finite_float("--episode-time"),
        default=15.0,
        help="seconds per episode, a whole number of control periods (default 15)",
    )
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.set_defaults(run=run_tune)


def run_tune(args: argparse.Namespace) -> int:
    """Run ``ftc-gym tune``; print the report."""
    from ftc_gym.config import filter_config_of
    from ftc_gym.experiments.tune import TuneSettings, tune
    from ftc_gym.experiments.tune_report import report

    try:
        check_folder(args.out, "--out")
        start = None if args.start is None else filter_config_of(args.start)
        settings = TuneSettings(
            trials=args.trials,
            robots=args.robots,
            seed=args.seed,
            cost=args.cost,
            mode=args.mode,
            scales=tuple(args.scales),
            episode_time=args.episode_time,
            estimator=args.estimator,
        )
        doc = tune(args.out, settings, start=start, progress=not args.no_progress)
    except (ValueError, FileNotFoundError, ImportError) as exc:
        return _fail("tune", exc)
    print(report(doc))
    print(f"wrote {args.out}/filter_config.json, trials.json, report.md, cost.png")
    return 0


#: The subcommands: each adds its parser (which names its ``run_<command>``).
# -- compare-estimators ---------------------------------------------------------------------
def add_compare_estimators(sub: Any) -> None:
    """``ftc-gym compare-estimators``: estimators side by side on the same seeded runs."""
    from ftc_gym.estimation.modes import MODES
    from ftc_gym.experiments.compare import ESTIMATORS

    c = sub.add_parser(
        "compare-estimators",
        help="estimators side by side on the same seeds (the peers need the peers extra)",
    )
    _study_options(c, "compare")
    c.add_argument(
        "--estimators",
        default=",".join(ESTIMATORS),
        help=f"comma-separated, among {', '.join(ESTIMATORS)} (default: all)",
    )
    c.add_argument(
        "--modes", default=",".join(MODES), help="comma-separated localization modes (all)"
    )
    c.add_argument("--no-figures", action="store_true", help="no error_bounds.png")
    c.add_argument("--no-progress", action="store_true", help="no progress bar")
    c.set_defaults(run=run_compare_estimators)


def _study_options(c: Any, out: str) -> None:
    """The options every seeded study shares: ``--out``, ``--trials``, ``--seed``."""
    c.add_argument("--out", default=out, help=f"output folder (default ./{out})")
    c.add_argument(
        "--trials", type=_positive_int("--trials", 2), default=100, help="runs per cell (100)"
    )
    c.add_argument(
        "--seed", type=_positive_int("--seed", 0), default=0, help="trial i uses seed + i (0)"
    )


def run_compare_estimators(args: argparse.Namespace) -> int:
    """Run ``ftc-gym compare-estimators``; print where the tables went."""
    from ftc_gym.experiments.compare import check_estimators, check_modes, compare_estimators

    try:
        check_folder(args.out, "--out")
        names, modes = check_estimators(args.estimators), check_modes(args.modes)
        res = compare_estimators(
            out=args.out,
            trials=args.trials,
            seed=args.seed,
            estimators=names,
            modes=modes,
            figures_on=not args.no_figures,
            progress=not args.no_progress,
        )
    except (ValueError, ImportError) as exc:  # ImportError: a peer without its extra
        return _fail("compare-estimators", exc)
    print(f"wrote {res['out']}/table.md, results.json in {res['elapsed_s']:.1f} s")
    return 0


# -- camera-study ---------------------------------------------------------------------------
def add_camera_study(sub: Any) -> None:
    """``ftc-gym camera-study``: latency, frame rate, outliers and presets on seeded runs."""
    from ftc_gym.experiments.camera_study import STUDY_PATHS

    c = sub.add_parser(
        "camera-study",
        help="what today's camera does to the EKF: latency, rate, outliers, presets",
    )
    _study_options(c, "camera-study")
    c.add_argument(
        "--paths", default=",".join(STUDY_PATHS), help=f"comma-separated, among {STUDY_PATHS}"
    )
    c.add_argument("--no-figures", action="store_true", help="no figures")
    c.add_argument("--no-progress", action="store_true", help="no progress bar")
    c.set_defaults(run=run_camera_study)


def run_camera_study(args: argparse.Namespace) -> int:
    """Run ``ftc-gym camera-study``; print where the report went."""
    from ftc_gym.experiments.camera_study import camera_study

    try:
        check_folder(args.out, "--out")
        res = camera_study(
            out=args.out,
            trials=args.trials,
            seed=args.seed,
            paths=tuple(p.strip() for p in args.paths.split(",") if p.strip()),
            figures_on=not args.no_figures,
            progress=not args.no_progress,
        )
    except ValueError as exc:
        return _fail("camera-study", exc)
    print(f"wrote {res['out']}/report.md, results.json and the figures in {res['elapsed_s']:.1f} s")
    return 0


# -- replay and record -----------------------------------------------------------------------
def add_replay(sub: Any) -> None:
    """``ftc-gym replay``: an estimator over a recorded log, its estimates and figure."""
    from ftc_gym.estimation.modes import MODES

    r = sub.add_parser(
        "replay",
        help="run an estimator over a log (the format's CSV/Parquet, or a Road Runner .log)",
    )
    r.add_argument("log", help="the log: .csv / .parquet (sidecar .json beside it) or .log")
    r.add_argument("--out", required=True, help="output folder")
    r.add_argument(
        "--estimator", default="ekf", choices=ESTIMATOR_NAMES, help="the built-in estimator (ekf)"
    )
    r.add_argument(
        "--filter-config", default=None, help="a FilterConfig JSON file or preset name (paper)"
    )
    r.add_argument(
        "--localization", default=MODES[-1], choices=MODES, help=f"the mode ({MODES[-1]})"
    )
    r.add_argument(
        "--geometry",
        default=None,
        help="the robot, replacing the log's: a JSON file or text of RobotGeometry fields "
        "or of track_width, wheelbase, wheel_diameter, par0_y, par1_y, perp_x (in)",
    )
    r.add_argument("--field", default=None, help="the field preset the camera saw")
    r.add_argument(
        "--index",
        type=_positive_int("--index", 0),
        default=0,
        help="which log of a Road Runner file holding several (0)",
    )
    r.add_argument("--seed", type=_positive_int("--seed", 0), default=0, help="the PF's (0)")
    r.add_argument("--wpilog", action="store_true", help="also write replay.wpilog")
    r.add_argument("--no-figure", action="store_true", help="no replay.png")
    r.set_defaults(run=run_replay)


def run_replay(args: argparse.Namespace) -> int:
    """Run ``ftc-gym replay``; print what went where."""
    from ftc_gym.replay.commands import replay_to_folder
    from ftc_gym.replay.sources import geometry_of, load_log

    try:
        check_folder(args.out, "--out")
        geometry = None if args.geometry is None else geometry_of(args.geometry)
        log = load_log(args.log, geometry=geometry, field=args.field, index=args.index)
        res, folder = replay_to_folder(
            log,
            args.out,
            source=str(args.log),
            wpilog=args.wpilog,
            figure=not args.no_figure,
            estimator=args.estimator,
            filter_config=args.filter_config,
            localization=args.localization,
            seed=args.seed,
        )
    except (ValueError, ImportError, OSError) as exc:  # OSError: a missing --filter-config
        return _fail("replay", exc)
    gaps = f", {len(res.gaps)} gap(s)" if res.gaps else ""
    rmse = "" if res.metrics is None else f"; position RMSE {res.metrics['rmse_xy']:.3f} in"
    print(
        f"replayed {len(res.t)} packets ({res.t[-1]:.2f} s{gaps}) with the {res.estimator}"
        f"{rmse}; wrote {folder}"
    )
    return 0


def add_record(sub: Any) -> None:
    """``ftc-gym record``: simulated episodes written as logs, truth included."""
    from ftc_gym.estimation.modes import MODES

    r = sub.add_parser("record", help="write simulated episodes in the log format")
    r.add_argument("--episodes", type=_positive_int("--episodes", 1), default=1, help="(1)")
    r.add_argument(
        "--seed", type=_positive_int("--seed", 0), default=0, help="episode k uses seed + k (0)"
    )
    r.add_argument("--out", required=True, help="output folder")
    r.add_argument(
        "--env",
        nargs="+",
        default=None,
        metavar="KEY=VALUE",
        help=f"gymnasium.make keywords: {_ENV_KWARGS_FORMS}",
    )
    r.add_argument(
        "--localization", default=MODES[-1], choices=MODES, help=f"the mode ({MODES[-1]})"
    )
    r.add_argument(
        "--estimator", default="ekf", choices=ESTIMATOR_NAMES, help="the online estimator (ekf)"
    )
    r.add_argument(
        "--wpilog",
        action="store_true",
        help="also write each episode's truth, online estimate and fixes as .wpilog",
    )
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.set_defaults(run=run_record)


def run_record(args: argparse.Namespace) -> int:
    """Run ``ftc-gym record``; print where the episodes went."""
    from ftc_gym.replay.commands import record_to_folder

    try:
        check_folder(args.out, "--out")
        written = record_to_folder(
            args.out,
            args.episodes,
            args.seed,
            parse_env_kwargs(args.env, "--env"),
            localization=args.localization,
            estimator=args.estimator,
            wpilog=args.wpilog,
            progress=not args.no_progress,
        )
    except (ValueError, TypeError, ImportError) as exc:
        return _fail("record", exc)
    print(f"wrote {len(written)} episode(s) to {FsPath(args.out).resolve()}")
    return 0


COMMANDS = (
    add_reproduce,
    add_reference_check,
    add_train,
    add_evaluate,
    add_benchmark_rl,
    add_compare_estimators,
    add_tune,
    add_camera_study,
    add_replay,
    add_record,
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``ftc-gym``."""
    p = argparse.ArgumentParser(prog="ftc-gym", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    for add in COMMANDS:
        add(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ftc-gym`` console command."""
    args = build_parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
