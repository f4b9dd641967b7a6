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

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)

GOLDEN = Path(__file__).parent / "golden" / "golden.json"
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
    rec: dict[str, list[Any]] = {"obs": [obs], "state": [info["state"]], "reward": [],
                                 "estimate": [info["estimate"]], "cov": [info["covariance_diag"]]}
    for k in range(STEPS):
        obs, r, term, trunc, info = env.step(_actions(k))
        rec["obs"].append(obs)
        rec["state"].append(info["state"])
        rec["reward"].append(r)
        rec["estimate"].append(info["estimate"])
        rec["cov"].append(info["covariance_diag"])
        if term or trunc:
            break
    rec["summary"] = [[float(v) for v in info["localization"].values()]]
    return _pack(rec)


def vector_env() -> dict[str, Any]:
    """1500 steps of 64 robots (seeds 7 ..), sub-envs 1-63 leave the field and autoreset."""
    from ftc_gym.vector import FTCMecanumVectorEnv

    n = 64
    venv = FTCMecanumVectorEnv(n)
    obs, info = venv.reset(seed=7)
    rec: dict[str, list[Any]] = {"obs": [obs], "state": [info["state"]], "reward": [],
                                 "ended": []}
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
    flat = [[s[m][k]["mean"], s[m][k]["sem"]] for m in s for k in s[m]]
    return _pack({"summary": flat})


CASES: dict[str, Callable[[], dict[str, Any]]] = {
    **{f"single/{m}": (lambda m=m: single_env(m)) for m in MODES},
    "vector/64": vector_env,
    "reproduce/10": reproduce_summary,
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
        d = [abs(a - b) / max(1.0, abs(b)) for a, b in zip(g, v, strict=True)
             if not (math.isnan(a) and math.isnan(b))]  # fmt: skip
        worst = max([worst, *d])
    return (f"{name}: digest differs (largest relative difference in the 1-in-100 sample: "
            f"{worst:.3g}); if the change is meant to alter results, regenerate with "
            f"`python tests/golden_rollouts.py --write`")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="write tests/golden/golden.json")
    args = ap.parse_args()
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
