"""A curriculum over scenario difficulty and over what the reward asks, for learning from scratch.

A policy that starts from random weights first has to find out how a shift is done at all:
hand the torque over, synchronize, lock, give the throttle back. Comfort is a second lesson.
``SCRATCH`` goes from easy shifts to the full randomized distribution, and only then turns the
comfort terms of the reward up:

| stage | scenarios | reward |
|---|---|---|
| ``light`` | nominal car, pedal 0-0.3 | the preset's learning weights |
| ``nominal`` | nominal car, pedal 0-1 | the same |
| ``randomized`` | the run's randomization (``Randomization()``; ``.wide()`` with ``--randomization wide``) | the same |
| ``comfort`` | as ``randomized`` | the preset's comfort weights |

``RANDOMIZED_THEN_COMFORT`` keeps only the last two: the registered task's randomized cars from
the start (on them a plain PPO learns to shift within a million steps), then comfort.
``RANDOMIZED_THEN_RAMPED_COMFORT`` is the same with the comfort weights ramped in: from the stage's
start they move linearly from the learning weights to the comfort weights over ``ramp_steps`` env
steps (1 M), every field of ``RewardWeights`` alike (``ramped_weights``). An off-policy learner
(SAC) replays old transitions with the rewards they were stored with; a switch turns its whole
buffer stale at once, a ramp only a little at a time.

A stage's pedal range is limited to the run's (``train.py --pedal-min/--pedal-max``): the
curriculum narrows the scenarios a run asks for and never widens them, and a run whose range
leaves a stage no pedal is refused (``stage_pedal_range``).

A stage ends once the success rate over the last ``window`` shifts that started in it reaches
``threshold``. The last stage never ends. ``CurriculumCallback`` drives it inside SB3's
``learn``; it reads each ended shift's ``success`` from the step infos and changes the vector
env through ``set_distribution`` and ``set_reward_weights``.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from ddct_gym.env import RewardWeights


@dataclass(frozen=True)
class Stage:
    """One step of a curriculum: the scenarios to draw and which reward weights to use."""

    name: str
    pedal_range: tuple[float, float]
    randomize: bool
    comfort: bool = False  # use the comfort weights instead of the learning weights
    threshold: float = 0.9  # success rate over the window that ends the stage
    ramp_steps: int = 0  # env steps over which a comfort stage's weights move from the learning ones (0: at once)


SCRATCH: tuple[Stage, ...] = (
    Stage("light", (0.0, 0.3), False),
    Stage("nominal", (0.0, 1.0), False),
    Stage("randomized", (0.0, 1.0), True, threshold=0.95),
    Stage("comfort", (0.0, 1.0), True, comfort=True),
)
RANDOMIZED_THEN_COMFORT: tuple[Stage, ...] = (
    Stage("randomized", (0.0, 1.0), True, threshold=0.95),
    Stage("comfort", (0.0, 1.0), True, comfort=True),
)
RANDOMIZED_THEN_RAMPED_COMFORT: tuple[Stage, ...] = (
    Stage("randomized", (0.0, 1.0), True, threshold=0.95),
    Stage("comfort", (0.0, 1.0), True, comfort=True, ramp_steps=1_000_000),
)
CURRICULA: dict[str, tuple[Stage, ...]] = {"scratch": SCRATCH, "randomized_then_comfort": RANDOMIZED_THEN_COMFORT,
                                           "randomized_then_ramped_comfort": RANDOMIZED_THEN_RAMPED_COMFORT}


class Schedule:
    """Which stage a run is in, from the successes of the shifts it ended (no SB3 needed)."""

    def __init__(self, stages: tuple[Stage, ...], window: int = 1000) -> None:
        if not stages:
            raise ValueError("a curriculum needs at least one stage")
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window!r}")
        self.stages, self.window = stages, int(window)
        self.index = 0
        self._results: deque[bool] = deque(maxlen=self.window)

    @property
    def stage(self) -> Stage:
        return self.stages[self.index]

    @property
    def success_rate(self) -> float:
        return float(np.mean(self._results)) if self._results else 0.0

    def record(self, successes: np.ndarray) -> bool:
        """Count ended shifts (bools); True when this moved the run to the next stage."""
        self._results.extend(bool(s) for s in np.asarray(successes).reshape(-1))
        last = self.index == len(self.stages) - 1
        if last or len(self._results) < self.window or self.success_rate < self.stage.threshold:
            return False
        self.index += 1
        self._results.clear()
        return True


def stage_pedal_range(stage: Stage, run_range: tuple[float, float] = (0.0, 1.0)) -> tuple[float, float]:
    """The pedals ``stage`` draws in a run limited to ``run_range``: the overlap of the two, or a
    ``ValueError`` when they do not overlap."""
    lo, hi = max(stage.pedal_range[0], run_range[0]), min(stage.pedal_range[1], run_range[1])
    if lo > hi:
        raise ValueError(f"the pedal range {run_range[0]:g}-{run_range[1]:g} leaves curriculum stage {stage.name!r} "
                         f"(pedal {stage.pedal_range[0]:g}-{stage.pedal_range[1]:g}) no pedal")
    return lo, hi


def ramped_weights(learning: RewardWeights, comfort: RewardWeights, share: float) -> RewardWeights:
    """The weights ``share`` (clipped to [0, 1]) of the way from ``learning`` to ``comfort``, field by field."""
    share = min(max(float(share), 0.0), 1.0)
    return RewardWeights(**{f.name: (1.0 - share) * getattr(learning, f.name) + share * getattr(comfort, f.name)
                            for f in dataclasses.fields(RewardWeights)})


def _call(env: Any) -> Any:
    return env.env_method if hasattr(env, "env_method") else (lambda name, *a: getattr(env, name)(*a))


def apply(env: Any, stage: Stage, learning: RewardWeights, comfort: RewardWeights,
          randomization: Any = True, pedal_range: tuple[float, float] = (0.0, 1.0)) -> None:
    """Set a vector env (or SB3 VecEnv around one, through ``env_method``) to ``stage`` within the
    run's ``pedal_range``; a randomized stage draws from ``randomization`` (any ``randomize``
    argument of the env: True for ``Randomization()``, ``"wide"`` for ``Randomization.wide()``).
    A ramped comfort stage starts at the learning weights (``Ramp`` moves them on)."""
    call = _call(env)
    call("set_distribution", None, stage_pedal_range(stage, pedal_range),
         randomization if stage.randomize else False)
    call("set_reward_weights", comfort if stage.comfort and not stage.ramp_steps else learning)


class Ramp:
    """A ramped comfort stage's weights as its steps go by, set on the env each ``every`` env steps."""

    def __init__(self, learning: RewardWeights, comfort: RewardWeights, ramp_steps: int, start_step: int,
                 every: int = 10_000) -> None:
        if ramp_steps < 1:
            raise ValueError(f"ramp_steps must be >= 1, got {ramp_steps!r}")
        self.learning, self.comfort, self.ramp_steps = learning, comfort, int(ramp_steps)
        self.start_step, self.every = int(start_step), int(every)
        self.share = 0.0
        self._set_at: int | None = None

    def update(self, env: Any, step: int) -> bool:
        """Set the weights for env step ``step`` if ``every`` steps passed since the last setting or
        the ramp just ended; True when it set them."""
        share = min(max((step - self.start_step) / self.ramp_steps, 0.0), 1.0)
        due = self._set_at is None or step - self._set_at >= self.every or (share == 1.0 and self.share < 1.0)
        if not due or (self._set_at is not None and share == self.share):
            return False
        _call(env)("set_reward_weights", ramped_weights(self.learning, self.comfort, share))
        self.share, self._set_at = share, step
        return True


def make_callback(stages: tuple[Stage, ...], learning: RewardWeights, comfort: RewardWeights,
                  window: int = 1000, randomization: Any = True,
                  pedal_range: tuple[float, float] = (0.0, 1.0)) -> Any:
    """An SB3 callback that runs the curriculum and logs ``curriculum/stage`` and its success rate;
    its randomized stages draw from ``randomization``, every stage within ``pedal_range`` (see
    ``apply``)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class CurriculumCallback(BaseCallback):
        def __init__(self) -> None:
            super().__init__(verbose=1)
            self.schedule = Schedule(stages, window)
            self.ramp: Ramp | None = None
            # the env step at which the current stage began (a resumed run sets it, so its ramp goes on)
            self.stage_started_at: int | None = None

        def _enter(self) -> None:
            stage = self.schedule.stage
            if self.stage_started_at is None:
                self.stage_started_at = int(self.num_timesteps)
            apply(self.training_env, stage, learning, comfort, randomization, pedal_range)
            self.ramp = (Ramp(learning, comfort, stage.ramp_steps, self.stage_started_at)
                         if stage.comfort and stage.ramp_steps else None)

        def _on_training_start(self) -> None:
            self._enter()

        def _on_step(self) -> bool:
            ended = [info["success"] for info, done in zip(self.locals["infos"], self.locals["dones"], strict=True)
                     if done and "success" in info]
            if ended and self.schedule.record(np.array(ended)):
                self.stage_started_at = None
                self._enter()
                if self.verbose:
                    print(f"curriculum: stage {self.schedule.stage.name} at {self.num_timesteps} steps")
            if self.ramp is not None:
                self.ramp.update(self.training_env, self.num_timesteps)
                self.logger.record("curriculum/comfort_share_of_weights", self.ramp.share)
            self.logger.record("curriculum/stage", self.schedule.index)
            self.logger.record("curriculum/success_rate", self.schedule.success_rate)
            return True

    return CurriculumCallback()
