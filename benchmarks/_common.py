"""What every benchmark prints about the machine it ran on (imported by the scripts:
``python benchmarks/bench_*.py`` puts this folder on ``sys.path``)."""

from __future__ import annotations

import json
import os
import platform
import sys
from importlib import metadata
from typing import Any

__all__ = ["version", "load_average", "usable_cpus", "machine_info", "print_machine",
           "write_json"]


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
