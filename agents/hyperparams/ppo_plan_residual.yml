# PPO plan+residual (train.py --agent plan+residual): 10 ms steps; at a shift's first step the
# action's plan entries set the paper controller's plan, at every step its first three correct
# the controller's action. The hyperparameters of ppo_residual.yml on 128 envs; the reward
# weights, the bound and the tempo range are those of the best such run of docs/experiments.md
# (ppo_tempo), with a failure penalty of 2000 (the run's: 400): a failure stays costlier than the
# worst 2 s success of these weights (tests/test_shift_mode_and_curriculum.py).
DDCTShift-v0:
  n_envs: 128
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
    reward_weights: {time: 0.002, friction_work: 1.0, jerk: 0.2, comfort: 2.0, failure_penalty: 2000.0}
  correction:
    scale: 0.2  # bound of the force corrections (action units); the throttle's is a third of it
  plan:
    tempo_range: [0.3, 2.0]  # time_scale at tempo action -1 and +1, log-uniform between
    release_max: null        # no release action (s of t_release at +1 otherwise)
