# The smooth stage of ppo_launch (agents/recipes/ppo_launch.yml): the polish stage's PPO and
# weights (ppo_launch_polish.yml), started from its agent, with the comfort bound of the step and
# peak terms at 7 m/s^3 instead of 8.5 and half its friction weight. The polished agent keeps its
# launches' peaks at 9-11 m/s^3, on the judged 10 m/s^3 bound; the lower bound of the terms moves
# them below it, paid for in friction work, of which the agent had 25-30 % in hand below the
# launch controller's front.
DDCTLaunch-v0:
  n_envs: 64
  n_timesteps: !!float 2e6
  policy: MlpPolicy
  n_steps: 64
  batch_size: 1024
  n_epochs: 5
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: !!float 1e-4
  clip_range: 0.2
  ent_coef: 0.0
  normalize: "{'norm_obs': False, 'norm_reward': True}"
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-1.0)"
  env_kwargs:
    action_mode: shift
    randomize: false
    reward_weights: {progress: 300.0, progress_discount: 1.0, friction_work: 0.5, jerk: 0.05, comfort_jerk: 7.0,
                     comfort: 1.0, comfort_peak: 30.0, temperature: 0.05, failure_penalty: 5000.0}
