# TQC (sb3-contrib's truncated quantile critics) from scratch on the env's own actions
# (train.py --algo tqc --preset scratch): sac_scratch.yml's recipe and hyperparameters with
# TQC's critics (two, 25 quantiles each, the top two of each dropped from the target). On the
# registered task TQC completes 99 % of the validation shifts at 250 k steps where SAC with the
# same hyperparameters completes 86 % (benchmarks/offpolicy_screen.py), so the comfort ramp of
# randomized_then_ramped_comfort starts sooner. A 300 k buffer lets the stale part of the
# replay go soon after the ramp; comfort weights and friction work as in sac_scratch.yml.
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
