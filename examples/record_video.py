"""Record one episode of the paper's pure pursuit on ``FTCMecanum-v0`` as an mp4.

The controller acts on the EKF estimate (the default observation; ``--observation truth``
for the oracle) on the accuracy path, seed 0; it reaches the goal after 12.8 s of
simulated time. ``gymnasium.wrappers.RecordVideo`` (it needs moviepy:
``pip install -e ".[video]"``) writes ``<out>/pure-pursuit-episode-0.mp4``: 600 x 600, at
the env's 100 frames per second, so it plays in real time (1282 frames, 0.4 MB). Each
frame shows the true robot and its heading, its trail, the camera's field of view, the
wall images (the one in view highlighted) and the filter's estimate (dashed).

A new frame is drawn every ``--every`` control steps (default 5: 20 distinct frames per
simulated second) and repeated in between. RecordVideo keeps every frame in memory
(1.1 MB each), so the episode holds 257 distinct frames instead of 1282 (peak memory of
the whole run ~0.5 GB instead of ~1.6 GB). Measured on this project's 2-core machine:
10 s in all, the mp4 encoding most of it
(``--every 1``: 25 s).

    python examples/record_video.py --out videos/ [--seed 0] [--observation truth]
        [--every 5] [--episode-time 15]
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import RecordVideo

from ftc_gym import Timing
from ftc_gym.agents.pure_pursuit import PurePursuit

NAME_PREFIX = "pure-pursuit"


class RenderEvery(gym.Wrapper):
    """``render()`` draws a new frame on every ``every``-th call and returns the same
    array object (the last frame) in between, so a recorder that calls ``render()``
    after every step keeps the video in real time while holding one distinct frame per
    ``every`` steps in memory. The first call after ``reset()`` always draws."""

    def __init__(self, env: gym.Env, every: int) -> None:
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise ValueError(f"every must be an int >= 1 (control steps), got {every!r}")
        super().__init__(env)
        self.every = every
        self._calls = 0
        self._frame: Any = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self._calls = 0
        self._frame = None
        return self.env.reset(**kwargs)

    def render(self) -> Any:
        if self._frame is None or self._calls % self.every == 0:
            self._frame = self.env.render()
        self._calls += 1
        return self._frame


def record(
    out: str | Path,
    seed: int = 0,
    observation: str = "estimate",
    every: int = 5,
    episode_time: float | None = None,
) -> Path:
    """Drive one episode of pure pursuit with RecordVideo on; return the mp4's path.

    ``episode_time`` (s) shortens the env's time limit (default 15 s; the path takes
    about 12.5 s); ``every`` (control steps of 10 ms) how often a new frame is drawn.
    """
    kwargs: dict[str, Any] = {"observation": observation, "render_mode": "rgb_array"}
    if episode_time is not None:
        kwargs["timing"] = Timing(episode_time=episode_time)
    env = gym.make("FTCMecanum-v0", **kwargs)
    controller = PurePursuit.for_env(env)
    env = RecordVideo(
        RenderEvery(env, every),
        str(out),
        episode_trigger=lambda episode: episode == 0,
        name_prefix=NAME_PREFIX,
    )
    obs, _ = env.reset(seed=seed)
    start = True
    while True:
        action, _ = controller.predict(obs, episode_start=np.array([start]))
        start = False
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    env.close()  # RecordVideo writes the mp4 here (or at the next reset)
    print(f"episode: {info['episode_end']} after {info['time']:.2f} s")
    return Path(out) / f"{NAME_PREFIX}-episode-0.mp4"


def main(argv: Sequence[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="folder for the mp4 (made if missing)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--observation", choices=("estimate", "truth"), default="estimate")
    p.add_argument(
        "--every", type=int, default=5, help="draw a new frame every this many 10 ms control steps"
    )
    p.add_argument(
        "--episode-time",
        type=float,
        default=None,
        help="the time limit in seconds (default: the env's 15 s)",
    )
    args = p.parse_args(argv)
    path = record(args.out, args.seed, args.observation, args.every, args.episode_time)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")


if __name__ == "__main__":
    main()
