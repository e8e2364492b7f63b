# PPO residual on the paper controller (train.py --algo ppo --residual picks this file).
# Small initial action noise: the zero correction is the controller, and success needs a
# steady throttle and an off-going force in the dead band.
DDCTShift-v0:
  n_envs: 64
  n_timesteps: !!float 6e6
  policy: MlpPolicy
  n_steps: 64
  batch_size: 1024
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 2e-4
  clip_range: 0.2
  ent_coef: 0.0
  normalize: "{'norm_obs': False, 'norm_reward': True}"
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-2.0)"
