# Hyperparameters keyed by env id and algorithm (as rl-baselines3-zoo does).
# `ftc-gym train --algo ppo` reads FTCMecanum-v0/ppo. Keys other than n_envs,
# normalize, policy, n_timesteps and env_kwargs go to the SB3 algorithm's constructor.
# env_kwargs are the training env's EnvConfig overrides (reward: RewardWeights fields):
# episodes start at random points of the path with random headings (a curriculum), and
# the reward pays per inch of progress with a large bonus for reaching the end.
FTCMecanum-v0:
  ppo:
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
  sac:
    n_timesteps: 300000
    env_kwargs:
      random_start: true
      policy_period: 0.05
      reward: {progress: 1.0, cross_track: 0.05, time: 0.0, goal: 100.0}
    policy: MlpPolicy
    n_envs: 2
    learning_rate: 0.0003
    buffer_size: 300000
    learning_starts: 5000
    batch_size: 256
    gamma: 0.99
    tau: 0.005
    train_freq: 8
    gradient_steps: 4
    normalize: {norm_obs: true, norm_reward: false, clip_obs: 10.0}
    policy_kwargs: {net_arch: [128, 128]}
