# The polish stage of ppo_launch (agents/recipes/ppo_launch.yml): ppo_launch.yml's PPO, started
# from the comfort stage's agent (--init-from), with the comfort weights of ppo_scratch's comfort
# stage (a step above 8.5 m/s^3 costs 1, the peak's rise above it 30 per m/s^3), friction work at
# five times the shift's weight, a failure penalty of 5000 and a third of the learning rate. A
# launch can pay for comfort over up to 5 s of steps (a shift: 2 s), so the penalty is twice
# the shift's 2500: a stall stays the dearest outcome. Under the comfort stage's ten-fold friction
# weight the agent learns to lock near idle, where it stalls on steep grades; half of it keeps the
# launch speed up.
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
    reward_weights: {progress: 300.0, progress_discount: 1.0, friction_work: 1.0, jerk: 0.05, comfort_jerk: 8.5,
                     comfort: 1.0, comfort_peak: 30.0, temperature: 0.05, failure_penalty: 5000.0}
