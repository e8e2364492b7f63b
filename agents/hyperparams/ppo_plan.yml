# PPO plan agent (train.py --plan-only): one step per shift, the action is the paper
# controller's plan. A contextual bandit: many sub-envs, short rollouts, wide initial
# exploration of the plan (std 0.6 of the action range), several epochs per batch.
DDCTShift-v0:
  n_envs: 512
  policy: MlpPolicy
  n_steps: 4
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  normalize: "{'norm_obs': False, 'norm_reward': True}"
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-0.5)"
