# PPO on DDCTShift-v0 as registered (train.py --preset plain): no env_kwargs, so the env is the
# registered task (ddct_gym.env.TASK_KWARGS: the shift action mode, the default randomized cars,
# the undiscounted progress potential, a light peak term). A plain SB3 script with these
# hyperparameters learns to complete the shifts (README, "Train your own"). rl-zoo3 reads it as it is:
# python -m rl_zoo3.train --algo ppo --env DDCTShift-v0 --gym-packages ddct_gym -conf agents/hyperparams/ppo.yml
DDCTShift-v0:
  n_envs: 64
  n_timesteps: !!float 2e6
  policy: MlpPolicy
  n_steps: 64
  batch_size: 1024
  n_epochs: 5
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  normalize: "{'norm_obs': False, 'norm_reward': True}"
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-1.0)"
