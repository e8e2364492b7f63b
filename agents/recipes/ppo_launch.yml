# agents/pretrained/ppo_launch: PPO from scratch on DDCTLaunch-v0, built by
#   python train.py --recipe agents/recipes/ppo_launch.yml --out runs/ppo_launch
# Four stages, each agent chosen on its run's validation launches (never a test suite):
# - success: random weights until every validation launch succeeds (ppo_launch.yml);
# - comfort: the comfort weights and a ten-fold friction weight (ppo_launch_comfort.yml); its
#   checkpoint at 1 M steps is the last with every validation launch completed, before the agent
#   learns to lock near idle and stall on steep grades;
# - polish: half that friction weight, twice the failure penalty and a third of the learning rate
#   (ppo_launch_polish.yml);
# - fine: the comfort terms' bound at 8 m/s^3 and half the polish's learning rate
#   (ppo_launch_fine.yml).
# The polish's and the fine stage's checkpoints are the ones that complete every validation
# launch with the most of them within 10 m/s^3.
stages:
  success:
    flags: {preset: launch, seed: 1, total_timesteps: 1200000, eval_freq: 100000, checkpoint_freq: 200000,
            progress_bar: false, torch_threads: 1}
    checkpoint: 1200000
  comfort:
    flags: {init_from: success, hyperparams: agents/hyperparams/ppo_launch_comfort.yml, seed: 2,
            total_timesteps: 1000000, eval_freq: 100000, checkpoint_freq: 200000, progress_bar: false,
            torch_threads: 1}
    checkpoint: 1000000
  polish:
    flags: {init_from: comfort, hyperparams: agents/hyperparams/ppo_launch_polish.yml, seed: 3,
            total_timesteps: 2000000, eval_freq: 100000, checkpoint_freq: 100000, progress_bar: false,
            torch_threads: 1}
    checkpoint: 1099648
  fine:
    flags: {init_from: polish, hyperparams: agents/hyperparams/ppo_launch_fine.yml, seed: 5,
            total_timesteps: 1200000, eval_freq: 100000, checkpoint_freq: 100000, progress_bar: false,
            torch_threads: 1}
    checkpoint: 899712
