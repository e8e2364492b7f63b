# PPO from scratch on DDCTLaunch-v0 (train.py --preset launch): random initial weights, no
# controller in the loop, the shift frame's actions (a launch is a shift from CL2, held open, to
# CL1), launches of the env's default distribution (flat to 20 %, pedal 0.1-1, the nominal car).
# The reward: the progress potential of the registered shift task, the comfort terms at their
# bound from the start, friction work at five times the shift's weight, and the launch's
# temperature term (docs/agents.md, ppo_launch).
DDCTLaunch-v0:
  n_envs: 64
  n_timesteps: !!float 6e6
  policy: MlpPolicy
  n_steps: 64
  batch_size: 1024
  n_epochs: 5
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  normalize: "{'norm_obs': False, 'norm_reward': True}"
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-1.0)"
  env_kwargs:
    action_mode: shift
    randomize: false
    reward_weights: {progress: 300.0, progress_discount: 1.0, friction_work: 1.0, comfort_jerk: 9.0, comfort: 0.5,
                     comfort_peak: 10.0, temperature: 0.05, failure_penalty: 1000.0}
