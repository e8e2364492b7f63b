"""A plain open-loop clutch-to-clutch ramp: the floor every shift policy should beat.

At the shift command the off-going clutch's force ramps linearly from its clamp to zero over
``t_ramp`` while the oncoming clutch's force ramps linearly from zero to a fixed clamp over
the same time (a fixed overlap); then the forces are held. No engine intervention: the
throttle stays at the pedal throughout. The oncoming clamp is ``margin`` times the largest
torque the clutch must carry (the pre-shift torque through the ratio change, or the engine's
torque at the pedal after the shift), plus ``offset``, converted with the nominal friction
model. It needs no feedback and succeeds on every standard shift, with the jerk and the
friction work of an uncontrolled crossover.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from baselines.observations import as_batch, new_episodes
from baselines.shift_frame import in_shift_frame
from ddct_gym.engine import EngineMap
from ddct_gym.env import action_from_commands
from ddct_gym.observation import INDEX, decode
from ddct_gym.params import DDCTParams


class OpenLoopRamp:
    """Open-loop crossover with SB3's ``predict`` on batched observations (see module doc)."""

    def __init__(self, t_ramp: float = 0.3, margin: float = 1.5, offset: float = 10.0,
                 params: DDCTParams | None = None) -> None:
        if not (t_ramp > 0 and margin > 0 and offset >= 0):
            raise ValueError("t_ramp and margin must be > 0, offset >= 0")
        self.t_ramp, self.margin, self.offset = float(t_ramp), float(margin), float(offset)
        self.params = p = params if params is not None else DDCTParams()
        self.engine = EngineMap(p)
        self.torque_per_newton = p.n_surfaces * p.mu_kinetic * np.array([p.friction_radius_cl1, p.friction_radius_cl2])
        self._ratios = np.array([p.ratio(k) for k in range(1, 7)])
        self._n = 0

    def reset(self, mask: np.ndarray | None = None) -> None:
        if self._n:
            self.started[slice(None) if mask is None else np.asarray(mask, dtype=bool)] = False

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Absolute-mode actions (N, 3) float32 for observations (N, 18); (3,) for one (18,).
        Shift-frame observations (N, 21) get shift-mode actions through ``InShiftFrame``."""
        framed = in_shift_frame(self, observation, state, episode_start, deterministic)
        if framed is not None:
            return framed
        obs, single = as_batch(observation)
        n = obs.shape[0]
        if n != self._n:  # a new batch size: fresh per-row state
            self._n, self.c_old, self.F0, self.F1 = n, np.zeros(n, dtype=int), np.zeros(n), np.zeros(n)
            self.last_time, self.started = np.full(n, np.inf), np.zeros(n, dtype=bool)
        x = decode(obs)
        t = x[:, INDEX["time"]]
        new = new_episodes(t, self.last_time, ~self.started, episode_start)
        self.last_time = t.copy()
        if new.any():
            i = np.flatnonzero(new)
            xi = x[i]
            r_old, r_new = xi[:, INDEX["ratio_old"]], xi[:, INDEX["ratio_new"]]
            gear = np.abs(r_old[:, None] - self._ratios[None, :]).argmin(axis=1) + 1
            c_old = np.where(gear % 2 == 1, 0, 1)
            self.c_old[i] = c_old
            self.F0[i] = np.where(c_old == 0, xi[:, INDEX["F1"]], xi[:, INDEX["F2"]])
            w_new = np.where(c_old == 0, xi[:, INDEX["omega_cl2"]], xi[:, INDEX["omega_cl1"]])
            carried = np.abs(xi[:, INDEX["T_e_est"]]) * np.maximum(r_old / r_new, 1.0)
            after = np.abs(self.engine.torque(w_new, xi[:, INDEX["pedal"]]))
            torque = self.margin * np.maximum(carried, after) + self.offset
            self.F1[i] = np.minimum(torque / self.torque_per_newton[1 - c_old], self.params.clutch_force_max)
            self.started[i] = True
        s = np.clip(t / self.t_ramp, 0.0, 1.0)
        force = np.zeros((n, 2))
        rows = np.arange(n)
        force[rows, self.c_old] = self.F0 * (1.0 - s)
        force[rows, 1 - self.c_old] = self.F1 * s
        action = action_from_commands(force, x[:, INDEX["pedal"]], self.params.clutch_force_max)
        return (action[0] if single else action), state
