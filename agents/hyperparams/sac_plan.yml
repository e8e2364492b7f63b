# SAC plan agent (train.py --algo sac --agent plan): one step per shift, the action is the paper
# controller's plan. One env step brings n_envs shifts, so many gradient steps per env step.
# The env arguments (failure penalty 2000), the plan and the peak terms are those of ppo_plan.yml.
DDCTShift-v0:
  n_envs: 512
  policy: MlpPolicy
  learning_rate: !!float 3e-4
  buffer_size: 200000
  batch_size: 256
  learning_starts: 2048
  train_freq: 1
  gradient_steps: 32
  gamma: 0.99
  tau: 0.01
  normalize: "{'norm_obs': False, 'norm_reward': True}"
  policy_kwargs: "dict(net_arch=[64, 64])"
  env_kwargs:
    action_mode: absolute  # the controller's frame: the kind builds on its actions
    randomize: true
    reward_weights: {time: 0.002, friction_work: 1.0, jerk: 0.05, comfort: 2.0, failure_penalty: 2000.0,
                     peak_jerk: 0.3, comfort_peak: 5.0, comfort_peak_cap: 100.0}
  plan:
    tempo_range: [0.3, 2.0]  # time_scale at tempo action -1 and +1, log-uniform between
    release_max: 0.15        # s, t_release at release action +1 (0 at -1)
