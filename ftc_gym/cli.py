"""``ftc-gym``: the command line (``reproduce``, ``train``, ``evaluate``)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

__all__ = ["main", "build_parser"]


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


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``ftc-gym``."""
    p = argparse.ArgumentParser(prog="ftc-gym", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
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
        help="worker processes (default: all cores); results do not depend on it",
    )
    r.add_argument("--out", default="results", help="output folder (default ./results)")
    r.add_argument(
        "--no-wrap-heading",
        action="store_true",
        help="do not wrap the controller's heading error (the reference code)",
    )
    r.add_argument("--no-figures", action="store_true", help="the two tables only")
    r.add_argument("--quick", action="store_true", help="few trials, for a look in seconds")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")

    t = sub.add_parser("train", help="train a Stable-Baselines3 policy (needs the rl extra)")
    t.add_argument("--algo", choices=("ppo", "sac"), default="ppo")
    t.add_argument(
        "--timesteps",
        type=_positive_int("--timesteps", 1),
        default=None,
        help="total env steps (default: hyperparams.yml's n_timesteps)",
    )
    t.add_argument("--seed", type=_positive_int("--seed", 0), default=0)
    t.add_argument("--out", default="runs/ppo", help="folder for model.zip, vecnormalize.pkl")
    t.add_argument(
        "--vec",
        choices=("native", "subproc", "dummy"),
        default="native",
        help="native vector env (default, fastest), SubprocVecEnv or DummyVecEnv",
    )
    t.add_argument("--observation", choices=("estimate", "truth"), default="estimate")
    t.add_argument("--n-envs", type=_positive_int("--n-envs", 1), default=None)
    t.add_argument("--no-progress", action="store_true", help="no progress bar")

    e = sub.add_parser("evaluate", help="evaluate policies on the same held-out seeds")
    e.add_argument(
        "--policy",
        action="append",
        required=True,
        help="shipped | shipped-truth | pure-pursuit | PATH (repeatable)",
    )
    e.add_argument("--episodes", type=_positive_int("--episodes", 1), default=100)
    e.add_argument(
        "--seed",
        type=_positive_int("--seed", 0),
        default=100_000,
        help="first seed (default 100000: never used in training)",
    )
    e.add_argument("--out", default="eval")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ftc-gym`` console command."""
    args = build_parser().parse_args(argv)
    if args.command == "reproduce":
        from ftc_gym.experiments.reproduce import reproduce

        res = reproduce(out=args.out, trials=args.trials, seed=args.seed, workers=args.workers,
                        wrap_heading=not args.no_wrap_heading, figures_on=not args.no_figures,
                        quick=args.quick, progress=not args.no_progress)  # fmt: skip
        print(f"wrote {res['out']}/report.md, trials.csv, summary.json "
              f"in {res['elapsed_s']:.1f} s")  # fmt: skip
        s = res["summary"]
        for m, v in s.items():
            print(f"  {m:24s} paper_xy {v['paper_xy']['mean']:.3f}  rmse_xy "
                  f"{v['rmse_xy']['mean']:.3f}  rmse_theta {v['rmse_theta']['mean']:.4f}  "
                  f"rmse_xdot {v['rmse_xdot']['mean']:.4f}")  # fmt: skip
        return 0
    if args.command == "train":
        from agents.rl import train

        res = train(args.algo, args.timesteps, args.seed, args.out, args.vec, args.observation,
                    args.n_envs, progress_bar=not args.no_progress)  # fmt: skip
        print(f"saved {res.model_path} after {res.timesteps} steps in {res.wall_time_s:.0f} s "
              f"({res.fps:.0f} steps/s)")  # fmt: skip
        return 0
    if args.command == "evaluate":
        from ftc_gym.experiments.evaluation import evaluate, table

        try:
            results = evaluate(args.policy, args.episodes, args.seed, args.out,
                               progress=not args.no_progress)  # fmt: skip
        except (ValueError, FileNotFoundError) as exc:
            print(f"ftc-gym evaluate: error: {exc}", file=sys.stderr)
            return 2
        print(table(results, args.seed, args.episodes))
        print(f"wrote {args.out}/evaluation.json, evaluation.md, evaluation.png")
        return 0
    return 2  # pragma: no cover - argparse enforces the subcommand


if __name__ == "__main__":
    sys.exit(main())
