"""Helpers shared by the test modules (import them: ``from conftest import ...``).

- Bit-level comparison: :func:`bits`, :func:`assert_bits_equal` (no tolerance; -0.0 and
  0.0 differ).
- :func:`simulator`, :func:`driving_actions` and :func:`drop_readings`: the C simulator's
  robots started as the core tests' batches, the smooth seeded commands the filter and
  core tests drive with, and the readings the filter tests drop now and then.
- Bad ``out`` arguments of the functions that write results (``reproduce``,
  ``reference_check``): :func:`bad_out`, :func:`listing`, :data:`UNWRITABLE`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _digest import random_start

from ftc_gym.config import EnvConfig
from ftc_gym.core import CoreSimulator


def bits(a: np.ndarray) -> np.ndarray:
    """The raw bits of a float64 array (so -0.0 != 0.0 and no tolerance hides anything)."""
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def assert_bits_equal(c: np.ndarray, ref: np.ndarray, what: str) -> None:
    c = np.asarray(c, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64)
    assert c.shape == ref.shape, what
    if not np.array_equal(bits(c), bits(ref)):
        bad = np.argwhere(bits(c) != bits(ref))
        i = tuple(bad[0])
        pytest.fail(
            f"{what}: {len(bad)} values differ, first at {i}: C {c[i]!r} vs expected {ref[i]!r}"
        )


def simulator(config: EnvConfig, n: int, seed: int) -> CoreSimulator:
    """``n`` robots of the core tests' batches (:func:`_digest.random_start`, drawn from
    ``default_rng(seed)``, which also seeds each robot's noise), reset."""
    rng = np.random.default_rng(seed)
    sim = CoreSimulator(config, n)
    for i in range(n):
        state, progress = random_start(i, config, rng)
        sim.start_robot(i, state, progress, rng)
    sim.reset()
    return sim


def driving_actions(k: int, n: int) -> np.ndarray:
    """Smooth commands: robot i drives curves of its own (some straight out of the field,
    some turning on the spot past the images), a quarter stands still."""
    i = np.arange(n)[:, None]
    t = 0.02 * k + 0.37 * i
    a = 0.5 * np.sin(t + np.arange(4) * 0.7 + 0.1 * i) + 0.4 * np.cos(0.3 * i)
    a[i[:, 0] % 4 == 1] = 0.0  # the robots started at the goal stay there
    a[i[:, 0] % 8 == 2] = 1.1  # full speed ahead, clipped to 1
    a[i[:, 0] % 8 == 3] = [-0.6, 0.6, -0.6, 0.6]  # turn on the spot
    return a


def drop_readings(p: np.ndarray, k: int) -> None:
    """In place, at step ``k`` of the packets ``p`` (one per robot): now and then (``k % 13
    == 5``) one or two encoder readings go missing, and a camera fix of image 0 with one
    entry missing is reported."""
    n = p.shape[0]
    if k % 13 == 5:
        p["encoders"][k % n, k % 3] = np.nan
        p["encoders"][(k + 2) % n, [k % 3, (k + 1) % 3]] = np.nan
        p["camera"][(k + 1) % n, k % 3] = np.nan
        p["camera_valid"][(k + 1) % n] = 1
        p["image"][(k + 1) % n] = 0


#: A location no one can write, root included (Linux).
UNWRITABLE = "/proc/ftc_gym_out"


def bad_out(kind: str, tmp_path: Path) -> tuple[object, str]:
    """A bad ``out`` of ``kind`` in ``tmp_path`` (which gets ``f.txt`` and ``theirs/``
    holding ``notes.txt``) and a regex of the ``ValueError`` it must raise."""
    f = tmp_path / "f.txt"
    f.write_text("x")
    (tmp_path / "theirs").mkdir()
    (tmp_path / "theirs" / "notes.txt").write_text("keep")
    if kind == "unwritable" and not Path("/proc").is_dir():
        pytest.skip("no /proc here")
    return {
        "empty": ("", r"out must be a non-empty path"),
        "file": (f, r"out must be a folder, got the existing file"),
        "folder": (tmp_path / "theirs", r"out must be a file, got the existing folder"),
        "under a file": (f / "out", r"out '.*f.txt/out' lies under .*f.txt', a file"),
        "unwritable": (UNWRITABLE, r"out '/proc/ftc_gym_out' cannot be written"),
    }[kind]


def listing(tmp_path: Path) -> list[str]:
    """Every path under ``tmp_path`` (to check that a refused call wrote nothing)."""
    return sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
