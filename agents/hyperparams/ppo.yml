# PPO plain (train.py --agent plain): the env's own actions with the env's defaults (absolute
# action mode, the reward weights of ddct_gym.env.RewardWeights, no shaping). rl-zoo3 reads it
# as it is (it passes env_kwargs to the env):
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
  env_kwargs:
    action_mode: absolute
    reward_weights: {}  # the env's defaults
