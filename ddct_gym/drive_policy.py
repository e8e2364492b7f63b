"""Run a DDCTShift-v0 policy in a drive's shift windows and a launch policy in its launch windows.

``WindowPolicies(shift_policy, launch_policy)`` is one SB3-style ``predict`` for DDCTDrive-v0
observations. Each sub-env's window kind (observation entry ``window``) picks the policy whose
action it gets. Each policy sees the first ``shift_size`` / ``launch_size`` entries of the
observation: 21 is DDCTShift-v0's registered observation (the shift frame, what the shipped
agents act on), 23 adds the temperature estimates (DDCTLaunch-v0's shift-frame observation).
A controller in the CL1/CL2 frame runs through ``baselines.shift_frame.InShiftFrame``.

Both policies are asked for the whole batch at every step, so that a controller keeps its
per-sub-env state in its own rows: a sub-env in the other kind of window shows a policy the
last observation of its own kind that sub-env had (its time unchanged, so no controller starts
a new plan there), or, before it had any, another sub-env's current one; the actions for those
rows are dropped. A policy whose kind no sub-env is in is not asked. A sub-env that enters a
window (or starts its drive, or a new window of the kind it was in) is flagged in
``episode_start`` to the window's policy, so that a policy with memory (``agents.frame_stack``)
starts a new stack there.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ddct_gym.observation import SHIFT_INDEX, SHIFT_SIZE

WINDOW_INDEX = 23  # the observation's window entry: +1 shift, -1 launch
TIME = SHIFT_INDEX["time"]


class WindowPolicies:
    """A shift policy and a launch policy as one policy on DDCTDrive-v0 (see the module docstring)."""

    def __init__(self, shift_policy: Any, launch_policy: Any, shift_size: int = SHIFT_SIZE,
                 launch_size: int = SHIFT_SIZE) -> None:
        for name, size in (("shift_size", shift_size), ("launch_size", launch_size)):
            if size not in (SHIFT_SIZE, WINDOW_INDEX):
                raise ValueError(f"{name} must be {SHIFT_SIZE} (DDCTShift-v0's observation) or {WINDOW_INDEX} "
                                 f"(with the temperature estimates), got {size!r}")
        self.policies = (shift_policy, launch_policy)
        self.sizes = (shift_size, launch_size)
        self._held: list[np.ndarray | None] = [None, None]
        self._kind: np.ndarray | None = None  # each sub-env's window kind at the last step

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        obs = obs[None] if single else obs
        launch = obs[:, WINDOW_INDEX] < 0
        action = np.zeros((obs.shape[0], 3), dtype=np.float32)
        last = self._kind if self._kind is not None and self._kind.shape == launch.shape else ~launch
        entered = launch != last
        if episode_start is not None:
            entered |= np.broadcast_to(np.asarray(episode_start, dtype=bool).reshape(-1), launch.shape)
        self._kind = launch.copy()
        for kind, (policy, size) in enumerate(zip(self.policies, self.sizes, strict=True)):
            mine = launch if kind else ~launch
            if not mine.any():
                continue
            held = self._held[kind]
            if held is None or held.shape[0] != obs.shape[0]:
                held = np.repeat(obs[np.flatnonzero(mine)[:1], :size], obs.shape[0], axis=0)
            restarted = mine & (held[:, TIME] > obs[:, TIME])  # a new window after one of its kind
            held[mine] = obs[mine, :size]
            self._held[kind] = held
            out, _ = policy.predict(held.copy(), episode_start=mine & (entered | restarted),
                                    deterministic=deterministic)
            action[mine] = np.asarray(out, dtype=np.float32).reshape(-1, 3)[mine]
        return (action[0] if single else action), state
