"""Shared handling of batched observations for the baseline policies."""

from __future__ import annotations

from typing import Any

import numpy as np

from ddct_gym.env import CONTROL_DT


def as_batch(observation: Any) -> tuple[np.ndarray, bool]:
    """Observations as an (N, 18) float array, and whether a single (18,) one was given."""
    obs = np.asarray(observation, dtype=float)
    single = obs.ndim == 1
    return (obs[None] if single else obs), single


def new_episodes(t: np.ndarray, last_time: np.ndarray, fresh: np.ndarray,
                 episode_start: np.ndarray | None) -> np.ndarray:
    """Sub-envs that start a new shift: flagged by ``episode_start``, never started
    (``fresh``), or whose time since the command is 0 or went backwards (an autoreset)."""
    new = fresh | (t < 0.5 * CONTROL_DT) | (t < last_time - 1e-9)
    if episode_start is not None:
        new |= np.broadcast_to(np.asarray(episode_start, dtype=bool).reshape(-1), t.shape)
    return new
