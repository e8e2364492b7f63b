"""Run a controller written for the CL1/CL2 frame on ``action_mode="shift"``.

``InShiftFrame(policy)`` turns each shift-frame observation back into the CL1/CL2 layout
(the old gear's overall ratio says which clutch is off-going: odd gears run on CL1), asks the
policy for its absolute-mode action and maps the commands it stands for to shift-mode actions
(``ddct_gym.env.shift_action_from_commands``): force rates toward the commanded forces, and the
throttle target.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from baselines.observations import as_batch
from ddct_gym.env import shift_action_from_commands
from ddct_gym.kernels import clip
from ddct_gym.observation import SHIFT_INDEX, SHIFT_SCALE, SHIFT_SIZE, clutch_frame
from ddct_gym.params import DDCTParams


class InShiftFrame:
    """A CL1/CL2-frame policy (SB3's ``predict``) acting on DDCTShift-v0 in ``action_mode="shift"``."""

    def __init__(self, policy: Any, params: DDCTParams | None = None) -> None:
        self.policy = policy
        self.params = params or DDCTParams()
        self._ratios = np.array([self.params.ratio(g) for g in range(1, len(self.params.gear_ratios) + 1)])

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs, single = as_batch(observation)
        ratio_old = obs[:, SHIFT_INDEX["ratio_old"]] * SHIFT_SCALE[SHIFT_INDEX["ratio_old"]]
        old_gear = 1 + np.argmin(np.abs(ratio_old[:, None] - self._ratios[None, :]), axis=1)
        old_is_cl1 = old_gear % 2 == 1
        action, state = self.policy.predict(clutch_frame(obs, old_is_cl1).astype(np.float32), state=state,
                                            episode_start=episode_start, deterministic=deterministic)
        x = clip((np.asarray(action, dtype=float).reshape(-1, 3) + 0.9) / 1.9, 0.0, 1.0)
        force = x[:, :2] * self.params.clutch_force_max
        off_on = np.where(old_is_cl1[:, None], force, force[:, ::-1])
        now = obs[:, [SHIFT_INDEX["F_off"], SHIFT_INDEX["F_on"]]] * SHIFT_SCALE[SHIFT_INDEX["F_off"]]
        out = shift_action_from_commands(off_on, now, x[:, 2], obs[:, SHIFT_INDEX["pedal"]])
        return (out[0] if single else out), state


def in_shift_frame(policy: Any, observation: Any, state: Any, episode_start: np.ndarray | None,
                   deterministic: bool) -> tuple[np.ndarray, Any] | None:
    """For a CL1/CL2-frame controller's ``predict``: the shift-mode action of a shift-frame
    observation (``SHIFT_SIZE`` entries, ``action_mode="shift"``) through one ``InShiftFrame``
    kept on the controller, or None for a CL1/CL2 observation, which the controller serves
    itself. So the controllers run on either mode without a wrapper."""
    if np.shape(observation)[-1:] != (SHIFT_SIZE,):
        return None
    frame = getattr(policy, "_in_shift_frame", None)
    if frame is None:
        frame = policy._in_shift_frame = InShiftFrame(policy, getattr(policy, "params", None))
    return frame.predict(observation, state=state, episode_start=episode_start, deterministic=deterministic)
