"""What every benchmark prints about the machine it ran on (imported by the scripts:
``python benchmarks/bench_*.py`` puts this folder on ``sys.path``)."""

from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Sequence
from importlib import metadata
from typing import Any

__all__ = [
    "version",
    "load_average",
    "usable_cpus",
    "machine_info",
    "print_machine",
    "write_json",
    "Rates",
    "time_reproduce_cli",
]


def version(dist: str) -> str:
    """An installed distribution's version from its metadata (nothing is imported), or
    ``"absent"``."""
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "absent"


def load_average() -> list[float] | None:
    """The 1, 5 and 15 min load averages (None where the platform has none)."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except (AttributeError, OSError):
        return None


def usable_cpus() -> int | None:
    """The CPUs this process may run on (None where the platform does not say)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return None


def machine_info(*dists: str, **extra: Any) -> dict[str, Any]:
    """The interpreter, the versions of ``dists`` (from their metadata), ``extra`` facts,
    the CPU count, the usable CPUs and the load average at this moment."""
    return {
        "python": platform.python_version(),
        "executable": sys.executable,
        **{d: version(d) for d in dists},
        **extra,
        "cpu_count": os.cpu_count(),
        "cpus_usable": usable_cpus(),
        "load_average_1_5_15min": load_average(),
    }


def print_machine(info: dict[str, Any]) -> None:
    """:func:`machine_info`'s facts, one per line."""
    print("machine:")
    for k, v in info.items():
        print(f"  {k:<24} {v}")


def write_json(path: str, doc: dict[str, Any]) -> None:
    """A benchmark's results as JSON at ``path`` (and say so)."""
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(doc, fh, indent=2)
        fh.write("\n")
    print(f"wrote {path}")


class Rates:
    """The median and the best of a case's per-round rates (``self.rates``)."""

    rates: list[float]

    @property
    def median(self) -> float:
        return statistics.median(self.rates)

    @property
    def best(self) -> float:
        return max(self.rates)


def time_reproduce_cli(out: str, extra: Sequence[str]) -> tuple[float, str]:
    """Wall time (s) and standard output of ``ftc-gym reproduce --out OUT --no-progress
    EXTRA...`` in a fresh subprocess; ``RuntimeError`` with its stderr if it fails."""
    cmd = [sys.executable, "-m", "ftc_gym.cli", "reproduce", "--out", out, "--no-progress", *extra]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr}")
    return wall, proc.stdout
