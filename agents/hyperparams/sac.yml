# SAC plain (train.py --algo sac --agent plain): the env's own actions with the env's defaults
# (absolute action mode, the reward weights of ddct_gym.env.RewardWeights, no shaping). rl-zoo3
# reads it as it is (it passes env_kwargs to the env):
# python -m rl_zoo3.train --algo sac --env DDCTShift-v0 --gym-packages ddct_gym -conf agents/hyperparams/sac.yml
DDCTShift-v0:
  n_envs: 64
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  learning_rate: !!float 3e-4
  buffer_size: 1000000
  batch_size: 512
  learning_starts: 5000
  train_freq: 1
  gradient_steps: 4
  gamma: 0.99
  tau: 0.01
  normalize: "{'norm_obs': False, 'norm_reward': True}"
  policy_kwargs: "dict(net_arch=[256, 256])"
  env_kwargs:
    action_mode: absolute
    reward_weights: {}  # the env's defaults
