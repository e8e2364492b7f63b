"""Training-only reward shaping toward the metrics agents are judged by.

DDCTShift-v0's reward (ddct_gym/env.py) penalizes the squared jerk of every step, and a step above
10 m/s^3. Agents are judged on each shift's *peak* |jerk| and on the share of shifts that stay
within 10 m/s^3. A sum of squared jerks favours short shifts whose single peak is high.

``PeakJerkShaping`` adds, each step, minus ``peak_weight`` times the rise of the shift's peak
|jerk| so far (per m/s^3), and minus ``over_weight`` times the rise of its excess over
10 m/s^3. Over a shift the added terms sum to ``-(peak_weight * peak + over_weight *
max(peak - 10, 0))``: the episode's return then ranks shifts as ``friction work + lambda *
peak jerk`` does, the cost ``baselines.tempo_oracle`` allocates by, with ``lambda =
peak_weight / friction_work weight`` (in kJ per m/s^3). Evaluation never sees it: evaluate.py
reports the metrics, not the reward.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorWrapper

from ddct_gym.env import COMFORT_JERK


class PeakJerkShaping(VectorWrapper):
    """Adds ``-(peak_weight * d(peak) + over_weight * d(max(peak - 10, 0)))`` to each step's reward."""

    def __init__(self, env: gym.vector.VectorEnv, peak_weight: float, over_weight: float = 0.0) -> None:
        super().__init__(env)
        weights = np.array([peak_weight, over_weight], dtype=float)
        if not (np.isfinite(weights).all() and (weights >= 0).all()):
            raise ValueError(f"shaping weights must be finite and >= 0, got {peak_weight!r}, {over_weight!r}")
        self.peak_weight, self.over_weight = float(peak_weight), float(over_weight)
        self._peak = np.zeros(env.num_envs)  # each sub-env's peak |jerk| so far in its shift (m/s^3)

    def _cost(self, peak: np.ndarray) -> np.ndarray:
        return self.peak_weight * peak + self.over_weight * np.maximum(peak - COMFORT_JERK, 0.0)

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._peak = np.array(info["peak_jerk"], dtype=float)
        return obs, info

    def step(self, actions: Any) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(actions)
        peak = np.array(info["peak_jerk"], dtype=float)
        ended = terminated | truncated
        if ended.any():  # the ended shifts' peaks; info already holds the next shifts' start
            peak[ended] = np.asarray(info["final_info"]["peak_jerk"], dtype=float)[ended]
        shaped = reward - (self._cost(peak) - self._cost(self._peak))
        self._peak = np.where(ended, np.asarray(info["peak_jerk"], dtype=float), peak)
        return obs, shaped, terminated, truncated, info
