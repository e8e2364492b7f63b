"""The drive's parts: the shift schedule, the driver, the rigid cruise against the driveline and
the cruise's cooling."""

import numpy as np
import pytest

from ddct_gym.cruise import RigidCars, cruise_step, pedal_and_torque, rigid_acceleration
from ddct_gym.cruise_heat import CruiseCooling, dot, rows_dot, rows_times, times
from ddct_gym.driveline import Driveline
from ddct_gym.driver import DriverParams, demanded_acceleration, integrated_error
from ddct_gym.engine import EngineMap
from ddct_gym.params import RPM_TO_RAD_S, DDCTParams
from ddct_gym.scenarios import schedule_speed_kmh
from ddct_gym.shift_schedule import ShiftSchedule, scheduled_gear, start_gear
from ddct_gym.thermal import StepMatrices, ThermalParams, thermal_step


def test_the_default_schedule_is_ddctshifts():
    s = ShiftSchedule()
    for pedal in (0.0, 0.4, 1.0):
        for lower in range(1, 6):
            assert s.up_kmh(np.array(lower), pedal) == pytest.approx(schedule_speed_kmh(f"{lower}-{lower + 1}", pedal))
            assert s.down_kmh(np.array(lower + 1), pedal) == pytest.approx(
                schedule_speed_kmh(f"{lower + 1}-{lower}", pedal))


def test_the_schedule_shifts_one_gear_across_a_line_and_holds_between_them():
    s = ShiftSchedule()
    gear = np.array([1, 1, 2, 2, 2, 6, 6])
    kmh = np.array([11.0, 12.0, 13.0, 15.0, 21.0, 39.0, 200.0])
    np.testing.assert_array_equal(scheduled_gear(s, gear, kmh, np.zeros(7)), [1, 2, 2, 2, 3, 5, 6])
    # the hysteresis: between 3-2 (14 km/h) and 2-3 (20 km/h) at pedal 0 both gears hold
    np.testing.assert_array_equal(scheduled_gear(s, np.array([2, 3]), np.array([17.0, 17.0]), np.zeros(2)), [2, 3])
    np.testing.assert_array_equal(start_gear(s, np.array([0.0, 25.0, 130.0]), np.zeros(3)), [1, 3, 6])


@pytest.mark.parametrize("change", [{"downshift_kmh": ((5.0, 7.0), (25.0, 25.0), (22.0, 35.0), (30.0, 45.0),
                                                       (40.0, 50.0))},
                                    {"upshift_kmh": ((11.5, 20.0),)}, {"min_dwell_s": -1.0},
                                    {"open_rpm": float("nan")}])
def test_a_schedule_without_hysteresis_or_with_bad_numbers_is_refused(change):
    with pytest.raises(ValueError, match="ShiftSchedule"):
        ShiftSchedule(**change)


def test_the_driver_asks_for_the_trace_slope_and_the_pi_and_holds_a_saturated_integral():
    p = DriverParams()
    a = demanded_acceleration(p, np.array([10.0]), np.array([11.0]), np.array([9.0]), np.array([2.0]))
    assert a[0] == pytest.approx(1.0 / p.preview_s + p.speed_gain_per_s * 1.0 + p.integral_gain_per_s2 * 2.0)
    held = integrated_error(p, np.array([1.0, 1.0, 1.0]), np.array([1.0, 1.0, -1.0]), 0.5,
                            np.array([False, True, True]), np.array([False, False, False]))
    np.testing.assert_allclose(held, [1.5, 1.0, 0.5])
    assert integrated_error(p, np.array([2.9]), np.array([1.0]), 1.0, np.array([False]), np.array([False]))[0] == \
        p.integral_limit_m
    with pytest.raises(ValueError, match=r"DriverParams\.preview_s"):
        DriverParams(preview_s=0.0)


def test_the_pedal_gets_the_torque_it_asks_for_within_the_map():
    p = DDCTParams()
    engine = EngineMap(p)
    omega = np.full(3, 2000 * RPM_TO_RAD_S)
    closed, full = engine.torque_range(omega)
    pedal, torque = pedal_and_torque(engine, omega, np.array([closed[0] - 50.0, 0.5 * (closed[0] + full[0]),
                                                              full[0] + 50.0]))
    np.testing.assert_allclose(pedal, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(torque, engine.torque(omega, pedal))


@pytest.mark.parametrize("gear, throttle", [(1, 0.3), (3, 0.6), (6, 0.0)])
def test_the_cruise_is_the_driveline_locked_in_gear_as_one_rigid_body(gear, throttle):
    """The rigid cruise's acceleration is the locked driveline's: 2 s of the full model at a held
    throttle end within 0.5 % of the speed change the rigid body integrates."""
    p = DDCTParams(vehicle_mass=1800.0)
    odd, even = (gear, gear + 1) if gear % 2 else (gear + 1, gear)
    if gear == 6:
        odd, even = 5, 6
    v0 = 40.0 / 3.6 * gear ** 0.5
    dl = Driveline(1, p)
    init = dl.reset(odd, even, 1 if gear % 2 else 2, v0, throttle)
    for _ in range(200):
        dl.step(init["force"], init["throttle"])
    cars, engine = RigidCars.of([p]), EngineMap(p)
    rows, g = np.zeros(1, dtype=np.int64), np.array([gear])
    v = np.array([v0])
    for _ in range(2000):
        omega = cars.ratio[0, gear] * v / p.wheel_radius
        force = engine.torque(omega, np.array([throttle])) * cars.ratio[0, gear] / p.wheel_radius
        v = v + 1e-3 * rigid_acceleration(cars, rows, g, v, force)
    assert abs(dl.signal("v")[0] - v[0]) < 0.005 * abs(v[0] - v0) + 1e-4


def test_a_cruise_step_follows_the_trace_and_brakes_a_car_with_open_clutches_to_a_stop():
    p = DDCTParams()
    cars, engine, driver = RigidCars.of([p, p]), EngineMap(p), DriverParams()
    rows, gear = np.arange(2), np.array([3, 0])
    v = np.array([14.0, 1.0])
    integral = np.zeros(2)
    for _ in range(100):
        step = cruise_step(cars, cars, engine, driver, rows, gear, v, integral, np.array([15.0, 3.0]),
                           np.array([15.0, 3.0]), np.full(2, 0.1))
        v, integral = step.v, step.integral
    assert abs(v[0] - 15.0) < 0.05 and 0.0 < step.pedal[0] < 1.0
    assert v[1] == 0.0 and step.pedal[1] == 0.0


def test_the_cruises_cooling_at_once_is_its_steps_one_by_one_and_heats_no_node():
    """CruiseCooling takes n fine and m coarse backward Euler steps at once: the same
    temperatures and heat lost as the steps one by one, no node beyond its start range and the
    ambient (why a calm car's steps may wait), and the Python-float mirror bit for bit alike."""
    params = ThermalParams()
    cooling = CruiseCooling(params, 3, 0.1, 0.5)
    rng = np.random.default_rng(0)
    nodes = rng.uniform(40.0, 240.0, (3, 6))
    estimate = nodes + rng.uniform(-5.0, 5.0, (3, 6))
    cooling.pending[:] = [[7, 0], [0, 40], [25, 13]]
    truth, est, lost = cooling.taken(np.arange(3), nodes, estimate)
    for k, (fine, coarse) in enumerate(cooling.pending.tolist()):
        x, e, total = nodes[k:k + 1], estimate[k:k + 1], 0.0
        for dt in [0.1] * fine + [0.5] * coarse:
            m = StepMatrices.of(params, dt)
            e = thermal_step(m, e, np.zeros((1, 2)))[0]
            x, step_lost = thermal_step(m, x, np.zeros((1, 2)))
            total += float(step_lost[0])
        np.testing.assert_allclose(truth[k], x[0], rtol=1e-12)
        np.testing.assert_allclose(est[k], e[0], rtol=1e-12)
        assert lost[k] == pytest.approx(total, rel=1e-9) and lost[k] > 0.0
        assert truth[k].max() <= nodes[k].max() and truth[k].min() >= min(nodes[k].min(), params.ambient_c)
    m = cooling.pending_matrix(25, 13)
    assert times(nodes[2].tolist(), m.tolist()) == rows_times(nodes[2:3], m)[0].tolist()
    assert times(nodes[2].tolist(), m.tolist()) == rows_times(nodes, np.stack([m] * 3))[2].tolist()
    assert dot(nodes[1].tolist(), cooling.capacities.tolist()) == rows_dot(nodes, cooling.capacities)[1]
    assert cooling.is_calm(np.array([[240.0] * 6, [251.0] * 6]), np.array([245.0, 300.0])).tolist() == [True, False]
