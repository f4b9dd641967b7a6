# PPO for FTCMecanum-v0, in rl-baselines3-zoo's own format (one file per algorithm, keyed
# by env id): `python -m rl_zoo3.train --algo ppo --env FTCMecanum-v0 --gym-packages ftc_gym
# --conf-file agents/zoo/ppo.yml` reads it as it is, and `ftc-gym train --algo ppo` reads the
# same file (the one place these hyperparameters live).
# n_timesteps, n_envs, policy, normalize and env_kwargs are zoo keys; the rest go to SB3's PPO.
# env_kwargs go to gymnasium.make as they are (nested settings as plain dicts): episodes
# start at random points of the path with random headings (a curriculum), and the reward
# pays per inch of progress with a large bonus for reaching the end.
FTCMecanum-v0:
  n_timesteps: 6000000
  env_kwargs:
    random_start: true
    reward: {progress: 1.0, cross_track: 0.05, time: 0.0, goal: 100.0}
  policy: MlpPolicy
  n_envs: 8
  n_steps: 512
  batch_size: 512
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 0.0003
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
  policy_kwargs: {net_arch: [64, 64], log_std_init: -1.0}
