"""Drive the paper's accuracy-test path with pure pursuit acting on the EKF estimate,
then print the episode's localization metrics (``info["localization"]``).

    python examples/localize_accuracy_path.py [--seed 0] [--localization model+odometry]
"""

from __future__ import annotations

import argparse

import gymnasium as gym

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)
from ftc_gym.agents.pure_pursuit import PurePursuit
from ftc_gym.estimation.modes import MODES


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--localization", choices=MODES, default="model+odometry+camera")
    args = p.parse_args()

    env = gym.make("FTCMecanum-v0", localization=args.localization)
    controller = PurePursuit.for_env(env)
    obs, info = env.reset(seed=args.seed)
    while True:
        action, _ = controller.predict(obs)  # the controller sees only the estimate
        obs, reward, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    print(
        f"{args.localization}: {'reached the end' if terminated else 'time limit'} "
        f"at t = {info['time']:.2f} s"
    )
    for k, v in info["localization"].items():
        print(f"  {k:22s} {v:.4f}" if isinstance(v, float) else f"  {k:22s} {v}")
    env.close()


if __name__ == "__main__":
    main()
