"""Microseconds per robot-step of the C core against the numba kernels: the simulation
step alone, and simulation + the paper's EKF (with its score and policy features).

Both step the same N robots of the default world (accuracy field and path) in one call:
the C core through :class:`ftc_gym._ftc_core.Batch` (arrays checked once; the actions
copied into its buffer, then one C call), numba through
:func:`ftc_gym.simulator.control_step` on the packed work array. Two workloads:
``random`` (uniform commands in [-1.3, 1.3], clipped) and ``driving`` (smooth curves,
some robots standing, some at full speed out of the field, some turning past the images;
:func:`tests.test_core.driving_actions`' pattern). 16 precomputed action batches are
cycled; nobody is reset during a round (a robot that leaves the field drives on).

The ``+filter`` rows add the filter in its default mode (model+odometry+camera): the C
core's :class:`ftc_gym._ftc_core.Localizer` (filter, score, features from the packets,
one more C call), against :func:`ftc_gym.estimation.localizer.localize_step` fed as the
vector env feeds it (the raw readings cast to float32, the image indices to int64).

Method: warm-up (numba's cache load and first-call checks excluded), then ``--repeats``
rounds of ``--steps`` steps, C and numba alternating (``gc.collect()`` before each), so
load from other processes hits both alike. Reported: the median and the best round, in
us per robot-step (wall time / (N x steps)), and the ratio numba / C. Single-threaded
both. A benchmark, not a test: exit code 0.

Run: ``.venv/bin/python benchmarks/bench_core.py [--n 1024] [--steps 300] [--repeats 7]``.
"""

from __future__ import annotations

import argparse
import gc
import math
import statistics
import time
from collections.abc import Callable

import numpy as np

from ftc_gym.config import EnvConfig, FilterConfig
from ftc_gym.core import CoreFilterModel, CoreLocalizer, CoreSimulator
from ftc_gym.estimation.localizer import (
    FW_DIM,
    OBS_DIM,
    FilterModel,
    localize_reset,
    localize_step,
)
from ftc_gym.noise import NoiseStreams
from ftc_gym.simulator import (
    W_CAM,
    W_OBS,
    W_PROGRESS,
    W_STATE,
    W_TASK,
    W_WHEELS,
    SimModel,
    control_step,
    sense,
    work_width,
)
from ftc_gym.state import STATE_DIM, S


def driving(k: int, n: int) -> np.ndarray:
    """Smooth commands of step ``k`` for ``n`` robots (see the module docstring)."""
    i = np.arange(n)[:, None]
    t = 0.02 * k + 0.37 * i
    a = 0.5 * np.sin(t + np.arange(4) * 0.7 + 0.1 * i) + 0.4 * np.cos(0.3 * i)
    a[i[:, 0] % 4 == 1] = 0.0
    a[i[:, 0] % 8 == 2] = 1.1
    a[i[:, 0] % 8 == 3] = [-0.6, 0.6, -0.6, 0.6]
    return a


def build(config: EnvConfig, n: int, seed: int) -> tuple[CoreSimulator, np.ndarray,
                                                          NoiseStreams, SimModel]:  # fmt: skip
    """The same N robots (random poses on the field) in the C core and the numba work."""
    rng = np.random.default_rng(seed)
    sim = CoreSimulator(config, n)
    model = SimModel.from_config(config)
    work = np.zeros((n, work_width(model.substeps)))
    work[:, W_CAM] = -1.0
    noise = NoiseStreams(n)
    f = config.field
    for i in range(n):
        s = np.zeros(STATE_DIM)
        s[S.X], s[S.Y] = rng.uniform(f.xmin, f.xmax), rng.uniform(f.ymin, f.ymax)
        s[S.THETA] = rng.uniform(-math.pi, math.pi)
        sim.start_robot(i, s, 0.0, rng)
        noise.state[i] = sim.robots["rng"][i].ravel()
        work[i, W_STATE : W_STATE + STATE_DIM] = s
        work[i, W_PROGRESS] = 0.0
    sim.reset()
    sense(work, model.packed, noise.state, np.ones(n, dtype=np.bool_))
    return sim, work, noise, model


def rounds(cases: dict[str, Callable[[int], None]], steps: int, repeats: int) -> dict[str, list]:
    """Wall time (s) of ``steps`` calls of each case, interleaved, ``repeats`` times."""
    out: dict[str, list] = {k: [] for k in cases}
    for _ in range(repeats):
        for name, fn in cases.items():
            gc.collect()
            t0 = time.perf_counter()
            for k in range(steps):
                fn(k)
            out[name].append(time.perf_counter() - t0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1024, help="robots per step")
    ap.add_argument("--steps", type=int, default=300, help="steps per round")
    ap.add_argument("--repeats", type=int, default=7, help="interleaved rounds")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    n = args.n
    config = EnvConfig()
    act_rng = np.random.default_rng(args.seed + 1)
    workloads = {
        "random": [act_rng.uniform(-1.3, 1.3, (n, 4)) for _ in range(16)],
        "driving": [driving(k, n) for k in range(16)],
    }
    print(f"N = {n} robots, {args.steps} steps per round, {args.repeats} rounds, one thread")
    print(f"{'workload':<9} {'kernel':<13} {'median us':>10} {'best us':>9}  (per robot-step)")
    for wname, batches in workloads.items():
        sim, work, noise, model = build(config, n, args.seed)
        flat = [b.ravel() for b in batches]
        batch = sim._batch
        buf = sim.actions

        def c_step(k: int, batch=batch, buf=buf, batches=batches) -> None:
            np.copyto(buf, batches[k & 15])
            batch.step()

        def nb_step(k: int, work=work, model=model, noise=noise, flat=flat) -> None:
            control_step(work, flat[k & 15], model.packed, noise.state)

        mode = "model+odometry+camera"
        loc = CoreLocalizer(sim, CoreFilterModel.from_config(config, FilterConfig(), mode))
        loc.reset()
        fm = FilterModel.from_config(config, FilterConfig(), mode).packed
        fw = np.zeros((n, FW_DIM))
        fobs = np.zeros((n, OBS_DIM))
        for i in range(n):
            localize_reset(fw, i, work[i, W_STATE:W_WHEELS].copy(), fm, fobs, 0.0)
        cloc = loc._loc

        def c_filter(k: int, c_step=c_step, cloc=cloc) -> None:
            c_step(k)
            cloc.step()

        def nb_filter(k: int, nb_step=nb_step, work=work, fw=fw, fm=fm, fobs=fobs) -> None:
            nb_step(k)
            w = work
            raw = w[:, W_OBS:W_TASK].astype(np.float32)
            localize_step(fw, w[:, W_WHEELS:W_OBS].reshape(-1), raw.reshape(-1),
                          w[:, W_CAM].astype(np.int64), w[:, W_STATE:W_WHEELS].reshape(-1),
                          fm, fobs, 1)  # fmt: skip

        cases = {"C": c_step, "numba": nb_step, "C+filter": c_filter,
                 "numba+filter": nb_filter}  # fmt: skip
        for fn in cases.values():  # warm-up
            for k in range(20):
                fn(k)
        res = rounds(cases, args.steps, args.repeats)
        per = {k: [t / (n * args.steps) * 1e6 for t in v] for k, v in res.items()}
        for k, v in per.items():
            print(f"{wname:<9} {k:<13} {statistics.median(v):>10.4f} {min(v):>9.4f}")
        for suffix in ("", "+filter"):
            nb_t, c_t = per["numba" + suffix], per["C" + suffix]
            ratio = statistics.median(nb_t) / statistics.median(c_t)
            best = min(nb_t) / min(c_t)
            print(f"{wname:<9} numba{suffix} / C{suffix}: {ratio:.2f} (median), "
                  f"{best:.2f} (best)")


if __name__ == "__main__":
    main()
