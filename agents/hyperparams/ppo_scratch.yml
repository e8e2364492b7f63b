# PPO from scratch on the env's own actions (train.py --preset scratch, the default): random
# initial weights, no controller in the loop. The registered task (shift mode, randomized cars,
# the undiscounted progress potential and a light peak term) until 95 % of the shifts succeed,
# then the comfort weights (the curriculum `randomized_then_comfort` of agents/curriculum.py).
DDCTShift-v0:
  n_envs: 64
  n_timesteps: !!float 6e6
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
  comfort_reward_weights: {jerk: 0.05, jerk_cap: 100.0, comfort_jerk: 8.5, comfort: 1.0, comfort_peak: 30.0,
                           failure_penalty: 2500.0}
  curriculum: randomized_then_comfort
