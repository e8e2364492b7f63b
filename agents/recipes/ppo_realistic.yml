# agents/pretrained/ppo_realistic: a gated agent for shifts as cars meet them, built by
#   python train.py --recipe agents/recipes/ppo_realistic.yml --out runs/ppo_realistic
# Four fine-tunes, each chosen on validation sets of realistic draws (never a test suite):
# the realistic distribution for every shift, then two steps on downshifts at a deep pedal,
# and the downshifts into first gear with the pedal released, whose exploration is re-opened
# (--init-log-std) so that it finds the throttle blip that keeps the engine from stalling.
# The realistic fine-tune drives every other power-on shift; the power-off expert is ppo_gated's.
stages:
  realistic:
    flags: {init_from: agents/pretrained/ppo_scratch, start_stage: comfort, randomization: wide,
            power_off_share: 0.2, speed_spread: 0.1, replay_hard: 0.5, seed: 61,
            hyperparams: agents/hyperparams/ppo_scratch_finetune.yml, total_timesteps: 2249856,
            eval_freq: 250000, checkpoint_freq: 250000, progress_bar: false, torch_threads: 1}
    checkpoint: 2249856
  downshifts:
    flags: {init_from: realistic, start_stage: comfort, randomization: wide, shifts: down,
            pedal_min: 0.4, speed_spread: 0.1, replay_hard: 0.5, seed: 71,
            hyperparams: agents/hyperparams/ppo_scratch_finetune.yml, total_timesteps: 1499904,
            eval_freq: 250000, checkpoint_freq: 250000, progress_bar: false, torch_threads: 1}
    checkpoint: 1499904
  downshifts_longer:
    flags: {init_from: downshifts, start_stage: comfort, randomization: wide, shifts: down,
            pedal_min: 0.4, speed_spread: 0.1, replay_hard: 0.5, seed: 91,
            hyperparams: agents/hyperparams/ppo_scratch_finetune.yml, total_timesteps: 2999808,
            eval_freq: 500000, checkpoint_freq: 250000, progress_bar: false, torch_threads: 1}
    checkpoint: 2999808
  first_gear:
    flags: {init_from: agents/pretrained/ppo_gated/power_off_first, init_log_std: -1.0,
            start_stage: comfort, randomization: wide, shifts: 2-1, pedal_max: 0.0, speed_spread: 0.1,
            replay_hard: 0.5, seed: 93, hyperparams: agents/hyperparams/ppo_scratch_finetune.yml,
            total_timesteps: 1999872, eval_freq: 500000, checkpoint_freq: 250000, progress_bar: false,
            torch_threads: 1}
    checkpoint: 1999872
gated:
  power_off: agents/pretrained/ppo_gated/power_off
  power_on: realistic
  power_off_first: first_gear
  power_on_down: downshifts_longer
  first_pedal_below: 0.4
  down_pedal_min: 0.4
