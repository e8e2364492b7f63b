"""Random actions and the paper controller with Gaussian noise on its actions, with and without
the safety shield.

Both act in the shift mode (the registered task's, where a zero action holds and the bands make
"open" and "handed back" reachable under noise): uniform random actions in [-1, 1] (one seeded
generator), and every action of ``PaperController`` with seeded Gaussian noise of std ``--noise``
(action units) before the env clips it; each suite runs once with ``shield=False`` and once with
``shield=True``.
Prints success, the share within 10 m/s^3, and the engine stalls, per suite and setting:

    python benchmarks/shield_noise.py [--noise 0.2 0.5] [--suites standard,robust_wide]
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from baselines import PaperController
from ddct_gym import suites
from ddct_gym.rollout import rollout

STALL_RAD_S = 250 * 2 * np.pi / 60  # the env's stall speed


class NoisyController:
    """``PaperController`` whose actions get Gaussian noise of std ``noise`` from one seeded generator."""

    def __init__(self, noise: float, seed: int = 0) -> None:
        self.controller, self.noise, self.rng = PaperController(), noise, np.random.default_rng(seed)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        action, state = self.controller.predict(observation, state, episode_start, deterministic)
        return (action + self.noise * self.rng.standard_normal(action.shape)).astype(np.float32), state


class RandomActions:
    """Uniform random actions in [-1, 1] from one seeded generator."""

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        return self.rng.uniform(-1.0, 1.0, (len(observation), 3)).astype(np.float32), state


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--noise", type=float, nargs="+", default=[0.2, 0.5])
    parser.add_argument("--suites", default="standard,robust_wide")
    args = parser.parse_args()
    print("| suite | actions | shield | success | within 10 m/s^3 | stalls |")
    print("|---|---|---|---|---|---|")
    for name in args.suites.split(","):
        scenarios = suites.load(name)
        for noise in (None, *args.noise):
            label = "random" if noise is None else f"controller + noise {noise:g}"
            for shield in (False, True):
                policy = RandomActions() if noise is None else NoisyController(noise)
                result = rollout(policy, scenarios, {"action_mode": "shift", "shield": shield})
                m = result.metrics
                stalls = int(np.sum(np.nanmin(result.traces["omega_e"], axis=1) < STALL_RAD_S))
                within = np.mean(m["success"] & (m["peak_jerk"] <= 10.0))
                print(f"| {name} | {label} | {'on' if shield else 'off'} | {100 * np.mean(m['success']):.1f} % | "
                      f"{100 * within:.1f} % | {stalls} |", flush=True)


if __name__ == "__main__":
    main()
