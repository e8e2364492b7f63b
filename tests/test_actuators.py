"""Optional actuator dynamics: clutch force lag and rate limit, engine torque lag."""

import numpy as np
import pytest

from ddct_gym.driveline import ActuatorConfig, Driveline


def _step_response(config: ActuatorConfig, steps: int = 30) -> tuple[Driveline, list[float]]:
    dl = Driveline(1, actuators=config)
    init = dl.reset(1, 2, 1, 17.51 / 3.6, 0.3)
    command = init["force"].copy()
    command[0, 1] = 3000.0  # step the open clutch's force command
    forces = []
    for _ in range(steps):
        dl.step(command, init["throttle"])
        forces.append(dl.force[0, 1])
    return dl, forces


def test_actuators_are_off_by_default_and_a_force_step_is_immediate():
    assert Driveline(1).actuators is None
    _, forces = _step_response(ActuatorConfig())
    assert forces[0] == 3000.0


def test_first_order_clutch_lag_follows_its_time_constant():
    tau = 0.05
    _, forces = _step_response(ActuatorConfig(clutch_time_constant=tau), steps=10)
    # Updated once per 1 ms substep: after k substeps F = 3000 (1 - exp(-k h / tau)).
    for k, f in enumerate(forces, start=1):
        assert f == pytest.approx(3000.0 * (1.0 - np.exp(-k * 0.01 / tau)), rel=1e-9)


def test_rate_limit_bounds_the_force_slope():
    _, forces = _step_response(ActuatorConfig(clutch_rate_limit=50_000.0), steps=8)
    np.testing.assert_allclose(forces[:5], [500.0, 1000.0, 1500.0, 2000.0, 2500.0])
    assert forces[6] == 3000.0


def test_engine_torque_lag_delays_a_throttle_step():
    dl = Driveline(1, actuators=ActuatorConfig(engine_time_constant=0.1))
    init = dl.reset(1, 2, 1, 30 / 3.6, 0.2)
    t0 = dl.signal("T_e")[0]
    dl.step(init["force"], np.array([0.8]))
    demand = dl.engine.torque(dl.signal("omega_e"), np.array([0.8]))[0]
    rise = (dl.signal("T_e")[0] - t0) / (demand - t0)
    assert rise == pytest.approx(1.0 - np.exp(-0.01 / 0.1), rel=0.02)


def test_bad_actuator_settings_raise():
    with pytest.raises(ValueError, match="time constants"):
        ActuatorConfig(clutch_time_constant=-1.0)
    with pytest.raises(ValueError, match="rate_limit"):
        ActuatorConfig(clutch_rate_limit=0.0)
