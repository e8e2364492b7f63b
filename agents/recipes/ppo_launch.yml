# agents/pretrained/ppo_launch: PPO from scratch on DDCTLaunch-v0, built by
#   python train.py --recipe agents/recipes/ppo_launch.yml --out runs/ppo_launch
# Two stages, each chosen on its run's validation launches (never a test suite): random weights
# until every validation launch succeeds (ppo_launch.yml), then the comfort weights and a
# heavier friction-work weight from that agent (ppo_launch_comfort.yml).
stages:
  success:
    flags: {preset: launch, seed: 1, total_timesteps: 1200000, eval_freq: 100000, checkpoint_freq: 200000,
            progress_bar: false, torch_threads: 1}
    checkpoint: 1200000
  comfort:
    flags: {init_from: success, hyperparams: agents/hyperparams/ppo_launch_comfort.yml, seed: 2,
            total_timesteps: 4000000, eval_freq: 100000, checkpoint_freq: 200000, progress_bar: false,
            torch_threads: 1}
