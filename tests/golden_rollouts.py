"""Golden rollouts: seeded runs whose numbers are pinned (``tests/golden/golden.json``).

``tests/test_golden.py`` recomputes them and asserts that they are bit-identical to the
stored ones, so a change of the noise draw order, the physics, the filter or the
reproduction's bookkeeping cannot pass unnoticed. When a change is *meant* to alter
results, regenerate the file and say so in the commit:

    .venv/bin/python tests/golden_rollouts.py --write

Each entry stores a SHA-256 digest of the full arrays (exact) and a subsample of the
values (every 100th step, the first columns or sub-envs), so a failure reports how large
the difference is.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from _digest import ADDED_METRICS

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)

GOLDEN = Path(__file__).parent / "golden" / "golden.json"
#: ``info`` keys added after the returns were recorded (issue 24: the camera gate and
#: the estimator's name), left out of the digests, which keep pinning every entry they
#: pinned; the new keys have their own tests.
ADDED_INFO = frozenset({"camera_gated", "_camera_gated", "estimator", "_estimator"})
#: ``info["randomization"]`` entries added after the digests (issue 25: the camera's)
ADDED_RANDOMIZATION = frozenset({"latency", "outlier_rate"})

MODES = ("model", "odometry", "model+odometry", "model+odometry+camera")
STEPS = 1500


def _actions(k: int, n: int = 1) -> np.ndarray:
    """Fixed wheel commands of step ``k`` for ``n`` robots: slow sinusoids, so a robot
    drives curves (and sub-env i > 0 of a batch drives straight out of the field)."""
    t = 0.02 * k
    a = 0.4 * np.sin(t + np.arange(4) * 0.7) + 0.3
    out = np.tile(a, (n, 1))
    out[1:] = 0.9
    return out.astype(np.float32) if n > 1 else a.astype(np.float32)


def _pack(arrays: dict[str, list[Any]]) -> dict[str, Any]:
    """Digest of the concatenated float64 arrays and every 100th step's values."""
    h = hashlib.sha256()
    sample = {}
    for name, seq in arrays.items():
        arr = np.ascontiguousarray(np.asarray(seq, dtype=np.float64))
        h.update(name.encode())
        h.update(arr.tobytes())
        sub = arr[::100]
        if sub.ndim > 1 and sub.shape[1] > 4:  # a batch (or a wide row): a few columns
            sub = sub[:, :4]
        sample[name] = [float(f"{v:.17g}") for v in sub.ravel()]
    return {"sha256": h.hexdigest(), "sample": sample}


def single_env(mode: str) -> dict[str, Any]:
    """1500 steps of the EKF env in ``mode`` (seed 123) under the fixed actions."""
    env = gymnasium.make("FTCMecanum-v0", localization=mode, off_field_ends_episode=False)
    obs, info = env.reset(seed=123)
    rec: dict[str, list[Any]] = {
        "obs": [obs],
        "state": [info["state"]],
        "reward": [],
        "estimate": [info["estimate"]],
        "cov": [info["covariance_diag"]],
    }
    for k in range(STEPS):
        obs, r, term, trunc, info = env.step(_actions(k))
        rec["obs"].append(obs)
        rec["state"].append(info["state"])
        rec["reward"].append(r)
        rec["estimate"].append(info["estimate"])
        rec["cov"].append(info["covariance_diag"])
        if term or trunc:
            break
    loc = info["localization"]
    rec["summary"] = [[float(v) for k, v in loc.items() if k not in ADDED_METRICS]]
    return _pack(rec)


def vector_env() -> dict[str, Any]:
    """1500 steps of 64 robots (seeds 7 ..), sub-envs 1-63 leave the field and autoreset."""
    from ftc_gym.vector import FTCMecanumVectorEnv

    n = 64
    venv = FTCMecanumVectorEnv(n)
    obs, info = venv.reset(seed=7)
    rec: dict[str, list[Any]] = {"obs": [obs], "state": [info["state"]], "reward": [], "ended": []}
    for k in range(STEPS):
        obs, r, term, trunc, info = venv.step(_actions(k, n))
        rec["obs"].append(obs)
        rec["state"].append(info["state"])
        rec["reward"].append(r)
        rec["ended"].append(np.asarray(term | trunc, dtype=np.float64) + 2 * trunc)
    return _pack(rec)


def reproduce_summary() -> dict[str, Any]:
    """``ftc-gym reproduce --trials 10 --no-figures`` (no ablation): summary.json."""
    import tempfile

    from ftc_gym.experiments.reproduce import reproduce

    with tempfile.TemporaryDirectory() as d:
        res = reproduce(out=d, trials=10, figures_on=False, progress=False, ablation=False)
    s = res["summary"]
    flat = [[s[m][k]["mean"], s[m][k]["sem"]] for m in s for k in s[m] if k not in ADDED_METRICS]
    return _pack({"summary": flat})


def _hash_value(h: Any, v: Any, path: str = "") -> None:
    """Feed ``v`` into ``h``: dicts by sorted key, arrays by dtype, shape and bytes (object
    arrays element by element), anything else by its type's name and repr."""
    if isinstance(v, dict):
        if path.endswith("/localization"):
            added = ADDED_METRICS
        elif path.endswith("/randomization"):
            added = ADDED_RANDOMIZATION
        elif path in ("", "/final_info"):
            added = ADDED_INFO
        else:
            added = frozenset()
        for k in sorted(set(v) - added):
            h.update(f"{path}/{k}".encode())
            _hash_value(h, v[k], f"{path}/{k}")
    elif isinstance(v, np.ndarray):
        h.update(f"nd{v.dtype}{v.shape}".encode())
        if v.dtype == object:
            for x in v.ravel():
                _hash_value(h, x, path)
        else:
            h.update(np.ascontiguousarray(v).tobytes())
    else:
        h.update(type(v).__name__.encode())
        h.update(repr(v).encode())


def _returns_actions(k: int, kind: int) -> np.ndarray:
    """Wheel commands of step ``k``: curves (0), full ahead (1: off the field), or the
    curves reversed (2); float32 and float64 in turn (both accepted types)."""
    a = 0.4 * np.sin(0.02 * k + np.arange(4) * 0.7) + 0.3
    a = np.full(4, 0.9) if kind == 1 else (-a if kind == 2 else a)
    return a.astype(np.float32 if k % 2 else np.float64)


def single_returns(**kwargs: Any) -> dict[str, Any]:
    """Every return of ``reset`` and ``step`` (observation, reward, flags, every ``info``
    entry and its type) of three episodes (seeds 11-13, one per action kind) of
    ``gymnasium.make("FTCMecanum-v0", **kwargs)``."""
    env = gymnasium.make("FTCMecanum-v0", **kwargs)
    h = hashlib.sha256()
    rewards = []
    for ep in range(3):
        for v in env.reset(seed=11 + ep):
            _hash_value(h, v)
        for k in range(1600):
            out = env.step(_returns_actions(k, ep))
            for v in out:
                _hash_value(h, v)
            rewards.append(out[1])
            if out[2] or out[3]:
                break
    return {
        "sha256": h.hexdigest(),
        "sample": {"reward": [float(f"{r:.17g}") for r in rewards[::100]]},
    }


def vector_returns(**kwargs: Any) -> dict[str, Any]:
    """Every return of 700 steps of 12 sub-envs (seeds 3 ..; a third drive curves, a third
    full ahead, a third backwards) of the native vector env with ``kwargs``."""
    env = gymnasium.make_vec(
        "FTCMecanum-v0", num_envs=12, vectorization_mode="vector_entry_point", **kwargs
    )
    h = hashlib.sha256()
    for v in env.reset(seed=3):
        _hash_value(h, v)
    rewards = []
    for k in range(700):
        a = np.tile(0.4 * np.sin(0.02 * k + np.arange(4) * 0.7) + 0.3, (12, 1))
        a[1::3] = 0.9
        a[2::3] = -0.5
        out = env.step(a)
        for v in out:
            _hash_value(h, v)
        rewards.append(out[1][:4])
    return _pack_digest(h, {"reward": rewards})


def _pack_digest(h: Any, arrays: dict[str, list[Any]]) -> dict[str, Any]:
    sample = {
        name: [float(f"{v:.17g}") for v in np.asarray(seq, dtype=np.float64)[::100].ravel()]
        for name, seq in arrays.items()
    }
    return {"sha256": h.hexdigest(), "sample": sample}


_RANDOMIZED = {"randomization": {"noise_scale": (0.5, 16), "fov_deg": (50, 90)}}

#: Whole returns (every info entry and its type), recorded when the single env's step
#: moved into the binding; equal to those of the Python-built step before it (checked).
RETURNS: dict[str, Callable[[], dict[str, Any]]] = {
    "returns/single/raw": lambda: single_returns(observation="raw"),
    "returns/single/estimate": lambda: single_returns(),
    "returns/single/raw_features": lambda: single_returns(observation="raw_features"),
    "returns/single/paid_once": lambda: single_returns(
        off_field_ends_episode=False, goal_ends_episode=False
    ),
    "returns/single/randomized_dropout": lambda: single_returns(
        camera={"dropout": 0.5}, **_RANDOMIZED
    ),
    "returns/vector/next_step": lambda: vector_returns(),
    "returns/vector/same_step_randomized": lambda: vector_returns(
        autoreset_mode="SameStep", **_RANDOMIZED
    ),
    "returns/vector/period_estimate_no_var": lambda: vector_returns(
        policy_period=0.03, observation="estimate_no_var"
    ),
    "returns/vector/raw": lambda: vector_returns(observation="raw"),
}

CASES: dict[str, Callable[[], dict[str, Any]]] = {
    **{f"single/{m}": (lambda m=m: single_env(m)) for m in MODES},
    "vector/64": vector_env,
    "reproduce/10": reproduce_summary,
    **RETURNS,
}


def compare(name: str, got: dict[str, Any], want: dict[str, Any]) -> str | None:
    """None when equal, else a message with the largest difference in the samples."""
    if got["sha256"] == want["sha256"]:
        return None
    worst = 0.0
    for k, v in want["sample"].items():
        g = got["sample"].get(k, [])
        if len(g) != len(v):
            return f"{name}: {k} has {len(g)} sampled values, the golden file {len(v)}"
        d = [
            abs(a - b) / max(1.0, abs(b))
            for a, b in zip(g, v, strict=True)
            if not (math.isnan(a) and math.isnan(b))
        ]
        worst = max([worst, *d])
    return (
        f"{name}: digest differs (largest relative difference in the 1-in-100 sample: "
        f"{worst:.3g}); if the change is meant to alter results, regenerate with "
        f"`python tests/golden_rollouts.py --write`"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="write tests/golden/golden.json")
    ap.add_argument("--only", nargs="*", help="compute these cases only (no --write)")
    args = ap.parse_args()
    if args.only:
        want = json.loads(GOLDEN.read_text())
        for name in args.only:
            print(compare(name, CASES[name](), want[name]) or f"{name}: identical")
        return
    data = {name: fn() for name, fn in CASES.items()}
    if args.write:
        GOLDEN.parent.mkdir(exist_ok=True)
        GOLDEN.write_text(json.dumps(data, indent=1) + "\n")
        print(f"wrote {GOLDEN}")
    else:
        want = json.loads(GOLDEN.read_text())
        for name, got in data.items():
            print(compare(name, got, want[name]) or f"{name}: identical")


if __name__ == "__main__":
    main()
