# Fine-tuning a scratch agent (train.py --preset scratch_finetune --init-from FOLDER --start-stage
# comfort): the scratch preset with a third of
# its learning rate, half its clip range and 128 envs, smaller steps from weights that already
# shift. The power-on expert of agents/pretrained/ppo_gated trained with it.
DDCTShift-v0:
  n_envs: 128
  n_timesteps: !!float 3e7
  policy: MlpPolicy
  n_steps: 64
  batch_size: 1024
  n_epochs: 5
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: !!float 1e-4
  clip_range: 0.1
  ent_coef: 0.0
  normalize: "{'norm_obs': False, 'norm_reward': True}"
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-1.0)"
  env_kwargs:
    action_mode: shift
    randomize: true
    reward_weights: {progress: 300.0, progress_discount: 0.995}
  comfort_reward_weights: {progress: 300.0, progress_discount: 0.995, jerk: 0.05, jerk_cap: 100.0,
                           comfort_jerk: 8.5, comfort: 1.0, comfort_peak: 30.0, failure_penalty: 2500.0}
  curriculum: scratch
