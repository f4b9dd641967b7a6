"""PPO training throughput (env steps/s) on the native vector env against SB3's DummyVecEnv.

What it measures, in one run, each case a call of :func:`ftc_gym.agents.rl.train` with the
shipped hyperparameters (``agents/zoo/ppo.yml``: 8 envs x 512 steps per rollout = 4096
env steps, 5 epochs of minibatches of 512, VecNormalize), ``checkpoint_freq=0``,
``progress_bar=False``, ``verbose=False``, into a temporary folder:

1. ``ppo native``: ``train("ppo", --timesteps, vec="native")``, PPO on the native vector
   env (:class:`ftc_gym.agents.sb3_vec.FTCSB3VecEnv`, the 8 robots stepped together by
   the C core), the default of ``ftc-gym train``;
2. ``ppo dummy``: the same hyperparameters on SB3's ``DummyVecEnv`` of 8 registered
   single envs (``vec="dummy"``: ``gymnasium.make("FTCMecanum-v0")`` each, stepped one
   after another), which is how SB3 users usually train: the baseline,
   ``--baseline-timesteps`` steps;
3. with ``--subproc``, ``ppo subproc``: SB3's ``SubprocVecEnv`` (8 forked processes),
   ``--baseline-timesteps`` steps;
4. with ``--recurrent``, ``ppo_lstm native``: sb3-contrib's RecurrentPPO
   (``agents/zoo/ppo_lstm.yml``) on the raw sensor packet (``observation="raw"``, as
   ``ftc-gym benchmark-rl`` trains it), ``--recurrent-timesteps`` steps, for information.

Cases 1-3 run with each ``--observation`` (default the estimate regime only; any of
:data:`ftc_gym.regimes.OBSERVATIONS`).

The figure is ``TrainResult.fps``: env steps done (``model.num_timesteps``, whole rollouts)
over the wall time of the whole ``model.learn`` (rollout collection with the policy's
forward passes, and the gradient updates); building the envs and the model and saving
the files are outside it. To say where the time goes, the benchmark also times, per case:

- ``update``: the gradient updates alone (``PPO.train`` / ``RecurrentPPO.train``, wrapped
  with a timer in this process); ``collect`` = ``learn - update``;
- ``env``: the same VecEnv and VecNormalize stepped alone with uniform random actions,
  one rollout's worth (512 steps of the 8 envs), no policy (``--no-env-only`` skips it).

Method: one untimed warm-up run of one rollout per case (first-call costs of torch and
SB3 out of the numbers; ``--no-warmup`` skips it), then ``--repeats`` rounds, every
case once per round in a fixed order (``gc.collect()`` before each), so load from other
processes hits them alike. ``train`` sets ``torch.set_num_threads(1)`` itself. Reported
per case: the median and the best round (steps/s), us per env step split into collect /
update and env alone, and the ratio to ``ppo dummy`` of the same observation (median /
median and best / best).

Target (issue "Training throughput stays >= 10 000 steps/s for PPO on the native vector
env"): PPO on the native vector env >= 10 000 env steps/s. Checked on the median round
(the best round is never lower, so it meets the target whenever the median does);
``RESULT: PASS`` when every measured observation meets it. The exit code is 0
regardless: this is a benchmark, not a test.

Run: ``.venv/bin/python benchmarks/bench_training.py [--timesteps N]
[--baseline-timesteps N] [--repeats R] [--observation estimate ...] [--subproc]
[--recurrent] [--recurrent-timesteps N] [--seed S] [--no-warmup] [--no-env-only]
[--json PATH]``. With the defaults a run should take about 30-40 s on an idle 2-core
machine (an estimate from short runs at ~11 000 and ~8 000 steps/s; ``--subproc`` and
``--recurrent`` add about 10-15 s each).
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import statistics
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import _common  # noqa: I001  (this folder: python benchmarks/<script>.py)
import numpy as np

from ftc_gym.agents import rl
from ftc_gym.regimes import OBSERVATIONS

TARGET_RATE = 10_000.0  # env steps/s of PPO on the native vector env
BASELINE_VEC = "dummy"
N_ACTION_BATCHES = 16


@dataclass
class Case(_common.Rates):
    """One training configuration under test."""

    algo: str
    vec: str
    observation: str
    timesteps: int  # asked per round (train rounds up to whole rollouts)
    rates: list[float] = field(default_factory=list)  # TrainResult.fps per round
    done: list[int] = field(default_factory=list)  # TrainResult.timesteps per round
    learn_s: list[float] = field(default_factory=list)  # TrainResult.wall_time_s
    update_s: list[float] = field(default_factory=list)  # time in <Algo>.train
    call_s: list[float] = field(default_factory=list)  # the whole train() call
    env_rates: list[float] = field(default_factory=list)  # env alone, env steps/s

    @property
    def label(self) -> str:
        return f"{self.algo} {self.vec}"

    def us_per_step(self, parts: list[float]) -> float:
        """Median over the rounds of ``parts[i] / done[i]``, in us per env step."""
        return statistics.median(p / d * 1e6 for p, d in zip(parts, self.done, strict=True))


def make_cases(args: argparse.Namespace) -> list[Case]:
    cases = []
    for obs in args.observation:
        cases.append(Case("ppo", "native", obs, args.timesteps))
        cases.append(Case("ppo", BASELINE_VEC, obs, args.baseline_timesteps))
        if args.subproc:
            cases.append(Case("ppo", "subproc", obs, args.baseline_timesteps))
    if args.recurrent:
        cases.append(Case("ppo_lstm", "native", "raw", args.recurrent_timesteps))
    return cases


@contextlib.contextmanager
def timed_updates(algos: Sequence[str]) -> Iterator[list[float]]:
    """Wrap the update phase (``PPO.train``, ``RecurrentPPO.train``) with a timer: the
    returned list's one element accumulates its wall time. Restored on exit."""
    from stable_baselines3 import PPO

    classes: list[Any] = [PPO]
    if "ppo_lstm" in algos:
        from sb3_contrib import RecurrentPPO

        classes.append(RecurrentPPO)
    acc = [0.0]
    saved = [(cls, cls.__dict__["train"]) for cls in classes]

    def wrap(fn: Any) -> Any:
        def train(self: Any) -> None:
            t0 = time.perf_counter()
            try:
                fn(self)
            finally:
                acc[0] += time.perf_counter() - t0

        return train

    for cls, fn in saved:
        cls.train = wrap(fn)
    try:
        yield acc
    finally:
        for cls, fn in saved:
            cls.train = fn


def run_train(
    c: Case, timesteps: int, seed: int, root: Path, tag: str, acc: list[float]
) -> tuple[Any, float, float]:
    """One ``train`` call of case ``c``: its TrainResult, the update time and the wall time
    of the whole call."""
    out = root / f"{tag}-{c.algo}-{c.vec}-{c.observation}"
    acc[0] = 0.0
    t0 = time.perf_counter()
    res = rl.train(
        c.algo,
        timesteps,
        seed,
        out,
        vec=c.vec,
        observation=c.observation,
        checkpoint_freq=0,
        progress_bar=False,
        verbose=False,
    )
    return res, acc[0], time.perf_counter() - t0


def hyperparams(algo: str) -> tuple[int, int, dict[str, Any] | None, float, dict[str, Any]]:
    """The shipped zoo entry's n_envs, n_steps, normalize (None: off), gamma, env_kwargs."""
    hp = rl.load_hyperparams(algo)
    norm = hp.get("normalize", False)
    norm = {} if norm is True else (norm if isinstance(norm, dict) else None)
    kw = rl.conf_env_kwargs(rl.conf_file_for(algo))
    return (
        int(hp.get("n_envs", 1)),
        int(hp.get("n_steps", 2048)),
        norm,
        float(hp.get("gamma", 0.99)),
        kw,
    )


def env_only_rate(c: Case, seed: int) -> float:
    """Env steps/s of the case's VecEnv (+ VecNormalize) stepped alone with uniform random
    actions for one rollout (``n_steps`` steps of the ``n_envs`` envs), after a few
    untimed steps."""
    from stable_baselines3.common.vec_env import VecNormalize

    n, n_steps, norm, gamma, kw = hyperparams(c.algo)
    env = rl.make_vec_env_for(n, seed, c.vec, c.observation, kw)
    if norm is not None:
        env = VecNormalize(env, **{"gamma": gamma, **norm})
    try:
        rng = np.random.default_rng(seed)
        acts = rng.uniform(-1.0, 1.0, (N_ACTION_BATCHES, n, 4)).astype(np.float32)
        env.reset()
        for i in range(8):
            env.step(acts[i % N_ACTION_BATCHES])
        step = env.step
        t0 = time.perf_counter()
        for i in range(n_steps):
            step(acts[i % N_ACTION_BATCHES])
        dt = time.perf_counter() - t0
    finally:
        env.close()
    return n * n_steps / dt


def machine_info() -> dict[str, Any]:
    """Interpreter, library versions and CPU facts of this run."""
    return _common.machine_info(
        "numpy", "torch", "stable_baselines3", "sb3_contrib", "gymnasium", "ftc_gym"
    )


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--timesteps",
        type=int,
        default=245_760,
        help="env steps per round of PPO on the native env (default 245760 = "
        "60 rollouts of 8 x 512)",
    )
    p.add_argument(
        "--baseline-timesteps",
        type=int,
        default=40_960,
        help="env steps per round on DummyVecEnv / SubprocVecEnv (default 40960 = 10 rollouts)",
    )
    p.add_argument("--repeats", type=int, default=1, help="rounds (every case once each)")
    p.add_argument(
        "--observation",
        nargs="+",
        choices=OBSERVATIONS,
        default=["estimate"],
        help="observation regime(s) of the PPO cases (default estimate)",
    )
    p.add_argument("--subproc", action="store_true", help="also PPO on SubprocVecEnv")
    p.add_argument(
        "--recurrent",
        action="store_true",
        help="also RecurrentPPO (ppo_lstm) on the native env, raw observation",
    )
    p.add_argument(
        "--recurrent-timesteps",
        type=int,
        default=40_960,
        help="env steps per round of RecurrentPPO (default 40960)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--no-warmup", action="store_true", help="skip the untimed one-rollout run per case"
    )
    p.add_argument(
        "--no-env-only",
        action="store_true",
        help="skip timing the VecEnvs alone (random actions, no policy)",
    )
    p.add_argument("--json", default=None, metavar="PATH", help="also write JSON to PATH")
    args = p.parse_args(argv)
    if (
        min(args.timesteps, args.baseline_timesteps, args.recurrent_timesteps, args.repeats) < 1
        or args.seed < 0
    ):
        p.error(
            "--timesteps, --baseline-timesteps, --recurrent-timesteps and --repeats "
            "must be >= 1, --seed >= 0"
        )
    args.observation = list(dict.fromkeys(args.observation))
    return args


def fmt_rate(r: float) -> str:
    return f"{r:,.0f}"


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    info = machine_info()
    _common.print_machine(info)
    cases = make_cases(args)
    n, n_steps, _, _, _ = hyperparams("ppo")
    print(
        f"settings: ppo.yml {n} envs x {n_steps} steps per rollout; native "
        f"{args.timesteps:,d} steps, {BASELINE_VEC}{'/subproc' if args.subproc else ''} "
        f"{args.baseline_timesteps:,d}"
        + (f", ppo_lstm {args.recurrent_timesteps:,d}" if args.recurrent else "")
        + f" per round; observation {args.observation}; repeats={args.repeats} "
        f"seed={args.seed} warmup={'off' if args.no_warmup else 'one rollout per case'} "
        f"order=round-robin",
        flush=True,
    )

    t_all = time.perf_counter()
    with (
        tempfile.TemporaryDirectory(prefix="bench_training_") as tmp,
        timed_updates([c.algo for c in cases]) as acc,
    ):
        root = Path(tmp)
        if not args.no_warmup:
            for c in cases:
                t0 = time.perf_counter()
                run_train(c, 1, args.seed, root, "warmup", acc)
                if not args.no_env_only:
                    env_only_rate(c, args.seed)
                print(
                    f"  warm-up {c.label:<17} {c.observation:<16} "
                    f"{time.perf_counter() - t0:6.2f} s",
                    flush=True,
                )
        for r in range(args.repeats):
            for c in cases:
                gc.collect()
                res, upd, call = run_train(c, c.timesteps, args.seed, root, f"r{r}", acc)
                c.rates.append(res.fps)
                c.done.append(res.timesteps)
                c.learn_s.append(res.wall_time_s)
                c.update_s.append(upd)
                c.call_s.append(call)
                if not args.no_env_only:
                    gc.collect()
                    c.env_rates.append(env_only_rate(c, args.seed))
                print(
                    f"  round {r + 1}: {c.label:<17} {c.observation:<16} "
                    f"{res.timesteps:>9,d} steps in {res.wall_time_s:7.2f} s: "
                    f"{fmt_rate(res.fps):>7} steps/s",
                    flush=True,
                )
    total_s = time.perf_counter() - t_all
    import torch

    threads = torch.get_num_threads()
    load_end = _common.load_average()

    base = {c.observation: c for c in cases if c.algo == "ppo" and c.vec == BASELINE_VEC}
    print()
    head = (
        f"{'case':<17} {'observation':<16} {'steps/round':>11} {'median steps/s':>15} "
        f"{'best steps/s':>13} {'vs dummy (median / best)':>25} {'us/step':>8} "
        f"{'collect':>8} {'update':>8} {'env alone':>10} {'target':>9}"
    )
    print(head)
    print("-" * len(head))
    rows: list[dict[str, Any]] = []
    for c in cases:
        b = base.get(c.observation) if c.algo == "ppo" else None
        ratio = None if b is None else (c.median / b.median, c.best / b.best)
        learn = c.us_per_step(c.learn_s)
        update = c.us_per_step(c.update_s)
        env_us = 1e6 / statistics.median(c.env_rates) if c.env_rates else None
        target = c.algo == "ppo" and c.vec == "native"
        rs = "" if ratio is None else f"{ratio[0]:.2f}x / {ratio[1]:.2f}x"
        es = "" if env_us is None else f"{env_us:10.1f}"
        print(
            f"{c.label:<17} {c.observation:<16} {statistics.median(c.done):>11,.0f} "
            f"{fmt_rate(c.median):>15} {fmt_rate(c.best):>13} {rs:>25} {learn:>8.1f} "
            f"{learn - update:>8.1f} {update:>8.1f} {es:>10} "
            f"{'>= 10,000' if target else '':>9}"
        )
        rows.append(
            {
                "algo": c.algo,
                "vec": c.vec,
                "observation": c.observation,
                "timesteps_asked": c.timesteps,
                "timesteps": c.done,
                "steps_per_s": c.rates,
                "median_steps_per_s": c.median,
                "best_steps_per_s": c.best,
                "ratio_vs_dummy_median_best": ratio,
                "learn_s": c.learn_s,
                "update_s": c.update_s,
                "train_call_s": c.call_s,
                "us_per_step": learn,
                "collect_us_per_step": learn - update,
                "update_us_per_step": update,
                "env_only_steps_per_s": c.env_rates,
                "env_only_us_per_step": env_us,
            }
        )
    print(
        "(us per env step, medians over the rounds: the whole learn = collect + update; "
        "'env alone' = the VecEnv + VecNormalize with random actions, no policy)"
    )
    if args.repeats > 1:
        print()
        print("per-round steps/s (in measured order):")
        for c in cases:
            print(
                f"  {c.label:<17} {c.observation:<16} " + " ".join(f"{x:>9,.0f}" for x in c.rates)
            )

    print()
    verdicts = []
    overall = True
    for c in cases:
        if not (c.algo == "ppo" and c.vec == "native"):
            continue
        ok = c.median >= TARGET_RATE
        overall = overall and ok
        b = base[c.observation]
        obs = "" if args.observation == ["estimate"] else f" ({c.observation})"
        line = (
            f"PPO on the native vector env{obs}: {fmt_rate(c.median)} steps/s "
            f"(target >= {TARGET_RATE:,.0f}): {'PASS' if ok else 'FAIL'}; "
            f"{c.median / b.median:.2f}x DummyVecEnv "
            f"({fmt_rate(b.median)} steps/s)"
        )
        print(line)
        verdicts.append(
            f"{c.observation} {fmt_rate(c.median)} steps/s >= "
            f"{TARGET_RATE:,.0f}: {'PASS' if ok else 'FAIL'} "
            f"({c.median / b.median:.2f}x DummyVecEnv)"
        )
        learn, update = c.us_per_step(c.learn_s), c.us_per_step(c.update_s)
        parts = (
            f"  of its {learn:.1f} us per env step: collect {learn - update:.1f} "
            f"({(learn - update) / learn:.0%}), update {update:.1f} "
            f"({update / learn:.0%})"
        )
        if c.env_rates:
            env_us = 1e6 / statistics.median(c.env_rates)
            parts += f"; the env alone takes {env_us:.1f} ({env_us / learn:.0%})"
        print(parts)
        budget = 1e6 / TARGET_RATE
        print(
            f"  the target allows {budget:.1f} us per env step; the update alone takes {update:.1f}"
        )
    for c in cases:
        if c.algo == "ppo_lstm":
            print(
                f"RecurrentPPO (ppo_lstm) on the native vector env, raw observation: "
                f"{fmt_rate(c.median)} steps/s (for information)"
            )
    print()
    print(f"RESULT: {'PASS' if overall else 'FAIL'} -- " + "; ".join(verdicts))
    print(f"torch threads {threads}; load average at the end {load_end}; total {total_s:.1f} s")

    if args.json:
        out = {
            "machine": info,
            "settings": vars(args),
            "results": rows,
            "target_steps_per_s": TARGET_RATE,
            "pass": overall,
            "torch_threads": threads,
            "load_average_end": load_end,
            "total_s": total_s,
        }
        _common.write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
