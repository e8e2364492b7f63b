# sac_scratch.yml with the comfort terms' bound at 7.5 m/s^3 instead of 8.5: the comfort stage
# charges every step and the shift's peak above 7.5, so that the hard power-on shifts above
# pedal 0.7, whose peaks sat just over 10 m/s^3, are pushed below it with room to spare.
DDCTShift-v0:
  n_envs: 64
  n_timesteps: !!float 6e6
  policy: MlpPolicy
  learning_rate: !!float 3e-4
  buffer_size: 300000
  batch_size: 256
  learning_starts: 10000
  train_freq: 1
  gradient_steps: 2
  gamma: 0.995
  tau: 0.01
  ent_coef: auto_0.01
  normalize: "{'norm_obs': False, 'norm_reward': True}"
  policy_kwargs: "dict(net_arch=[256, 256])"
  comfort_reward_weights: {jerk: 0.05, jerk_cap: 100.0, comfort_jerk: 7.5, comfort: 1.0, comfort_peak: 30.0,
                           failure_penalty: 2500.0, friction_work: 8.0}
  curriculum: randomized_then_ramped_comfort
