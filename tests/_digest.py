"""Digests of the C core's outputs, pinned in ``tests/golden/core.json``.

``tests/test_core.py`` and ``tests/test_core_filter.py`` hold the C core bit for bit
against the numba kernels it replaced. So that they outlive those kernels, what the
kernels computed is kept here: each test case feeds every C array it compares into a
:class:`Digest` (a running SHA-256 of name, dtype, shape and raw bytes, in a fixed
order), and :meth:`Digest.check` asserts it equals the stored one. The digests were
recorded while the numba kernels were in the package and every bit-for-bit comparison
with them held, so an equal digest means "bit-identical to what numba computed".

Each entry also stores, for a mismatch's message only, a short digest of each name's
arrays (which outputs differ) and a small sample of the values (how large the difference
is): a few values spread over every sampled array (a rollout samples every 100th step,
its last step and its resets).

Fields added to a struct after its digests were recorded (:data:`ADDED_FIELDS`) are left
out of the hash: the digest still pins every field it pinned, bit for bit, and the new
fields have their own tests. Record mode keeps leaving them out, so the digests keep
meaning "the fields the numba kernels had".

Record mode (``FTC_GOLDEN_RECORD=1``) rewrites the entries of the tests that run, from
the C path. Regenerate only when a change is MEANT to alter results, and say so in the
commit::

    FTC_GOLDEN_RECORD=1 .venv/bin/pytest tests/test_core.py tests/test_core_filter.py
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import numpy.lib.recfunctions as rfn
import pytest

from ftc_gym import _ftc_core
from ftc_gym.estimation.metrics import METRIC_NAMES

GOLDEN = Path(__file__).parent / "golden" / "core.json"
#: ``FTC_GOLDEN_RECORD=1``: write the digests instead of checking them.
RECORD = os.environ.get("FTC_GOLDEN_RECORD", "") not in ("", "0")
#: values kept per sampled array: spread over it, each one further into its row than the
#: last (a (64, 6) array of robots gives robots 0, 10, 21, 32, 43, 54, columns 0, 5, 4, ..)
SAMPLE = 6
#: a rollout samples every this many steps, its last step and its resets
EVERY = 100


#: Per C struct, the fields added after its digests were recorded (issue 24: the
#: estimators by name, the camera gate, the sub-stepped prediction, consistency counts;
#: issue 25: latency compensation, recovery).
ADDED_FIELDS: dict[str, tuple[str, ...]] = {
    "ftc_filter_params": (
        "kind",
        "substeps",
        "gate",
        "gate_threshold",
        "ukf_alpha",
        "ukf_beta",
        "ukf_kappa",
        "particles",
        "resample_fraction",
        "roughening",
        "history",
        "recovery",
        "recovery_tolerance",
        "recovery_variance",
        "camera_mounted",
        "camera_mount",
        "packet_time",
    ),
    "ftc_ekf": (
        "gated",
        "hist_head",
        "hist_count",
        "last_capture",
        "replayed",
        "late",
        "stale",
        "gate_run",
        "run_innovation",
        "run_heading",
        "recovered",
        "last_time",
    ),
    "ftc_score": ("gated", "nees_inside", "late", "stale", "recoveries"),
    "ftc_image": ("z", "nx", "ny", "nz", "size"),
    "ftc_packet": ("camera_sd",),
}


#: The ``info["localization"]`` metrics when the digests (here and in golden_rollouts.py)
#: were recorded: METRIC_NAMES' first 13 (rmse_x .. final_position_error).
RECORDED_METRICS = 13
#: The metrics added after them (issue 24: consistency and gating), left out.
ADDED_METRICS = frozenset(METRIC_NAMES[RECORDED_METRICS:])

#: The metric accumulators' columns when the digests were recorded (A_SQ .. A_NIS_N of
#: ftc_gym.estimation.metrics; issue 24 appended the gate's and the NEES band's counts).
RECORDED_ACCUMULATORS = 13


def recorded_fields(a: np.ndarray) -> np.ndarray:
    """``a`` without the fields of :data:`ADDED_FIELDS` (packed: the bytes the struct had
    when its digests were recorded, the new fields being appended at its end)."""
    for type_name, added in ADDED_FIELDS.items():
        if a.dtype == _ftc_core.DTYPES[type_name]:
            kept = [f for f in a.dtype.names if f not in added]
            return rfn.repack_fields(a[kept])
    return a


def sampled(k: int, steps: int) -> bool:
    """Whether a rollout's step ``k`` (0-based, of ``steps``) is sampled: every
    :data:`EVERY`-th and the last (where a difference that began mid-run shows)."""
    return (k + 1) % EVERY == 0 or k == steps - 1


class Digest:
    """A running SHA-256 of named arrays and a sample of their values."""

    def __init__(self) -> None:
        self._h = hashlib.sha256()
        self._parts: dict[str, Any] = {}  # a digest of each name's arrays alone
        self.arrays = 0
        self.sample: dict[str, list[float]] = {}

    def add(self, name: str, values: Any, sample: bool = True) -> None:
        """Hash ``name``, the dtype, the shape and the bytes of ``values`` (any array, a
        structured one too); ``sample``: keep a few of its values (of each field of a
        structured array; raw uint64 generator words are never sampled: a relative
        difference of them means nothing)."""
        a = np.ascontiguousarray(recorded_fields(np.asarray(values)))
        if a.dtype.hasobject:
            raise TypeError(f"{name}: object arrays have no stable bytes")
        fields = ",".join(a.dtype.names or ())
        head, data = f"{name}|{a.dtype.str}|{fields}|{a.shape}|".encode(), a.tobytes()
        part = self._parts.setdefault(name, hashlib.sha256())
        for h in (self._h, part):
            h.update(head)
            h.update(data)
        self.arrays += 1
        if not sample:
            return
        for key, v in (
            [(f"{name}.{f}", a[f]) for f in a.dtype.names] if a.dtype.names else [(name, a)]
        ):
            flat = np.asarray(v).reshape(-1)
            if flat.size == 0 or flat.dtype.kind not in "fib":
                continue
            idx = np.arange(SAMPLE)
            idx = np.unique(np.minimum(idx * flat.size // SAMPLE + idx, flat.size - 1))
            self.sample.setdefault(key, []).extend(float(x) for x in flat[idx])

    def entry(self) -> dict[str, Any]:
        """``sha256`` (what the check compares), ``arrays`` (how many were hashed), and
        for a mismatch's message: ``parts`` (the first 16 hex digits of each name's own
        digest) and ``sample``."""
        parts = {k: h.hexdigest()[:16] for k, h in self._parts.items()}
        return {
            "sha256": self._h.hexdigest(),
            "arrays": self.arrays,
            "parts": parts,
            "sample": self.sample,
        }

    def check(self, request: pytest.FixtureRequest) -> None:
        """Assert the digest equals the stored one of this test case (record mode: store
        it). The key is the test module and the test's name with its parameters."""
        key = f"{request.node.module.__name__}::{request.node.name}"
        got = self.entry()
        if RECORD:
            data = _load()
            data[key] = got
            _write(data)
            return
        want = _load().get(key)
        if want is None:
            pytest.fail(
                f"{key}: no digest in {GOLDEN.name}; record it with "
                f"FTC_GOLDEN_RECORD=1 (see tests/_digest.py)",
                pytrace=False,
            )
        msg = compare(key, got, want)
        if msg is not None:
            pytest.fail(msg, pytrace=False)


def _rel(a: float, b: float) -> float:
    if math.isnan(a) or math.isnan(b):
        return 0.0 if math.isnan(a) and math.isnan(b) else math.inf
    if a == b:  # the same infinity too
        return 0.0
    return abs(a - b) / max(1.0, abs(b))


def compare(key: str, got: dict[str, Any], want: dict[str, Any]) -> str | None:
    """None when the digests are equal, else a message with the largest relative
    difference between the sampled values (as ``tests/golden_rollouts.py`` reports)."""
    if got["sha256"] == want["sha256"]:
        return None
    hint = (
        "if the change is MEANT to alter results, regenerate with FTC_GOLDEN_RECORD=1 "
        "(see tests/_digest.py) and say so in the commit"
    )
    if (
        got["arrays"] != want["arrays"]
        or got["parts"].keys() != want["parts"].keys()
        or got["sample"].keys() != want["sample"].keys()
    ):
        return (
            f"{key}: digest differs: {got['arrays']} arrays hashed, the golden file "
            f"{want['arrays']}; names {sorted(got['parts'])}, the golden file "
            f"{sorted(want['parts'])}; {hint}"
        )
    differ = [k for k, v in want["parts"].items() if got["parts"][k] != v]
    head = f"{key}: digest differs in {', '.join(differ) or 'none of the parts'}"
    worst, where = 0.0, ""
    for name, v in want["sample"].items():
        g = got["sample"][name]
        if len(g) != len(v):
            return f"{head}; {name} has {len(g)} sampled values, the golden file {len(v)}; {hint}"
        for i, (a, b) in enumerate(zip(g, v, strict=True)):
            d = _rel(a, b)
            if d > worst:
                worst, where = d, f" (in {name}[{i}]: {a!r}, golden {b!r})"
    if worst == 0.0:
        return (
            f"{head}; the sampled values agree (the difference lies outside the sample, "
            f"or in a signed zero or a NaN's bits); {hint}"
        )
    return f"{head}; largest relative difference in the sampled values: {worst:.3g}{where}; {hint}"


def _load() -> dict[str, Any]:
    return json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {}


def _write(data: dict[str, Any]) -> None:
    """Sorted entries, one line per sampled array (a diff shows which ones changed)."""
    lines = ["{"]
    for i, (key, e) in enumerate(sorted(data.items())):
        lines.append(f" {json.dumps(key)}: {{")
        lines.append(f'  "sha256": {json.dumps(e["sha256"])}, "arrays": {e["arrays"]},')
        for field in ("parts", "sample"):
            lines.append(f"  {json.dumps(field)}: {{")
            items = sorted(e[field].items())
            lines += [
                f"   {json.dumps(k)}: {json.dumps(v)}{',' if j < len(items) - 1 else ''}"
                for j, (k, v) in enumerate(items)
            ]
            lines.append("  }," if field == "parts" else "  }")
        lines.append(" }" + ("," if i < len(data) - 1 else ""))
    lines.append("}")
    GOLDEN.parent.mkdir(exist_ok=True)
    GOLDEN.write_text("\n".join(lines) + "\n")


def random_start(i: int, config: Any, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """Robot ``i``'s start state and path progress (in) for the core tests' batches: a
    quarter at the path's start, a quarter at its end (they reach the goal), the rest
    anywhere on the field, moving; drawn from ``rng`` (the digests depend on the order)."""
    f, path = config.field, config.path
    state = np.zeros(6)  # [x, y, theta, xdot, ydot, thetadot]
    if i % 4 == 0:
        state[[0, 1, 2]] = path.start
        progress = 0.0
    elif i % 4 == 1:
        state[[0, 1]] = path.end
        state[2] = rng.uniform(-math.pi, math.pi)
        progress = path.length
    else:
        state[0] = rng.uniform(f.xmin, f.xmax)
        state[1] = rng.uniform(f.ymin, f.ymax)
        state[2] = rng.uniform(-math.pi, math.pi)
        state[[3, 4, 5]] = rng.normal(0, 5, 3)
        progress = rng.uniform(0, path.length)
    return state, progress
