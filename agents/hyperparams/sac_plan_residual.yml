# SAC plan+residual (train.py --algo sac --agent plan+residual): 10 ms steps; at a shift's first
# step the action's plan entries set the paper controller's plan, at every step its first three
# correct the controller's action. The hyperparameters of sac_residual.yml; the env arguments,
# the bound and the plan of ppo_plan_residual.yml.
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
    reward_weights: {time: 0.002, friction_work: 1.0, jerk: 0.2, comfort: 2.0, failure_penalty: 2000.0}
  correction:
    scale: 0.2  # bound of the force corrections (action units); the throttle's is a third of it
  plan:
    tempo_range: [0.3, 2.0]  # time_scale at tempo action -1 and +1, log-uniform between
    release_max: null        # no release action (s of t_release at +1 otherwise)
