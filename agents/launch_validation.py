"""The validation a DDCTLaunch-v0 run scores itself on: fixed launches no suite holds, and the
metrics evaluate.py reports for launches, with the policy's place against the launch
controller's ``time_scale`` front.

Its launches come from a generator seed of their own and from the validation seeds
(``agents.validation.VALIDATION_SEED_BASE``), so that no checkpoint is chosen on a test suite:
``VALIDATION_LAUNCHES`` of the default distribution, and ``EDGE_LAUNCHES`` at its two ends, which
a uniform draw of 40 rarely reaches: light launches (pedal 0.1-0.3) on grades below 3 %, and
grades of 17-20 % within 0.03 of their least pedal, the hardest to climb; and
``RANDOMIZED_LAUNCHES`` of the default distribution on randomized cars from drawn start
temperatures, as the ``launch_randomized`` held-out suites draw them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agents.sb3_loading import training_policy
from agents.validation import VALIDATION_SEED_BASE
from ddct_gym import suites
from ddct_gym.launch_rollout import launch_rollout, summarize_launches
from ddct_gym.launch_scenarios import LAUNCH_RANDOMIZATION, least_pedal
from ddct_gym.metrics import front_work

VALIDATION_LAUNCHES = 40
EDGE_LAUNCHES = 20  # half light and gentle, half steep at the least pedal
LAUNCH_VALIDATION_GENERATOR_SEED = suites.VALIDATION_GENERATOR_SEED + 1
EDGE_GENERATOR_SEED = 77
EDGE_SEED_OFFSET = 5000  # edge launches' scenario seeds: VALIDATION_SEED_BASE + this + i
RANDOMIZED_LAUNCHES = 120  # a failure rate of 2-3 % shows in it; 40 draws often miss it
RANDOMIZED_GENERATOR_SEED = LAUNCH_VALIDATION_GENERATOR_SEED + 1
RANDOMIZED_SEED_OFFSET = 6000  # randomized launches' scenario seeds: VALIDATION_SEED_BASE + this + i
# the validation's parts, in the order of its scenarios: (name, number of launches)
PARTS = (("default", VALIDATION_LAUNCHES), ("edges", EDGE_LAUNCHES), ("randomized", RANDOMIZED_LAUNCHES))
# env arguments that only shape which training launches are drawn
LAUNCH_DISTRIBUTION_KEYS = ("pedal_range", "randomize", "clutch_temperature_range")


def edge_launches() -> list[dict[str, Any]]:
    """The ``EDGE_LAUNCHES`` validation launches at the default distribution's two ends (grades
    in rad, as the suites write them)."""
    rng, base, out = np.random.default_rng(EDGE_GENERATOR_SEED), VALIDATION_SEED_BASE + EDGE_SEED_OFFSET, []
    for _ in range(EDGE_LAUNCHES // 2):
        grade = math.atan(rng.uniform(0.0, 0.03))
        out.append({"pedal": round(max(least_pedal(grade), rng.uniform(0.1, 0.3)), 6), "grade": round(grade, 6)})
    for _ in range(EDGE_LAUNCHES - EDGE_LAUNCHES // 2):
        grade = math.atan(rng.uniform(0.17, 0.20))
        out.append({"pedal": round(min(1.0, least_pedal(grade) + rng.uniform(0.0, 0.03)), 6), "grade": round(grade, 6)})
    return [{**launch, "seed": base + i} for i, launch in enumerate(out)]


def randomized_launches() -> list[dict[str, Any]]:
    """The ``RANDOMIZED_LAUNCHES`` validation launches on randomized cars from drawn start temperatures."""
    return suites.drawn_launches(RANDOMIZED_GENERATOR_SEED, RANDOMIZED_LAUNCHES,
                                 VALIDATION_SEED_BASE + RANDOMIZED_SEED_OFFSET, LAUNCH_RANDOMIZATION,
                                 suites.LAUNCH_RANDOMIZED_TEMPERATURE_C)


class LaunchValidation:
    """Runs the current policy on ``VALIDATION_LAUNCHES`` launches of DDCTLaunch-v0's default
    distribution (``suites.drawn_launches``), the ``edge_launches`` and the
    ``randomized_launches``, and logs the launch metrics and ``below_front``:
    the share of friction work the policy saves against the launch controller's front on the
    same launches, read at the policy's own mean peak jerk (as ``evaluate.py --front`` draws it)."""

    def __init__(self, env_kwargs: dict[str, Any]) -> None:
        self.scenarios = suites.drawn_launches(LAUNCH_VALIDATION_GENERATOR_SEED, VALIDATION_LAUNCHES,
                                               VALIDATION_SEED_BASE) + edge_launches() + randomized_launches()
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
        policy = training_policy(model, vecnorm)
        metrics = summarize_launches(launch_rollout(policy, self.scenarios, self.env_kwargs))
        at = front_work(metrics["peak_jerk_mean"], *self.front())
        return {**metrics, "below_front": 1.0 - metrics["friction_work_mean"] / at}
