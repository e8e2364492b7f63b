"""DDCTDrive-v0: a whole drive cycle of a dry dual-clutch transmission car as a Gymnasium task.

## Description

The car of DDCTShift-v0 drives a speed trace (``ddct_gym.cycles``: WLTC class 3b and 3a,
NEDC, FTP-75) under a driver (``ddct_gym.driver``: road-load feedforward plus a PI on the speed
error, braking below the trace) and a shift schedule (``ddct_gym.shift_schedule``: an up/down
map over speed and pedal with hysteresis). The agent acts every 10 ms, but only inside the
windows where the transmission works: each shift the schedule asks for (DDCTShift-v0's episode,
started from the car's speed, pedal and clutch heat) and each launch from standstill
(DDCTLaunch-v0's). Between windows the env drives the car itself with the clutch locked, or
open while it brakes to a stop and stands (``ddct_gym.cruise``), without asking the agent. An
episode is the cycle, or a segment of it. The clutch heat carries through: each window starts
from the thermal state the last one and the cruise left, truth and control-unit estimate alike.

## Action Space

DDCTShift-v0's ``action_mode="shift"``: ``Box(-1, 1, (3,), float32)``, (off-going force rate,
oncoming force rate, throttle intervention). In a launch window the off-going clutch is CL2
(held open) and the oncoming CL1, as in DDCTLaunch-v0's shift frame.

## Observation Space

``Box(LOW, HIGH, (27,), float32)``: the shift-frame observation of DDCTShift-v0 with the
thermal estimates (23 entries, ``ddct_gym.observation.SHIFT_THERMAL_NAMES``: in a launch window
``ratio_old`` is 0 and ``direction`` +1), then the cycle context:

| index | name | meaning | scale |
|---|---|---|---|
| 23 | window | +1 shift window, -1 launch window | 1 |
| 24 | progress | cycle time over the cycle's duration | 1 |
| 25 | v_trace | the trace's speed now | 40 m/s |
| 26 | v_trace_ahead | the trace's speed 3 s ahead | 40 m/s |

The first 21 entries are DDCTShift-v0's registered observation, so that a DDCTShift-v0 policy
acts on ``obs[..., :21]`` (``ddct_gym.drive_policy.WindowPolicies``).

## Rewards

Inside each window the window's reward (DDCTShift-v0's terms with ``reward_weights``, the same
for shifts and launches), summed over the windows, plus the optional cycle term
``peak_temperature`` (per C): the rise of the cycle's peak interface temperature above
``RewardWeights.temperature_threshold_c`` (capped at ``temperature_cap_c`` above it), charged as
it rises, so that over the cycle it sums to the weight times the capped excess of the cycle's
peak. The cruise pays nothing.

## Episode End

Termination when the cycle's time runs out (the last window's step, or the cruise after it,
reaches the end of the trace). A failed window (stall, over-rev or its time limit) does not end
the cycle: the control unit's fallback completes the shift (the car cruises on in the new gear
where its engine speed allows, else the old one) or, after a failed launch, opens the clutches
and the driver starts again; the failure is counted and paid in the window's reward.
``max_episode_steps`` on the vector env truncates as usual.

## Info

The window's info (DDCTShift-v0's keys with the thermal ones, ``shift`` the window's shift name
or ``"launch"``) and the cycle's accounts so far (``DriveCore.cycle_info``): ``cycle_time`` (s),
``window``, ``shifts``, ``launches``, ``shifts_ok``, ``launches_ok``, ``comfort_ok`` (completed
windows with a peak jerk within 10 m/s^3), ``peak_jerk_max``, ``cycle_friction_work``,
``cycle_heat_stored``, ``cycle_heat_lost`` (J: ``cycle_friction_work = cycle_heat_stored +
cycle_heat_lost`` to rounding), ``peak_clutch_temp`` (C, the truth), ``hot_mode_s`` (time with
either interface above 250 C), ``trace_rmse_kmh`` (the time-weighted RMS of the car's speed
minus the trace's) and ``cycle_ended``.

## Arguments

``gymnasium.make("DDCTDrive-v0", ...)`` / ``gymnasium.make_vec("DDCTDrive-v0", num_envs=N, ...)``:

- ``cycle``: a name of ``ddct_gym.cycles.CYCLES`` (default ``"wltc_3b"``) or a ``DriveCycle``;
  ``start_s``, ``duration_s``: the segment (default: the whole cycle).
- ``params``, ``randomize``: the nominal car and its randomization (as DDCTShift-v0's; the
  grade stays the cycle's, 0, unless a reset gives one), drawn once per episode.
- ``driver``, ``schedule``: a ``DriverParams`` / ``ShiftSchedule`` or a dict of its fields.
- ``thermal``: the clutch thermal network (True, a ``ThermalParams`` or a dict; a drive needs
  it); ``clutch_temperature``: every node's start, C (one number or a (CL1, CL2) pair; default
  ``ThermalParams.start_c``).
- ``reward_weights``, ``peak_temperature``: the windows' weights and the cycle term (0, off).
- ``cruise_dt``, ``cruise_dt_max``: the cruise's step near a schedule line or a stop and elsewhere
  (s, default 0.1 and 0.5); ``substeps``, ``obs_noise``: the windows'.
- ``shield``: the safety shield in every window (``ddct_gym.shield``; as DDCTShift-v0's, off by
  default): the info then holds the window's ``shield_*`` keys, ``shield_interventions``
  counting the steps it changed in the window so far.
- ``record``: keep each sub-env's ``CycleRecord`` (1 Hz speed, gear, clutch temperatures and
  its windows) in ``core.records``, for figures.

``reset(seed=..., options={...})`` takes ``params`` (overrides of the car), ``grade`` (rad) and
``clutch_temperature``; the vector env also ``options={"scenarios": [one dict per sub-env]}``
and a list of seeds; sub-env i is seeded with ``seed + i`` and equals a single env seeded so.
A segment without any window is refused at reset (``ValueError``). ``step`` before ``reset``,
after the cycle's end (single env), with NaN or an ill-shaped action raises, as DDCTShift-v0's.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ddct_gym import observation as ob
from ddct_gym.drive import PREVIEW_S, DriveCore
from ddct_gym.env import (
    ACTION_SPACE,
    ResetNeededError,
    _integer,
    _seed_list,
    final_step,
    per_env_options,
    single_action,
)

CONTEXT_NAMES = ("window", "progress", "v_trace", "v_trace_ahead")
LOW = np.concatenate((ob.SHIFT_THERMAL_LOW, np.array([-1.0, 0.0, 0.0, 0.0], dtype=np.float32)))
HIGH = np.concatenate((ob.SHIFT_THERMAL_HIGH, np.array([1.0, 1.0, 1.5, 1.5], dtype=np.float32)))
OBSERVATION_SPACE = gym.spaces.Box(LOW, HIGH, (LOW.size,), np.float32)
assert PREVIEW_S == 3.0  # the docstring's table


def _info_row(core: DriveCore, i: int, window_ended: bool) -> dict[str, Any]:
    info = core.windows.info_row(i, window_ended)
    info.update({k: v[i].item() for k, v in core.cycle_info().items()})
    return info


class DDCTDriveEnv(gym.Env):
    """Single DDCTDrive-v0 environment (the batch of one of ``DriveCore``); see the module docstring."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, **kwargs: Any) -> None:
        self.core = DriveCore(1, **kwargs)
        self.observation_space = OBSERVATION_SPACE
        self.action_space = ACTION_SPACE
        self._index = np.zeros(1, dtype=np.int64)
        self._ended = True

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._ended = True
        self.core.reset(self._index, [self.np_random], [options])
        self._ended = False
        return self.core.observation()[0], _info_row(self.core, 0, False)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._ended:
            raise ResetNeededError("no cycle to drive (never reset, a failed reset, or the cycle has ended): call "
                                   "reset() before step()")
        a = single_action(action)
        window_steps = self.core.windows.driveline.steps[0]
        obs, reward, terminated = self.core.step(a[None])
        done = self._ended = bool(terminated[0])
        window_ended = done or self.core.windows.driveline.steps[0] <= window_steps
        return obs[0], float(reward[0]), done, False, _info_row(self.core, 0, window_ended)


class DDCTDriveVectorEnv(VectorEnv):
    """Native batched DDCTDrive-v0: N cars on one ``DriveCore``, each on its own cycle clock.

    Autoreset ``SAME_STEP``, as DDCTShift-v0's: a sub-env whose cycle ends starts its next cycle
    (a new car from its generator) within the same ``step``; its last observation and info are
    in ``info["final_obs"]`` / ``info["final_info"]``."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, **kwargs: Any) -> None:
        self.num_envs = _integer(num_envs, "num_envs", 1)
        if max_episode_steps is not None:
            max_episode_steps = _integer(max_episode_steps, "max_episode_steps (or None)", 1)
        self.max_episode_steps = max_episode_steps
        self.core = DriveCore(self.num_envs, **kwargs)
        self.single_observation_space = OBSERVATION_SPACE
        self.single_action_space = ACTION_SPACE
        self.observation_space = batch_space(OBSERVATION_SPACE, self.num_envs)
        self.action_space = batch_space(ACTION_SPACE, self.num_envs)
        self.rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        self._all = np.arange(self.num_envs)
        self._options: list[Mapping[str, Any] | None] = [None] * self.num_envs
        self._steps = np.zeros(self.num_envs, dtype=np.int64)

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        n = self.num_envs
        options = dict(options or {})
        if seed is not None:
            for i, s in enumerate(_seed_list(seed, n)):
                self.rngs[i] = seeding.np_random(s)[0]
        per_env = per_env_options(options, n)
        self.core.reset(self._all, self.rngs, per_env)
        self._options = per_env
        self._steps[:] = 0
        return self.core.observation(), self.info()

    def info(self) -> dict[str, Any]:
        """The batched info: the windows' (with their masks) and the cycle's accounts."""
        out = self.core.windows.info_arrays()
        everyone = out["_shift"]
        for k, v in self.core.cycle_info().items():
            out[k], out[f"_{k}"] = v, everyone
        return out

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        core = self.core
        obs, reward, terminated = core.step(actions)
        self._steps += 1
        truncated = (self._steps >= self.max_episode_steps) & ~terminated if self.max_episode_steps else \
            np.zeros(self.num_envs, dtype=bool)
        ended = terminated | truncated
        info = self.info()
        if ended.any():
            idx = np.flatnonzero(ended)
            final_obs, final_info = final_step(obs, info, ended)
            core.reset(idx, [self.rngs[i] for i in idx.tolist()], [self._options[i] for i in idx.tolist()])
            self._steps[idx] = 0
            obs = core.observation()
            info = self.info()
            info.update(final_obs=final_obs, _final_obs=ended, final_info=final_info, _final_info=ended)
        return obs, reward, terminated, truncated, info
