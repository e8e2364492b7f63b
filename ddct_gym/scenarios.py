"""Shift scenarios: shift names, the shift schedule, scenario draws and randomization.

A scenario is the shift (``"1-2"`` ... ``"5-6"`` up, ``"2-1"`` ... ``"6-5"`` down), the vehicle
speed at the shift command (km/h), the driver's pedal (0..1; 0 is a power-off shift), the
road grade (rad) and optional parameter overrides (docs/environment.md, Scenarios).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ddct_gym.params import DDCTParams, with_overrides

UPSHIFTS = ("1-2", "2-3", "3-4", "4-5", "5-6")
DOWNSHIFTS = ("2-1", "3-2", "4-3", "5-4", "6-5")
SHIFTS = UPSHIFTS + DOWNSHIFTS

# Shift schedule (paper Fig. 6), km/h = offset + slope * pedal, indexed by the lower gear.
_UPSHIFT_LINES = ((11.5, 20.0), (20.0, 35.0), (30.0, 45.0), (40.0, 55.0), (50.0, 60.0))
_DOWNSHIFT_LINES = ((5.0, 7.0), (14.0, 25.0), (22.0, 35.0), (30.0, 45.0), (40.0, 50.0))

SCENARIO_KEYS = ("shift", "speed_kmh", "pedal", "grade", "params")


@dataclass(frozen=True)
class Shift:
    """A shift between adjacent gears; odd gears run on CL1, even gears on CL2."""

    name: str
    old_gear: int
    new_gear: int

    @property
    def upshift(self) -> bool:
        return self.new_gear > self.old_gear

    @property
    def odd_gear(self) -> int:
        return self.old_gear if self.old_gear % 2 else self.new_gear

    @property
    def even_gear(self) -> int:
        return self.new_gear if self.old_gear % 2 else self.old_gear

    @property
    def old_clutch(self) -> int:
        """1 (CL1, odd gears) or 2 (CL2, even gears)."""
        return 1 if self.old_gear % 2 else 2

    @property
    def new_clutch(self) -> int:
        return 3 - self.old_clutch


def parse_shift(name: str) -> Shift:
    """``"1-2"`` -> Shift; unknown names raise ``ValueError``."""
    if name not in SHIFTS:
        raise ValueError(f"unknown shift {name!r}; known shifts: {', '.join(SHIFTS)}")
    old, new = (int(g) for g in name.split("-"))
    return Shift(name, old, new)


def schedule_speed_kmh(shift: str, pedal: float) -> float:
    """Vehicle speed (km/h) at which the shift schedule commands ``shift`` at ``pedal``."""
    s = parse_shift(shift)
    lower = min(s.old_gear, s.new_gear)
    offset, slope = (_UPSHIFT_LINES if s.upshift else _DOWNSHIFT_LINES)[lower - 1]
    return offset + slope * float(pedal)


@dataclass(frozen=True)
class Randomization:
    """Domain randomization ranges: mass and friction factors, grade (rad).

    One factor scales both ``mu_kinetic`` and ``mu_static``.
    """

    mass: tuple[float, float] = (0.85, 1.15)
    mu: tuple[float, float] = (0.8, 1.2)
    grade: tuple[float, float] = (-0.05, 0.08)

    def __post_init__(self) -> None:
        for name in ("mass", "mu", "grade"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise ValueError(f"Randomization.{name} must be (low, high) with low <= high")
        if self.mass[0] <= 0 or self.mu[0] <= 0:
            raise ValueError("Randomization factors must be > 0")


@dataclass(frozen=True)
class Scenario:
    """One fully specified shift episode."""

    shift: str
    speed_kmh: float
    pedal: float
    grade: float
    params: DDCTParams = field(repr=False)

    @property
    def speed(self) -> float:
        """Vehicle speed at the shift command, m/s."""
        return self.speed_kmh / 3.6


@dataclass(frozen=True)
class ScenarioDistribution:
    """Which scenarios ``reset`` draws when its options leave parts unspecified.

    ``shifts``: the shift names to draw from (uniformly); ``pedal_range``: uniform pedal;
    ``randomization``: domain randomization ranges, or None (off, the default).
    """

    shifts: tuple[str, ...] = SHIFTS
    pedal_range: tuple[float, float] = (0.0, 1.0)
    randomization: Randomization | None = None

    def __post_init__(self) -> None:
        if not self.shifts:
            raise ValueError("ScenarioDistribution.shifts must not be empty")
        for s in self.shifts:
            parse_shift(s)
        lo, hi = self.pedal_range
        if not 0.0 <= lo <= hi <= 1.0:
            raise ValueError(f"pedal_range must satisfy 0 <= low <= high <= 1, got {self.pedal_range}")

    def draw(self, rng: np.random.Generator, nominal: DDCTParams, options: Mapping[str, Any] | None = None) -> Scenario:
        """A scenario: the parts in ``options`` as given, the rest drawn from ``rng``.

        The generator always draws the same five numbers in the same order (shift, pedal,
        mass, mu, grade), whatever the options say, so that streams stay aligned.
        """
        options = dict(options or {})
        unknown = sorted(set(options) - set(SCENARIO_KEYS))
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; known: {', '.join(SCENARIO_KEYS)}")
        u = rng.random(5)
        shift = options.get("shift", self.shifts[min(int(u[0] * len(self.shifts)), len(self.shifts) - 1)])
        parse_shift(shift)
        pedal = float(options.get("pedal", self.pedal_range[0] + u[1] * (self.pedal_range[1] - self.pedal_range[0])))
        if not (math.isfinite(pedal) and 0.0 <= pedal <= 1.0):
            raise ValueError(f"pedal must be in [0, 1], got {options.get('pedal')!r}")
        speed_kmh = float(options.get("speed_kmh", schedule_speed_kmh(shift, pedal)))
        if not (math.isfinite(speed_kmh) and speed_kmh > 0):
            raise ValueError(f"speed_kmh must be > 0, got {options.get('speed_kmh')!r}")
        overrides = options.get("params") or {}
        if not isinstance(overrides, Mapping):
            raise ValueError(f"reset option 'params' must be a dict of DDCTParams field overrides, got {overrides!r}")
        overrides = dict(overrides)
        params = with_overrides(nominal, overrides)
        rnd = self.randomization
        changes: dict[str, float] = {}
        if rnd is not None:
            if "vehicle_mass" not in overrides:
                changes["vehicle_mass"] = params.vehicle_mass * _between(rnd.mass, u[2])
            if "mu_kinetic" not in overrides and "mu_static" not in overrides:
                factor = _between(rnd.mu, u[3])
                changes["mu_kinetic"] = params.mu_kinetic * factor
                changes["mu_static"] = params.mu_static * factor
            if "road_grade" not in overrides:
                changes["road_grade"] = _between(rnd.grade, u[4])
        if "grade" in options:
            grade = float(options["grade"])
            if not (math.isfinite(grade) and abs(grade) < 0.5):
                raise ValueError(f"grade must be a finite angle in (-0.5, 0.5) rad, got {options['grade']!r}")
            changes["road_grade"] = grade
        if changes:
            params = with_overrides(params, changes)
        return Scenario(shift=shift, speed_kmh=speed_kmh, pedal=pedal, grade=params.road_grade, params=params)


def _between(bounds: tuple[float, float], u: float) -> float:
    return bounds[0] + u * (bounds[1] - bounds[0])


def scenario_dicts(shifts: Sequence[str] = SHIFTS, pedals: Sequence[float] = (0.0, 0.3, 0.6, 0.9)) -> list[dict]:
    """Reset-option dicts for every shift at every pedal (speeds from the schedule)."""
    return [{"shift": s, "pedal": float(p)} for p in pedals for s in shifts]
