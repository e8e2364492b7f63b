"""Residual agents: the policy adds a bounded correction to a base controller's action.

``ResidualVectorEnv`` wraps the native DDCTShift-v0 vector env: each step it asks the base
policy (the paper controller by default) for its action, appends that action to the
observation the agent sees, and applies ``Correction.apply``: ``clip(base + bound *
clip(correction, -1, 1), -1, 1)``, the throttle's bound a third of the forces'. The zero
correction therefore reproduces the base controller exactly, so training starts from it.

The plan layer (``agents/plan_residual.py``) applies the same ``Correction`` on top of a controller
whose plan the policy chooses per shift (the ``plan+residual`` kind).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorWrapper
from gymnasium.vector.utils import batch_space

THROTTLE_SHARE = 1.0 / 3.0
N_CORRECTION = 3  # correction entries: CL1 force, CL2 force, throttle (the env's absolute action)


@dataclass(frozen=True)
class Correction:
    """The bounds of a residual correction, in action units: ``scale`` for the two clutch
    forces, ``scale * throttle_share`` for the throttle."""

    scale: float = 0.3
    throttle_share: float = THROTTLE_SHARE

    def __post_init__(self) -> None:
        if not (np.isfinite(self.scale) and 0 < self.scale <= 2):
            raise ValueError(f"residual scale must be in (0, 2], got {self.scale!r}")
        if not (np.isfinite(self.throttle_share) and self.throttle_share > 0):
            raise ValueError(f"residual throttle_share must be finite and > 0, got {self.throttle_share!r}")
        object.__setattr__(self, "scale", float(self.scale))
        object.__setattr__(self, "throttle_share", float(self.throttle_share))

    @property
    def bounds(self) -> np.ndarray:
        """Largest change of each action entry (float32, (3,)). The throttle's is smaller:
        success needs the throttle within 0.02 of the pedal for 200 ms, which exploration
        noise at the forces' bound would prevent."""
        return np.array([self.scale, self.scale, self.scale * self.throttle_share], dtype=np.float32)

    def apply(self, base: np.ndarray, correction: np.ndarray) -> np.ndarray:
        """The applied action: ``base`` moved by the clipped ``correction`` (both (N, 3))."""
        return np.clip(base + self.bounds * np.clip(correction, -1, 1), -1.0, 1.0)


def checked_actions(actions: Any, num_envs: int, width: int, what: str) -> np.ndarray:
    """``actions`` as float32 (num_envs, width); a ``ValueError`` naming ``what`` otherwise."""
    out = np.asarray(actions, dtype=np.float32)
    if out.shape != (num_envs, width) or not np.isfinite(out).all():
        raise ValueError(f"{what} must be finite with shape ({num_envs}, {width}), got shape {out.shape}")
    return out


class ResidualVectorEnv(VectorWrapper):
    """Observation: the env's 18 entries, then the base action (3); action: the correction (3)."""

    def __init__(self, env: gym.vector.VectorEnv, base_policy: Any, scale: float = 0.3,
                 throttle_share: float = THROTTLE_SHARE) -> None:
        super().__init__(env)
        self.correction = Correction(scale, throttle_share)
        self.base_policy = base_policy
        n = env.num_envs
        low = np.concatenate((env.single_observation_space.low, -np.ones(N_CORRECTION, np.float32)))
        high = np.concatenate((env.single_observation_space.high, np.ones(N_CORRECTION, np.float32)))
        self.single_observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.metadata = env.metadata
        self._base_action = np.zeros((n, N_CORRECTION), dtype=np.float32)
        self._state: Any = None

    @property
    def scale(self) -> float:
        return self.correction.scale

    def _augment(self, obs: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        self._base_action, self._state = self.base_policy.predict(obs, state=self._state, episode_start=episode_start)
        return self._observation(obs, self._base_action)

    @staticmethod
    def _observation(obs: np.ndarray, base: np.ndarray) -> np.ndarray:
        return np.concatenate((obs, base), axis=-1).astype(np.float32)

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._state = None
        return self._augment(obs, np.ones(self.num_envs, dtype=bool)), info

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        correction = checked_actions(actions, self.num_envs, N_CORRECTION, "residual actions")
        obs, reward, terminated, truncated, info = self.env.step(self.correction.apply(self._base_action, correction))
        ended = terminated | truncated
        if ended.any() and "final_obs" in info:
            # The last observation of an ended episode, with the base action applied at it.
            final = info["final_obs"].copy()
            for i in np.flatnonzero(ended):
                final[i] = self._observation(final[i][None], self._base_action[i:i + 1])[0]
            info = {**info, "final_obs": final}
        return self._augment(obs, ended), reward, terminated, truncated, info
