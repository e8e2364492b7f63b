"""DDCTLaunch-v0: a launch from standstill of a dry dual-clutch transmission as a Gymnasium task.

## Description

The car of DDCTShift-v0 stands still, its engine idling at 800 rpm (``IDLE_RPM``) with the
throttle that holds idle, first gear preselected on CL1, second on CL2, both clutches open,
the brake just released. At t = 0 the driver presses the pedal. The agent moves both clutch
forces and the throttle every 10 ms to bring the engine up, slip CL1 until the car's speed
carries the engine, lock it, keep CL2 open and give the throttle back to the driver: smoothly
(low jerk), with little friction work and without cooking the facings. Nothing holds the car
on a grade but CL1: it rolls back from the first step until CL1 carries the grade's torque.
This is the most thermally demanding manoeuvre of a dry clutch: the thermal network is on by
default (``thermal=True``), and the friction fades above the onset (``ddct_gym.friction``).

## Action Space

As DDCTShift-v0's (``Box(-1, 1, (3,))``, ``action_mode`` ``"absolute"``, ``"delta"`` or
``"shift"``). In the shift frame the launch is a shift from CL2 (off-going: held open) to CL1
(oncoming): the same policy shape serves both tasks.

## Observation Space

DDCTShift-v0's observation with the thermal network's two temperature estimates at its end
(20 entries; 23 in the shift frame; 18 or 21 with ``thermal=False``). A launch has no old
gear: ``ratio_old`` is 0 and ``direction`` +1. ``time`` saturates at its 2 s bound (a
controller counts its own steps beyond it).

## Rewards

DDCTShift-v0's terms with ``LAUNCH_REWARD``: its jerk, friction work, time and comfort
weights, and the temperature term on (0.05 per C of the launch's peak interface temperature
above 250 C, at most 100 C; without the thermal network, DDCTShift-v0's defaults).
``reward_weights`` replaces them.

## Episode End

Success once CL1 is locked, the CL2 force is below 1 % of ``clutch_force_max`` and the throttle
within 0.02 of the pedal, all held for 200 ms. Failure on engine stall (< 250 rpm), over-rev,
or at 5.0 s (``LAUNCH_LIMIT``) without success. The env refuses what DDCTShift-v0 refuses
(``step`` before ``reset``, after the end, NaN or ill-shaped actions, bad arguments and options).

## Info

DDCTShift-v0's info (``shift`` is ``"launch"``), the thermal keys ``temp_cl1``, ``temp_cl2``,
``heat_stored``, ``heat_lost`` and the coefficients ``mu_cl1``, ``mu_cl2``.

## Arguments

``gymnasium.make("DDCTLaunch-v0", ...)`` / ``gymnasium.make_vec("DDCTLaunch-v0", num_envs=N, ...)``:
DDCTShift-v0's ``params``, ``action_mode``, ``reward_weights``, ``obs_noise``, ``obs_delay``,
``actuators``, ``substeps``, ``thermal``, ``render_mode`` (and ``max_episode_steps``,
``replay_hard`` for the vector env), and the launch distribution:

- ``pedal_range`` (default 0.1..1) and ``grade_percent_range`` (default 0..20 %): the pedal is
  drawn from the larger of its low end and the grade's least pedal
  (``launch_scenarios.least_pedal``: a pedal that climbs the grade once CL1 is locked);
- ``randomize``: as DDCTShift-v0's, with the grade factor off (the launch draws its own);
  True is ``LAUNCH_RANDOMIZATION``;
- ``clutch_temperature_range``: each clutch's start temperature uniform in it (C).

``reset(seed=..., options={...})`` takes ``pedal``, ``grade`` (rad), ``params``, ``actuators``,
``obs_noise``, ``clutch_temperature`` and ``thermal_nodes`` (all six node temperatures, C: a
launch that continues another's heat); the vector env takes ``options={"scenarios": [...]}``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

from ddct_gym.env import (
    _I,
    CONTROL_DT,
    DDCTShiftEnv,
    DDCTShiftVectorEnv,
    EpisodeStart,
    RewardWeights,
    ShiftCore,
    randomize_argument,
    thermal_argument,
)
from ddct_gym.launch_scenarios import IDLE_RPM, LAUNCH_RANDOMIZATION, LaunchDistribution, LaunchScenario
from ddct_gym.scenarios import WIDE, Randomization
from ddct_gym.thermal import ThermalParams

LAUNCH_LIMIT = 5.0  # s
LAUNCH_REWARD = RewardWeights(temperature=0.05)
# (odd gear, even gear, off-going clutch, oncoming clutch): first gear on CL1, second preselected
_LAUNCH_GEARS = (1, 2, 2, 1)


def launch_randomization(value: Any) -> Randomization | None:
    """The ``randomize`` argument of a launch: as DDCTShift-v0's, the grade factor always off."""
    if value is True or (isinstance(value, str) and value == "default"):
        return LAUNCH_RANDOMIZATION
    rnd = randomize_argument(value)
    if rnd is WIDE:
        return dataclasses.replace(WIDE, grade=None)
    return rnd


class LaunchCore(ShiftCore):
    """``ShiftCore`` with launches for episodes: the start at standstill and the launch
    distribution; the step, observation, reward and info are the shift's."""

    episode_limit: ClassVar[float] = LAUNCH_LIMIT
    step_limit: ClassVar[int] = round(LAUNCH_LIMIT / CONTROL_DT)

    def __init__(self, num_envs: int, pedal_range: tuple[float, float] = (0.1, 1.0),
                 grade_percent_range: tuple[float, float] = (0.0, 20.0), randomize: Any = False,
                 clutch_temperature_range: tuple[float, float] | None = None,
                 reward_weights: RewardWeights | Mapping[str, Any] | None = None,
                 thermal: bool | ThermalParams | Mapping[str, Any] | None = True, **kwargs: Any) -> None:
        for name in ("shifts", "power_off_share", "speed_spread"):
            if name in kwargs:
                raise ValueError(f"{name} is an argument of DDCTShift-v0; a launch has none")
        rnd = launch_randomization(randomize)
        if reward_weights is None:  # the temperature term needs the thermal network
            reward_weights = LAUNCH_REWARD if thermal_argument(thermal) is not None else RewardWeights()
        super().__init__(num_envs, reward_weights=reward_weights, thermal=thermal, **kwargs)
        self.distribution = LaunchDistribution(pedal_range, grade_percent_range, rnd, clutch_temperature_range)

    def reset(self, idx: np.ndarray, rngs: Sequence[np.random.Generator],
              options: Sequence[Mapping[str, Any] | None], given: Sequence[Any] | None = None) -> None:
        scen = [self.distribution.draw(rngs[k], self.params, options[k]) if given is None or given[k] is None
                else given[k] for k in range(len(idx))]
        self._begin(idx, scen, self._start(idx, scen), rngs)

    def _start(self, idx: np.ndarray, scen: Sequence[LaunchScenario]) -> EpisodeStart:
        """Start the driveline of ``idx`` at standstill, the engine idling."""
        rows = self._episode_rows(scen, [_LAUNCH_GEARS] * len(scen))
        nodes_c, fade = self._begin_heat(idx, scen)
        init = self.driveline.reset_standstill(1, 2, IDLE_RPM, params=[s.params for s in scen], index=idx,
                                               friction_scale=fade)
        return EpisodeStart(rows, init, nodes_c, ["launch"] * len(scen), [0] * len(scen))

    def _set_ratios(self, idx: np.ndarray) -> None:
        """A launch has no old gear: ``ratio_old`` 0, ``ratio_new`` first gear's, ``direction`` +1."""
        self._info[idx, _I["ratio_old"]] = 0.0
        self._info[idx, _I["ratio_new"]] = self.driveline.ratios[idx, 0]
        self._info[idx, _I["direction"]] = 1.0

    def set_distribution(self, *args: Any, **kwargs: Any) -> None:
        raise ValueError("DDCTLaunch-v0 has no set_distribution: make a new env with other launch arguments")


class DDCTLaunchEnv(DDCTShiftEnv):
    """Single DDCTLaunch-v0 environment (the batch of one of ``LaunchCore``); see the module docstring."""

    core_class: ClassVar[type] = LaunchCore


class DDCTLaunchVectorEnv(DDCTShiftVectorEnv):
    """Native batched DDCTLaunch-v0 (autoreset ``SAME_STEP``, as DDCTShift-v0's).

    ``final_nodes`` (N, 6) holds the thermal node temperatures (C) each sub-env's last ended
    episode left, read before its autoreset: where the next launch of an abuse test starts
    (``ddct_gym.launch_rollout``)."""

    core_class: ClassVar[type] = LaunchCore

    def __init__(self, num_envs: int = 1, **kwargs: Any) -> None:
        super().__init__(num_envs, **kwargs)
        self.final_nodes = np.full((self.num_envs, 6), np.nan)

    def _autoreset(self, idx: np.ndarray, given: Any) -> None:
        if self.core.thermal is not None:
            self.final_nodes[idx] = self.core.thermal.temps[idx]
        super()._autoreset(idx, given)

    def set_distribution(self, *args: Any, **kwargs: Any) -> None:
        self.core.set_distribution(*args, **kwargs)
