"""`ftc-gym tune` from a filter mis-tuned 10x: trials and wall time back to the ANEES band.

What it measures (issue 24's tuning target): the paper's filter with its process noise Q
(``position_var_rate``, ``velocity_var``) and its measurement noise R (the four encoder
and camera coefficients) all multiplied by ``--misscale`` (default 10) is written as a
``FilterConfig`` JSON file and given to :func:`ftc_gym.experiments.tune.tune` as its
start, exactly as ``ftc-gym tune --start FILE`` does. The tuner searches the default
scales (``q_position``, ``q_velocity``, ``r``) with the default NEES cost over
``--robots`` robots per trial in the camera mode (``model+odometry+camera``); ``--cost
nees+nis`` adds the innovations' consistency, which keeps the tuned filter useful (the
NEES cost alone can be met by an odd Q).

Reported: the first trial whose ANEES lies inside its 95 % band (``trials_to_band``,
counted from 1; trial 1 is the start itself), the wall time until that trial ended, the
whole run's wall time, and the tuned config's ANEES. Target: inside the band within 50
trials and under 5 minutes (300 s). ``RESULT: PASS`` when both hold. The exit code is 0
regardless: this is a benchmark, not a test.

Run: ``.venv/bin/python benchmarks/bench_tune.py [--trials 50] [--robots 100]
[--misscale 10] [--json FILE]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
from pathlib import Path
from typing import Any

from _common import machine_info, print_machine, write_json

from ftc_gym.config import FilterConfig
from ftc_gym.experiments.tune import COSTS, SCALES, TuneSettings, scaled, tune

TARGET_TRIALS = 50
TARGET_SECONDS = 300.0


def misscaled_start(factor: float) -> FilterConfig:
    """The paper's filter with Q and R both multiplied by ``factor``."""
    return scaled(FilterConfig(), {"q": factor, "r": factor})


def measure(trials: int, robots: int, factor: float, cost: str, progress: bool) -> dict[str, Any]:
    """One tuning run from the mis-scaled start written to a JSON file; its figures."""
    with tempfile.TemporaryDirectory() as tmp:
        start_file = Path(tmp) / "misscaled.json"
        start_file.write_text(json.dumps(dataclasses.asdict(misscaled_start(factor))))
        settings = TuneSettings(trials=trials, robots=robots, cost=cost)
        doc = tune(Path(tmp) / "out", settings, start=str(start_file), progress=progress)
    rows = doc["trials"]
    hit = doc["trials_to_band"]
    seconds_to_band = None if hit is None else sum(r["seconds"] for r in rows[:hit])
    return {
        "trials": trials,
        "robots": robots,
        "misscale": factor,
        "cost": cost,
        "nees_band": doc["nees_band"],
        "start_anees": doc["start_trial"].get("anees"),
        "start_rmse_xy": doc["start_trial"].get("rmse_xy"),
        "trials_to_band": hit,
        "seconds_to_band": seconds_to_band,
        "wall_time_s": doc["wall_time_s"],
        "best_anees": doc["best"].get("anees"),
        "best_params": doc["best"]["params"],
        "best_rmse_xy": doc["best"].get("rmse_xy"),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=TARGET_TRIALS, help="Optuna trials (50)")
    p.add_argument("--robots", type=int, default=100, help="robots per trial (100)")
    p.add_argument("--misscale", type=float, default=10.0, help="Q and R factor (10)")
    p.add_argument("--cost", choices=COSTS, default="nees", help="the tuner's cost (nees)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", help="also write the figures to this JSON file")
    a = p.parse_args()
    machine = machine_info("optuna")
    print_machine(machine)
    r = measure(a.trials, a.robots, a.misscale, a.cost, not a.no_progress)
    lo, hi = r["nees_band"]
    print(f"start: Q and R x{a.misscale:g} ({', '.join(SCALES['q'] + SCALES['r'])})")
    print(f"ANEES band ({a.robots} runs): [{lo:.3f}, {hi:.3f}]; start ANEES {r['start_anees']:.3f}")
    hit, secs = r["trials_to_band"], r["seconds_to_band"]
    if hit is None:
        print(f"never inside the band in {a.trials} trials ({r['wall_time_s']:.1f} s)")
    else:
        print(f"inside the band at trial {hit} of {a.trials}, after {secs:.1f} s")
    print(f"start position RMSE {r['start_rmse_xy']:.3f} in (cost {a.cost})")
    print(f"best ANEES {r['best_anees']:.3f}, position RMSE {r['best_rmse_xy']:.3f} in, with")
    scales = ", ".join(f"{k} x{v:.4g}" for k, v in r["best_params"].items())
    print(f"  {scales} (of the start's)")
    print(f"whole run: {r['wall_time_s']:.1f} s")
    ok = hit is not None and hit <= TARGET_TRIALS and secs is not None
    ok = ok and secs <= TARGET_SECONDS
    print(f"RESULT: {'PASS' if ok else 'FAIL'} (target: <= {TARGET_TRIALS} trials, <= 300 s)")
    if a.json:
        write_json(a.json, {"machine": machine, **r})


if __name__ == "__main__":
    main()
