# PPO residual on the paper controller (train.py --agent residual). Small initial action noise:
# the zero correction is the controller, and success needs a steady throttle and an off-going
# force in the dead band. The reward weights and the bound are those of the bound-0.3 residual
# run of docs/experiments.md, with a failure penalty of 2000 (the run's: 400): a failure stays costlier
# than the worst 2 s success of these weights (tests/test_shift_mode_and_curriculum.py).
DDCTShift-v0:
  n_envs: 64
  n_timesteps: !!float 6e6
  policy: MlpPolicy
  n_steps: 64
  batch_size: 1024
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 2e-4
  clip_range: 0.2
  ent_coef: 0.0
  normalize: "{'norm_obs': False, 'norm_reward': True}"
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-2.0)"
  env_kwargs:
    action_mode: absolute  # the controller's frame: the kind builds on its actions
    randomize: true
    reward_weights: {time: 0.002, friction_work: 1.0, jerk: 0.05, comfort: 0.5, failure_penalty: 2000.0}
  correction:
    scale: 0.3  # bound of the force corrections (action units); the throttle's is a third of it
