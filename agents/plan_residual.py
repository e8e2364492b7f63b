"""The plan layer of the ``plan+residual`` kind (and the base of the ``plan`` kind's bandit): a
policy chooses the paper controller's plan for each shift.

The paper controller trades jerk against friction work through its plan: ``time_scale`` (every
phase duration times it) and ``t_release`` (how long the off-going clutch of a power-on
downshift takes from its clamp to the plan, s). ``PlanSpace`` maps plan actions in [-1, 1] to
a plan: the tempo action to ``time_scale``, log-uniformly from ``tempo_range[0]`` (-1) to
``tempo_range[1]`` (+1), and, with ``release_max``, the release action to ``t_release``,
linearly from 0 (-1) to ``release_max`` s (+1).

``PlanVectorEnv`` runs the controller on the native vector env with the plan the agent's
action sets at each shift's first step:

- Observation: the env's 18 entries, the controller's action for the coming step (3), and the
  plan actions chosen for the current shift (zeros at its first step, before the choice), so
  that the value of a state can depend on them. At a shift's first step this is what a plan
  agent decides from.
- Action: the plan actions (``PlanSpace.n_actions``), read at a shift's first step and ignored
  after it; with a ``Correction`` (``agents/residual.py``), the three correction entries come
  first and move the controller's action at every step (the ``plan+residual`` kind).

``agents/plan.py`` poses the choice of the plan alone as a contextual bandit on this
layer, one step per shift. ``FixedPlans`` is a policy with a fixed plan per sub-env.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorWrapper
from gymnasium.vector.utils import batch_space

from agents.residual import N_CORRECTION, Correction, checked_actions


@dataclass(frozen=True)
class PlanSpace:
    """How plan actions in [-1, 1] map to the controller's plan (module docstring)."""

    tempo_range: tuple[float, float]
    """time_scale at tempo action -1 and +1 (log-uniform between)"""
    release_max: float | None = None
    """s, t_release at release action +1 (0 at -1, linear between); None: no release action"""

    def __post_init__(self) -> None:
        try:
            lo, hi = (float(x) for x in self.tempo_range)
        except (TypeError, ValueError):
            lo = hi = float("nan")
        if not (np.isfinite([lo, hi]).all() and 0 < lo < hi):
            raise ValueError(f"tempo_range must be (lo, hi) with 0 < lo < hi, got {self.tempo_range!r}")
        object.__setattr__(self, "tempo_range", (lo, hi))
        if self.release_max is not None:
            try:
                release_max = float(self.release_max)
            except (TypeError, ValueError):
                release_max = float("nan")
            if not (np.isfinite(release_max) and release_max > 0):
                raise ValueError(f"release_max must be > 0 s (or None: no release action), got {self.release_max!r}")
            object.__setattr__(self, "release_max", release_max)

    @property
    def n_actions(self) -> int:
        """Plan actions: the tempo, and the release when ``release_max`` is set."""
        return 1 + (self.release_max is not None)

    def time_scale(self, actions: np.ndarray) -> np.ndarray:
        """The ``time_scale`` of plan actions (N, n_actions) in [-1, 1]."""
        lo, hi = self.tempo_range
        return lo * (hi / lo) ** ((actions[:, 0] + 1.0) / 2.0)

    def release(self, actions: np.ndarray) -> np.ndarray | None:
        """The ``t_release`` (s) of plan actions, or None without a release action."""
        if self.release_max is None:
            return None
        return self.release_max * (actions[:, 1] + 1.0) / 2.0


class PlanVectorEnv(VectorWrapper):
    """The paper controller drives the env with the plan the action sets at each shift's first
    step (module docstring); observation: the env's 18 entries, the controller's action (3), the
    plan actions; action: [the correction (3), with ``correction``], the plan actions."""

    def __init__(self, env: gym.vector.VectorEnv, space: PlanSpace, correction: Correction | None = None,
                 controller: Any = None) -> None:
        super().__init__(env)
        if controller is None:
            from baselines import PaperController

            controller = PaperController()
        if not hasattr(controller, "replan"):
            raise ValueError("the plan layer needs a controller with replan() (PaperController)")
        self.space = space
        self.correction = correction
        self.controller = controller
        n, n_plan = env.num_envs, space.n_actions
        self.n_plan = n_plan
        self.n_correction = N_CORRECTION if correction is not None else 0
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (self.n_correction + n_plan,), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, n)
        extra = N_CORRECTION + n_plan
        low = np.concatenate((env.single_observation_space.low, -np.ones(extra, np.float32)))
        high = np.concatenate((env.single_observation_space.high, np.ones(extra, np.float32)))
        self.single_observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.metadata = env.metadata
        self.tempo = np.ones(n)  # the time_scale each sub-env's current shift runs at
        self.release = np.zeros(n)  # and its t_release (s), with a release action
        self._plan_action = np.zeros((n, n_plan), dtype=np.float32)
        self._fresh = np.ones(n, dtype=bool)  # sub-envs at the first step of a shift
        self._obs = np.zeros((n, env.single_observation_space.shape[0]), dtype=np.float32)
        self._action = np.zeros((n, N_CORRECTION), dtype=np.float32)  # the controller's, for the coming step
        self._state: Any = None
        self._held: np.ndarray | None = None  # sub-envs that apply _hold_action instead (hold())
        self._hold_action = np.zeros((n, N_CORRECTION), dtype=np.float32)

    @property
    def plan_actions(self) -> np.ndarray:
        """The plan actions each sub-env's current shift runs with (zeros before the choice)."""
        return self._plan_action.copy()

    def _augment(self, obs: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        self._obs, self._fresh = obs, episode_start
        self._action, self._state = self.controller.predict(obs, state=self._state, episode_start=episode_start)
        self._plan_action[episode_start] = 0.0
        return self._observation(obs, self._action, self._plan_action)

    @staticmethod
    def _observation(obs: np.ndarray, action: np.ndarray, plan: np.ndarray) -> np.ndarray:
        return np.concatenate((obs, action, plan), axis=-1).astype(np.float32)

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._state = None
        self._held = None
        return self._augment(obs, np.ones(self.num_envs, dtype=bool)), info

    def hold(self, mask: np.ndarray, action: np.ndarray) -> None:
        """From the next step until ``reset()``, the sub-envs in ``mask`` apply their rows of
        ``action`` (N, 3) instead of the controller's, and their new shifts are not replanned:
        for sub-envs whose episodes nobody reads, an action that keeps them from ending spares
        the env their autoresets."""
        self._held = np.asarray(mask, dtype=bool).copy()
        self._hold_action[self._held] = np.asarray(action, dtype=np.float32)[self._held]

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        width = self.n_correction + self.n_plan
        what = "plan+residual actions" if self.correction is not None else "plan actions"
        actions = checked_actions(actions, self.num_envs, width, what)
        self._set_plans(np.clip(actions[:, self.n_correction:].astype(np.float64), -1.0, 1.0))
        applied = self._action
        if self.correction is not None:
            applied = self.correction.apply(self._action, actions[:, :N_CORRECTION])
        if self._held is not None:
            applied = np.where(self._held[:, None], self._hold_action, applied)
        obs, reward, terminated, truncated, info = self.env.step(applied)
        ended = terminated | truncated
        if ended.any() and "final_obs" in info:
            # The last observation of an ended episode, with the controller's action and plan at it.
            final = info["final_obs"].copy()
            for i in np.flatnonzero(ended):
                final[i] = self._observation(final[i][None], self._action[i:i + 1], self._plan_action[i:i + 1])[0]
            info = {**info, "final_obs": final}
        return self._augment(obs, ended), reward, terminated, truncated, info

    def _set_plans(self, plan: np.ndarray) -> None:
        """Replan the shifts at their first step with the plan their actions ask for (not the
        held ones: a replan costs a controller step of the replanned rows, and their actions
        are not used)."""
        fresh = self._fresh if self._held is None else self._fresh & ~self._held
        if not fresh.any():
            self._fresh = np.zeros_like(fresh)
            return
        scale = self.space.time_scale(plan)
        self.tempo[fresh] = scale[fresh]
        release = self.space.release(plan)
        if release is not None:
            self.release[fresh] = release[fresh]
        self._plan_action[fresh] = plan[fresh]
        first = self.controller.replan(self._obs, fresh, scale, release)
        self._action[fresh] = first[fresh]
        self._fresh = np.zeros_like(fresh)


class FixedPlans:
    """A policy of ``PlanVectorEnv`` without correction: plan actions fixed per sub-env (rows of
    ``plan``, shape (N, number of plan actions); a 1-D ``plan`` is the tempo alone)."""

    def __init__(self, plan: np.ndarray) -> None:
        plan = np.asarray(plan, dtype=np.float32)
        self.plan = plan[:, None] if plan.ndim == 1 else plan

    def predict(self, obs: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        return self.plan[: len(obs)], state
