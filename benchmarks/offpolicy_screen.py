"""Screen an off-policy algorithm on the registered task: SAC, or sb3-contrib's TQC or CrossQ.

The env stack of ``train.py --preset plain`` (64 sub-envs of ``DDCTShift-v0`` with no arguments,
rewards normalized) and the hyperparameters of ``agents/hyperparams/sac_scratch.yml``'s learning
stage (two gradient steps of batch 256 per vector step, gamma 0.995, initial entropy coefficient
0.01); CrossQ keeps its own networks (actor 256x256, batch-renormalized critics 1024x1024) and
has no target networks. It validates on train.py's 200 robust draws every ``--eval-freq`` steps
and at the end, and prints one JSON line each (steps, training seconds without the validations,
success, share within 10 m/s^3, peak jerk, friction work, saving against the controller's front):

    python benchmarks/offpolicy_screen.py --algo tqc --steps 250000
    python benchmarks/offpolicy_screen.py --algo crossq --steps 250000 --max-wall-s 240
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout's packages
import ddct_gym  # noqa: F401  (registers DDCTShift-v0)
from agents.validation import Validation
from ddct_gym.env import TASK_KWARGS, RewardWeights
from ddct_gym.sb3 import SB3VecEnv
from ddct_gym.scenarios import SHIFTS

N_ENVS = 64
GAMMA = 0.995
METRICS = ("success_rate", "comfort_share", "peak_jerk_mean", "friction_work_mean", "below_front")


def make_model(algo: str, env: Any, seed: int) -> Any:
    """The algorithm with the learning stage's hyperparameters of ``sac_scratch.yml``."""
    common = dict(learning_rate=3e-4, buffer_size=1_000_000, batch_size=256, learning_starts=10_000, train_freq=1,
                  gradient_steps=2, gamma=GAMMA, ent_coef="auto_0.01", seed=seed, device="cpu", verbose=0)
    if algo == "sac":
        from stable_baselines3 import SAC

        return SAC("MlpPolicy", env, tau=0.01, policy_kwargs=dict(net_arch=[256, 256]), **common)
    if algo == "tqc":
        from sb3_contrib import TQC

        return TQC("MlpPolicy", env, tau=0.01, policy_kwargs=dict(net_arch=[256, 256]), **common)
    if algo == "crossq":
        from sb3_contrib import CrossQ

        return CrossQ("MlpPolicy", env, **common)
    raise ValueError(f"--algo must be sac, tqc or crossq, got {algo!r}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", default="tqc", choices=("sac", "tqc", "crossq"))
    parser.add_argument("--steps", type=int, default=250_000, help="env steps to train for at most")
    parser.add_argument("--eval-freq", type=int, default=250_000, help="env steps between validations")
    parser.add_argument("--max-wall-s", type=float, default=float("inf"),
                        help="stop once training (the validations aside) took this many seconds")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    adapter = SB3VecEnv(gym.make_vec("DDCTShift-v0", num_envs=N_ENVS),
                        final_info_keys=("friction_work", "peak_jerk", "success", "shift_duration"))
    adapter.seed(args.seed)
    vecnorm = VecNormalize(VecMonitor(adapter), gamma=GAMMA, norm_obs=False, norm_reward=True)
    model = make_model(args.algo, vecnorm, args.seed)
    task = {**TASK_KWARGS, "reward_weights": RewardWeights(**TASK_KWARGS["reward_weights"]),
            "shifts": list(SHIFTS), "pedal_range": (0.0, 1.0)}
    validation = Validation(task, None)
    started, validating, validated_at = time.perf_counter(), [0.0], [-1]

    def training_s() -> float:
        return time.perf_counter() - started - validating[0]

    def validate() -> None:
        at, t = training_s(), time.perf_counter()
        metrics = validation(model, vecnorm)
        validating[0] += time.perf_counter() - t
        validated_at[0] = int(model.num_timesteps)
        print(json.dumps({"algo": args.algo, "steps": int(model.num_timesteps), "training_s": round(at, 1),
                          **{k: round(float(metrics[k]), 4) for k in METRICS}}), flush=True)

    class Validating(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next_at = args.eval_freq

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_at:
                self.next_at += args.eval_freq
                validate()
            return training_s() < args.max_wall_s

    model.learn(args.steps, callback=Validating())
    if validated_at[0] != model.num_timesteps:  # the end gets its own validation
        validate()
    print(f"{args.algo}: {model.num_timesteps} steps in {training_s():.0f} s of training "
          f"({model.num_timesteps / training_s():.0f} steps/s)")


if __name__ == "__main__":
    main()
