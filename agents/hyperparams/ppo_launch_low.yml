# A fifth stage of ppo_launch tried from its fine agent: the fine stage's PPO and weights
# (ppo_launch_fine.yml) with the comfort terms' bound at 7.5 m/s^3 instead of 8 and the learning
# rate at 3e-5. Run with --pedal-max 0.7: each grade's pedal is drawn from its least pedal to
# 0.7, so the light launches on gentle grades, the ones the fine agent peaks highest on, are
# drawn more often, while the steep grades are drawn at their least pedal, the hardest to climb.
DDCTLaunch-v0:
  n_envs: 64
  n_timesteps: !!float 3e6
  policy: MlpPolicy
  n_steps: 64
  batch_size: 1024
  n_epochs: 5
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: !!float 3e-5
  clip_range: 0.2
  ent_coef: 0.0
  normalize: "{'norm_obs': False, 'norm_reward': True}"
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-1.0)"
  env_kwargs:
    action_mode: shift
    randomize: false
    reward_weights: {progress: 300.0, progress_discount: 1.0, friction_work: 1.0, jerk: 0.05, comfort_jerk: 7.5,
                     comfort: 1.0, comfort_peak: 30.0, temperature: 0.05, failure_penalty: 5000.0}
