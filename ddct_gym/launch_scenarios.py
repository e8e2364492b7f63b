"""Launch scenarios: a start from standstill, what it draws and the pedal a grade needs.

A launch scenario is the driver's pedal (0..1, pressed at t = 0), the road grade (rad), the
car (parameter overrides), the clutch start temperatures and, optionally, the episode's
actuator settings and sensor noise (docs/environment.md, DDCTLaunch-v0). The engine idles at
``IDLE_RPM`` before the pedal goes down.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ddct_gym.params import DDCTParams, real_number, with_overrides
from ddct_gym.scenarios import (
    _N_BASE_DRAWS,
    _N_EXTRA_DRAWS,
    FADE_FACTORS,
    Randomization,
    _actuator_option,
    _clutch_temperature_option,
    _option,
    checked_options,
    draw_temperatures,
    drawn_changes,
    temperature_range,
)
from ddct_gym.thermal import N_NODES, check_temperature

LAUNCH_KEYS = ("pedal", "grade", "params", "actuators", "obs_noise", "clutch_temperature", "thermal_nodes")
IDLE_RPM = 800.0
MAX_GRADE_PERCENT = 20.0
# The least pedal a grade needs: at it the locked car still climbs in first gear with the
# heaviest randomized load (the engine's torque at 1200 rpm beats the grade's, +15 % mass,
# with a margin). 0.1 on the flat, 0.8 on 20 %.
PEDAL_FLOOR, PEDAL_PER_GRADE = 0.1, 3.5
# The randomization of launch cars: mass and friction, static friction above kinetic; the
# grade is the launch's own (``LaunchDistribution.grade_percent_range``), never a factor.
LAUNCH_RANDOMIZATION = Randomization(grade=None)


def grade_rad(percent: float) -> float:
    """A road grade in per cent (rise over run) as the angle (rad) ``DDCTParams.road_grade`` holds."""
    return math.atan(float(percent) / 100.0)


def least_pedal(grade: float) -> float:
    """The least pedal a launch on ``grade`` (rad) is drawn with: ``PEDAL_FLOOR`` +
    ``PEDAL_PER_GRADE`` x the grade's tangent."""
    return min(PEDAL_FLOOR + PEDAL_PER_GRADE * max(math.tan(grade), 0.0), 1.0)


@dataclass(frozen=True)
class LaunchScenario:
    """One fully specified launch. ``thermal_nodes``: every node's start temperature (C,
    ``ddct_gym.thermal.NODES``) where a launch continues another's heat (the abuse suite);
    it takes precedence over ``clutch_temperature``."""

    pedal: float
    grade: float
    params: DDCTParams = field(repr=False)
    actuators: Mapping[str, float | None] = field(default_factory=dict, hash=False)
    obs_noise: float | None = None
    clutch_temperature: tuple[float, float] | None = None
    thermal_nodes: tuple[float, ...] | None = None
    shift: str = "launch"
    name: str = "launch"
    speed_kmh: float = 0.0


@dataclass(frozen=True)
class LaunchDistribution:
    """Which launches ``reset`` draws when its options leave parts unspecified: the grade
    uniform in ``grade_percent_range`` (per cent), the pedal uniform from the larger of
    ``pedal_range``'s low end and the grade's ``least_pedal`` up to its high end, the car under
    ``randomization`` (None: off; its ``grade`` must be off) and each clutch's start temperature
    uniform in ``clutch_temperature_range`` (C; None: ``ThermalParams.start_c``).

    The generator always draws five numbers (grade, pedal, mass, mu, one spare), then seven
    more for an extended randomization, two for a randomized fade and two for the start
    temperatures, each only when on.
    """

    pedal_range: tuple[float, float] = (0.1, 1.0)
    grade_percent_range: tuple[float, float] = (0.0, MAX_GRADE_PERCENT)
    randomization: Randomization | None = None
    clutch_temperature_range: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name, low, high in (("pedal_range", 0.0, 1.0), ("grade_percent_range", -MAX_GRADE_PERCENT,
                                                             MAX_GRADE_PERCENT)):
            value = getattr(self, name)
            if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:
                raise ValueError(f"{name} must be a (low, high) pair, got {value!r}")
            lo, hi = (real_number(v, name) for v in value)
            if not low <= lo <= hi <= high:
                raise ValueError(f"{name} must satisfy {low:g} <= low <= high <= {high:g}, got {value!r}")
            object.__setattr__(self, name, (lo, hi))
        rnd = self.randomization
        if rnd is not None and (not isinstance(rnd, Randomization) or rnd.grade is not None):
            raise ValueError("a launch's randomization must be a Randomization with grade=None (the grade is the "
                             f"launch's own grade_percent_range), got {rnd!r}")
        object.__setattr__(self, "clutch_temperature_range", temperature_range(self.clutch_temperature_range))

    def draw(self, rng: np.random.Generator, nominal: DDCTParams, options: Mapping[str, Any] | None = None
             ) -> LaunchScenario:
        """A launch: the parts in ``options`` as given, the rest drawn from ``rng``."""
        options = checked_options(options, LAUNCH_KEYS)
        rnd = self.randomization
        u = rng.random(_N_BASE_DRAWS)
        extra = rng.random(_N_EXTRA_DRAWS) if rnd is not None and rnd.extended else None
        u_fade = rng.random(len(FADE_FACTORS)) if rnd is not None and rnd.fades else None
        drawn_temperature = draw_temperatures(self.clutch_temperature_range, rng)
        lo, hi = self.grade_percent_range
        grade = _option(options, "grade", grade_rad(lo + u[0] * (hi - lo)))
        if not abs(grade) < 0.5:
            raise ValueError(f"grade must be a finite angle in (-0.5, 0.5) rad, got {options['grade']!r}")
        floor = max(self.pedal_range[0], least_pedal(grade))
        pedal = _option(options, "pedal", floor + u[1] * (max(self.pedal_range[1], floor) - floor))
        if not 0.0 < pedal <= 1.0:
            raise ValueError(f"pedal must be in (0, 1] (a launch presses it), got {options.get('pedal')!r}")
        overrides = options.get("params") or {}
        if not isinstance(overrides, Mapping):
            raise ValueError(f"reset option 'params' must be a dict of DDCTParams field overrides, got {overrides!r}")
        try:
            params = with_overrides(nominal, dict(overrides))
        except ValueError as e:
            raise ValueError(f"reset option 'params': {e}") from e
        actuators = _actuator_option(options.get("actuators"))
        obs_noise = _option(options, "obs_noise", None)
        if obs_noise is not None and obs_noise < 0:
            raise ValueError(f"reset option 'obs_noise' must be >= 0, got {options['obs_noise']!r}")
        clutch_temperature = _clutch_temperature_option(options.get("clutch_temperature")) or drawn_temperature
        changes: dict[str, float] = {"road_grade": grade}
        if rnd is not None:
            obs_noise = drawn_changes(rnd, rnd.factors(u[2:5], extra), rnd.fade_factors(u_fade), params, overrides,
                                      changes, actuators, obs_noise)
        params = with_overrides(params, changes)
        return LaunchScenario(pedal=pedal, grade=grade, params=params, actuators=actuators, obs_noise=obs_noise,
                              clutch_temperature=clutch_temperature,
                              thermal_nodes=_nodes_option(options.get("thermal_nodes")))


def _nodes_option(value: Any) -> tuple[float, ...] | None:
    """The reset option ``thermal_nodes``: six node temperatures (C), each within the reset range."""
    if value is None:
        return None
    if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__len__") or len(value) != N_NODES:
        raise ValueError(f"reset option 'thermal_nodes' must hold {N_NODES} temperatures in C, got {value!r}")
    return tuple(check_temperature(v, "reset option 'thermal_nodes'") for v in value)
