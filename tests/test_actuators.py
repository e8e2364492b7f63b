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


def _wide_run(in_substep: bool, record: bool, n: int = 96, steps: int = 110) -> tuple[np.ndarray, list, np.ndarray]:
    """Episodes of the wide randomization (per-vehicle clutch lag and rate limit) under the
    paper controller with random actions mixed in; the trajectory of every observable."""
    from baselines import PaperController
    from ddct_gym.env import DDCTShiftVectorEnv

    env = DDCTShiftVectorEnv(num_envs=n, randomize="wide")
    dl = env.core.driveline
    dl.record = record
    if in_substep:  # the loop that resolves each event in its own substep
        dl._substeps_actuated = dl._substeps_engine_lag
    obs, _ = env.reset(seed=3)
    controller, rng = PaperController(), np.random.default_rng(0)
    out = []
    for _ in range(steps):
        action = controller.predict(obs)[0]
        action = np.where(rng.random((n, 1)) < 0.2, rng.uniform(-1, 1, (n, 3)), action).astype(np.float32)
        obs, reward, *_ = env.step(action)
        out.append(np.concatenate([dl.state.ravel(), dl.friction_work.ravel(), dl.lock, dl.signals.ravel(),
                                   dl.force.ravel(), obs.ravel(), reward]))
    return np.array(out), dl.events, dl.last_substeps


@pytest.mark.parametrize("record", [False, True])
def test_clutch_dynamics_with_events_deferred_equal_events_resolved_in_their_substep(record):
    """Every substep's clutch inputs are computed first and events wait for one batched
    resolution per pass; bit for bit the same as resolving each in the substep it occurs in
    (unlocks at a substep's start, locks and reversals within one)."""
    deferred, events, substeps = _wide_run(False, record)
    in_substep, events_ref, substeps_ref = _wide_run(True, record)
    np.testing.assert_array_equal(deferred, in_substep)
    if record:
        assert sorted(events) == sorted(events_ref)
        assert {kind[:-1] for _, _, kind in events} == {"lock", "unlock", "reverse"}
        np.testing.assert_array_equal(substeps, substeps_ref)
