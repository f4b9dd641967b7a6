"""RLlib PPO on ``FTCMecanum-v0`` acting on the EKF estimate, evaluated as the SB3 policies are.

    .venv/bin/python examples/rllib_ppo.py --timesteps 20000 --out runs/rllib_smoke  # smoke
    .venv/bin/python examples/rllib_ppo.py --timesteps 1000000 --out runs/rllib_ppo  # full run

Needs the ``ray`` extra (``pip install 'ftc_gym[ray]'``: Ray core and RLlib; ``make``
installs it). Written against Ray 2.60's RLlib (the new API stack: ``RLModule``,
``EnvRunner``, ``Learner``, connectors).

**Task.** The SB3 PPO's (``agents/zoo/ppo.yml``, the one place of its settings): the
default env (accuracy path, observation ``"estimate"``: the policy sees only what the
EKF knows), episodes starting at random points of the path with random headings
(``random_start``), the reward 1 per inch of progress, -0.05 per inch of cross-track
error, +100 at the end, -10 for leaving the field; here every weight is multiplied by
:data:`REWARD_SCALE` (0.01: the same optimum). RLlib's PPO has no return normalisation
like SB3's ``VecNormalize(norm_reward=True)``; the scale keeps its value targets (and
value loss) of order 1. Observations are normalised by RLlib's ``MeanStdFilter``
connector (running mean and std, clipped at 10: SB3's ``VecNormalize(norm_obs=True)``);
the PPO settings are the zoo file's (4096 steps per iteration over 8 envs, minibatches
of 512, 5 epochs, gamma 0.99, lambda 0.95, lr 3e-4, clip 0.2, no entropy bonus, no KL
penalty, gradient norm 0.5, separate [64, 64] tanh policy and value networks, a
state-independent log std).

**Vectorization: what Ray 2.60 supports.** RLlib's ``SingleAgentEnvRunner`` builds its
env with ``gymnasium.make_vec(env, num_envs=num_envs_per_env_runner,
vectorization_mode=gym_env_vectorize_mode)``; ``gym_env_vectorize_mode`` takes
gymnasium's ``"sync"`` (default), ``"async"`` or ``"vector_entry_point"``. For an env
registered with ``tune.register_env(name, creator)`` (what RLlib requires for its
workers: the creator travels to every env runner through Ray) it registers ``name``
with gymnasium on each runner with a ``vector_entry_point`` that calls
``creator(env_config | {"num_envs": n})`` (the plain dict: the ``EnvContext``'s
``worker_index`` is lost there). With ``"vector_entry_point"`` the creator here returns
the native vector env (``gymnasium.make_vec("FTCMecanum-v0", num_envs=n,
vectorization_mode="vector_entry_point")``: all robots in one C call per step), not a
``SyncVectorEnv`` of single envs. RLlib wraps it in gymnasium's ``DictInfoToList`` and
handles its ``NEXT_STEP`` autoreset (the step after an end returns the next episode's
first observation).

**Seeding.** RLlib seeds env runner ``w`` by ``reset(seed=seed + w)`` (``w`` = 0 for the
local runner, 1.. for remote ones) and torch/numpy in each runner. Gymnasium's vector
env would seed its sub-env ``i`` with ``seed + w + i``, so runner 1's sub-env 0 would
share runner 0's sub-env 1's noise streams; :class:`SpreadSeeds` seeds it
``(seed + w) * num_envs + i`` instead: every robot of every runner its own seed (and
none in the evaluation range, checked).

**Evaluation.** The project's: :func:`ftc_gym.experiments.runner.run_episode` (the one
evaluation path of ``ftc-gym evaluate``) on 100 held-out seeds (100000..100099, as
``ftc-gym evaluate``'s default; training never seeds them), from the path's start on the
training settings without curriculum and reward weights
(:func:`ftc_gym.agents.rl.evaluation_env_kwargs`), the policy deterministic (the
Gaussian's mean, clipped to the action space as RLlib's connector does). The RLlib
module is wrapped in :class:`RLlibPolicy`, which gives it SB3's ``predict(obs, state,
episode_start, deterministic)`` and applies the training's final observation filter.
Prints the training budget (env steps sampled, wall time) and the success rate, and
writes ``OUT/checkpoint`` (``Algorithm.save_to_path``), ``OUT/training.json`` and
``OUT/evaluation.json`` / ``evaluation.md`` (``ftc-gym evaluate``'s metrics and table).

**Measured here** (2 cores shared with other work, one env runner of 8 robots, the
learner in the driver; Ray 2.60): the smoke run above, 20 495 steps in 9.1 s of
training (2 250 steps/s; 60 s in all with Ray's start-up and the 100 evaluation
episodes): 0 % success on the 100 held-out seeds, as expected that early (a rerun gives
the same returns and evaluation: the run is seeded). A trend check
of 200 870 steps (49 iterations, 205 s of training at ~1 000 steps/s on the loaded
machine) reached 85 % on 20 held-out seeds (100000..100019), mean time 12.7 s. The full
run's budget, ``--timesteps 1000000`` (the default; the SB3 PPO ran 6 M), is the
proposal to reach >= 90 % on the 100 held-out seeds: not yet run here.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)

ENV_ID = "FTCMecanum-v0"
#: The id the env runners make: the ``module:`` prefix imports ftc_gym (and so registers
#: the env) in a Ray worker that has not imported it.
WORKER_ENV_ID = "ftc_gym:FTCMecanum-v0"
#: The name the env is registered under for RLlib's env runners (``tune.register_env``).
RLLIB_ENV_NAME = "ftc_gym_native_vector"
#: Every reward weight of the zoo's PPO task is multiplied by this (returns of order 1).
REWARD_SCALE = 0.01
#: The first held-out seed (``ftc-gym evaluate``'s default).
EVAL_SEED = 100_000


class SpreadSeeds(gym.vector.VectorWrapper):
    """``reset(seed=s)`` seeds sub-env ``i`` with ``s * num_envs + i`` (gymnasium: ``s + i``),
    so env runners seeded ``s, s + 1, ...`` (RLlib's per-worker seeds) share no seed."""

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        if isinstance(seed, int | np.integer):
            seed = [int(seed) * self.num_envs + i for i in range(self.num_envs)]
        return self.env.reset(seed=seed, options=options)


def make_env(config: dict[str, Any]) -> gym.Env | gym.vector.VectorEnv:
    """The env creator for ``tune.register_env``: with ``num_envs`` in ``config`` (RLlib's
    ``vector_entry_point`` call) the native vector env of that many robots (seeds spread by
    :class:`SpreadSeeds`), else one env; the rest of ``config`` are ``gymnasium.make``
    keywords of ``FTCMecanum-v0``."""
    kwargs = dict(config)
    n = kwargs.pop("num_envs", None)
    if n is None:
        return gym.make(WORKER_ENV_ID, **kwargs)
    return SpreadSeeds(
        gym.make_vec(
            WORKER_ENV_ID, num_envs=int(n), vectorization_mode="vector_entry_point", **kwargs
        )
    )


def training_env_kwargs() -> dict[str, Any]:
    """The zoo PPO task's env settings (``agents/zoo/ppo.yml``) with every reward weight
    (the file's, and the defaults of the others: ``off_field``) scaled by
    :data:`REWARD_SCALE`; observation ``"estimate"``."""
    import dataclasses

    from ftc_gym.agents.rl import conf_env_kwargs, conf_file_for
    from ftc_gym.config import RewardWeights

    kw = conf_env_kwargs(conf_file_for("ppo"))
    reward = kw.get("reward") or {}
    if not isinstance(reward, dict):
        raise ValueError(f"agents/zoo/ppo.yml: reward must be a mapping, got {reward!r}")
    weights = dataclasses.asdict(RewardWeights(**reward))
    kw["reward"] = {k: float(v) * REWARD_SCALE for k, v in weights.items()}
    kw["observation"] = "estimate"
    return kw


def on_episode_end(*, episode: Any, metrics_logger: Any, **_: Any) -> None:
    """RLlib callback: each training episode's success (``info["is_success"]`` of its
    last step), logged with RLlib's mean reduction: ``env_runners/success_rate`` of a
    training result."""
    info = episode.get_infos(-1) or {}
    metrics_logger.log_value(
        "success_rate", float(bool(info.get("is_success", False))), reduce="mean", window=100
    )


def register(ray: Any) -> None:
    """Register the env creator for RLlib's env runners (``tune.register_env``). When this
    file is imported as a module (a test, another script) rather than run, its functions
    are pickled by value, so that Ray workers, which cannot import it, get them too."""
    from ray import tune

    if __name__ != "__main__":
        ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    tune.register_env(RLLIB_ENV_NAME, make_env)


def build_config(args: argparse.Namespace) -> Any:
    """The PPO config (RLlib's new API stack)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.connectors.env_to_module.mean_std_filter import MeanStdFilter
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    return (
        PPOConfig()
        .environment(RLLIB_ENV_NAME, env_config=training_env_kwargs())
        .env_runners(
            num_env_runners=args.num_env_runners,
            num_envs_per_env_runner=args.num_envs,
            gym_env_vectorize_mode="vector_entry_point",
            env_to_module_connector=lambda env, spaces, device: MeanStdFilter(),
            num_cpus_per_env_runner=1,
        )
        .learners(num_learners=0)  # the learner in this process
        .training(
            train_batch_size_per_learner=args.train_batch_size,
            minibatch_size=args.minibatch_size,
            num_epochs=args.num_epochs,
            gamma=0.99,
            lambda_=0.95,
            lr=3e-4,
            clip_param=0.2,
            entropy_coeff=0.0,
            use_kl_loss=False,
            vf_loss_coeff=0.5,
            vf_clip_param=float("inf"),
            grad_clip=0.5,
            grad_clip_by="global_norm",
        )
        .rl_module(
            model_config=DefaultModelConfig(
                fcnet_hiddens=[64, 64],
                fcnet_activation="tanh",
                vf_share_layers=False,
                free_log_std=True,
            )
        )
        .callbacks(on_episode_end=on_episode_end)
        .debugging(seed=args.seed)
    )


class RLlibPolicy:
    """An RLlib ``RLModule`` with SB3's ``predict``: what :func:`run_episode` calls.

    ``obs_mean`` / ``obs_std`` / ``clip``: the ``MeanStdFilter`` state the module was
    trained with ((obs - mean) / (std + 1e-8), clipped to +-clip; RLlib's transform).
    Deterministic actions are the action distribution's deterministic version (the
    Gaussian's mean), others a sample; both clipped to the action space, as RLlib's
    module-to-env connector does. ``state`` is returned as given (a feed-forward module).
    """

    def __init__(
        self,
        module: Any,
        obs_mean: np.ndarray,
        obs_std: np.ndarray,
        clip: float,
        action_space: gym.spaces.Box,
    ) -> None:
        self.module = module
        self.obs_mean = np.asarray(obs_mean, dtype=np.float64)
        self.obs_std = np.asarray(obs_std, dtype=np.float64)
        self.clip = float(clip)
        self.action_space = action_space

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """Observations as the module saw them in training."""
        x = (np.asarray(obs, dtype=np.float64) - self.obs_mean) / (self.obs_std + 1e-8)
        return np.clip(x, -self.clip, self.clip).astype(np.float32)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Actions for one observation (16,) or a batch (N, 16): wheel commands in [-1, 1]."""
        import torch

        obs = np.asarray(observation)
        batch = obs[None] if obs.ndim == 1 else obs
        with torch.no_grad():
            out = self.module.forward_inference({"obs": torch.from_numpy(self.normalize(batch))})
            dist = self.module.get_inference_action_dist_cls().from_logits(
                out["action_dist_inputs"]
            )
            if deterministic:
                dist = dist.to_deterministic()
            act = dist.sample().numpy()
        act = np.clip(act, self.action_space.low, self.action_space.high).astype(np.float32)
        return (act[0] if obs.ndim == 1 else act), state


def policy_from_algo(algo: Any) -> RLlibPolicy:
    """The trained module and the env runners' merged observation filter as an
    :class:`RLlibPolicy` (CPU, eval mode)."""
    from ray.rllib.utils.filter import RunningStat

    module = algo.get_module()
    module.eval()
    states = algo.env_runner_group.foreach_env_runner(
        lambda er: er.get_state(components="env_to_module_connector"),
        local_env_runner=algo.config.num_env_runners == 0,
    )
    pipeline = states[0]["env_to_module_connector"]
    filt = next(v for k, v in pipeline.items() if "MeanStdFilter" in k)
    agent = next(iter(filt.values()))
    stats = RunningStat.from_state(agent["running_stats"][0])
    return RLlibPolicy(
        module,
        stats.mean,
        stats.std,
        agent["clip_by_value"],
        gym.spaces.Box(-1.0, 1.0, (4,), np.float32),
    )


def evaluate_policy(
    policy: Any, make_kwargs: dict[str, Any], episodes: int, seed: int, progress: bool = True
) -> dict[str, Any]:
    """``ftc-gym evaluate``'s metrics of ``policy`` over seeds ``seed .. seed + episodes - 1``
    on ``gymnasium.make("FTCMecanum-v0", **make_kwargs)`` (its one evaluation path,
    :func:`~ftc_gym.experiments.runner.run_episode`)."""
    from ftc_gym.experiments.evaluation import summarize_episodes
    from ftc_gym.experiments.runner import run_episode

    env = gym.make(ENV_ID, **make_kwargs)
    it: Any = range(episodes)
    if progress:
        from ftc_gym.progress import progress_bar

        it = progress_bar(it, desc="evaluation", unit="ep")
    try:
        rows = [run_episode(env, policy, seed + k) for k in it]
    finally:
        env.close()
    return summarize_episodes(rows, make_kwargs)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])

    def count(name: str, minimum: int) -> Any:
        def parse(text: str) -> int:
            try:
                v = int(text)
            except ValueError:
                raise argparse.ArgumentTypeError(
                    f"{name} must be an integer, got {text!r}"
                ) from None
            if v < minimum:
                raise argparse.ArgumentTypeError(f"{name} must be >= {minimum}, got {v}")
            return v

        return parse

    p.add_argument(
        "--timesteps",
        type=count("--timesteps", 1),
        default=1_000_000,
        help="env steps to sample, in whole iterations of --train-batch-size (default 1000000)",
    )
    p.add_argument(
        "--seed",
        type=count("--seed", 0),
        default=0,
        help="RLlib's seed: env runner w's robots get seeds (seed + w) * num_envs + i (default 0)",
    )
    p.add_argument(
        "--eval-episodes",
        type=count("--eval-episodes", 1),
        default=100,
        help="held-out evaluation episodes (default 100)",
    )
    p.add_argument(
        "--eval-seed",
        type=count("--eval-seed", 0),
        default=EVAL_SEED,
        help=f"first evaluation seed (default {EVAL_SEED}, ftc-gym evaluate's)",
    )
    p.add_argument(
        "--out",
        default="runs/rllib_ppo",
        help="run folder: checkpoint/, training.json, evaluation.json, "
        "evaluation.md (default runs/rllib_ppo)",
    )
    p.add_argument(
        "--num-env-runners",
        type=count("--num-env-runners", 0),
        default=1,
        help="remote env runners (default 1; 0: sample in this process)",
    )
    p.add_argument(
        "--num-envs",
        type=count("--num-envs", 1),
        default=8,
        help="robots per env runner, one native vector env (default 8)",
    )
    p.add_argument(
        "--train-batch-size",
        type=count("--train-batch-size", 1),
        default=4096,
        help="env steps per training iteration (default 4096)",
    )
    p.add_argument(
        "--minibatch-size",
        type=count("--minibatch-size", 1),
        default=512,
        help="SGD minibatch (default 512)",
    )
    p.add_argument(
        "--num-epochs",
        type=count("--num-epochs", 1),
        default=5,
        help="passes over each iteration's batch (default 5)",
    )
    p.add_argument(
        "--address",
        default=None,
        help="an existing Ray cluster (auto, HOST:6379, ray://HOST:10001); "
        "default: a local Ray instance",
    )
    p.add_argument("--no-progress", action="store_true", help="no evaluation progress bar")
    args = p.parse_args(argv)
    if args.minibatch_size > args.train_batch_size:
        p.error(
            f"--minibatch-size ({args.minibatch_size}) must be <= --train-batch-size "
            f"({args.train_batch_size})"
        )
    # the first training episodes' seeds: (seed + w) * num_envs + i, w = 0 .. runners
    top = (args.seed + args.num_env_runners + 1) * args.num_envs
    eval_end = args.eval_seed + args.eval_episodes
    if args.seed * args.num_envs < eval_end and args.eval_seed < top:
        p.error(
            f"the training seeds {args.seed * args.num_envs}..{top - 1} overlap the "
            f"evaluation seeds {args.eval_seed}..{eval_end - 1}: change --seed or "
            "--eval-seed"
        )
    return args


def _fmt(value: Any, spec: str) -> str:
    """``value`` formatted, or a dash of the same width when no training episode ended in
    the iteration (RLlib reports NaN or nothing then)."""
    width = int(spec.split(".")[0])
    if value is None or not np.isfinite(value):
        return "-".rjust(width)
    return format(float(value), spec)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    from ftc_gym.agents.rl import evaluation_env_kwargs
    from ftc_gym.experiments.evaluation import table
    from ftc_gym.experiments.runner import import_ray

    ray = import_ray("examples/rllib_ppo.py")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.address is None:
        ray.init(
            address="local",
            include_dashboard=False,
            num_cpus=max(os.cpu_count() or 1, args.num_env_runners + 1),
        )
    else:
        ray.init(address=args.address)
    try:
        register(ray)
        config = build_config(args)
        algo = config.build_algo()
        t0 = time.perf_counter()
        sampled = 0
        it = 0
        result: dict[str, Any] = {}
        print(
            f"RLlib PPO on {ENV_ID} (estimate): {args.num_env_runners} env runner(s) x "
            f"{args.num_envs} robots (native vector env), {args.train_batch_size} steps per "
            f"iteration, {args.timesteps} steps asked",
            flush=True,
        )
        while sampled < args.timesteps:
            result = algo.train()
            it += 1
            runners = result.get("env_runners", {})
            sampled = int(runners.get("num_env_steps_sampled_lifetime", sampled))
            ret = _fmt(runners.get("episode_return_mean"), "8.3f")
            succ = _fmt(runners.get("success_rate"), "6.1%")
            dt = time.perf_counter() - t0
            print(
                f"iter {it:4d}  steps {sampled:9d}  return {ret}  train success {succ}  "
                f"{dt:7.1f} s  {sampled / dt:7.0f} steps/s",
                flush=True,
            )
        wall = time.perf_counter() - t0
        checkpoint = algo.save_to_path(str((out / "checkpoint").resolve()))
        policy = policy_from_algo(algo)
        algo.stop()
    finally:
        ray.shutdown()

    make_kwargs = {"observation": "estimate", **evaluation_env_kwargs(training_env_kwargs())}
    res = evaluate_policy(
        policy, make_kwargs, args.eval_episodes, args.eval_seed, progress=not args.no_progress
    )
    results = {"rllib-ppo": res}
    training = {
        "algo": "PPO (RLlib)",
        "ray_version": ray.__version__,
        "timesteps": sampled,
        "timesteps_requested": args.timesteps,
        "iterations": it,
        "wall_time_s": wall,
        "fps": sampled / wall,
        "seed": args.seed,
        "num_env_runners": args.num_env_runners,
        "num_envs": args.num_envs,
        "train_batch_size": args.train_batch_size,
        "env_kwargs": training_env_kwargs(),
        "reward_scale": REWARD_SCALE,
        "checkpoint": str(checkpoint),
    }
    (out / "training.json").write_text(json.dumps(training, indent=2))
    (out / "evaluation.json").write_text(json.dumps(results, indent=2, allow_nan=False))
    (out / "evaluation.md").write_text(table(results, args.eval_seed, args.eval_episodes))
    print(table(results, args.eval_seed, args.eval_episodes))
    print(
        f"training budget: {sampled} env steps ({args.timesteps} asked, {it} iterations of "
        f"{args.train_batch_size}) in {wall:.1f} s ({sampled / wall:.0f} steps/s)"
    )
    print(
        f"success rate: {res['success_rate']:.1%} on {args.eval_episodes} held-out seeds "
        f"({args.eval_seed}..{args.eval_seed + args.eval_episodes - 1})"
    )
    print(f"wrote {out}/checkpoint, training.json, evaluation.json, evaluation.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
