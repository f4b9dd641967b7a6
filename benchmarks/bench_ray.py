"""Wall time of the default ``ftc-gym reproduce`` on Ray (``--backend ray``) vs locally.

What it measures, in one run (this machine: 2 cores):

1. Ray's start-up, timed on its own, in a separate driver process (spawned, so that this
   process stays unconnected to Ray and its local pool forks as ``ftc-gym reproduce``'s
   does): ``ray.init`` of a local instance with ``--cpus`` CPUs (default 2), then the
   first tasks (the worker processes start and import ftc_gym: one two-trial batch per
   CPU, run as Ray tasks) — what a user pays once per run;
2. ``reproduce()`` with the defaults (100 trials per mode, figures, the ablation: as
   ``ftc-gym reproduce``), ``--rounds`` times each way, interleaved ``local, ray, local,
   ray, ...``: ``backend="local"`` in this process (a process pool of ``--cpus``
   processes; its start-up, forking the pool, is in its time) and ``backend="ray"`` in
   the driver process on the instance of step 1 (already started: its start-up is
   aside); both with ``workers=--cpus``, timed around the ``reproduce`` call;
3. every round's ``summary.json`` and ``trials.csv`` against the first local round's,
   byte for byte (the Ray backend must give identical files);
4. ``ray.shutdown()``, timed;
5. with ``--cli``, once each, ``ftc-gym reproduce`` as a user runs it (a fresh
   ``python -m ftc_gym.cli reproduce --out TMP --no-progress [--backend ray]``
   subprocess: interpreter start-up, imports and, for Ray, its whole start-up and
   shutdown included).

Target (issue 11): the Ray backend's wall time for the default reproduction within 1.5x
of the local backend's, start-up aside; the ``RESULT`` line checks it on the median and
on the best round (both must meet it). The exit code is 0 regardless: a benchmark, not
a test.

Run: ``.venv/bin/python benchmarks/bench_ray.py [--rounds 2] [--cpus 2] [--cli]
[--json PATH]`` (needs the ray extra: ``pip install 'ftc_gym[ray]'``; about 1 min with
the defaults, 1.5 min with ``--cli``).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import _common  # (this folder: python benchmarks/<script>.py)

TARGET_RATIO = 1.5
FILES = ("summary.json", "trials.csv")


def _files(folder: Path) -> dict[str, bytes]:
    return {name: (folder / name).read_bytes() for name in FILES}


def time_cli(extra: Sequence[str]) -> float:
    """Wall time (s) of ``ftc-gym reproduce`` with the defaults in a fresh subprocess."""
    with tempfile.TemporaryDirectory(prefix="bench_ray_cli_") as tmp:
        return _common.time_reproduce_cli(tmp, extra)[0]


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """``--rounds``, ``--cpus``, ``--cli`` and ``--json PATH``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--rounds",
        type=int,
        default=2,
        help="default reproductions per backend, interleaved (default 2)",
    )
    p.add_argument(
        "--cpus",
        type=int,
        default=2,
        help="the Ray instance's CPUs and the local pool's processes (default 2)",
    )
    p.add_argument(
        "--cli",
        action="store_true",
        help="also time one `ftc-gym reproduce` subprocess per backend",
    )
    p.add_argument("--json", default=None, metavar="PATH", help="also write the results here")
    args = p.parse_args(argv)
    if args.rounds < 1:
        p.error(f"--rounds must be >= 1, got {args.rounds}")
    if args.cpus < 1:
        p.error(f"--cpus must be >= 1, got {args.cpus}")
    return args


def _ray_driver(conn: Any, cpus: int) -> None:
    """The Ray side, in its own (spawned) process: start a local instance of ``cpus``
    CPUs, time its start-up, then run a default ``reproduce(backend="ray")`` into each
    folder it is sent (None: shut down)."""
    from ftc_gym.experiments.reproduce import reproduce
    from ftc_gym.experiments.runner import Trial, import_ray, run_trials

    ray = import_ray("benchmarks/bench_ray.py")
    t0 = time.perf_counter()
    ray.init(address="local", num_cpus=cpus, include_dashboard=False)
    t_init = time.perf_counter() - t0
    t0 = time.perf_counter()
    # one batch per CPU: every worker process starts and imports ftc_gym
    run_trials([Trial("model", k) for k in range(2 * cpus)], workers=cpus, backend="ray")
    conn.send((ray.__version__, t_init, time.perf_counter() - t0))
    while (out := conn.recv()) is not None:
        t0 = time.perf_counter()
        reproduce(out=out, workers=cpus, progress=False, backend="ray")
        conn.send(time.perf_counter() - t0)
    t0 = time.perf_counter()
    ray.shutdown()
    conn.send(time.perf_counter() - t0)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    from ftc_gym.experiments.reproduce import reproduce
    from ftc_gym.experiments.runner import import_ray

    import_ray("benchmarks/bench_ray.py")
    print(
        f"python {platform.python_version()}, {os.cpu_count()} CPUs, "
        f"load average {os.getloadavg()[0]:.2f}"
    )

    # The Ray driver lives in a process of its own: this one stays unconnected, so its
    # local pool forks as `ftc-gym reproduce` does (a process connected to Ray cannot fork
    # safely; the runner would use a fork server there).
    ctx = mp.get_context("spawn")
    conn, child_conn = ctx.Pipe()
    driver = ctx.Process(target=_ray_driver, args=(child_conn, args.cpus), daemon=True)
    driver.start()
    version, t_init, t_first = conn.recv()
    print(
        f"ray {version}; start-up: ray.init {t_init:.2f} s, first tasks (worker processes "
        f"start and import ftc_gym) {t_first:.2f} s; total {t_init + t_first:.2f} s"
    )

    times: dict[str, list[float]] = {"local": [], "ray": []}
    identical = True
    reference: dict[str, bytes] | None = None
    with tempfile.TemporaryDirectory(prefix="bench_ray_") as tmp:
        for k in range(args.rounds):
            for backend in ("local", "ray"):
                out = Path(tmp) / f"{backend}{k}"
                if backend == "local":
                    t0 = time.perf_counter()
                    reproduce(out=out, workers=args.cpus, progress=False)
                    times[backend].append(time.perf_counter() - t0)
                else:
                    conn.send(str(out))
                    times[backend].append(conn.recv())
                files = _files(out)
                reference = reference or files
                same = files == reference
                identical &= same
                print(
                    f"round {k + 1}, {backend:5s}: {times[backend][-1]:6.2f} s  "
                    f"(summary.json, trials.csv {'identical' if same else 'DIFFER'})"
                )
    conn.send(None)
    t_shutdown = conn.recv()
    driver.join(timeout=60)
    print(f"ray.shutdown {t_shutdown:.2f} s")

    med = {b: statistics.median(v) for b, v in times.items()}
    best = {b: min(v) for b, v in times.items()}
    r_med, r_best = med["ray"] / med["local"], best["ray"] / best["local"]
    print("")
    print("| backend | median (s) | best (s) | rounds (s) |")
    print("| --- | --- | --- | --- |")
    for b, v in times.items():
        print(f"| {b} | {med[b]:.2f} | {best[b]:.2f} | {', '.join(f'{t:.2f}' for t in v)} |")
    print(
        f"ray / local: {r_med:.2f}x (median), {r_best:.2f}x (best); Ray's start-up "
        f"({t_init + t_first:.2f} s) and shutdown ({t_shutdown:.2f} s) aside"
    )
    cli: dict[str, float] = {}
    if args.cli:
        cli["local"] = time_cli(["--workers", str(args.cpus)])
        cli["ray"] = time_cli(["--workers", str(args.cpus), "--backend", "ray"])
        print(
            f"as a user runs it (fresh `ftc-gym reproduce` process, everything included): "
            f"local {cli['local']:.1f} s, --backend ray {cli['ray']:.1f} s"
        )
    print(f"load average at the end {os.getloadavg()[0]:.2f} (2 cores shared with other work)")
    ok = r_med <= TARGET_RATIO and r_best <= TARGET_RATIO and identical
    print(
        f"RESULT: {'PASS' if ok else 'FAIL'} -- ray / local {r_med:.2f}x median, "
        f"{r_best:.2f}x best (target <= {TARGET_RATIO}x, start-up aside); files "
        f"{'identical' if identical else 'DIFFER'}"
    )
    if args.json:
        doc: dict[str, Any] = {
            "ray_version": version,
            "cpus": args.cpus,
            "rounds": args.rounds,
            "ray_init_s": t_init,
            "ray_first_tasks_s": t_first,
            "ray_shutdown_s": t_shutdown,
            "times_s": times,
            "median_s": med,
            "best_s": best,
            "ratio_median": r_med,
            "ratio_best": r_best,
            "identical_files": identical,
            "cli_s": cli,
            "target_ratio": TARGET_RATIO,
            "pass": ok,
        }
        Path(args.json).write_text(json.dumps(doc, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
