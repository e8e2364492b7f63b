# The four-stage scratch recipe that trained the shipped ppo_scratch (train.py --hyperparams this
# file): the shift action mode, the progress potential discounted at 0.995, and the curriculum
# `scratch` of agents/curriculum.py: easy shifts first, then the randomized cars, then comfort.
DDCTShift-v0:
  n_envs: 64
  n_timesteps: !!float 3e7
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
  env_kwargs:
    action_mode: shift
    randomize: true
    reward_weights: {progress: 300.0, progress_discount: 0.995}
  comfort_reward_weights: {progress: 300.0, progress_discount: 0.995, jerk: 0.05, jerk_cap: 100.0,
                           comfort_jerk: 8.5, comfort: 1.0, comfort_peak: 30.0, failure_penalty: 2500.0}
  curriculum: scratch
