# SAC for FTCMecanum-v0, in rl-baselines3-zoo's own format (one file per algorithm, keyed
# by env id): `python -m rl_zoo3.train --algo sac --env FTCMecanum-v0 --gym-packages ftc_gym
# --conf-file agents/zoo/sac.yml` reads it as it is, and `ftc-gym train --algo sac` reads the
# same file (the one place these hyperparameters live).
# n_timesteps, n_envs, policy, normalize and env_kwargs are zoo keys; the rest go to SB3's SAC.
# The policy acts every 50 ms (policy_period, s): five control steps per action.
FTCMecanum-v0:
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
