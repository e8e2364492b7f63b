# PPO plan agent (train.py --agent plan): one step per shift, the action is the paper
# controller's plan. A contextual bandit: many sub-envs, short rollouts, wide initial
# exploration of the plan (std 0.6 of the action range), several epochs per batch. The env
# arguments, the plan and the peak terms are the shipped agents/pretrained/ppo_plan's, except the
# failure penalty: 2000 keeps a failure costlier than the worst 2 s success of these weights
# (tests/test_shift_mode_and_curriculum.py). The shipped agent trained with 400:
# python train.py --agent plan --reward failure_penalty=400 --total-timesteps 300000 --seed 27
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
  env_kwargs:
    action_mode: absolute  # the controller's frame: the kind builds on its actions
    randomize: true
    reward_weights: {time: 0.002, friction_work: 1.0, jerk: 0.05, comfort: 2.0, failure_penalty: 2000.0,
                     peak_jerk: 0.3, comfort_peak: 5.0, comfort_peak_cap: 100.0}
  plan:
    tempo_range: [0.3, 2.0]  # time_scale at tempo action -1 and +1, log-uniform between
    release_max: 0.15        # s, t_release at release action +1 (0 at -1)
