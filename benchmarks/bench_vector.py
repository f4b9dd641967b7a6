"""Env-steps per second of the native vector env against SyncVectorEnv and CartPole's.

What it measures, in one run, for N robots per step (``--sizes``, default 1 64 1024
16384) and two workloads (``--workloads``, default both), all with the estimated-state
observation (the default ``FTCMecanum-v0``):

1. ``native``: ``gymnasium.make_vec("FTCMecanum-v0", num_envs=N,
   vectorization_mode="vector_entry_point")`` (:class:`ftc_gym.vector.FTCMecanumVectorEnv`
   on the C core, single-threaded, the default);
2. ``native+threads``: the same with ``threads=True`` (the C core's OpenMP threads, one
   per usable core: 2 on the machine this was written on);
3. ``sync``: ``gymnasium.vector.SyncVectorEnv([lambda: gymnasium.make("FTCMecanum-v0")] * N)``
   -- a Python loop over N single envs (skipped at N >= 16384 unless ``--sync-all``:
   a round there takes minutes);
4. ``cartpole``: ``gymnasium.make_vec("CartPole-v1", num_envs=N,
   vectorization_mode="vector_entry_point")``, Gymnasium's numpy-vectorized CartPole, for
   scale.

Workloads: ``random`` (16 fixed batches of uniform wheel commands in [-1, 1], cycled; the
robots jitter near the start, where a wall image is mostly in view: camera fixes on
~70-85% of robot-steps; they end at the 15 s time limit or when they drift off the
field) and ``driving`` (all four wheels at a constant 0.8 for every robot: each drives
forward across the field, has an image in view near the start only (~19% of
robot-steps), leaves the field after about 500 steps and is autoreset). Robots that
drive together cross the field together, so the cost of a step would depend on where
in the crossing a round falls; so before the timed steps, the driving robots are
staggered: in ``STAGGER`` = 512 untimed steps robot i stands still for its first
``i * 512 // N`` steps (``--no-stagger``: all start together). CartPole gets random 0/1
actions and, for ``driving``, always 1.

Method: every env is built and reset with ``seed`` (and, driving, staggered), then warmed
up (first-call checks and cache loading are excluded); the warm-up also calibrates the
steps per round so a round takes about ``--round-time`` seconds (the noise is drawn
inside the C step, every step, so any round length carries its full cost). Episode ends
are handled by each env's default autoreset (NEXT_STEP), whose resets are part of the
timed loop as in a rollout.
All cases are measured round-robin (``A B C ... A B C ...``, ``gc.collect()`` before each
block) for ``--repeats`` rounds, so load from other processes on a shared machine hits
all of them alike. After the rounds, an untimed pass of one round's steps per FTC case
counts the episode ends (= autoresets), reported per 1000 env-steps and per second (at
the median rate). Reported per case: the median and the best round (env-steps/s = N x
steps / wall time) and the same as us per env-step; per N the ratios native / sync,
native / cartpole and native+threads / native (median / median and best / best).

Targets (issue "Core v2", at N = 1024, each workload): ``native`` (one thread) >= 1.8e6
env-steps/s (<= 0.556 us per env-step) and >= 45x SyncVectorEnv; ``native+threads`` >=
1.7x ``native``. A target is met when both the median- and the best-based number meet
it; ``RESULT: PASS`` when every target is met in every workload. The exit code is 0
regardless: this is a benchmark, not a test.

``--profile N`` then shows, at N robots and threads off, what the step costs at the
public level (see :func:`profile`): the bare C calls (``CoreSimulator.step`` alone, and
with the localizer's ``step``) against the env with ``observation="raw"`` and the default
env, so the Python overhead around the kernels per robot-step is visible; the env with
the camera disabled and with ``off_field_ends_episode=False``; the camera fixes and
episode ends counted; and per-step traces of the default env (steps classed by whether
any sub-env ended or was autoreset in them; the cost per ended and per reset sub-env),
so the difference between the workloads can be put down to its causes.

Run: ``.venv/bin/python benchmarks/bench_vector.py [--sizes 1 64 1024 16384] [--repeats R]
[--workloads random driving] [--round-time S] [--sync-all] [--no-stagger] [--profile 1024]
[--profile-repeats R] [--profile-round-time S] [--only-profile] [--json PATH]``.
"""

from __future__ import annotations

import argparse
import gc
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import _common  # noqa: I001  (this folder: python benchmarks/<script>.py)
import gymnasium as gym
import numpy as np

from ftc_gym.config import EnvConfig, FilterConfig, make_config
from ftc_gym.core import CoreSimulator

ENV_ID = "FTCMecanum-v0"
N_ACTION_BATCHES = 16
DRIVE = 0.8  # the driving workload's wheel command, all four wheels
WORKLOADS = ("random", "driving")
TARGET_RATE = 1.8e6  # env-steps/s at N = 1024, one thread
TARGET_RATIO = 45.0  # native / SyncVectorEnv at N = 1024
TARGET_THREADS = 1.7  # native+threads / native at N = 1024
TARGET_N = 1024
MODE = "model+odometry+camera"  # the default env's filter mode
STAGGER = 512  # driving: robot i starts i * STAGGER // N steps late (about one crossing)
WINDOW = 100  # steps per window of the profile's trace
TRACE_STEPS = 1600  # steps of each trace (three crossings of the field, one time limit)


@dataclass
class Case(_common.Rates):
    """One vector env under test."""

    label: str
    workload: str
    n: int
    build: Callable[[], gym.vector.VectorEnv]
    actions: np.ndarray
    stagger: bool = False  # spread the robots over a crossing first (see stagger_starts)
    env: gym.vector.VectorEnv | None = None
    steps: int = 0
    rates: list[float] = field(default_factory=list)  # env-steps/s per round
    ends: int = 0  # episode ends in the counting pass (of ``steps`` steps)

    @property
    def ends_per_env_step(self) -> float:
        return self.ends / (self.n * self.steps) if self.steps else 0.0


def native(n: int, threads: bool, **kw: Any) -> Callable[[], gym.vector.VectorEnv]:
    return lambda: gym.make_vec(
        ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", threads=threads, **kw
    )


def sync(n: int) -> Callable[[], gym.vector.VectorEnv]:
    return lambda: gym.vector.SyncVectorEnv([lambda: gym.make(ENV_ID) for _ in range(n)])


def cartpole(n: int) -> Callable[[], gym.vector.VectorEnv]:
    return lambda: gym.make_vec("CartPole-v1", num_envs=n, vectorization_mode="vector_entry_point")


def workload_actions(
    workload: str, n: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """The FTC action batches ``(16, n, 4)`` and CartPole's ``(16, n)`` of ``workload``."""
    if workload == "random":
        ftc = rng.uniform(-1.0, 1.0, (N_ACTION_BATCHES, n, 4)).astype(np.float32)
        cp = rng.integers(0, 2, (N_ACTION_BATCHES, n))
    elif workload == "driving":
        ftc = np.full((N_ACTION_BATCHES, n, 4), DRIVE, dtype=np.float32)
        cp = np.ones((N_ACTION_BATCHES, n), dtype=np.int64)
    else:
        raise ValueError(f"unknown workload {workload!r}")
    return ftc, cp


def make_cases(
    sizes: Sequence[int], workloads: Sequence[str], sync_all: bool, seed: int, stagger: bool
) -> list[Case]:
    rng = np.random.default_rng(seed)
    cases = []
    for w in workloads:
        st = stagger and w == "driving"
        for n in sizes:
            ftc, cp = workload_actions(w, n, rng)
            cases.append(Case("native", w, n, native(n, False), ftc, st))
            cases.append(Case("native+threads", w, n, native(n, True), ftc, st))
            if n < 16384 or sync_all:
                cases.append(Case("sync", w, n, sync(n), ftc, st))
            cases.append(Case("cartpole", w, n, cartpole(n), cp))
    return cases


def stagger_starts(step: Callable[[np.ndarray], Any], actions: np.ndarray) -> None:
    """Untimed: ``STAGGER`` steps in which robot i stands still (action 0) for its first
    ``i * STAGGER // N`` steps, then drives. Driving robots that start together cross
    the field together (camera fixes near the start only, all ending in the same step);
    spread over one crossing, every stretch of steps sees the same mix, as a rollout
    whose episodes began at different times does."""
    n = actions.shape[1]
    delay = np.arange(n) * STAGGER // n
    k = len(actions)
    for i in range(STAGGER):
        a = actions[i % k].copy()
        a[delay > i] = 0
        step(a)


def run_steps(env: gym.vector.VectorEnv, actions: np.ndarray, steps: int) -> float:
    """Wall time (s) of ``steps`` steps cycling the precomputed ``actions``."""
    step = env.step
    k = len(actions)
    t0 = time.perf_counter()
    for i in range(steps):
        step(actions[i % k])
    return time.perf_counter() - t0


def machine_info() -> dict[str, Any]:
    """Interpreter, library versions (numba's from its metadata: it is not imported) and
    CPU facts of this run."""
    return _common.machine_info("numpy", "numba", "gymnasium", "ftc_gym")


def fmt_rate(r: float) -> str:
    return f"{r:,.0f}"


# -- profile ---------------------------------------------------------------------------
def make_localizer(sim: CoreSimulator, config: EnvConfig) -> Any:
    """The filter (the paper's EKF, default mode), scoring and features on ``sim``'s robots
    as the vector env runs them: :class:`ftc_gym.estimation.localization.Localization`
    (``ftc_gym.core.CoreLocalizer`` in versions before it). Both have ``reset(mask)`` and
    ``step()``."""
    try:
        from ftc_gym.estimation.localization import Localization
    except ImportError:  # the C localizer's first binding
        from ftc_gym import core

        fm = core.CoreFilterModel.from_config(config, FilterConfig(), MODE)
        return core.CoreLocalizer(sim, fm)  # type: ignore[attr-defined]
    return Localization(sim, FilterConfig(), MODE)


class BareCore:
    """The C calls alone: ``CoreSimulator(config, n).step(actions)`` (and, ``with_filter``,
    the localizer's ``step()``, :func:`make_localizer`) in a loop. Robots that left the
    field, reached the goal or ran out of time are put back at the path's start between
    chunks of ``CHUNK`` steps, outside the timer, so the robots see what the env's robots
    see (the env restarts them one step after their end)."""

    CHUNK = 8

    def __init__(self, config: EnvConfig, n: int, with_filter: bool, seed: int) -> None:
        self.n = n
        self.sim = CoreSimulator(config, n)
        self.loc = make_localizer(self.sim, config) if with_filter else None
        self.rngs = [np.random.default_rng(seed + i) for i in range(n)]
        self.start = np.zeros(6)
        self.start[:3] = config.path.start
        self.max_ticks = config.timing.episode_ticks
        self.restarts = 0
        self.restart(np.ones(n, dtype=np.bool_))

    def restart(self, mask: np.ndarray) -> None:
        for i in np.flatnonzero(mask).tolist():
            self.sim.start_robot(i, self.start, 0.0, self.rngs[i])
        self.sim.reset(mask)
        if self.loc is not None:
            self.loc.reset(mask)

    def restart_due(self) -> None:
        t = self.sim.tasks
        due = (t["off_field"] > 0) | (t["reached_goal"] > 0)
        due |= self.sim.robots["tick"] >= self.max_ticks
        if due.any():
            self.restarts += int(np.count_nonzero(due))
            self.restart(due)

    def step_untimed(self, actions: np.ndarray) -> None:
        """One step and the restarts it makes due (for :func:`stagger_starts`)."""
        self.sim.step(actions)
        if self.loc is not None:
            self.loc.step()
        self.restart_due()

    def run(self, actions: np.ndarray, steps: int) -> float:
        """Wall time (s) of ``steps`` steps, the restarts between chunks excluded."""
        sim_step = self.sim.step
        loc_step = None if self.loc is None else self.loc.step
        k = len(actions)
        total = 0.0
        done = 0
        while done < steps:
            m = min(self.CHUNK, steps - done)
            t0 = time.perf_counter()
            if loc_step is None:
                for i in range(done, done + m):
                    sim_step(actions[i % k])
            else:
                for i in range(done, done + m):
                    sim_step(actions[i % k])
                    loc_step()
            total += time.perf_counter() - t0
            done += m
            self.restart_due()
        return total


def count_pass(env: gym.vector.VectorEnv, actions: np.ndarray, steps: int) -> tuple[int, int]:
    """Untimed: episode ends and camera fixes (``info["camera_fused"]``, 0 without a
    filter) in ``steps`` more steps."""
    k = len(actions)
    ends = fused = 0
    for i in range(steps):
        _, _, term, trunc, info = env.step(actions[i % k])
        ends += int(np.count_nonzero(term | trunc))
        if "camera_fused" in info:
            fused += int(np.count_nonzero(info["camera_fused"]))
    return ends, fused


STEP_CLASSES = (
    ("no end, no reset", False, False),
    ("ends only", True, False),
    ("resets only", False, True),
    ("ends and resets", True, True),
)


def trace(env: gym.vector.VectorEnv, actions: np.ndarray, steps: int) -> dict[str, Any]:
    """Time every step of a rollout of ``env`` (default NEXT_STEP autoreset).

    Each step is classed by whether any sub-env's episode ended in it (its info then
    carries ``is_success``, ``episode_end`` and the end-of-episode summary) and whether
    any sub-env was autoreset in it (those that ended the step before): per class the
    steps and their median time. The fit ``t = base + A [ended > 0] + B [reset > 0] +
    a ended + b reset`` (on the steps within 3x the median, so preempted steps do not
    weigh in) separates the cost per ended / reset sub-env (a, b) from the fixed cost of a
    step that has any (A, B); the bursts of robots that start together show a and b."""
    k = len(actions)
    ts = np.zeros(steps)
    ended = np.zeros(steps)
    resets = np.zeros(steps)
    pending = 0
    step = env.step
    for i in range(steps):
        t0 = time.perf_counter()
        _, _, term, trunc, _ = step(actions[i % k])
        ts[i] = time.perf_counter() - t0
        e = int(np.count_nonzero(term | trunc))
        ended[i] = e
        resets[i] = pending
        pending = e
    keep = ts <= 3.0 * np.median(ts)
    x = np.stack([np.ones(steps), ended > 0, resets > 0, ended, resets], axis=1)
    coef, *_ = np.linalg.lstsq(x[keep], ts[keep], rcond=None)
    n = env.num_envs
    win = [float(ts[i : i + WINDOW].mean()) / n * 1e9 for i in range(0, steps - WINDOW + 1, WINDOW)]
    classes = {}
    for name, e, r in STEP_CLASSES:
        m = ((ended > 0) == e) & ((resets > 0) == r)
        med = float(np.median(ts[m])) * 1e6 if m.any() else None
        classes[name] = {"steps": int(m.sum()), "median_us": med}
    base = classes["no end, no reset"]["median_us"]
    extra = 0.0  # us per step above the plain steps' median, averaged over all steps
    if base is not None:
        for c in classes.values():
            if c["median_us"] is not None:
                extra += c["steps"] * (c["median_us"] - base)
        extra /= steps
    return {
        "steps": steps,
        "ends": int(ended.sum()),
        "classes": classes,
        "extra_ns_per_robot_step": extra / n * 1e3,
        "window_ns_per_robot_step": win,
        "fit_us": dict(
            zip(
                ("base", "any_end", "any_reset", "per_ended", "per_reset"),
                (float(c) * 1e6 for c in coef),
                strict=True,
            )
        ),
    }


def profile(
    n: int, seed: int, workloads: Sequence[str], repeats: int, round_time: float, stagger: bool
) -> dict[str, Any]:
    """The step at the public level, at ``n`` robots, threads off, per workload.

    Rows, all measured round-robin for ``repeats`` rounds (after :func:`stagger_starts`
    for ``driving``):

    - the bare C calls (:class:`BareCore`): ``CoreSimulator.step`` alone, then with the
      localizer's ``step`` (:func:`make_localizer`); each also with the camera disabled;
    - the env with ``observation="raw"`` (simulation and sensors only);
    - the default env (plus the filter, scoring and features);
    - the default env with ``camera={"enabled": False}``, with
      ``off_field_ends_episode=False``, and with both.

    Values: us per step, the median and the best over the rounds. Then, untimed:

    - one round's steps of each env count its episode ends and camera fixes;
    - :func:`trace` (``TRACE_STEPS`` steps) of the timed default env classes its steps
      by ends and resets (driving robots staggered: the steady state);
    - :func:`trace` of a fresh default env, whose robots start together so the ends come
      in bursts, gives the cost per ended and per reset sub-env.
    """
    rng = np.random.default_rng(seed)
    nocam = {"camera": {"enabled": False}}
    nooff = {"off_field_ends_episode": False}
    rows: list[tuple[str, str, Callable[[np.ndarray, int], float], np.ndarray]] = []
    envs: dict[tuple[str, str], gym.vector.VectorEnv] = {}
    for w in workloads:
        acts = workload_actions(w, n, rng)[0]
        st = stagger and w == "driving"
        for key, cfg, flt in (
            ("C sim", make_config(), False),
            ("C sim+filter", make_config(), True),
            ("C sim, camera off", make_config(**nocam), False),
            ("C sim+filter, camera off", make_config(**nocam), True),
        ):
            b = BareCore(cfg, n, flt, seed)
            if st:
                stagger_starts(b.step_untimed, acts)
            rows.append((w, key, b.run, acts))
        for key, kw in (
            ("env raw", {"observation": "raw"}),
            ("env estimate", {}),
            ("env estimate, camera off", nocam),
            ("env estimate, off_field_ends_episode=False", nooff),
            ("env estimate, both", {**nocam, **nooff}),
        ):
            env = native(n, False, **kw)()
            env.reset(seed=seed)
            if st:
                stagger_starts(env.step, acts)
            envs[(w, key)] = env
            rows.append((w, key, lambda a, s, env=env: run_steps(env, a, s), acts))
    # warm-up and calibration, then the rounds
    steps: dict[tuple[str, str], int] = {}
    for w, key, fn, acts in rows:
        fn(acts, 8)
        probe = max(8, min(300, 20000 // n))
        dt = fn(acts, probe)
        steps[(w, key)] = max(8, round(round_time * probe / dt))
    times: dict[tuple[str, str], list[float]] = {(w, k): [] for w, k, _, _ in rows}
    for _ in range(repeats):
        for w, key, fn, acts in rows:
            gc.collect()
            s = steps[(w, key)]
            times[(w, key)].append(fn(acts, s) / s * 1e6)
    out: dict[str, Any] = {
        "n": n,
        "stagger": stagger,
        "rows": {},
        "counts": {},
        "trace_steady": {},
        "trace_together": {},
    }
    for (w, key), v in times.items():
        out["rows"].setdefault(w, {})[key] = {
            "median_us": statistics.median(v),
            "best_us": min(v),
            "samples_us": v,
        }
    for w, key, _, acts in rows:
        env = envs.get((w, key))
        if env is None:
            continue
        s = max(steps[(w, key)], 256)
        ends, fused = count_pass(env, acts, s)
        out["counts"].setdefault(w, {})[key] = {
            "ends_per_1000_env_steps": ends / (s * n) * 1e3,
            "camera_fixes_per_robot_step": fused / (s * n),
        }
        if key == "env estimate":
            out["trace_steady"][w] = trace(env, acts, TRACE_STEPS)
        env.close()
    for w in workloads:
        acts = workload_actions(w, n, np.random.default_rng(seed))[0]
        env = native(n, False)()
        env.reset(seed=seed)
        run_steps(env, acts, 3)
        env.reset(seed=seed)
        out["trace_together"][w] = trace(env, acts, TRACE_STEPS)
        env.close()
    return out


def print_profile(prof: dict[str, Any]) -> None:
    n = prof["n"]
    rows = prof["rows"]
    wls = list(rows)
    budget = 1e9 / TARGET_RATE  # ns per env-step at the target
    print()
    print(
        f"profile at N={n}, threads off, driving robots "
        f"{'staggered' if prof['stagger'] else 'starting together'}; ns per robot-step "
        f"(us per step / N * 1000), median and best round:"
    )
    head = f"  {'row':<44}" + "".join(f" {w + ' median':>14} {w + ' best':>12}" for w in wls)
    two = len(wls) == 2
    if two:
        head += f" {'driving-random (best)':>22}"
    print(head)
    print("  " + "-" * (len(head) - 2))
    for key in rows[wls[0]]:
        line = f"  {key:<44}"
        for w in wls:
            r = rows[w][key]
            line += f" {r['median_us'] / n * 1e3:>14.1f} {r['best_us'] / n * 1e3:>12.1f}"
        if two:
            d = (rows["driving"][key]["best_us"] - rows["random"][key]["best_us"]) / n * 1e3
            line += f" {d:>+22.1f}"
        print(line)

    def ns(w: str, key: str) -> float:
        """The best round (the least loaded) in ns per robot-step."""
        return rows[w][key]["best_us"] / n * 1e3

    est = "env estimate"
    print()
    print("derived, ns per robot-step (from the best rounds):")
    for w in wls:
        sim, full = ns(w, "C sim"), ns(w, "C sim+filter")
        sim0, full0 = ns(w, "C sim, camera off"), ns(w, "C sim+filter, camera off")
        pad = " " * (len(w) + 2)
        print(
            f"  {w}: kernels {full:.1f} = simulation {sim:.1f} + filter, scoring, features "
            f"{full - sim:.1f}"
        )
        print(
            f"{pad}  Python around the kernels: raw env {ns(w, 'env raw') - sim:+.1f}, "
            f"estimate env {ns(w, est) - full:+.1f}; at the target ({budget:.1f} ns per "
            f"env-step) these kernels leave {budget - full:+.1f}"
        )
        print(
            f"{pad}  camera in the kernels: image selection and the fix {sim - sim0:+.1f}, "
            f"its EKF update {(full - sim) - (full0 - sim0):+.1f}"
        )
        print(
            f"{pad}  in the env: camera off saves {ns(w, est) - ns(w, est + ', camera off'):+.1f}"
            f", off_field_ends_episode=False saves "
            f"{ns(w, est) - ns(w, est + ', off_field_ends_episode=False'):+.1f}, both "
            f"{ns(w, est) - ns(w, est + ', both'):+.1f}"
        )
    print()
    print(
        "episode ends and camera fixes (untimed count pass after the rounds); every step of "
        f"{TRACE_STEPS} timed, of the timed estimate env (steady) and of a fresh one whose "
        "robots start together:"
    )
    for w in wls:
        c = prof["counts"][w][est]
        c_on = prof["counts"][w][est + ", off_field_ends_episode=False"]
        ts, tt = prof["trace_steady"][w], prof["trace_together"][w]
        pad = " " * (len(w) + 2)
        e = c["ends_per_1000_env_steps"]
        print(
            f"  {w}: camera fixes on {c['camera_fixes_per_robot_step'] * 100:.1f}% of "
            f"robot-steps ({c_on['camera_fixes_per_robot_step'] * 100:.1f}% with "
            f"off_field_ends_episode=False); {e:.2f} ends per 1000 env-steps = "
            f"{e / 1e3 * 1e9 / ns(w, est):,.0f} resets/s"
        )
        cl = ts["classes"]
        parts = [
            f"{name} {v['steps']} ({v['median_us']:.0f} us)"
            for name, v in cl.items()
            if v["median_us"] is not None
        ]
        print(f"{pad}  steady: steps (median time): " + ", ".join(parts))
        print(
            f"{pad}  steady: the steps with ends or resets cost "
            f"{ts['extra_ns_per_robot_step']:.1f} ns per robot-step more than plain ones "
            f"(averaged over all steps); fit: any end +{ts['fit_us']['any_end']:.0f} us, "
            f"any reset +{ts['fit_us']['any_reset']:.0f} us per step"
        )
        f = tt["fit_us"]
        print(
            f"{pad}  together: {tt['ends']} ends; {f['per_ended']:.2f} us per ended sub-env "
            f"(its info), {f['per_reset']:.2f} us per reset sub-env; any end "
            f"+{f['any_end']:.0f} us, any reset +{f['any_reset']:.0f} us per step"
        )
        win = tt["window_ns_per_robot_step"]
        print(
            f"{pad}  together: mean of each {WINDOW}-step window {min(win):.1f} .. "
            f"{max(win):.1f} ns per robot-step (where a short round falls matters)"
        )
    if two:
        d = ns("driving", est) - ns("random", est)
        dk = ns("driving", "C sim+filter") - ns("random", "C sim+filter")

        def effect(w: str, other: str) -> float:
            return ns(w, est) - ns(w, est + other)

        dc = effect("driving", ", camera off") - effect("random", ", camera off")
        doff = effect("driving", ", off_field_ends_episode=False") - effect(
            "random", ", off_field_ends_episode=False"
        )
        dx = (
            prof["trace_steady"]["driving"]["extra_ns_per_robot_step"]
            - prof["trace_steady"]["random"]["extra_ns_per_robot_step"]
        )
        print()
        print(
            f"driving - random, estimate env: {d:+.1f} ns per robot-step "
            f"({ns('driving', est):.1f} vs {ns('random', est):.1f}): kernels {dk:+.1f}, "
            f"steps with ends or resets {dx:+.1f}, the rest {d - dk - dx:+.1f}; "
            f"the camera's effect {dc:+.1f}, the off-field ends' effect {doff:+.1f}"
        )


# -- main ------------------------------------------------------------------------------
def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--sizes", type=int, nargs="+", default=[1, 64, 1024, 16384], help="numbers of robots N"
    )
    p.add_argument("--workloads", nargs="+", choices=WORKLOADS, default=list(WORKLOADS))
    p.add_argument("--repeats", type=int, default=5, help="interleaved rounds")
    p.add_argument(
        "--round-time",
        type=float,
        default=0.4,
        help="target seconds per timed round (sets the steps per round)",
    )
    p.add_argument("--min-steps", type=int, default=5, help="minimum steps per round")
    p.add_argument(
        "--sync-all", action="store_true", help="also run SyncVectorEnv at N >= 16384 (slow)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--no-stagger",
        action="store_true",
        help="driving: all robots start together (no staggered pre-roll)",
    )
    p.add_argument(
        "--profile",
        type=int,
        default=0,
        metavar="N",
        help="also profile the step at N robots (public level)",
    )
    p.add_argument(
        "--profile-repeats",
        type=int,
        default=9,
        help="interleaved rounds of the profile (its best round is used)",
    )
    p.add_argument(
        "--profile-round-time", type=float, default=0.2, help="target seconds per profile round"
    )
    p.add_argument("--only-profile", action="store_true", help="skip the benchmark")
    p.add_argument("--json", default=None, metavar="PATH", help="also write JSON to PATH")
    args = p.parse_args(argv)
    if min(args.sizes) < 1 or args.repeats < 1 or args.round_time <= 0 or args.min_steps < 1:
        p.error("--sizes >= 1, --repeats >= 1, --round-time > 0, --min-steps >= 1")
    if args.profile < 0 or args.profile_repeats < 1 or args.profile_round_time <= 0:
        p.error("--profile >= 1, --profile-repeats >= 1, --profile-round-time > 0")
    if args.only_profile and not args.profile:
        p.error("--only-profile needs --profile N")
    return args


def check(ok_m: bool, ok_b: bool) -> str:
    return "PASS" if ok_m and ok_b else "FAIL"


def benchmark(args: argparse.Namespace) -> dict[str, Any]:
    cases = make_cases(args.sizes, args.workloads, args.sync_all, args.seed, not args.no_stagger)
    for c in cases:
        t0 = time.perf_counter()
        c.env = c.build()
        c.env.reset(seed=args.seed)
        built = time.perf_counter() - t0
        if c.stagger:
            stagger_starts(c.env.step, c.actions)
        # warm-up: first-call checks, caches; then calibrate the steps per round
        run_steps(c.env, c.actions, 3)
        probe = max(2, min(300, int(20000 / c.n)))
        dt = run_steps(c.env, c.actions, probe)
        c.steps = max(args.min_steps, round(args.round_time * probe / dt))
        print(
            f"  built {c.workload:<7} {c.label:<15} N={c.n:<6} in {built:6.2f} s; "
            f"{c.steps} steps per round",
            flush=True,
        )
    for _ in range(args.repeats):
        for c in cases:
            assert c.env is not None
            gc.collect()
            dt = run_steps(c.env, c.actions, c.steps)
            c.rates.append(c.n * c.steps / dt)
    for c in cases:
        assert c.env is not None
        if c.label != "cartpole":
            c.ends = count_pass(c.env, c.actions, c.steps)[0]
        c.env.close()
        c.env = None

    by = {(c.workload, c.label, c.n): c for c in cases}
    ratios: dict[str, Any] = {}
    verdicts: list[str] = []
    overall = TARGET_N in args.sizes
    for w in args.workloads:
        print()
        print(f"workload {w!r}:")
        head = (
            f"{'N':>6}  {'env':<15} {'median env-steps/s':>19} {'best env-steps/s':>17} "
            f"{'median us/env-step':>19} {'best us/env-step':>17} {'steps/round':>11} "
            f"{'ends/1000':>9} {'resets/s':>9}"
        )
        print(head)
        print("-" * len(head))
        for c in (c for c in cases if c.workload == w):
            ends = "" if c.label == "cartpole" else f"{c.ends_per_env_step * 1e3:9.2f}"
            rps = "" if c.label == "cartpole" else f"{c.ends_per_env_step * c.median:9,.0f}"
            print(
                f"{c.n:>6}  {c.label:<15} {fmt_rate(c.median):>19} {fmt_rate(c.best):>17} "
                f"{1e6 / c.median:>19.3f} {1e6 / c.best:>17.3f} {c.steps:>11} "
                f"{ends:>9} {rps:>9}"
            )
        print()
        print("per-round env-steps/s (in measured order):")
        for c in (c for c in cases if c.workload == w):
            print(f"  N={c.n:<6} {c.label:<15} " + " ".join(f"{r:>11,.0f}" for r in c.rates))
        print()
        print("ratios (median / best):")
        for n in args.sizes:
            parts = []
            for lab, other in (
                ("native", "sync"),
                ("native", "cartpole"),
                ("native+threads", "native"),
            ):
                a, b = by.get((w, lab, n)), by.get((w, other, n))
                if a is None or b is None:
                    continue
                rm, rb = a.median / b.median, a.best / b.best
                ratios[f"{w}:{lab}/{other}@{n}"] = (rm, rb)
                parts.append(f"{lab}/{other} = {rm:6.2f}x / {rb:6.2f}x")
            print(f"  N={n:<6} " + "   ".join(parts))
        if TARGET_N not in args.sizes:
            continue
        nat = by[(w, "native", TARGET_N)]
        print()
        print(f"targets at N={TARGET_N}, workload {w!r}:")
        w1 = check(nat.median >= TARGET_RATE, nat.best >= TARGET_RATE)
        print(
            f"  native rate {fmt_rate(nat.median)} / {fmt_rate(nat.best)} env-steps/s "
            f"(median / best) >= {TARGET_RATE:.2g}: {w1}"
        )
        checks = [("rate", w1)]
        if f"{w}:native/sync@{TARGET_N}" in ratios:
            rm, rb = ratios[f"{w}:native/sync@{TARGET_N}"]
            w2 = check(rm >= TARGET_RATIO, rb >= TARGET_RATIO)
            print(f"  native / sync {rm:.1f}x / {rb:.1f}x >= {TARGET_RATIO:.0f}x: {w2}")
            checks.append(("vs sync", w2))
        rm, rb = ratios[f"{w}:native+threads/native@{TARGET_N}"]
        w3 = check(rm >= TARGET_THREADS, rb >= TARGET_THREADS)
        print(f"  native+threads / native {rm:.2f}x / {rb:.2f}x >= {TARGET_THREADS}x: {w3}")
        checks.append(("threads", w3))
        verdicts.append(f"{w}: " + ", ".join(f"{k} {v}" for k, v in checks))
        overall = overall and all(v == "PASS" for _, v in checks)
    if TARGET_N in args.sizes:
        print()
        print(f"RESULT: {'PASS' if overall else 'FAIL'} -- " + "; ".join(verdicts))
    return {
        "results": [
            {
                "label": c.label,
                "workload": c.workload,
                "n": c.n,
                "steps_per_round": c.steps,
                "env_steps_per_s": c.rates,
                "median": c.median,
                "best": c.best,
                "ends_per_1000_env_steps": c.ends_per_env_step * 1e3,
            }
            for c in cases
        ],
        "ratios_median_best": ratios,
        "pass": overall if TARGET_N in args.sizes else None,
    }


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    info = machine_info()
    _common.print_machine(info)
    out: dict[str, Any] = {"machine": info, "settings": vars(args)}
    if not args.only_profile:
        print(
            f"settings: sizes={args.sizes} workloads={args.workloads} repeats={args.repeats} "
            f"round-time={args.round_time} s seed={args.seed} order=round-robin",
            flush=True,
        )
        out["benchmark"] = benchmark(args)
    if args.profile:
        prof = profile(
            args.profile,
            args.seed,
            args.workloads,
            args.profile_repeats,
            args.profile_round_time,
            not args.no_stagger,
        )
        print_profile(prof)
        out["profile"] = prof
    if args.json:
        _common.write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
