"""The callbacks of a training run: progress (a bar or a line per tenth of the run) and
the periodic evaluation on held-out seeds. SB3 is imported inside the functions, so
importing this module stays light."""

from __future__ import annotations

import time
from pathlib import Path as FsPath
from typing import Any

import numpy as np


def _episode_stats(model: Any) -> tuple[float | None, float | None]:
    """Mean return and success rate of the model's last (up to) 100 training episodes."""
    eps = list(model.ep_info_buffer or [])
    ret = float(np.mean([e["r"] for e in eps])) if eps else None
    succ = list(model.ep_success_buffer or [])
    if not succ:  # VecMonitor's own record of info["is_success"]
        succ = [e["is_success"] for e in eps if "is_success" in e]
    return ret, (float(np.mean(succ)) if succ else None)


def _callbacks(planned: int, show_bar: bool, verbose: bool, eval_info: dict[str, Any]) -> Any:
    """The progress callback (SB3 imported here, not at module import)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class TrainingProgress(BaseCallback):
        """A progress bar (or, without one, a line per tenth of the run) with the true step
        count, the mean return and success rate of the last 100 training episodes and the
        last periodic evaluation."""

        def __init__(self) -> None:
            super().__init__()
            self.bar: Any = None
            self._next_line = planned / 10
            self._last_refresh = 0.0

        def summary(self) -> str:
            ret, succ = _episode_stats(self.model)
            if ret is None:
                parts = ["no episode ended yet"]
            else:
                parts = [
                    f"return {ret:.2f}",
                    f"success {100 * succ:.0f} %" if succ is not None else "success -",
                ]
            if eval_info.get("mean_return") is not None:
                s = eval_info.get("success_rate")
                parts.append(
                    f"eval return {eval_info['mean_return']:.2f}"
                    + (f", success {100 * s:.0f} %" if s is not None else "")
                )
            return "  ".join(parts)

        def write(self, text: str) -> None:
            if self.bar is not None:
                self.bar.write(text)
            elif verbose:
                print(text, flush=True)

        def _on_training_start(self) -> None:
            if show_bar:
                from ftc_gym.progress import progress_bar

                self.bar = progress_bar(total=planned, unit="step", dynamic_ncols=True)

        def _on_step(self) -> bool:
            n = self.model.num_timesteps
            if self.bar is not None:
                self.bar.update(n - self.bar.n)
                now = time.perf_counter()
                if now - self._last_refresh > 0.5:
                    self._last_refresh = now
                    self.bar.set_postfix_str(self.summary(), refresh=False)
            elif verbose and n >= self._next_line:
                while self._next_line <= n:
                    self._next_line += planned / 10
                print(f"{n:>10,d} / {planned:,d} steps  {self.summary()}", flush=True)
            return True

        def _on_training_end(self) -> None:
            if self.bar is not None:
                self.bar.update(self.model.num_timesteps - self.bar.n)
                self.bar.set_postfix_str(self.summary())
                self.bar.close()
                self.bar = None

    return TrainingProgress()


def _eval_callback(
    eval_env: Any,
    n_envs: int,
    freq: int,
    episodes: int,
    seed: int,
    outdir: FsPath,
    save_best: Any,
    progress: Any,
    eval_info: dict[str, Any],
) -> Any:
    """SB3's ``EvalCallback`` on ``eval_env``, re-seeded before every evaluation so that
    each one runs the same held-out episodes (seeds ``seed .. seed + episodes - 1``)."""
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

    class NewBest(BaseCallback):
        def _on_step(self) -> bool:
            save_best(self.model, self.parent)
            return True

    class SeededEval(EvalCallback):
        def _on_step(self) -> bool:
            if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
                self.eval_env.seed(seed)
                ok = super()._on_step()
                succ = self.evaluations_successes[-1] if self.evaluations_successes else []
                eval_info.update(
                    mean_return=self.last_mean_reward,
                    success_rate=float(np.mean(succ)) if succ else None,
                    best_mean_return=self.best_mean_reward,
                    evaluations=len(self.evaluations_timesteps),
                )
                s = eval_info["success_rate"]
                progress.write(
                    f"eval at {self.num_timesteps:,d} steps: return {self.last_mean_reward:.2f}"
                    + (f", success {100 * s:.0f} %" if s is not None else "")
                    + f" ({episodes} episodes, seeds {seed}..{seed + episodes - 1}); best "
                    f"{self.best_mean_reward:.2f}"
                )
                return ok
            return True

    return SeededEval(
        eval_env,
        callback_on_new_best=NewBest(),
        n_eval_episodes=episodes,
        eval_freq=max(freq // n_envs, 1),
        log_path=str(outdir),
        best_model_save_path=str(outdir / "best"),
        deterministic=True,
        verbose=0,
    )
