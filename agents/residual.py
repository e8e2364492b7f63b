"""Residual agents: the policy adds a bounded correction to a base controller's action.

``ResidualVectorEnv`` wraps the native DDCTShift-v0 vector env: each step it asks the base
policy (the paper controller by default) for its action, appends that action to the
observation the agent sees, and applies ``clip(base + scale * agent_action, -1, 1)`` (the
throttle's scale a third of the forces'). The zero action therefore reproduces the base
controller exactly, so training starts from it.

Plan actions. With ``tempo_range=(lo, hi)`` the action has a fourth entry, the tempo: at the
first step of each episode it sets the base controller's ``time_scale`` for that shift,
log-uniformly from ``lo`` (action -1) to ``hi`` (+1). With ``release_max`` as well, a fifth
entry sets the controller's ``t_release`` for the shift (how long the off-going clutch of a
power-on downshift takes from its clamp to the plan), linearly from 0 (-1) to ``release_max``
s (+1). The controller plans the shift with them; the entries are ignored after the first
step. The observation then ends with the chosen plan actions (0 at the first step, before
the choice), so that the value of a state can depend on them. The policy can so choose per
situation where the controller's trade-off between jerk and friction work should sit, which
a single ``time_scale`` cannot. With ``plan_flag=True`` the observation ends with one more
entry, 1 while the shift's plan is still to be chosen (its first step) and 0 after, which
``agents.plan_policy.PlanMaskedPolicy`` reads.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorWrapper
from gymnasium.vector.utils import batch_space

THROTTLE_SHARE = 1.0 / 3.0


class ResidualVectorEnv(VectorWrapper):
    """Observation: the env's 18 entries, the base action (3), the plan actions; action: the
    correction (3), then the plan actions."""

    def __init__(self, env: gym.vector.VectorEnv, base_policy: Any, scale: float = 0.3,
                 throttle_share: float = THROTTLE_SHARE, tempo_range: tuple[float, float] | None = None,
                 release_max: float | None = None, plan_flag: bool = False) -> None:
        super().__init__(env)
        if not 0 < scale <= 2:
            raise ValueError(f"residual scale must be in (0, 2], got {scale!r}")
        self.tempo_range: tuple[float, float] | None = None
        self.release_max: float | None = None
        if tempo_range is not None:
            lo, hi = (float(x) for x in tempo_range)
            if not (np.isfinite([lo, hi]).all() and 0 < lo < hi):
                raise ValueError(f"tempo_range must be 0 < lo < hi, got {tempo_range!r}")
            if not hasattr(base_policy, "replan"):
                raise ValueError("plan actions need a base policy with replan() (PaperController)")
            self.tempo_range = (lo, hi)
        if release_max is not None:
            if self.tempo_range is None:
                raise ValueError("release_max needs tempo_range (the plan actions come in that order)")
            if not (np.isfinite(release_max) and release_max > 0):
                raise ValueError(f"release_max must be > 0 s, got {release_max!r}")
            self.release_max = float(release_max)
        self.n_plan = (self.tempo_range is not None) + (self.release_max is not None)
        if plan_flag and not self.n_plan:
            raise ValueError("plan_flag needs plan actions (tempo_range)")
        self.plan_flag = int(bool(plan_flag))  # the number of flag entries (0 or 1)
        if self.n_plan:
            self.single_action_space = gym.spaces.Box(-1.0, 1.0, (3 + self.n_plan,), dtype=np.float32)
            self.action_space = batch_space(self.single_action_space, env.num_envs)
        n = env.num_envs
        self.tempo = np.ones(n)  # the time_scale each sub-env's current shift runs at
        self.release = np.zeros(n)  # and its t_release (s), when chosen
        self._plan_action = np.zeros((n, self.n_plan), dtype=np.float32)
        self._fresh = np.ones(n, dtype=bool)
        self._obs = np.zeros((n, env.single_observation_space.shape[0]), dtype=np.float32)
        self.base_policy = base_policy
        self.scale = float(scale)
        # The throttle's correction is smaller: success needs the throttle within 0.02 of
        # the pedal for 200 ms, which exploration noise at the forces' scale would prevent.
        self._scales = np.array([scale, scale, scale * throttle_share], dtype=np.float32)
        extra = 3 + self.n_plan + self.plan_flag
        low = np.concatenate((env.single_observation_space.low, -np.ones(extra - self.plan_flag, np.float32),
                              np.zeros(self.plan_flag, np.float32)))
        high = np.concatenate((env.single_observation_space.high, np.ones(extra, np.float32)))
        self.single_observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.metadata = env.metadata
        self._base_action = np.zeros((n, 3), dtype=np.float32)
        self._state: Any = None

    def _augment(self, obs: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        self._obs, self._fresh = obs, episode_start
        self._base_action, self._state = self.base_policy.predict(obs, state=self._state, episode_start=episode_start)
        self._plan_action[episode_start] = 0.0
        return self._observation(obs, self._base_action, self._plan_action, episode_start)

    def _observation(self, obs: np.ndarray, base: np.ndarray, plan: np.ndarray, pending: np.ndarray) -> np.ndarray:
        parts = (obs, base, plan, pending.reshape(-1, 1)) if self.plan_flag else (obs, base, plan)
        return np.concatenate(parts, axis=-1).astype(np.float32)

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._state = None
        return self._augment(obs, np.ones(self.num_envs, dtype=bool)), info

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        correction = np.asarray(actions, dtype=np.float32)
        width = 3 + self.n_plan
        if correction.shape != (self.num_envs, width) or not np.isfinite(correction).all():
            raise ValueError(f"residual actions must be finite with shape ({self.num_envs}, {width})")
        if self.n_plan:
            self._plan(np.clip(correction[:, 3:].astype(np.float64), -1.0, 1.0))
            correction = correction[:, :3]
        applied = np.clip(self._base_action + self._scales * np.clip(correction, -1, 1), -1.0, 1.0)
        obs, reward, terminated, truncated, info = self.env.step(applied)
        ended = terminated | truncated
        if ended.any() and "final_obs" in info:
            # The last observation of an ended episode, with the base action applied at it.
            final = info["final_obs"].copy()
            for i in np.flatnonzero(ended):
                final[i] = self._observation(final[i][None], self._base_action[i:i + 1], self._plan_action[i:i + 1],
                                             np.zeros(1, dtype=bool))[0]
            info = {**info, "final_obs": final}
        return self._augment(obs, ended), reward, terminated, truncated, info

    def _plan(self, action: np.ndarray) -> None:
        """Replan the shifts that start this step with the plan their actions ask for."""
        fresh = self._fresh
        if not fresh.any():
            return
        lo, hi = self.tempo_range
        scale = lo * (hi / lo) ** ((action[:, 0] + 1.0) / 2.0)
        self.tempo[fresh] = scale[fresh]
        release = None
        if self.release_max is not None:
            release = self.release_max * (action[:, 1] + 1.0) / 2.0
            self.release[fresh] = release[fresh]
        self._plan_action[fresh] = action[fresh]
        first = self.base_policy.replan(self._obs, fresh, scale, release)
        self._base_action[fresh] = first[fresh]
        self._fresh = np.zeros_like(fresh)


class PlannedResidual(VectorWrapper):
    """A correction on top of a learned plan: the agent's action is the correction (3) alone;
    at each shift's first step ``planner`` (a plan agent's policy, ``train.py --plan-only``)
    chooses the plan from the same observation it was trained on. ``env`` is the
    ``ResidualVectorEnv`` with the plan actions the planner was trained with."""

    def __init__(self, env: ResidualVectorEnv, planner: Any) -> None:
        super().__init__(env)
        if not isinstance(env, ResidualVectorEnv) or not env.n_plan or env.plan_flag:
            raise ValueError("PlannedResidual needs a ResidualVectorEnv with plan actions and no plan flag")
        self.planner = planner
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, env.num_envs)
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        self._obs, info = self.env.reset(**kwargs)
        return self._obs, info

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        correction = np.asarray(actions, dtype=np.float32)
        if correction.shape != (self.num_envs, 3) or not np.isfinite(correction).all():
            raise ValueError(f"residual actions must be finite with shape ({self.num_envs}, 3)")
        env: ResidualVectorEnv = self.env  # type: ignore[assignment]
        plan = np.zeros((self.num_envs, env.n_plan), dtype=np.float32)
        if env._fresh.any():  # the plan is read at first steps only
            plan = np.asarray(self.planner.predict(self._obs, deterministic=True)[0], dtype=np.float32)
        obs, reward, terminated, truncated, info = env.step(np.concatenate((correction, plan), axis=1))
        self._obs = obs
        return obs, reward, terminated, truncated, info


class PlanPolicy:
    """A policy for ``ResidualVectorEnv`` with plan actions from a policy of the plan alone:
    zero correction, and that policy's plan (read at a shift's first step, ignored after it)."""

    def __init__(self, plan_policy: Any) -> None:
        self.plan_policy = plan_policy

    def predict(self, obs: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        plan, _ = self.plan_policy.predict(obs, deterministic=deterministic)
        zeros = np.zeros((len(obs), 3), dtype=np.float32)
        return np.concatenate((zeros, np.asarray(plan, dtype=np.float32)), axis=1), state


class _Constant:
    def __init__(self, plan: np.ndarray) -> None:
        self.plan = plan

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        return self.plan[: len(obs)], None


class FixedPlans(PlanPolicy):
    """Zero correction and plan actions fixed per sub-env (rows of ``plan``, shape (N, number
    of plan actions))."""

    def __init__(self, plan: np.ndarray) -> None:
        plan = np.asarray(plan, dtype=np.float32)
        super().__init__(_Constant(plan[:, None] if plan.ndim == 1 else plan))
