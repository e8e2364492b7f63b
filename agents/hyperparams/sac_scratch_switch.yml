# SAC from scratch with the comfort weights switched on at once (train.py --algo sac --preset scratch
# --hyperparams agents/hyperparams/sac_scratch_switch.yml; the preset sac_scratch.yml ramps them in): the registered
# task (shift mode, randomized cars, the undiscounted progress potential), then the comfort
# weights of ppo_scratch.yml once 95 % of the shifts succeed. Two gradient steps of batch 256 per
# vector step of 64 envs (SAC's speed here is its gradient steps), and a small initial entropy
# coefficient: at SB3's 1.0 the entropy bonus drowns the shift at the start.
DDCTShift-v0:
  n_envs: 64
  n_timesteps: !!float 6e6
  policy: MlpPolicy
  learning_rate: !!float 3e-4
  buffer_size: 1000000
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
                           failure_penalty: 2500.0}
  curriculum: randomized_then_comfort
