# ppo on DDCTShift-v0, rl-zoo3 style. Used by train.py, and by
# python -m rl_zoo3.train --algo ppo --env DDCTShift-v0 --gym-packages ddct_gym -conf agents/hyperparams/ppo.yml
DDCTShift-v0:
  n_envs: 64
  n_timesteps: !!float 3e6
  policy: MlpPolicy
  n_steps: 64
  batch_size: 1024
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  normalize: "{'norm_obs': False, 'norm_reward': True}"
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-1.0)"
