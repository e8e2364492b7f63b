"""How fast plain PPO learns DDCTShift-v0 from scratch, on three fixed difficulty levels.

PPO from random weights with the hyperparameters of ``agents/hyperparams/ppo.yml`` on the
registered task (``ddct_gym.env.TASK_KWARGS``: the shift action mode, the progress potential),
and no curriculum: each level's distribution stays fixed for the whole run.

- level 1: one nominal 1-2 upshift at pedal 0.3 (the paper's first case, at its schedule speed);
- level 2: the ten shift types on the nominal car, pedal uniform in [0, 1];
- level 3: the ten shift types under randomized mass, friction and grade (the registered task).

For each level it prints the env steps and the wall-clock seconds until the training success
rate (over the last ``--window`` ended shifts) first reaches 90 % and then 99 %, or "-" when the
level's step budget ran out first.

    python benchmarks/learnability.py [--levels 1 2 3] [--max-steps 8000000] [--seed 0]
    python benchmarks/learnability.py --levels 1 --progress-discount 0.995 --comfort-peak 0   # an ablation
    python benchmarks/learnability.py --levels 3 --shield   # through the safety shield (ddct_gym.shield)
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import deque
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout's packages
import ddct_gym  # noqa: F401  (registers DDCTShift-v0)
from agents import config as agent_config
from agents import sb3_loading
from ddct_gym.env import TASK_KWARGS
from ddct_gym.sb3 import SB3VecEnv

LEVELS: dict[int, dict[str, Any]] = {
    1: {"shifts": ("1-2",), "pedal_range": (0.3, 0.3), "randomize": False},
    2: {"pedal_range": (0.0, 1.0), "randomize": False},
    3: {"pedal_range": (0.0, 1.0), "randomize": True},
}
MARKS = (0.9, 0.99)


def learn_level(level: int, max_steps: int, seed: int, window: int, action_mode: str | None = None,
                progress: float | None = None, progress_discount: float | None = None,
                comfort_peak: float | None = None, shield: bool = False) -> dict[float, tuple[int, float]]:
    """Train on one level; the (steps, seconds) at which each success mark was first reached.
    ``action_mode``, ``progress`` (the potential's weight), ``progress_discount`` and
    ``comfort_peak`` (the peak term's weight) replace the registered task's, for ablations;
    ``shield`` trains through the safety shield."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    hp = agent_config.load_hyperparams(agent_config.parse_args(["--preset", "plain"]))
    for key in ("env_kwargs", "n_timesteps", "env_id"):
        hp.pop(key, None)
    n_envs = int(hp.pop("n_envs"))
    normalize = hp.pop("normalize")
    policy = hp.pop("policy")
    hp["policy_kwargs"] = sb3_loading.policy_kwargs_for_sb3(hp["policy_kwargs"])
    weights = dict(TASK_KWARGS["reward_weights"])
    for name, value in (("progress", progress), ("progress_discount", progress_discount),
                        ("comfort_peak", comfort_peak)):
        if value is not None:
            weights[name] = value
    kwargs = {**LEVELS[level], "reward_weights": weights, **({"action_mode": action_mode} if action_mode else {}),
              **({"shield": True} if shield else {})}
    venv = gym.make_vec("DDCTShift-v0", num_envs=n_envs, **kwargs)
    adapter = SB3VecEnv(venv, final_info_keys=("success",))
    adapter.seed(seed)
    env = VecNormalize(VecMonitor(adapter), gamma=hp["gamma"], **normalize)
    model = PPO(policy, env, seed=seed, device="cpu", verbose=0, **hp)
    reached: dict[float, tuple[int, float]] = {}
    start = time.perf_counter()

    class Marks(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.results: deque[bool] = deque(maxlen=window)

        def _on_step(self) -> bool:
            for info, done in zip(self.locals["infos"], self.locals["dones"], strict=True):
                if done:
                    self.results.append(bool(info["success"]))
            rate = np.mean(self.results) if len(self.results) == window else 0.0
            for mark in MARKS:
                if mark not in reached and rate >= mark:
                    reached[mark] = (self.num_timesteps, time.perf_counter() - start)
            return len(reached) < len(MARKS)

    model.learn(total_timesteps=max_steps, callback=Marks())
    return reached


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--levels", type=int, nargs="+", default=[1, 2, 3], choices=sorted(LEVELS))
    parser.add_argument("--max-steps", type=int, default=8_000_000, help="step budget per level")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--window", type=int, default=500, help="ended shifts the success rate is taken over")
    parser.add_argument("--action-mode", choices=("absolute", "delta", "shift"), default=None,
                        help="ablation: another action mode than the task's shift mode")
    parser.add_argument("--progress", type=float, default=None,
                        help="ablation: another weight of the progress potential (0: off)")
    parser.add_argument("--progress-discount", type=float, default=None,
                        help="ablation: another discount of the progress potential (the task's: 1)")
    parser.add_argument("--comfort-peak", type=float, default=None,
                        help="ablation: another weight of the peak term (the task's: 5; 0: off)")
    parser.add_argument("--shield", action="store_true", help="train through the safety shield")
    parser.add_argument("--torch-threads", type=int, default=2)
    args = parser.parse_args()
    import torch

    torch.set_num_threads(args.torch_threads)
    print("| level | 90 % success: steps | s | 99 % success: steps | s |")
    print("|---|---|---|---|---|")
    for level in args.levels:
        reached = learn_level(level, args.max_steps, args.seed, args.window, args.action_mode, args.progress,
                              args.progress_discount, args.comfort_peak, args.shield)
        cells = [f"{reached[m][0]:,} | {reached[m][1]:.0f}" if m in reached else "- | -" for m in MARKS]
        print(f"| {level} | {' | '.join(cells)} |", flush=True)


if __name__ == "__main__":
    main()
