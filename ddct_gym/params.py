"""Driveline parameters: one frozen dataclass, SI units (docs/physics.md lists their sources).

Defaults come from Table 1 of the paper ("Gearshift control for dry dual-clutch
transmissions"). Fields the paper does not give are marked *assumed* below and in
docs/physics.md. The engine map is stored as plain tables here (speed nodes, throttle nodes,
torque) so that a measured map can be dropped in by overriding three fields;
``ddct_gym.engine`` evaluates it.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import numbers
from dataclasses import dataclass
from typing import Any

RPM_TO_RAD_S = 2.0 * math.pi / 60.0

# Full-load curve (rpm: N m), *assumed*: the shape of the paper's Fig. 3.
_FULL_LOAD_RPM = (300, 800, 1000, 1500, 2000, 2500, 3000, 3500, 4000, 4500, 5000, 5500, 6000, 6500)
_FULL_LOAD_NM = (45, 125, 140, 165, 182, 193, 200, 205, 205, 202, 196, 188, 176, 160)


def _drag_torque(rpm: float) -> float:
    """Closed-throttle engine drag (N m), *assumed*: -(8 + 0.004 rpm)."""
    return -(8.0 + 0.004 * rpm)


def _default_speed_nodes_rpm() -> tuple[float, ...]:
    # 0 rpm carries the full-load value held from 300 rpm and the drag line continued;
    # 7000 rpm (over-rev) holds the 6500 rpm full-load value and continues the drag line.
    return (0.0, *map(float, _FULL_LOAD_RPM), 7000.0)


def _default_torque_table() -> tuple[tuple[float, ...], ...]:
    full = (float(_FULL_LOAD_NM[0]), *map(float, _FULL_LOAD_NM), float(_FULL_LOAD_NM[-1]))
    return tuple((_drag_torque(rpm), f) for rpm, f in zip(_default_speed_nodes_rpm(), full, strict=False))


# Fields that must be strictly positive (masses, inertias, stiffnesses, geometry).
_POSITIVE = (
    "vehicle_mass", "wheel_radius", "final_drive", "inertia_engine", "inertia_input",
    "stiffness_input", "damping_input", "inertia_cl1", "inertia_cl2", "inertia_odd_gear",
    "inertia_even_gear", "inertia_output", "stiffness_output", "damping_output",
    "inertia_wheel", "mu_kinetic", "mu_static", "n_surfaces", "friction_radius_cl1",
    "friction_radius_cl2", "gravity", "clutch_force_max", "engine_fuel_cut_rpm",
    "engine_stall_rpm", "engine_overrev_rpm", "engine_torque_factor",
)
# mu(T): the interface temperature (C) at which a fade_depth is reached (docs/physics.md, Friction).
FADE_REFERENCE_C = 350.0
FADE_DEPTH_MAX = 0.6
_NON_NEGATIVE = ("rolling_resistance", "drag_coefficient", "frontal_area", "air_density", "fade_depth")
_TABLES = ("gear_ratios", "engine_speed_nodes_rpm", "engine_throttle_nodes", "slip_speed_nodes_rad_s",
           "slip_friction_factors")
_SCALAR_ORDER = (*_POSITIVE, *_NON_NEGATIVE, "road_grade", "fade_onset_c")
_SCALARS = frozenset(_SCALAR_ORDER)


def real_number(value: Any, name: str) -> float:
    """``value`` as a finite Python float (Python and NumPy ints and floats; not bool), else a
    ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(float(value)):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class DDCTParams:
    """Vehicle, driveline and clutch parameters of the DDCT model (SI units).

    Table 1 of the paper: ``vehicle_mass`` (kg), ``wheel_radius`` (m), ``gear_ratios``
    (gears 1..6), ``final_drive``, inertias (kg m^2) of engine crank, flywheel/input,
    clutch discs, odd/even gears, output shaft and tyre, input and output shaft stiffness
    (N m/rad) and damping (N m s/rad), friction coefficient, number of friction surfaces
    and friction radii (m).

    *Assumed* (not in the paper): ``mu_static`` equal to ``mu_kinetic`` (the paper gives one
    constant coefficient; the model takes any ``mu_static >= mu_kinetic``, and the wide
    randomization of ``ddct_gym.scenarios`` draws the ratio in 1.0-1.3), rolling resistance,
    drag coefficient, frontal area, air density, road grade (rad), ``clutch_force_max`` (N),
    and the engine map (torque table over speed in rpm and throttle 0..1, with fuel cut,
    stall and over-rev speeds in rpm). ``engine_torque_factor`` is the true engine torque
    over the map's (1.0: the engine delivers its map; the control unit's estimate is always
    the map's value).

    Friction that moves (docs/physics.md, Friction; ``ddct_gym.friction`` evaluates it), both
    coefficients times ``fade(T) x slip(w)``:

    - ``fade_onset_c`` (C, default 250) and ``fade_depth`` (default 0.3): with the clutch
      thermal network on, each clutch's coefficients are flat up to its interface temperature
      ``fade_onset_c`` and then fall linearly, by ``fade_depth`` of their value at
      ``FADE_REFERENCE_C`` = 350 C (and on at that slope, to at most twice the depth): the
      phenolic resin of organic facings decomposes from 250-300 C on. ``fade_depth = 0`` turns
      it off. Needs ``0 < fade_onset_c < 350`` and ``0 <= fade_depth <= 0.6``.
    - ``slip_speed_nodes_rad_s`` and ``slip_friction_factors`` (default empty: off): a table of
      the kinetic coefficient's factor over the slip speed |w| (rad/s), as Modelica's
      ``mu_pos``, linear between nodes and held beyond the last; the nodes increase strictly
      from 0, the factors are > 0 and ``mu_kinetic x max(factor) <= mu_static``.

    Every number is checked: finite, in its range (strictly positive physical quantities,
    ``n_surfaces`` a positive integer, ``gear_ratios`` six strictly decreasing values, the
    engine nodes strictly increasing), else ``ValueError`` naming the field. NumPy scalars
    are accepted and stored as Python numbers.
    """

    vehicle_mass: float = 1660.0
    wheel_radius: float = 0.32
    gear_ratios: tuple[float, ...] = (4.2, 2.5, 1.6, 1.2, 1.0, 0.9)
    final_drive: float = 3.07
    inertia_engine: float = 0.33
    inertia_input: float = 0.1
    stiffness_input: float = 12000.0
    damping_input: float = 100.0
    inertia_cl1: float = 0.1
    inertia_cl2: float = 0.1
    inertia_odd_gear: float = 0.002
    inertia_even_gear: float = 0.002
    inertia_output: float = 0.1
    stiffness_output: float = 15000.0
    damping_output: float = 360.0
    inertia_wheel: float = 1.15
    mu_kinetic: float = 0.3
    mu_static: float = 0.3
    n_surfaces: int = 2
    friction_radius_cl1: float = 0.097
    friction_radius_cl2: float = 0.094
    rolling_resistance: float = 0.012
    drag_coefficient: float = 0.30
    frontal_area: float = 2.2
    air_density: float = 1.2
    road_grade: float = 0.0
    gravity: float = 9.81
    clutch_force_max: float = 6000.0
    engine_speed_nodes_rpm: tuple[float, ...] = dataclasses.field(default_factory=_default_speed_nodes_rpm)
    engine_throttle_nodes: tuple[float, ...] = (0.0, 1.0)
    engine_torque_table: tuple[tuple[float, ...], ...] = dataclasses.field(default_factory=_default_torque_table)
    engine_fuel_cut_rpm: float = 6500.0
    engine_stall_rpm: float = 250.0
    engine_overrev_rpm: float = 7000.0
    engine_torque_factor: float = 1.0
    fade_onset_c: float = 250.0
    fade_depth: float = 0.3
    slip_speed_nodes_rad_s: tuple[float, ...] = ()
    slip_friction_factors: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        self._check_scalars(_SCALARS)
        for name in _TABLES:
            object.__setattr__(self, name, _numbers(getattr(self, name), f"DDCTParams.{name}"))
        table = self.engine_torque_table
        if isinstance(table, (str, bytes)) or not hasattr(table, "__iter__"):
            raise ValueError(f"DDCTParams.engine_torque_table must be a table (rows of numbers), got {table!r}")
        rows = tuple(_numbers(row, "DDCTParams.engine_torque_table") for row in table)
        object.__setattr__(self, "engine_torque_table", rows)
        ratios = self.gear_ratios
        if len(ratios) != 6 or not all(r > 0 for r in ratios):
            raise ValueError(f"DDCTParams.gear_ratios must be 6 positive numbers, got {ratios!r}")
        if any(b >= a for a, b in itertools.pairwise(ratios)):
            raise ValueError(f"DDCTParams.gear_ratios must decrease strictly from gear 1 to gear 6, got {ratios!r}")
        _check_engine_table(self)
        _check_slip_table(self)
        _check_slip_against_static(self)

    def _check_scalars(self, names: frozenset[str] | tuple[str, ...]) -> None:
        """Store the scalar fields ``names`` as Python numbers and check them, then the checks
        between scalar fields (in field order, so the first bad field is the one named)."""
        for name in _SCALAR_ORDER:
            if name in names:
                object.__setattr__(self, name, real_number(getattr(self, name), f"DDCTParams.{name}"))
        for name in _POSITIVE:
            if name in names and not getattr(self, name) > 0:
                raise ValueError(f"DDCTParams.{name} must be a finite number > 0, got {getattr(self, name)!r}")
        for name in _NON_NEGATIVE:
            if name in names and not getattr(self, name) >= 0:
                raise ValueError(f"DDCTParams.{name} must be a finite number >= 0, got {getattr(self, name)!r}")
        if not float(self.n_surfaces).is_integer():
            raise ValueError(f"DDCTParams.n_surfaces must be a positive integer, got {self.n_surfaces!r}")
        object.__setattr__(self, "n_surfaces", int(self.n_surfaces))
        if not abs(self.road_grade) < 0.5:
            raise ValueError(f"DDCTParams.road_grade must be in (-0.5, 0.5) rad, got {self.road_grade!r}")
        if self.mu_static < self.mu_kinetic:
            raise ValueError(f"DDCTParams.mu_static ({self.mu_static}) must be >= mu_kinetic ({self.mu_kinetic}): "
                             "the other way round a clutch chatters between lock and slip without end")
        if not self.engine_stall_rpm < self.engine_fuel_cut_rpm <= self.engine_overrev_rpm:
            raise ValueError("DDCTParams: engine_stall_rpm < engine_fuel_cut_rpm <= engine_overrev_rpm is required")
        if not 0.0 < self.fade_onset_c < FADE_REFERENCE_C:
            raise ValueError(f"DDCTParams.fade_onset_c must be in (0, {FADE_REFERENCE_C:g}) C, "
                             f"got {self.fade_onset_c!r}")
        if not self.fade_depth <= FADE_DEPTH_MAX:
            raise ValueError(f"DDCTParams.fade_depth must be in [0, {FADE_DEPTH_MAX:g}], got {self.fade_depth!r}")

    def ratio(self, gear: int) -> float:
        """Overall ratio gear x final drive for gear 1..6 (engine side over output side)."""
        return self.gear_ratios[check_gear(gear) - 1] * self.final_drive

    def replace(self, **overrides: Any) -> DDCTParams:
        """A copy with fields overridden by name; unknown names raise ``ValueError``."""
        return with_overrides(self, overrides)


def _numbers(values: Any, name: str) -> tuple[float, ...]:
    """A sequence of finite numbers as a tuple of floats, else ``ValueError`` naming ``name``."""
    if not isinstance(values, (str, bytes)) and hasattr(values, "__iter__"):
        try:
            return tuple(real_number(v, name) for v in values)
        except ValueError:
            pass
    raise ValueError(f"{name} must be a sequence of finite numbers, got {values!r}")


def _check_engine_table(p: DDCTParams) -> None:
    speeds, throttles, table = p.engine_speed_nodes_rpm, p.engine_throttle_nodes, p.engine_torque_table
    if len(speeds) < 2 or any(b <= a for a, b in itertools.pairwise(speeds)):
        raise ValueError("DDCTParams.engine_speed_nodes_rpm must be >= 2 strictly increasing values")
    if len(throttles) < 2 or throttles[0] != 0.0 or throttles[-1] != 1.0 or any(
            b <= a for a, b in itertools.pairwise(throttles)):
        raise ValueError("DDCTParams.engine_throttle_nodes must increase strictly from 0.0 to 1.0")
    if len(table) != len(speeds) or any(len(row) != len(throttles) for row in table):
        raise ValueError("DDCTParams.engine_torque_table must have one row per speed node and one column per "
                         "throttle node")
    for row in table:
        if not all(math.isfinite(t) for t in row) or any(b < a for a, b in itertools.pairwise(row)):
            raise ValueError("DDCTParams.engine_torque_table: torque must be finite and non-decreasing in throttle")


def _check_slip_table(p: DDCTParams) -> None:
    nodes, factors = p.slip_speed_nodes_rad_s, p.slip_friction_factors
    if len(nodes) != len(factors) or len(nodes) == 1:
        raise ValueError("DDCTParams.slip_speed_nodes_rad_s and slip_friction_factors must be both empty or of "
                         f"one length >= 2, got {len(nodes)} and {len(factors)}")
    if nodes and (nodes[0] != 0.0 or any(b <= a for a, b in itertools.pairwise(nodes))):
        raise ValueError(f"DDCTParams.slip_speed_nodes_rad_s must increase strictly from 0, got {nodes!r}")
    if any(not f > 0 for f in factors):
        raise ValueError(f"DDCTParams.slip_friction_factors must be > 0, got {factors!r}")


def _check_slip_against_static(p: DDCTParams) -> None:
    factors = p.slip_friction_factors
    if factors and p.mu_kinetic * max(factors) > p.mu_static:
        raise ValueError(f"DDCTParams: mu_kinetic x max(slip_friction_factors) ({p.mu_kinetic * max(factors):g}) "
                         f"must be <= mu_static ({p.mu_static:g}): kinetic friction above static chatters")


def check_gear(gear: int) -> int:
    """Validate a gear number 1..6 and return it as int."""
    if isinstance(gear, bool) or not float(gear).is_integer() or not 1 <= int(gear) <= 6:
        raise ValueError(f"gear must be an integer 1..6, got {gear!r}")
    return int(gear)


PARAM_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(DDCTParams))


def with_overrides(params: DDCTParams, overrides: dict[str, Any] | None) -> DDCTParams:
    """``params`` with fields replaced by name, validated; unknown names raise ``ValueError``."""
    if not overrides:
        return params
    unknown = sorted(set(overrides) - set(PARAM_NAMES))
    if unknown:
        raise ValueError(f"unknown parameter name(s) {unknown}; known: {', '.join(PARAM_NAMES)}")
    clean = {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()}
    if clean.keys() <= _SCALARS:
        # Scalars only (a randomized draw): the tables are the checked tuples of ``params``, so
        # only the new numbers and the checks between scalars need to run.
        new = object.__new__(DDCTParams)
        new.__dict__.update(params.__dict__)
        new.__dict__.update(clean)
        new._check_scalars(clean.keys())
        _check_slip_against_static(new)
        return new
    if "engine_torque_table" in clean:
        clean["engine_torque_table"] = tuple(tuple(row) for row in clean["engine_torque_table"])
    return dataclasses.replace(params, **clean)
