"""Env-steps per second of the native vector env against SyncVectorEnv and CartPole's.

What it measures, in one run, for N robots per step (``--sizes``, default 1 64 1024
16384), all with the estimated-state observation (the default ``FTCMecanum-v0``):

1. ``native``: ``gymnasium.make_vec("FTCMecanum-v0", num_envs=N,
   vectorization_mode="vector_entry_point")`` (:class:`ftc_gym.vector.FTCMecanumVectorEnv`,
   single-threaded, the default);
2. ``native+threads``: the same with ``threads=True`` (numba's threads);
3. ``sync``: ``gymnasium.vector.SyncVectorEnv([lambda: gymnasium.make("FTCMecanum-v0")] * N)``
   -- a Python loop over N single envs (skipped at N = 16384 unless ``--sync-all``:
   a round there takes minutes);
4. ``cartpole``: ``gymnasium.make_vec("CartPole-v1", num_envs=N,
   vectorization_mode="vector_entry_point")``, Gymnasium's numpy-vectorized CartPole, for
   scale.

Method: every env is built and reset with ``seed`` first, then warmed up (numba
compilation / cache loading and first-call checks are excluded); the warm-up also
calibrates the steps per round so a round takes about ``--round-time`` seconds (the
noise is drawn inside the control kernel, every step, so any round length carries its
full cost). The actions are precomputed (16
fixed random batches, cycled); episode ends are handled by each env's default autoreset
(NEXT_STEP), whose resets are part of the timed loop as in a rollout. Then all cases are
measured round-robin (``A B C ... A B C ...``, ``gc.collect()`` before each block) for
``--repeats`` rounds, so load from other processes on a shared machine hits all of them
alike. Reported per case:
the median and the best round (env-steps/s = N x steps / wall time) and the same as us
per env-step; per N the ratio native / sync (median / median and best / best).

Targets (at N = 1024, for each native variant): >= 1e6 env-steps/s (<= 1 us per
env-step) and >= 20x SyncVectorEnv. A target is met when both the median- and the
best-based number meet it; ``RESULT: PASS`` when some native variant meets both targets.
The exit code is 0 regardless: this is a benchmark, not a test.

``--profile N`` then times the parts of the native env's step at N robots (threads off;
see :func:`profile`), to show what to optimise.

Run: ``.venv/bin/python benchmarks/bench_vector.py [--sizes 1 64 1024 16384] [--repeats R]
[--round-time S] [--sync-all] [--profile 1024] [--only-profile] [--json PATH]``.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numba as nb
import numpy as np

import ftc_gym
from ftc_gym.env import reward_terms
from ftc_gym.estimation.localizer import FilterModel, localize_step, localize_step_parallel
from ftc_gym.simulator import (
    T_CROSS,
    T_OFF,
    T_PROGRESS,
    T_REACHED,
    W_CAM,
    W_OBS,
    W_STATE,
    W_TASK,
    W_WHEELS,
    control_step,
    control_step_parallel,
)
from ftc_gym.vector import FTCMecanumVectorEnv

ENV_ID = "FTCMecanum-v0"
N_ACTION_BATCHES = 16
TARGET_RATE = 1e6  # env-steps/s at N = 1024
TARGET_RATIO = 20.0  # native / SyncVectorEnv at N = 1024
TARGET_N = 1024


@dataclass
class Case:
    """One vector env under test."""

    label: str
    n: int
    build: Callable[[], gym.vector.VectorEnv]
    actions: np.ndarray
    block: int = 1  # steps per round are a multiple of this
    env: gym.vector.VectorEnv | None = None
    steps: int = 0
    rates: list[float] = field(default_factory=list)  # env-steps/s per round

    @property
    def median(self) -> float:
        return statistics.median(self.rates)

    @property
    def best(self) -> float:
        return max(self.rates)


def native(n: int, threads: bool) -> Callable[[], gym.vector.VectorEnv]:
    return lambda: gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                                threads=threads)  # fmt: skip


def sync(n: int) -> Callable[[], gym.vector.VectorEnv]:
    return lambda: gym.vector.SyncVectorEnv([lambda: gym.make(ENV_ID) for _ in range(n)])


def cartpole(n: int) -> Callable[[], gym.vector.VectorEnv]:
    return lambda: gym.make_vec("CartPole-v1", num_envs=n, vectorization_mode="vector_entry_point")


def make_cases(sizes: Sequence[int], sync_all: bool, seed: int) -> list[Case]:
    rng = np.random.default_rng(seed)
    cases = []
    for n in sizes:
        ftc = rng.uniform(-1.0, 1.0, (N_ACTION_BATCHES, n, 4)).astype(np.float32)
        cp = rng.integers(0, 2, (N_ACTION_BATCHES, n))
        cases.append(Case("native", n, native(n, False), ftc))
        cases.append(Case("native+threads", n, native(n, True), ftc))
        if n < 16384 or sync_all:
            cases.append(Case("sync", n, sync(n), ftc))
        cases.append(Case("cartpole", n, cartpole(n), cp))
    return cases


def run_steps(env: gym.vector.VectorEnv, actions: np.ndarray, steps: int) -> float:
    """Wall time (s) of ``steps`` steps cycling the precomputed ``actions``."""
    step = env.step
    k = len(actions)
    t0 = time.perf_counter()
    for i in range(steps):
        step(actions[i % k])
    return time.perf_counter() - t0


def machine_info() -> dict[str, Any]:
    """Interpreter, library versions and CPU facts of this run."""
    import numba

    try:
        usable: int | None = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = None
    try:
        load: list[float] | None = [round(x, 2) for x in os.getloadavg()]
    except (AttributeError, OSError):
        load = None
    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "numba_threads": numba.get_num_threads(),
        "gymnasium": gym.__version__,
        "ftc_gym": ftc_gym.__version__,
        "cpu_count": os.cpu_count(),
        "cpus_usable": usable,
        "load_average_1_5_15min": load,
    }


def fmt_rate(r: float) -> str:
    return f"{r:,.0f}"


# -- profile ---------------------------------------------------------------------------
def _time_us(fn: Callable[[], Any], calls: int, rounds: int = 7,
             setup: Callable[[], Any] | None = None) -> float:  # fmt: skip
    """Median over ``rounds`` of the mean wall time (us) of ``calls`` calls of ``fn``
    (``setup`` runs untimed before each round)."""
    out = []
    for _ in range(rounds):
        if setup is not None:
            setup()
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        out.append((time.perf_counter() - t0) / calls * 1e6)
    return statistics.median(out)


def _timed(acc: dict[str, float], name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
    """``fn`` with its wall time added to ``acc[name]`` (about 0.2 us overhead a call)."""

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        acc[name] += time.perf_counter() - t0
        return out

    return wrapper


def profile(n: int, seed: int) -> dict[str, list[tuple[str, float]]]:
    """Where the time of ``FTCMecanumVectorEnv.step`` goes at ``n`` robots (threads off).

    ``"in_situ"``: a rollout (random actions, NEXT_STEP autoreset) with timers around the
    env's kernels (the control step draws its own noise), the autoreset, the info and
    observation builders and ``reward_terms`` -- measured inside real steps, so cache
    effects are as in use. The rest is the numpy glue of ``step`` (action copy, the
    kernel inputs' ``astype`` and ``reshape`` copies, flags). ``"isolated"``: single
    pieces re-run on copies of the env's arrays (warm caches), to split the rest and the
    filter. Values: us per step.
    The internals named here (``_work``, ``_fw``, ...) are private: a profile, not an API.
    """
    import ftc_gym.vector as vec

    env = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point")
    assert isinstance(env, FTCMecanumVectorEnv)
    env.reset(seed=seed)
    acts = np.random.default_rng(seed).uniform(-1, 1, (N_ACTION_BATCHES, n, 4))
    acts = acts.astype(np.float32)
    for k in range(300):  # warm: a few hundred steps, episodes already ending
        env.step(acts[k % N_ACTION_BATCHES])
    nz = env._noise
    steps = 768

    # -- in situ
    names = {
        "_control": "kernel control_step",
        "_localize": "kernel localize_step",
        "_info": "info building (_info, incl. summarize_batch at episode ends)",
        "_observation": "observation astype(float32) (_observation)",
        "_reset_one": "autoreset: _reset_one (start state + noise stream states)",
        "_finish_resets": "autoreset: _finish_resets (sense + localize_reset)",
    }
    acc = dict.fromkeys([*names.values(), "reward_terms"], 0.0)
    saved = {attr: env.__dict__.get(attr) for attr in names}
    for attr, name in names.items():
        setattr(env, attr, _timed(acc, name, getattr(env, attr)))
    vec.reward_terms = _timed(acc, "reward_terms", reward_terms)
    try:
        gc.collect()
        t0 = time.perf_counter()
        for k in range(steps):
            env.step(acts[k % N_ACTION_BATCHES])
        total = time.perf_counter() - t0
    finally:  # the env's own methods back (instance attributes or the class's)
        vec.reward_terms = reward_terms
        for attr, orig in saved.items():
            if orig is None:
                delattr(env, attr)
            else:
                setattr(env, attr, orig)
    in_situ = [("env.step (total)", total / steps * 1e6)]
    in_situ += [(k, v / steps * 1e6) for k, v in acc.items()]
    in_situ.append(("rest: numpy glue of step (see isolated)",
                    (total - sum(acc.values())) / steps * 1e6))  # fmt: skip

    # -- isolated pieces (warm caches)
    calls = max(5, 20000 // n)
    wk = env._work
    iso: list[tuple[str, float]] = []
    iso.append(("action np.array(float64) copy + shape check", _time_us(
        lambda: np.array(acts[0], dtype=np.float64).shape == (n, 4), calls)))  # fmt: skip
    iso.append(("localize inputs: raw astype(float32)",
                _time_us(lambda: wk[:, W_OBS:W_TASK].astype(np.float32), calls)))  # fmt: skip
    iso.append(("localize inputs: cam astype(int64)",
                _time_us(lambda: wk[:, W_CAM].astype(np.int64), calls)))  # fmt: skip
    iso.append(("localize inputs: wheels + truth reshape(-1) (copies)", _time_us(
        lambda: (wk[:, W_WHEELS:W_OBS].reshape(-1), wk[:, W_STATE:W_WHEELS].reshape(-1)),
        calls)))  # fmt: skip
    cfg = env.config
    ticks = env._ticks

    def flags() -> Any:
        t = wk[:, W_TASK : W_TASK + 5]
        reached = t[:, T_REACHED] > 0.0
        off = t[:, T_OFF] > 0.0
        terms = reward_terms(t[:, T_PROGRESS], t[:, T_CROSS], reached, off, cfg)
        r = terms["progress"] + terms["cross_track"] + terms["time"] + terms["goal"]
        r = r + terms["off_field"]
        term = reached | off
        trunc = (ticks >= env._max_ticks) & ~term
        return terms, r.astype(np.float64), term, trunc, term | trunc

    iso.append(("rewards + flags (reward_terms and the numpy around it)",
                _time_us(flags, calls)))  # fmt: skip
    terms = flags()[0]
    none = np.zeros(n, dtype=np.bool_)
    some = none.copy()
    some[::100] = True
    iso.append(("_info, no episode end", _time_us(lambda: env._info(terms, none), calls)))
    iso.append(("_info, 1% of sub-envs ended (summarize_batch)",
                _time_us(lambda: env._info(terms, some), calls)))  # fmt: skip

    from ftc_gym.noise import fill_normals

    w = wk.copy()
    st = nz.state.copy()
    packed = env.model.packed
    flat = np.array(acts[0], dtype=np.float64).reshape(-1)
    iso.append(("kernel control_step (warm caches)", _time_us(
        lambda: control_step(w, flat, packed, st, 1), calls)))  # fmt: skip

    @nb.njit(cache=False)
    def draw_all(st: np.ndarray, out: np.ndarray, k: int) -> None:
        for i in range(st.shape[0]):
            for j in range(3):
                fill_normals(st[i], 4 * j, out, 0, k // 3)

    st0 = nz.state.copy()
    buf = np.empty(env._work.shape[1])
    k66 = 6 * env._substeps + 6
    draw_all(st0, buf, k66)
    iso.append((f"  of which its {k66} standard normals per robot (ftc_gym.noise)",
                _time_us(lambda: draw_all(st0, buf, k66), calls)))  # fmt: skip
    fw = env._fw.copy()
    fobs = env._fobs.copy()
    raw = wk[:, W_OBS:W_TASK].astype(np.float32).reshape(-1)
    cam = wk[:, W_CAM].astype(np.int64)
    wheels = wk[:, W_WHEELS:W_OBS].reshape(-1)
    truth = wk[:, W_STATE:W_WHEELS].reshape(-1)
    fm = env.filter_model.packed
    iso.append(("kernel localize_step (warm caches)", _time_us(
        lambda: localize_step(fw, wheels, raw, cam, truth, fm, fobs, 1), calls)))  # fmt: skip
    fm_model = FilterModel.from_config(cfg, env.filter_config, "model").packed
    fw_m = env._fw.copy()
    iso.append(("  localize_step, mode 'model' (predict + score + obs, no update)", _time_us(
        lambda: localize_step(fw_m, wheels, raw, cam, truth, fm_model, fobs, 1),
        calls)))  # fmt: skip
    nt = nb.get_num_threads()
    iso.append((f"kernel control_step_parallel ({nt} threads)", _time_us(
        lambda: control_step_parallel(w, flat, packed, st, nt), calls)))  # fmt: skip
    iso.append((f"kernel localize_step_parallel ({nt} threads)", _time_us(
        lambda: localize_step_parallel(fw, wheels, raw, cam, truth, fm, fobs, nt),
        calls)))  # fmt: skip
    raw_env = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                           observation="raw")  # fmt: skip
    raw_env.reset(seed=seed)
    for _ in range(300):
        raw_env.step(acts[0])
    iso.append(("env.step with observation='raw' (no filter), total", _time_us(
        lambda: raw_env.step(acts[0]), 256, rounds=3)))  # fmt: skip
    return {"in_situ": in_situ, "isolated": iso}


def print_profile(n: int, prof: dict[str, list[tuple[str, float]]]) -> None:
    total = prof["in_situ"][0][1]
    head = f"  {'part':<66} {'us/step':>9} {'ns/env-step':>11} {'% of step':>9}"
    for key, title in (("in_situ", "in situ (timers inside a rollout)"),
                       ("isolated", "isolated pieces (warm caches)")):  # fmt: skip
        print()
        print(f"profile of FTCMecanumVectorEnv.step at N={n}, threads off -- {title}:")
        print(head)
        print("  " + "-" * (len(head) - 2))
        for name, us in prof[key]:
            print(f"  {name:<66} {us:>9.1f} {us / n * 1e3:>11.1f} {us / total * 100:>8.1f}%")


# -- main ------------------------------------------------------------------------------
def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 16384],
                   help="numbers of robots N")  # fmt: skip
    p.add_argument("--repeats", type=int, default=5, help="interleaved rounds")
    p.add_argument("--round-time", type=float, default=0.4,
                   help="target seconds per timed round (sets the steps per round)")  # fmt: skip
    p.add_argument("--min-steps", type=int, default=5, help="minimum steps per round")
    p.add_argument("--sync-all", action="store_true",
                   help="also run SyncVectorEnv at N >= 16384 (slow)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--profile", type=int, default=0, metavar="N",
                   help="also time the parts of the native step at N robots")  # fmt: skip
    p.add_argument("--only-profile", action="store_true", help="skip the benchmark")
    p.add_argument("--json", default=None, metavar="PATH", help="also write JSON to PATH")
    args = p.parse_args(argv)
    if min(args.sizes) < 1 or args.repeats < 1 or args.round_time <= 0 or args.min_steps < 1:
        p.error("--sizes >= 1, --repeats >= 1, --round-time > 0, --min-steps >= 1")
    if args.only_profile and not args.profile:
        p.error("--only-profile needs --profile N")
    return args


def benchmark(args: argparse.Namespace) -> dict[str, Any]:
    cases = make_cases(args.sizes, args.sync_all, args.seed)
    for c in cases:
        t0 = time.perf_counter()
        c.env = c.build()
        c.env.reset(seed=args.seed)
        built = time.perf_counter() - t0
        # warm-up: compile / load caches, then calibrate the steps per round
        run_steps(c.env, c.actions, 3)
        probe = max(2, min(300, int(20000 / c.n)))
        dt = run_steps(c.env, c.actions, probe)
        c.steps = max(args.min_steps, round(args.round_time * probe / dt))
        c.steps = -(-c.steps // c.block) * c.block
        print(f"  built {c.label:<15} N={c.n:<6} in {built:6.2f} s; "
              f"{c.steps} steps per round", flush=True)  # fmt: skip
    for _ in range(args.repeats):
        for c in cases:
            assert c.env is not None
            gc.collect()
            dt = run_steps(c.env, c.actions, c.steps)
            c.rates.append(c.n * c.steps / dt)
    for c in cases:
        assert c.env is not None
        c.env.close()
        c.env = None

    print()
    head = (f"{'N':>6}  {'env':<15} {'median env-steps/s':>19} {'best env-steps/s':>17} "
            f"{'median us/env-step':>19} {'best us/env-step':>17} {'steps/round':>11}")  # fmt: skip
    print(head)
    print("-" * len(head))
    for c in cases:
        print(f"{c.n:>6}  {c.label:<15} {fmt_rate(c.median):>19} {fmt_rate(c.best):>17} "
              f"{1e6 / c.median:>19.3f} {1e6 / c.best:>17.3f} {c.steps:>11}")  # fmt: skip
    print()
    print("per-round env-steps/s (in measured order):")
    for c in cases:
        print(f"  N={c.n:<6} {c.label:<15} " + " ".join(f"{r:>11,.0f}" for r in c.rates))

    by = {(c.label, c.n): c for c in cases}
    print()
    print("ratios (median / best):")
    ratios: dict[str, Any] = {}
    for n in args.sizes:
        for lab in ("native", "native+threads"):
            nat = by[(lab, n)]
            parts = []
            for other in ("sync", "cartpole"):
                o = by.get((other, n))
                if o is None:
                    continue
                rm, rb = nat.median / o.median, nat.best / o.best
                ratios[f"{lab}/{other}@{n}"] = (rm, rb)
                parts.append(f"{lab}/{other} = {rm:6.2f}x / {rb:6.2f}x")
            print(f"  N={n:<6} " + "   ".join(parts))

    verdicts = []
    overall = False
    if TARGET_N in args.sizes:
        print()
        print(f"targets at N={TARGET_N}: >= {TARGET_RATE:.0e} env-steps/s (<= 1 us/env-step); "
              f">= {TARGET_RATIO:.0f}x SyncVectorEnv")  # fmt: skip
        for lab in ("native", "native+threads"):
            nat = by[(lab, TARGET_N)]
            ok_rate = nat.median >= TARGET_RATE and nat.best >= TARGET_RATE
            rm, rb = ratios[f"{lab}/sync@{TARGET_N}"]
            ok_ratio = rm >= TARGET_RATIO and rb >= TARGET_RATIO
            w1, w2 = ("PASS" if ok_rate else "FAIL"), ("PASS" if ok_ratio else "FAIL")
            print(f"  {lab:<15} rate {fmt_rate(nat.median)} / {fmt_rate(nat.best)} env-steps/s "
                  f"(median / best): {w1};  vs sync {rm:.1f}x / {rb:.1f}x: {w2}")  # fmt: skip
            verdicts.append(f"{lab}: rate {w1}, ratio {w2}")
            overall = overall or (ok_rate and ok_ratio)
        print()
        print(f"RESULT: {'PASS' if overall else 'FAIL'} -- " + "; ".join(verdicts))
    return {
        "results": [
            {
                "label": c.label,
                "n": c.n,
                "steps_per_round": c.steps,
                "env_steps_per_s": c.rates,
                "median": c.median,
                "best": c.best,
            }
            for c in cases
        ],  # fmt: skip
        "ratios_median_best": ratios,
        "pass": overall if TARGET_N in args.sizes else None,
    }


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    info = machine_info()
    print("machine:")
    for k, v in info.items():
        print(f"  {k:<24} {v}")
    out: dict[str, Any] = {"machine": info, "settings": vars(args)}
    if not args.only_profile:
        print(
            f"settings: sizes={args.sizes} repeats={args.repeats} "
            f"round-time={args.round_time} s seed={args.seed} order=round-robin",
            flush=True,
        )
        out["benchmark"] = benchmark(args)
    if args.profile:
        prof = profile(args.profile, args.seed)
        print_profile(args.profile, prof)
        out["profile_us_per_step"] = {k: dict(v) for k, v in prof.items()}
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=2)
            fh.write("\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
