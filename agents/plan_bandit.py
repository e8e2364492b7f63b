"""Plan agents: a policy that chooses the paper controller's plan for each shift, nothing else.

Learned inside a 10 ms-step env (the ``plan+residual`` kind), the plan is one decision in a
shift of ~60 steps, and PPO learns it from an advantage that the other steps' exploration
blurs; in our runs it settles on plans far from the best ones (``python -m
agents.plan_effect``). The plan alone is a contextual bandit, and ``PlanBanditVectorEnv``
poses it as one on the plan layer (``agents.plan.PlanVectorEnv``): one step of it is one whole
shift.

- Observation: the plan layer's at the shift's first step (the env's 18 entries, the
  controller's first action, zeros for the plan not yet chosen).
- Action: the plan actions only (tempo, and release time when configured), in [-1, 1].
- Reward: the shift's undiscounted return in the wrapped env (its reward plus any shaping),
  with the controller driving.
- Every step terminates; ``final_info`` carries the shift's friction work, peak jerk,
  success and duration, so ``VecMonitor`` logs them per shift.

All sub-envs run their shifts as one batch until the last one ends; a sub-env whose shift has
ended runs on (its next shift, at the slowest plan, is discarded), then all reset together.
A trained plan model acts in ``PlanVectorEnv`` itself, step by step, which is how evaluate.py
runs it: its observation there at a shift's first step is the one it was trained on.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector.utils import batch_space

from agents.plan import PlanSpace, PlanVectorEnv
from agents.residual import checked_actions

FINAL_KEYS = ("friction_work", "peak_jerk", "success", "shift_duration")


class PlanBanditVectorEnv(gym.vector.VectorEnv):
    """One step per shift: the action is the plan, the reward the shift's return."""

    def __init__(self, env: gym.vector.VectorEnv, space: PlanSpace, controller: Any = None,
                 max_shift_steps: int = 400) -> None:
        self.env = env
        self.plan_env = PlanVectorEnv(env, space, controller=controller)
        self.space = space
        self.n_plan = space.n_actions
        self.max_shift_steps = int(max_shift_steps)
        self.num_envs = env.num_envs
        self.single_observation_space = self.plan_env.single_observation_space
        self.observation_space = self.plan_env.observation_space
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (self.n_plan,), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = {**env.metadata, "autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}
        self.render_mode = None
        self._obs: np.ndarray | None = None

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        self._obs, info = self.plan_env.reset(seed=seed, options=options)
        return self._obs, info

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        n = self.num_envs
        plan = checked_actions(actions, n, self.n_plan, "plan actions")
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        action = np.clip(plan, -1.0, 1.0)
        total = np.zeros(n)
        done = np.zeros(n, dtype=bool)
        final = {k: np.zeros(n) for k in FINAL_KEYS}
        for _ in range(self.max_shift_steps):
            _, reward, terminated, truncated, info = self.plan_env.step(action)
            total += np.where(done, 0.0, reward)
            ended = (terminated | truncated) & ~done
            if ended.any():
                for k in FINAL_KEYS:
                    final[k][ended] = np.asarray(info["final_info"][k], dtype=float)[ended]
                done |= ended
                # The discarded next shift of an ended sub-env runs at the slowest plan, so
                # that it rarely ends (and autoresets, the costly part) before the batch does.
                action[ended] = 1.0
                if done.all():
                    break
        else:
            raise RuntimeError(f"{int((~done).sum())} shifts did not end within {self.max_shift_steps} steps")
        final_obs = np.empty(n, dtype=object)
        for i in range(n):
            final_obs[i] = self._obs[i]
        obs, info = self.reset()
        every = np.ones(n, dtype=bool)
        final_info: dict[str, Any] = {**final, **{f"_{k}": every for k in FINAL_KEYS}}
        final_info["success"] = final_info["success"].astype(bool)
        info = {**info, "final_obs": final_obs, "_final_obs": every, "final_info": final_info, "_final_info": every}
        return obs, total, every.copy(), np.zeros(n, dtype=bool), info

    def close(self, **kwargs: Any) -> None:
        self.plan_env.close(**kwargs)
