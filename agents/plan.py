"""The ``plan`` kind: a policy that chooses the paper controller's plan for each shift, nothing else.

Learned inside a 10 ms-step env (the ``plan+residual`` kind), the plan is one decision in a
shift of ~60 steps, and PPO learns it from an advantage that the other steps' exploration
blurs; in our runs it settles on plans far from the best ones (``python -m
analysis.plan_effect``). The plan alone is a contextual bandit, and ``PlanBanditVectorEnv``
poses it as one on the plan layer (``agents.plan_residual.PlanVectorEnv``): one step of it is
one whole shift.

- Observation: the plan layer's at the shift's first step (the env's 18 entries, the
  controller's first action, zeros for the plan not yet chosen).
- Action: the plan actions only (tempo, and release time when configured), in [-1, 1].
- Reward: the shift's undiscounted return in the wrapped env (its reward),
  with the controller driving.
- Every step terminates; ``final_info`` carries the shift's friction work, peak jerk,
  success and duration, so ``VecMonitor`` logs them per shift.

One bandit step runs its N shifts as one batch from their first 10 ms step until the last one
ends: every plan arrives at the step's start and every result is due at its return, so no shift
can start within a step, and a step costs its slowest shift's steps whatever the batch does. A
sub-env whose shift has ended cannot leave the native batch, so it holds its next (discarded)
shift at the env's ``initial_action``, unplanned, which keeps that shift from ending (no success
without the new clutch, no 2 s limit within one bandit step; one that stalls is held anew): each
shift costs the autoreset at its end (which starts the discarded one, on the nominal car, whose
matrices are cached) and the reset of its sub-env at the step's end, and no more.

Each shift is drawn from a seed of its own (``shift_seeds``): the first ones from ``reset``'s
seed (an int: ``seed + i``, as the native env; or a list), the later ones from a generator seeded
by it. A shift's scenario and result so depend on its seed and plan only, not on its batch or
on when the others ended, and it can be replayed alone: ``reset(seed=shift_seed)`` of a single
sub-env with that plan gives the same return and measurements. The options of ``reset`` apply
to its shifts only; later shifts are drawn from the env's distribution.

A trained plan model acts in ``PlanVectorEnv`` itself, step by step, which is how evaluate.py
runs it: its observation there at a shift's first step is the one it was trained on.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector.utils import batch_space

from agents.plan_residual import PlanSpace, PlanVectorEnv
from agents.residual import checked_actions

FINAL_KEYS = ("friction_work", "peak_jerk", "success", "shift_duration")


class PlanBanditVectorEnv(gym.vector.VectorEnv):
    """One step per shift: the action is the plan, the reward the shift's return."""

    def __init__(self, env: gym.vector.VectorEnv, space: PlanSpace, controller: Any = None,
                 max_shift_steps: int = 400) -> None:
        self.env = env
        self.plan_env = PlanVectorEnv(env, space, controller=controller)
        if not hasattr(env.unwrapped, "initial_action"):
            raise ValueError("the plan bandit needs a native env with initial_action() (DDCTShiftVectorEnv)")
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
        self._seed_source = np.random.default_rng()
        self.shift_seeds = np.zeros(self.num_envs, dtype=np.int64)
        """the seed each sub-env's coming shift was drawn from"""

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        n = self.num_envs
        if seed is None:
            seeds = self._seed_source.integers(2**63, size=n)
        elif isinstance(seed, (int, np.integer)):
            seeds = int(seed) + np.arange(n)
        else:
            seeds = np.asarray(seed, dtype=np.int64)
            if seeds.shape != (n,):
                raise ValueError(f"seed must be an int or a list of {n} seeds, got {len(seeds)}")
        self._seed_source = np.random.default_rng(seeds.tolist())
        return self._start(seeds, options)

    def _start(self, seeds: np.ndarray, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        self.shift_seeds = np.asarray(seeds, dtype=np.int64).copy()
        self._obs, info = self.plan_env.reset(seed=self.shift_seeds.tolist(), options=options)
        return self._obs, info

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        n = self.num_envs
        plan = checked_actions(actions, n, self.n_plan, "plan actions")
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        total, final = self._run_shifts(np.clip(plan, -1.0, 1.0))
        final_obs = np.empty(n, dtype=object)
        for i in range(n):
            final_obs[i] = self._obs[i]
        obs, info = self._start(self._seed_source.integers(2**63, size=n))
        every = np.ones(n, dtype=bool)
        final_info: dict[str, Any] = {**final, **{f"_{k}": every for k in FINAL_KEYS}}
        final_info["success"] = final_info["success"].astype(bool)
        info = {**info, "final_obs": final_obs, "_final_obs": every, "final_info": final_info, "_final_info": every}
        return obs, total, every.copy(), np.zeros(n, dtype=bool), info

    def _run_shifts(self, plan: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Each sub-env's shift under its plan, to its end: the return and the ``FINAL_KEYS``."""
        # Every autoreset within the step starts a discarded shift: the nominal car makes it
        # cheap (its matrices are cached), and the wanted shifts are reset from their seeds.
        n, native = self.num_envs, self.env.unwrapped
        randomization = native.distribution.randomization
        native.set_distribution(randomize=False)
        total, done = np.zeros(n), np.zeros(n, dtype=bool)
        final = {k: np.zeros(n) for k in FINAL_KEYS}
        hold = np.zeros((n, 3), dtype=np.float32)
        try:
            for _ in range(self.max_shift_steps):
                _, reward, terminated, truncated, info = self.plan_env.step(plan)
                total += np.where(done, 0.0, reward)
                ended = terminated | truncated
                if not ended.any():
                    continue
                first_end = ended & ~done
                for k in FINAL_KEYS:
                    final[k][first_end] = np.asarray(info["final_info"][k], dtype=float)[first_end]
                done |= ended
                if done.all():
                    return total, final
                # ended sub-envs (or a discarded shift that ended after all) now hold their next shift
                hold[ended] = native.initial_action()[ended]
                self.plan_env.hold(done, hold)
        finally:
            native.set_distribution(randomize=randomization or False)
        raise RuntimeError(f"{int((~done).sum())} shifts did not end within {self.max_shift_steps} steps")

    def close(self, **kwargs: Any) -> None:
        self.plan_env.close(**kwargs)
