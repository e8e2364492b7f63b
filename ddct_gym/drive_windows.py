"""The windows of a drive: shifts and launches on one batched ``ShiftCore``.

A drive's agent acts only inside windows. Each sub-env of a ``WindowCore`` holds one window at
a time, a shift (``DriveShift``: DDCTShift-v0's episode from the cruise's speed, pedal and car)
or a launch (a ``LaunchScenario``: DDCTLaunch-v0's), with the observation, reward and end of
that task in the shift frame. The heat a window starts with is the drive's: the thermal truth
from the scenario's ``thermal_nodes``, the control unit's estimate from its own carried nodes,
so that neither restarts from a default between windows.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ddct_gym import observation as ob
from ddct_gym.env import _TEMPS, EPISODE_LIMIT, EpisodeStart, ShiftCore
from ddct_gym.launch import LAUNCH_LIMIT, LaunchCore
from ddct_gym.launch_scenarios import LaunchScenario
from ddct_gym.scenarios import Scenario
from ddct_gym.thermal import INTERFACE_COLUMNS

SHIFT_STEPS = round(EPISODE_LIMIT / 0.01)
LAUNCH_STEPS = round(LAUNCH_LIMIT / 0.01)


@dataclass(frozen=True)
class DriveShift(Scenario):
    """A shift window: DDCTShift-v0's scenario with every thermal node's start (C) carried in."""

    thermal_nodes: tuple[float, ...] | None = None


Window = DriveShift | LaunchScenario


class WindowCore(ShiftCore):
    """``ShiftCore`` in the shift frame whose episodes are a drive's windows, shift or launch
    per sub-env; its step limit is each window's own (2 s a shift, 5 s a launch)."""

    def __init__(self, num_envs: int, **kwargs: Any) -> None:
        super().__init__(num_envs, action_mode="shift", **kwargs)
        if self.thermal is None:
            raise ValueError("a drive's windows need the thermal network (thermal must not be off)")
        self.step_limit = np.full(num_envs, SHIFT_STEPS)  # per sub-env: shadows the class's one number
        self.launch = np.zeros(num_envs, dtype=bool)
        self._estimates: np.ndarray | None = None

    def start(self, idx: np.ndarray, windows: Sequence[Window], estimate_nodes: np.ndarray,
              rngs: Sequence[np.random.Generator]) -> None:
        """Begin ``windows`` in sub-envs ``idx``, the control unit's thermal estimate at
        ``estimate_nodes`` (len(idx), 6), C."""
        self._estimates = np.asarray(estimate_nodes, dtype=float)
        try:
            self.reset(idx, rngs, [None] * len(idx), given=list(windows))
        finally:
            self._estimates = None

    def reset(self, idx: np.ndarray, rngs: Sequence[np.random.Generator],
              options: Sequence[Mapping[str, Any] | None], given: Sequence[Any] | None = None) -> None:
        if given is None or any(w is None for w in given):
            raise ValueError("a drive's windows are given by the drive, never drawn")
        super().reset(idx, rngs, options, given)

    def _start(self, idx: np.ndarray, scen: Sequence[Window]) -> EpisodeStart:
        """Shift windows start as DDCTShift-v0's episodes, launches as DDCTLaunch-v0's."""
        launch = np.array([isinstance(s, LaunchScenario) for s in scen])
        self.launch[idx] = launch
        parts = []
        for kind, start in ((~launch, ShiftCore._start), (launch, LaunchCore._start)):
            at = np.flatnonzero(kind)
            if at.size:
                parts.append((at, start(self, idx[at], [scen[k] for k in at.tolist()])))
        if len(parts) == 1:
            return parts[0][1]
        order = np.argsort(np.concatenate([at for at, _ in parts]), kind="stable")
        rows = tuple(np.concatenate(cols)[order] for cols in zip(*(p.rows for _, p in parts), strict=True))
        init = {k: np.concatenate([p.init[k] for _, p in parts])[order] for k in ("force", "throttle")}
        nodes = np.concatenate([p.clutch_c for _, p in parts])[order]
        names = [n for _, p in parts for n in p.names]
        shift_index = [n for _, p in parts for n in p.shift_index]
        return EpisodeStart(rows, init, nodes, [names[k] for k in order], [shift_index[k] for k in order])

    def _begin(self, idx: np.ndarray, scen: Sequence[Any], start: EpisodeStart,
               rngs: Sequence[np.random.Generator] | None) -> None:
        launch = self.launch[idx]
        self.step_limit[idx] = np.where(launch, LAUNCH_STEPS, SHIFT_STEPS)
        super()._begin(idx, scen, start, rngs)
        self.duration[idx] = np.where(launch, LAUNCH_LIMIT, EPISODE_LIMIT)

    def _set_ratios(self, idx: np.ndarray) -> None:
        launch = self.launch[idx]
        for kind, setter in ((~launch, ShiftCore._set_ratios), (launch, LaunchCore._set_ratios)):
            if kind.any():
                setter(self, idx[kind])

    def _start_heat(self, idx: np.ndarray, nodes_c: np.ndarray | None) -> None:
        super()._start_heat(idx, nodes_c)
        if self._estimates is not None:
            self.estimate.reset_nodes(idx, self._estimates)
            self._block[idx, _TEMPS] = self._estimates[:, INTERFACE_COLUMNS] / ob.TEMPERATURE_SCALE_C
