"""Step 1024 robots at once with the native vector env and a batched pure pursuit.

python examples/vector_env.py [--num-envs 1024] [--steps 1500] [--threads]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import ftc_gym  # noqa: F401
from ftc_gym.agents.pure_pursuit import PurePursuit


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--num-envs", type=int, default=1024)
    p.add_argument("--steps", type=int, default=1500)
    p.add_argument("--threads", action="store_true", help="the C core's threads (opt-in)")
    args = p.parse_args()
    n = args.num_envs
    envs = gym.make_vec(
        "FTCMecanum-v0", num_envs=n, vectorization_mode="vector_entry_point", threads=args.threads
    )
    controller = PurePursuit(envs.unwrapped.config.path, n_envs=n)
    obs, _ = envs.reset(seed=0)
    start = np.ones(n, dtype=bool)  # "this observation is an episode's first"
    ended = np.zeros(n, dtype=bool)
    finished = []
    t0 = time.perf_counter()
    for _ in range(args.steps):
        actions, _ = controller.predict(obs, episode_start=start)
        obs, _, terminated, truncated, info = envs.step(actions)
        # NEXT_STEP autoreset: the step after an end returns the next episode's first obs
        start = ended
        ended = terminated | truncated
        if "localization" in info:
            finished += list(info["localization"]["rmse_xy"][info["_localization"]])
    dt = time.perf_counter() - t0
    print(f"{n * args.steps / dt:,.0f} env-steps/s (with the controller) over {n} robots")
    if finished:
        print(f"{len(finished)} episodes ended; mean true (x, y) RMSE {np.mean(finished):.2f} in")


if __name__ == "__main__":
    main()
