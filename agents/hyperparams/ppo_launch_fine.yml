# The fine stage of ppo_launch (agents/recipes/ppo_launch.yml): the polish stage's PPO and
# weights (ppo_launch_polish.yml), started from its agent, with the comfort bound of the step and
# peak terms at 8 m/s^3 instead of 8.5 and half its learning rate (5e-5). The polished agent's
# launches peak at 9-12 m/s^3, on the judged 10 m/s^3 bound; the lower bound moves them under it
# in small steps (a bound of 7 m/s^3 with half the friction weight, ppo_launch_smooth.yml, trades
# the launches' success for it).
DDCTLaunch-v0:
  n_envs: 64
  n_timesteps: !!float 2e6
  policy: MlpPolicy
  n_steps: 64
  batch_size: 1024
  n_epochs: 5
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: !!float 5e-5
  clip_range: 0.2
  ent_coef: 0.0
  normalize: "{'norm_obs': False, 'norm_reward': True}"
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-1.0)"
  env_kwargs:
    action_mode: shift
    randomize: false
    reward_weights: {progress: 300.0, progress_discount: 1.0, friction_work: 1.0, jerk: 0.05, comfort_jerk: 8.0,
                     comfort: 1.0, comfort_peak: 30.0, temperature: 0.05, failure_penalty: 5000.0}
