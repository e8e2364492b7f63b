# A variant of ppo_launch's fine stage, not in its recipe (docs/agents.md, Launch agents): the
# polish stage's PPO and weights (ppo_launch_polish.yml), started from its agent, with the comfort
# bound of the step and peak terms at 7 m/s^3 instead of 8.5 and half its friction weight.
#   python train.py --init-from POLISH_AGENT --hyperparams agents/hyperparams/ppo_launch_smooth.yml --seed 4 --total-timesteps 2000000 --eval-freq 100000 --checkpoint-freq 100000 --no-progress-bar --torch-threads 1
# It brings most launches' peaks below 10 m/s^3, but from its second validation on it fails
# 5-48 % of the validation launches: the engine drags below stall while the clutch closes
# slowly. ppo_launch_fine.yml takes the smaller step (8 m/s^3, the polish's friction weight).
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
