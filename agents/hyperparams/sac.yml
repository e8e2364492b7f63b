# SAC on DDCTShift-v0 as registered (train.py --algo sac --preset plain): no env_kwargs, so the env
# is the registered task (ddct_gym.env.TASK_KWARGS). Two gradient steps per vector step of 64
# sub-envs: SAC's speed here is its gradient steps, and the env's samples are cheap. rl-zoo3
# reads it as it is:
# python -m rl_zoo3.train --algo sac --env DDCTShift-v0 --gym-packages ddct_gym -conf agents/hyperparams/sac.yml
DDCTShift-v0:
  n_envs: 64
  n_timesteps: !!float 2e6
  policy: MlpPolicy
  learning_rate: !!float 3e-4
  buffer_size: 1000000
  batch_size: 256
  learning_starts: 10000
  train_freq: 1
  gradient_steps: 2
  gamma: 0.995
  tau: 0.01
  normalize: "{'norm_obs': False, 'norm_reward': True}"
  policy_kwargs: "dict(net_arch=[256, 256])"
