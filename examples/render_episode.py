"""Render one episode to PNG frames: the paper's pure pursuit drives the accuracy path on
the true pose (``observation="truth"``, seed 0) while the EKF runs alongside; every 50th
control step (0.5 s) is written as a frame showing the true robot, its trail, the camera's
field of view, the images (the one in view highlighted) and the filter's estimate.

    python examples/render_episode.py --out frames/ [--every 50]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import matplotlib.image as mpimg

import ftc_gym  # noqa: F401
from ftc_gym.agents.pure_pursuit import PurePursuit


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default="frames")
    p.add_argument("--every", type=int, default=50)
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = gym.make("FTCMecanum-v0", observation="truth", render_mode="rgb_array")
    controller = PurePursuit.for_env(env)
    obs, _ = env.reset(seed=0)
    k = 0
    while True:
        action, _ = controller.predict(obs)
        obs, _, terminated, truncated, _ = env.step(action)
        if k % args.every == 0:
            mpimg.imsave(out / f"frame_{k:05d}.png", env.render())
        k += 1
        if terminated or truncated:
            break
    env.close()
    print(f"wrote {len(list(out.glob('frame_*.png')))} frames to {out}/")


if __name__ == "__main__":
    main()
