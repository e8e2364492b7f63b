# SAC residual on the paper controller (train.py --algo sac --agent residual). Small initial
# entropy: success needs a steady throttle and an off-going force in the dead band. The reward
# weights and the bound are those of the SAC residual run of docs/experiments.md, with a failure
# penalty of 2000 (the run's: 400): a failure stays costlier than the worst 2 s success of these
# weights (tests/test_shift_mode_and_curriculum.py).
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
  env_kwargs:
    action_mode: absolute  # the controller's frame: the kind builds on its actions
    randomize: true
    reward_weights: {time: 0.002, friction_work: 1.0, jerk: 0.05, comfort: 0.5, failure_penalty: 2000.0}
  correction:
    scale: 0.3  # bound of the force corrections (action units); the throttle's is a third of it
