# SAC residual on the paper controller (train.py --algo sac --residual picks this file).
# Small initial entropy: success needs a steady throttle and an off-going force in the dead band.
DDCTShift-v0:
  n_envs: 64
  policy: MlpPolicy
  learning_rate: !!float 3e-4
  buffer_size: 1000000
  batch_size: 512
  learning_starts: 5000
  train_freq: 1
  gradient_steps: 4
  gamma: 0.99
  tau: 0.01
  ent_coef: "auto_0.01"
  normalize: "{'norm_obs': False, 'norm_reward': True}"
  policy_kwargs: "dict(net_arch=[256, 256], log_std_init=-3.0)"
