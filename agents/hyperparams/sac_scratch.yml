# SAC from scratch on the env's own actions (train.py --algo sac --preset scratch): the registered
# task (shift mode, randomized cars, the undiscounted progress potential) until 95 % of the shifts
# succeed, then the comfort weights ramped in over 1 M env steps (the curriculum
# randomized_then_ramped_comfort): SAC replays its buffer with the rewards it stored, and a switch
# of the weights turns all of it stale at once. A 300 k buffer (under 5 minutes of samples) lets
# the stale part go soon. The comfort weights are ppo_scratch.yml's with friction work at 8 per kJ:
# at 0.2 SAC finds comfortable shifts that slip 3-5 kJ. Two gradient steps of batch 256 per vector
# step of 64 envs (SAC's speed here is its gradient steps), and a small initial entropy
# coefficient: at SB3's 1.0 the entropy bonus drowns the shift at the start.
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
  comfort_reward_weights: {jerk: 0.05, jerk_cap: 100.0, comfort_jerk: 8.5, comfort: 1.0, comfort_peak: 30.0,
                           failure_penalty: 2500.0, friction_work: 8.0}
  curriculum: randomized_then_ramped_comfort
