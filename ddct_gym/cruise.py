"""The cruise between a drive's windows: the car as one rigid body under the driver.

Between shift and launch windows no clutch slips: the car runs in its gear with the clutch
locked, or with both clutches open while it brakes to a stop or stands. There the driveline
of ``ddct_gym.driveline`` moves as one rigid body: every shaft at the kinematic speed of the
wheel, the twists carrying the quasi-steady torques of its acceleration, which is the state
``Driveline.reset`` starts a shift window from. The cruise integrates that body, the
wheel-referred inertia ``(I_e + I_in) r_g^2 + J_o + J_w`` of ``Driveline.reset`` over ``R^2``
(the idle shaft preselecting the next gear up), under the driver's wheel force, the true
engine map (times the car's ``engine_torque_factor``) and the road load of the driveline
(rolling resistance, grade and aerodynamic drag), in explicit Euler steps of ``CRUISE_DT``
near a schedule line or a stop and ``CRUISE_DT_MAX`` elsewhere.
The shuffle oscillation a window leaves in the shafts is dropped when the cruise takes over
(docs/physics.md, Drive cycles, names this and the step as assumptions).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ddct_gym.driveline import ROLLING_FULL_SPEED
from ddct_gym.driver import DriverParams, demanded_acceleration, integrated_error
from ddct_gym.engine import EngineMap
from ddct_gym.params import DDCTParams

CRUISE_DT = 0.1  # s: the cruise's step near an event (a schedule line, a stop)
CRUISE_DT_MAX = 0.5  # s: ... elsewhere (the driver's and the road's time scales are seconds)
GEAR_COLUMNS = 7  # column 0: both clutches open; 1..6: that gear locked


def _reflected(p: DDCTParams, odd: int, even: int) -> float:
    """J_o + J_w of ``Driveline.reset`` for the gear pair (odd, even), kg m^2."""
    j_o = (p.inertia_output + p.final_drive ** 2 * (p.inertia_odd_gear + p.inertia_even_gear)
           + p.ratio(odd) ** 2 * p.inertia_cl1 + p.ratio(even) ** 2 * p.inertia_cl2)
    return j_o + p.inertia_wheel + p.vehicle_mass * p.wheel_radius ** 2


def _pair(gear: int) -> tuple[int, int]:
    """(odd, even) gear of the shafts in ``gear``: the other shaft preselects the next gear up."""
    low = min(gear, 5)
    return (low, low + 1) if low % 2 else (low + 1, low)


@dataclass
class RigidCars:
    """The rigid-body numbers of N cars: ``ratio`` and ``mass_eq`` (N, 7) by gear column (0:
    clutches open, the engine off the wheels), kg; the road load's rolling, grade and drag
    parts (N), N and N s^2/m^2; wheel radius (m) and engine torque factor (N)."""

    radius: np.ndarray
    ratio: np.ndarray
    mass_eq: np.ndarray
    rolling_n: np.ndarray
    grade_n: np.ndarray
    drag_n_s2_m2: np.ndarray
    engine_factor: np.ndarray

    @classmethod
    def empty(cls, n: int) -> RigidCars:
        return cls(np.ones(n), np.zeros((n, GEAR_COLUMNS)), np.ones((n, GEAR_COLUMNS)), np.zeros(n), np.zeros(n),
                   np.zeros(n), np.ones(n))

    @classmethod
    def of(cls, params: Sequence[DDCTParams]) -> RigidCars:
        cars = cls.empty(len(params))
        cars.load(np.arange(len(params)), params)
        return cars

    def load(self, rows: np.ndarray, params: Sequence[DDCTParams]) -> None:
        """Put the cars ``params`` into rows ``rows``."""
        for i, p in zip(rows.tolist(), params, strict=True):
            r2 = p.wheel_radius ** 2
            engine = p.inertia_engine + p.inertia_input
            self.radius[i] = p.wheel_radius
            self.ratio[i] = [0.0, *(p.ratio(g) for g in range(1, 7))]
            self.mass_eq[i] = [_reflected(p, 1, 2) / r2,
                               *((engine * p.ratio(g) ** 2 + _reflected(p, *_pair(g))) / r2 for g in range(1, 7))]
            self.rolling_n[i] = p.rolling_resistance * p.vehicle_mass * p.gravity * np.cos(p.road_grade)
            self.grade_n[i] = p.vehicle_mass * p.gravity * np.sin(p.road_grade)
            self.drag_n_s2_m2[i] = 0.5 * p.air_density * p.drag_coefficient * p.frontal_area
            self.engine_factor[i] = p.engine_torque_factor

    def road_force(self, rows: np.ndarray | slice, v: np.ndarray) -> np.ndarray:
        """Road load (N) at speed ``v`` (m/s): the driveline's road torque over the wheel radius."""
        direction = np.minimum(np.maximum(v * (1.0 / ROLLING_FULL_SPEED) / self.radius[rows], -1.0), 1.0)
        return self.rolling_n[rows] * direction + self.grade_n[rows] + self.drag_n_s2_m2[rows] * v * np.abs(v)


@dataclass
class CruiseStep:
    """What one cruise step gives: the new speed (m/s) and error integral (m), the pedal (0..1)
    and brake force (N) it applied, and whether the brake was at its limit."""

    v: np.ndarray
    integral: np.ndarray
    pedal: np.ndarray
    brake_n: np.ndarray


def rigid_acceleration(cars: RigidCars, rows: np.ndarray, gear: np.ndarray, v: np.ndarray,
                       wheel_force: np.ndarray) -> np.ndarray:
    """The acceleration (m/s^2) of cars ``rows`` as rigid bodies in ``gear`` (0: clutches open) at
    speed ``v`` under the wheel force ``wheel_force`` (N: drive minus brake) and the road load."""
    return (wheel_force - cars.road_force(rows, v)) / cars.mass_eq[rows, gear]


def pedal_and_torque(engine: EngineMap, omega_e: np.ndarray, torque: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The throttle (0..1) that asks the engine map for ``torque`` (N m) at ``omega_e`` (rad/s),
    and the map's torque at it: ``torque`` within the closed-throttle and full-load torques (the
    map is linear in throttle between its nodes), the closed throttle's above the fuel cut."""
    nodes = engine.torque_at_throttle_nodes(omega_e)
    closed, full = nodes[..., 0], nodes[..., -1]
    if nodes.shape[-1] == 2:
        pedal = np.minimum(np.maximum((torque - closed) / (full - closed), 0.0), 1.0)
    else:
        pedal = engine.throttle_for_torque(omega_e, torque)
    return pedal, np.where(omega_e > engine.fuel_cut_speed, closed, np.minimum(np.maximum(torque, closed), full))


def pedal_for(cars: RigidCars, nominal: RigidCars, engine: EngineMap, rows: np.ndarray, gear: np.ndarray,
              v: np.ndarray, a_dem: np.ndarray, omega_e: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pedal (0..1), the wheel force (N) the driver asks for to accelerate at ``a_dem`` in
    ``gear`` (1..6) with the engine at ``omega_e`` (rad/s), from the nominal car's inertia and
    road load, and the engine map's torque (N m) at that pedal."""
    f_dem = nominal.mass_eq[0, gear] * a_dem + nominal.road_force(np.zeros(v.shape, dtype=np.int64), v)
    pedal, torque = pedal_and_torque(engine, omega_e, f_dem * cars.radius[rows] / cars.ratio[rows, np.maximum(gear, 1)])
    return pedal, f_dem, torque


def cruise_step(cars: RigidCars, nominal: RigidCars, engine: EngineMap, driver: DriverParams, rows: np.ndarray,
                gear: np.ndarray, v: np.ndarray, integral: np.ndarray, v_ref: np.ndarray, v_ahead: np.ndarray,
                dt: np.ndarray) -> CruiseStep:
    """One explicit Euler step of ``dt`` s (per car) of cars ``rows`` in ``gear`` (0: clutches
    open) at speed ``v`` (m/s) under the driver following ``v_ref`` (m/s, ``v_ahead`` at the
    preview). The speed never falls below 0 (the brake holds a stopped car)."""
    radius = cars.radius[rows]
    ratio = cars.ratio[rows, gear]
    coupled = gear > 0
    omega_e = ratio * v / radius
    a_dem = demanded_acceleration(driver, v_ref, v_ahead, v, integral)
    # open clutches: a rolling car is braked to a stop at least at stop_decel (it launches from rest)
    a_dem = np.where(coupled, a_dem, np.minimum(a_dem, -driver.stop_decel_m_s2))
    pedal, f_dem, torque = pedal_for(cars, nominal, engine, rows, gear, v, a_dem, omega_e)
    pedal *= coupled
    f_drive = torque * cars.engine_factor[rows] * ratio / radius  # 0 with the clutches open (ratio 0)
    mass = cars.mass_eq[rows, gear]
    brake_max = driver.brake_decel_max_m_s2 * mass
    brake = np.minimum(np.maximum(f_drive - f_dem, 0.0), brake_max) * (pedal <= 0.0)
    accel = rigid_acceleration(cars, rows, gear, v, f_drive - brake)
    v_new = np.maximum(v + accel * dt, 0.0)
    integral = integrated_error(driver, integral, v_ref - v, dt, pedal >= 1.0, brake >= brake_max)
    return CruiseStep(v_new, integral, pedal, brake)
