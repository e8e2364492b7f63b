# SAC plan agent (train.py --algo sac --plan-only): one step per shift, the action is the paper
# controller's plan. One env step brings n_envs shifts, so many gradient steps per env step.
DDCTShift-v0:
  n_envs: 512
  policy: MlpPolicy
  learning_rate: !!float 3e-4
  buffer_size: 200000
  batch_size: 256
  learning_starts: 2048
  train_freq: 1
  gradient_steps: 32
  gamma: 0.99
  tau: 0.01
  normalize: "{'norm_obs': False, 'norm_reward': True}"
  policy_kwargs: "dict(net_arch=[64, 64])"
