# RecurrentPPO (sb3-contrib) for FTCMecanum-v0, in rl-baselines3-zoo's own format (the zoo
# calls it ppo_lstm): `python -m rl_zoo3.train --algo ppo_lstm --env FTCMecanum-v0
# --gym-packages ftc_gym --conf-file agents/zoo/ppo_lstm.yml` reads it as it is, and
# `ftc-gym train --algo ppo_lstm` reads the same file. The memory baseline of
# `ftc-gym benchmark-rl`: trained on the raw sensor packet (--observation raw) it must
# localize in its LSTM. The PPO settings are agents/zoo/ppo.yml's; the LSTM is small (64
# units, and one for the critic) to keep the benchmark in its budget.
FTCMecanum-v0:
  n_timesteps: 6000000
  env_kwargs:
    random_start: true
    reward: {progress: 1.0, cross_track: 0.05, time: 0.0, goal: 100.0}
  policy: MlpLstmPolicy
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
  policy_kwargs: {net_arch: [64, 64], log_std_init: -1.0, lstm_hidden_size: 64}
