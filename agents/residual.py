"""Residual agents: the policy adds a bounded correction to a base controller's action.

``ResidualVectorEnv`` wraps the native DDCTShift-v0 vector env: each step it asks the base
policy (the paper controller by default) for its action, appends that action to the
observation the agent sees, and applies ``clip(base + scale * agent_action, -1, 1)`` (the
throttle's scale a third of the forces'). The zero action therefore reproduces the base
controller exactly, so training starts from it.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorWrapper
from gymnasium.vector.utils import batch_space

THROTTLE_SHARE = 1.0 / 3.0


class ResidualVectorEnv(VectorWrapper):
    """Observation: the env's 18 entries plus the base action (3); action: the correction."""

    def __init__(self, env: gym.vector.VectorEnv, base_policy: Any, scale: float = 0.3,
                 throttle_share: float = THROTTLE_SHARE) -> None:
        super().__init__(env)
        if not 0 < scale <= 2:
            raise ValueError(f"residual scale must be in (0, 2], got {scale!r}")
        self.base_policy = base_policy
        self.scale = float(scale)
        # The throttle's correction is smaller: success needs the throttle within 0.02 of
        # the pedal for 200 ms, which exploration noise at the forces' scale would prevent.
        self._scales = np.array([scale, scale, scale * throttle_share], dtype=np.float32)
        low = np.concatenate((env.single_observation_space.low, -np.ones(3, np.float32)))
        high = np.concatenate((env.single_observation_space.high, np.ones(3, np.float32)))
        self.single_observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, env.num_envs)
        self.metadata = env.metadata
        self._base_action = np.zeros((env.num_envs, 3), dtype=np.float32)
        self._state: Any = None

    def _augment(self, obs: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        self._base_action, self._state = self.base_policy.predict(obs, state=self._state, episode_start=episode_start)
        return np.concatenate((obs, self._base_action), axis=1).astype(np.float32)

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._state = None
        return self._augment(obs, np.ones(self.num_envs, dtype=bool)), info

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        correction = np.asarray(actions, dtype=np.float32)
        if correction.shape != (self.num_envs, 3) or not np.isfinite(correction).all():
            raise ValueError(f"residual actions must be finite with shape ({self.num_envs}, 3)")
        applied = np.clip(self._base_action + self._scales * np.clip(correction, -1, 1), -1.0, 1.0)
        obs, reward, terminated, truncated, info = self.env.step(applied)
        ended = terminated | truncated
        if ended.any() and "final_obs" in info:
            # The last observation of an ended episode, with the base action applied at it.
            final = info["final_obs"].copy()
            for i in np.flatnonzero(ended):
                final[i] = np.concatenate((final[i], self._base_action[i])).astype(np.float32)
            info = {**info, "final_obs": final}
        return self._augment(obs, ended), reward, terminated, truncated, info
