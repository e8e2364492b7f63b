"""The validation a DDCTLaunch-v0 run scores itself on: fixed launches no suite holds, and the
metrics evaluate.py reports for launches, with the policy's place against the launch
controller's ``time_scale`` front.

Its launches come from a generator seed of their own and from the validation seeds
(``agents.validation.VALIDATION_SEED_BASE``), so that no checkpoint is chosen on a test suite.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.sb3_loading import SB3Policy
from agents.validation import VALIDATION_SEED_BASE
from ddct_gym import suites
from ddct_gym.launch_rollout import launch_rollout, summarize_launches
from ddct_gym.metrics import front_work

VALIDATION_LAUNCHES = 40
LAUNCH_VALIDATION_GENERATOR_SEED = suites.VALIDATION_GENERATOR_SEED + 1
# env arguments that only shape which training launches are drawn
LAUNCH_DISTRIBUTION_KEYS = ("pedal_range", "randomize")


class LaunchValidation:
    """Runs the current policy on ``VALIDATION_LAUNCHES`` launches of DDCTLaunch-v0's default
    distribution (``suites.drawn_launches``) and logs the launch metrics and ``below_front``:
    the share of friction work the policy saves against the launch controller's front on the
    same launches, read at the policy's own mean peak jerk (as ``evaluate.py --front`` draws it)."""

    def __init__(self, env_kwargs: dict[str, Any]) -> None:
        self.scenarios = suites.drawn_launches(LAUNCH_VALIDATION_GENERATOR_SEED, VALIDATION_LAUNCHES,
                                               VALIDATION_SEED_BASE)
        self.env_kwargs = {k: v for k, v in env_kwargs.items() if k not in LAUNCH_DISTRIBUTION_KEYS}
        self._front: tuple[np.ndarray, np.ndarray] | None = None

    def front(self) -> tuple[np.ndarray, np.ndarray]:
        """The launch controller's (mean peak jerk, mean friction work) at each front setting."""
        if self._front is None:
            from baselines.launch_controller import LAUNCH_TIME_SCALES, LaunchController

            rows = [summarize_launches(launch_rollout(LaunchController(time_scale=x), self.scenarios))
                    for x in LAUNCH_TIME_SCALES]
            self._front = (np.array([r["peak_jerk_mean"] for r in rows]),
                           np.array([r["friction_work_mean"] for r in rows]))
        return self._front

    def __call__(self, model: Any, vecnorm: Any) -> dict[str, float]:
        obs_rms = vecnorm.obs_rms if vecnorm.norm_obs else None
        policy = SB3Policy(model, obs_rms, vecnorm.clip_obs, vecnorm.epsilon)
        metrics = summarize_launches(launch_rollout(policy, self.scenarios, self.env_kwargs))
        at = front_work(metrics["peak_jerk_mean"], *self.front())
        return {**metrics, "below_front": 1.0 - metrics["friction_work_mean"] / at}
