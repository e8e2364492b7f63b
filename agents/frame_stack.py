"""An observation with memory: the last ``k`` observations side by side, as SB3's ``VecFrameStack``
stacks them.

A run sets it with the hyperparameter ``frame_stack: k`` (rl-zoo3's name). Training wraps the
normalized env in ``VecFrameStack(venv, k)``; a loaded agent (``agents.sb3_loading.SB3Policy``)
keeps the same stack itself, from the ``episode_start`` flags ``predict`` is given. The layout
is ``VecFrameStack``'s: oldest first, the current observation last, and zeros in the slots from
before the episode's first step.

An agent without memory can start a run with one (``widen``): its first layers act on the
current observation, and the weights on the older ones start at zero, so the widened agent acts
as the old one did until training moves them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

FRAME_STACK_KEY = "frame_stack"
FRAME_STACK_MAX = 16


def frame_stack_of(hyperparams: dict[str, Any] | None, source: str = "hyperparams") -> int:
    """The number of stacked observations a run's hyperparameters set (1 without the key)."""
    value = (hyperparams or {}).get(FRAME_STACK_KEY, 1)
    if type(value) is not int or not 1 <= value <= FRAME_STACK_MAX:
        raise ValueError(f"{source}: {FRAME_STACK_KEY} must be an integer from 1 to {FRAME_STACK_MAX}, got {value!r}")
    return value


def stacked_space(space: Any, k: int) -> Any:
    """The observation space of ``k`` stacked observations of the flat Box ``space``."""
    if k == 1:
        return space
    from gymnasium import spaces

    return spaces.Box(np.tile(space.low, k), np.tile(space.high, k), dtype=space.dtype)


class ObservationStack:
    """The last ``k`` observations of every sub-env, as ``VecFrameStack`` keeps them."""

    def __init__(self, k: int) -> None:
        self.k = k
        self._stack: np.ndarray | None = None

    def update(self, obs: np.ndarray, episode_start: np.ndarray | None) -> np.ndarray:
        """The stacked observations after ``obs`` (N, d); rows whose ``episode_start`` is set (all,
        on the first call or a change of batch) begin a new stack."""
        n, d = obs.shape
        fresh = self._stack is None or self._stack.shape != (n, self.k * d)
        if fresh:
            self._stack = np.zeros((n, self.k * d), dtype=obs.dtype)
        else:
            self._stack[:, :-d] = self._stack[:, d:].copy()
            if episode_start is not None:
                self._stack[np.asarray(episode_start, dtype=bool), :-d] = 0
        self._stack[:, -d:] = obs
        return self._stack.copy()


def widen(state: dict[str, Any], target: dict[str, Any], k: int) -> dict[str, Any]:
    """``state`` (a policy's weights without memory) in the shapes of ``target`` (the same policy
    on ``k`` stacked observations): every weight whose input width grew ``k``-fold acts on the
    last (current) observation, with zero weights on the older ones."""
    import torch

    out = dict(state)
    for name, tensor in state.items():
        want = target.get(name)
        if want is None or tuple(want.shape) == tuple(tensor.shape):
            continue
        if tensor.ndim != 2 or tuple(want.shape) != (tensor.shape[0], k * tensor.shape[1]):
            continue  # left for the shape check to name
        wide = torch.zeros(tuple(want.shape), dtype=tensor.dtype)
        wide[:, -tensor.shape[1]:] = tensor
        out[name] = wide
    return out
