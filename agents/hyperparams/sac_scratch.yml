# SAC from scratch on the env's own actions (train.py --algo sac --agent scratch): the same
# action mode, progress potential, curriculum and reward weights as ppo_scratch.yml.
DDCTShift-v0:
  n_envs: 64
  n_timesteps: !!float 3e6
  policy: MlpPolicy
  learning_rate: !!float 3e-4
  buffer_size: 1000000
  batch_size: 512
  learning_starts: 10000
  train_freq: 1
  gradient_steps: 4
  gamma: 0.995
  tau: 0.01
  normalize: "{'norm_obs': False, 'norm_reward': True}"
  policy_kwargs: "dict(net_arch=[256, 256])"
  env_kwargs:
    action_mode: shift
    randomize: true
    reward_weights: {progress: 300.0, progress_discount: 0.995}
  comfort_reward_weights: {progress: 300.0, progress_discount: 0.995, jerk: 0.05, jerk_cap: 100.0,
                           comfort_jerk: 8.5, comfort: 1.0, comfort_peak: 30.0, failure_penalty: 2500.0}
  curriculum: scratch
