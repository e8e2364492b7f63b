# A polish of ppo_launch with a memory (ppo_launch_memory.yml): friction work at 2 per kJ and
# the learning rate at 1e-5, from a checkpoint of a memory stage; with --pedal-max 0.7 or on
# the whole pedal range (docs/experiments.md, "Does a memory bring the launch agent below the
# front on randomized cars?").
DDCTLaunch-v0:
  n_envs: 64
  n_timesteps: !!float 2e6
  policy: MlpPolicy
  frame_stack: 4
  n_steps: 64
  batch_size: 1024
  n_epochs: 5
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: !!float 1e-5
  clip_range: 0.2
  ent_coef: 0.0
  normalize: "{'norm_obs': False, 'norm_reward': True}"
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-1.0)"
  env_kwargs:
    action_mode: shift
    randomize: true
    clutch_temperature_range: [30.0, 150.0]
    reward_weights: {progress: 300.0, progress_discount: 1.0, friction_work: 2.0, jerk: 0.05, comfort_jerk: 7.5,
                     comfort: 1.0, comfort_peak: 30.0, temperature: 0.05, failure_penalty: 5000.0}
