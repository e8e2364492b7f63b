"""The validation a training run scores itself on: fixed scenarios no suite holds, and the
metrics evaluate.py reports, with the policy's place against the paper controller's front.

A run's checkpoints are chosen on this set alone, never on a test suite: its scenarios come from
a generator seed of their own and from validation seeds (``VALIDATION_SEED_BASE``) disjoint from
the training seeds (below it) and the evaluation seeds (at and above 1e9).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from agents.sb3_loading import training_policy
from ddct_gym import suites
from ddct_gym.env import WIDE, randomize_argument
from ddct_gym.metrics import front_work
from ddct_gym.rollout import rollout, summarize, summarize_groups
from ddct_gym.scenarios import REALISTIC, ScenarioDistribution

VALIDATION_SEED_BASE = 500_000_000  # disjoint from training seeds (< 5e8) and evaluation seeds (>= 1e9)
# env arguments that only shape which training scenarios are drawn: validation runs fixed scenarios without them
DISTRIBUTION_KEYS = ("shifts", "pedal_range", "power_off_share", "speed_spread", "replay_hard", "randomize")


def validation_scenarios(shifts: list[str], pedal_range: tuple[float, float], wide: bool = True
                         ) -> list[dict[str, Any]]:
    """The fixed validation set of a run on ``shifts`` within ``pedal_range``, from a generator
    seed of its own and with train.py's validation seeds, so that no checkpoint is ever chosen on
    a test suite. A run on the wide cars (``wide``) validates on shifts as cars meet them
    (``ddct_gym.scenarios.REALISTIC``, narrowed to the run's shifts and pedals); a run on the
    default cars on the ``robust`` suite's distribution (``suites.ROBUST_RANDOMIZATION``, pedal
    uniform), which it trains on."""
    released = pedal_range[0] == 0.0
    if wide:
        distribution = dataclasses.replace(REALISTIC, pedal_range=pedal_range,
                                           power_off_share=REALISTIC.power_off_share if released else 0.0)
    else:
        distribution = ScenarioDistribution(pedal_range=pedal_range, randomization=suites.ROBUST_RANDOMIZATION)
    return suites.drawn(distribution, suites.VALIDATION_GENERATOR_SEED, suites.VALIDATION_PER_SHIFT,
                        VALIDATION_SEED_BASE, shifts)


# A comfortable agent: what train.py reports the first time its validation meets it (every figure at least this).
COMFORT_FLOOR = {"success_rate": 0.99, "comfort_share": 0.95}


class Validation:
    """Runs the current policy on a fixed validation set (``validation_scenarios``) and logs
    evaluate.py's metrics, and ``below_front``: the share of friction work the policy saves
    against the paper controller's ``time_scale`` front on the same set, read at the policy's
    own mean peak jerk (as ``evaluate.py --front`` measures it against
    ``ddct_gym.suites.TARGET_BELOW_FRONT``). The set's scenarios are written out, car and all,
    so the env runs them without the run's randomization."""

    def __init__(self, env_kwargs: dict[str, Any], wrap: Any) -> None:
        wide = randomize_argument(env_kwargs["randomize"]) == WIDE
        self.scenarios = validation_scenarios(env_kwargs["shifts"], env_kwargs["pedal_range"], wide)
        self.env_kwargs = {k: v for k, v in env_kwargs.items() if k not in DISTRIBUTION_KEYS}
        self.wrap = wrap
        self._sweep: dict[float, Any] | None = None

    def sweep(self) -> dict[float, Any]:
        """The controller's rollouts here, by time_scale (``baselines.controller_sweep``)."""
        if self._sweep is None:
            from baselines import controller_sweep

            self._sweep = controller_sweep(self.scenarios, self.env_kwargs)
        return self._sweep

    def __call__(self, model: Any, vecnorm: Any) -> dict[str, float]:
        """The policy's metrics; ``below_front`` (against the jerk front), ``comfort_margin`` (its
        comfort share above the controller's best setting's) and ``groups_behind`` (the kinds of
        shift, by pedal band too, where the controller at time_scale 1.0 keeps more shifts within
        the comfort bound)."""
        policy = training_policy(model, vecnorm)
        result = rollout(policy, self.scenarios, self.env_kwargs, wrap=self.wrap)
        metrics = summarize(result)
        sweep = {x: summarize(r) for x, r in self.sweep().items()}
        at = front_work(metrics["peak_jerk_mean"], np.array([s["peak_jerk_mean"] for s in sweep.values()]),
                        np.array([s["friction_work_mean"] for s in sweep.values()]))
        controller = summarize_groups(self.sweep()[1.0])
        behind = sum(controller[g]["comfort_share"] > own["comfort_share"]
                     for g, own in summarize_groups(result).items())
        return {**metrics, "below_front": 1.0 - metrics["friction_work_mean"] / at,
                "comfort_margin": metrics["comfort_share"] - max(s["comfort_share"] for s in sweep.values()),
                "groups_behind": float(behind)}
