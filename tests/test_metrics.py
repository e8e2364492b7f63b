"""Metric functions against hand-computed cases."""

import numpy as np
import pytest

from ddct_gym import metrics


def test_jerk_peak_and_rms_of_a_known_acceleration_trace():
    # 10 ms steps: a rises 0 -> 0.05 -> 0.15 -> 0.15 -> 0.05 m/s^2: J = 0, 5, 10, 0, -10 m/s^3.
    a = np.array([0.0, 0.05, 0.15, 0.15, 0.05])
    np.testing.assert_allclose(metrics.jerk(a), [0, 5, 10, 0, -10], atol=1e-12)
    assert metrics.peak_jerk(a) == pytest.approx(10.0)
    assert metrics.rms_jerk(a) == pytest.approx(np.sqrt((25 + 100 + 0 + 100) / 4))


def test_vibration_dose_value_of_a_constant_offset():
    # (a - a_pre) = 2 for 100 steps of 10 ms: VDV = (16 * 1 s)^(1/4) = 2.
    a = np.full(100, 2.5)
    assert metrics.vibration_dose_value(a, 0.5) == pytest.approx(2.0)


def test_torque_hole_ignores_the_upshift_step_and_measures_the_dip():
    # Upshift: 300 N m before, 180 after; the trace dips to 150: hole 30, not 150.
    t = np.array([300, 290, 250, 150, 170, 180, 180.0])
    assert metrics.torque_hole(t, 300.0, 180.0) == pytest.approx(30.0)
    assert metrics.torque_hole(np.array([300, 250, 180.0]), 300.0, 180.0) == 0.0


def test_normalized_friction_work_and_speed_change():
    dw = metrics.shift_speed_change(12.894, 7.675, 15.2)
    assert dw == pytest.approx((12.894 - 7.675) * 15.2)
    w = 0.5 * (0.33 + 0.1) * dw**2
    assert metrics.normalized_friction_work(w, 0.33, 0.1, dw) == pytest.approx(1.0)


def test_friction_work_equals_the_integral_of_slip_power():
    # CL2 slips under a constant force while CL1 stays locked: W2 = n mu F r_f2 * integral |s2| dt.
    from ddct_gym.driveline import Driveline

    dl = Driveline(1, substeps=50, record=True)
    init = dl.reset(1, 2, 1, 17.51 / 3.6, 0.3)
    p = dl.params
    force = np.array([[init["force"][0, 0] * 3.0, 1000.0]])
    integral = 0.0
    for _ in range(30):
        dl.step(force, init["throttle"])
        states = dl.last_substeps[0]  # theta_in, omega_e, omega_in, omega_out, theta_out, omega_w
        slip2 = states[:, 2] - dl.ratios[0, 1] * states[:, 3]
        integral += np.trapezoid(np.abs(slip2), dx=dl.h)
    assert dl.lock[0] == 1 and dl.events == []
    expected = p.n_surfaces * p.mu_kinetic * 1000.0 * p.friction_radius_cl2 * integral
    assert dl.friction_work[0, 1] == pytest.approx(expected, rel=1e-5)
    assert dl.friction_work[0, 0] == pytest.approx(0.0, abs=1e-9)


def test_comfort_share_counts_only_shifts_that_succeed():
    peak = np.array([3.0, 12.0, 9.9, 10.0])
    assert metrics.comfort_share(peak, np.ones(4, dtype=bool)) == 0.75
    assert metrics.comfort_share(peak, np.array([True, True, False, True])) == 0.5
    with pytest.raises(ValueError, match="shape"):
        metrics.comfort_share(peak, np.ones(3, dtype=bool))


def test_a_policy_that_never_shifts_is_never_comfortable():
    """Holding the old gear (the zero action of the shift mode holds both forces) runs into the time
    limit without a jerk; those shifts fail, and none counts as within the comfort bound."""
    from ddct_gym import suites
    from ddct_gym.rollout import rollout, summarize

    class Hold:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.zeros((len(obs), 3), dtype=np.float32), state

    result = rollout(Hold(), suites.load("standard")[::8], {"action_mode": "shift"})
    assert set(result.failure) == {"timeout"}
    assert (result.metrics["peak_jerk"] <= metrics.COMFORT_JERK).all()  # smooth, but no shift
    assert not result.metrics["comfort"].any() and summarize(result)["comfort_share"] == 0.0


def test_suites_ship_as_generated_and_round_trip(tmp_path):
    from ddct_gym import suites

    for name in suites.SUITES:
        assert suites.load(name) == suites.generate(name), f"{name}.json differs from its generator"
    assert len(suites.load("paper")) == 2 and len(suites.load("standard")) == 40
    assert len(suites.load("robust")) == 40 * suites.ROBUST_DRAWS
    seeds = [s["seed"] for name in suites.SUITES for s in suites.load(name)]
    assert min(seeds) >= suites.EVAL_SEED_BASE
    custom = [{"shift": "3-4", "pedal": 0.5, "speed_kmh": 40.0, "grade": 0.02, "params": {"vehicle_mass": 1800.0},
               "seed": 7}]
    suites.save(custom, tmp_path / "mine.json")
    assert suites.load(tmp_path / "mine.json") == custom
    for bad in ([], [{"shift": "9-8", "seed": 1}], [{"shift": "1-2"}], [{"shift": "1-2", "seed": 1, "colour": 3}],
                [{"shift": "1-2", "seed": 1, "params": {"mass": 3}}]):
        (tmp_path / "bad.json").write_text(__import__("json").dumps(bad))
        with pytest.raises(ValueError):
            suites.load(tmp_path / "bad.json")


def test_held_out_randomized_suites_share_the_robust_layout_but_not_its_draws_or_seeds():
    from ddct_gym import suites

    robust = suites.load("robust")
    held_out = suites.randomized(271_828, 3, seed_offset=100_000)
    assert [(s["shift"], s["pedal"]) for s in held_out] == [(s["shift"], s["pedal"]) for s in robust]
    assert all(a["params"] != b["params"] for a, b in zip(held_out, robust, strict=True))
    assert not {s["seed"] for s in held_out} & {s["seed"] for s in robust}
    assert min(s["seed"] for s in held_out) >= 1_000_000_000
    mass = np.array([s["params"]["vehicle_mass"] for s in held_out])
    assert ((mass >= 1660 * 0.85) & (mass <= 1660 * 1.15)).all()


def test_the_env_measures_jerk_as_the_metrics_define_it():
    """The env computes each step's jerk inline (its reward, its peak_jerk info); over a whole
    shift it agrees with ddct_gym.metrics on the recorded acceleration trace."""
    from baselines import PaperController
    from ddct_gym import suites
    from ddct_gym.rollout import rollout

    result = rollout(PaperController(time_scale=0.5), suites.load("standard")[::4])
    for i in range(len(result.scenarios)):
        trace = result.trace(i)
        np.testing.assert_allclose(metrics.jerk(trace["accel"])[1:], trace["jerk"][1:], rtol=1e-9, atol=1e-9)
        assert metrics.peak_jerk(trace["accel"]) == pytest.approx(result.metrics["peak_jerk"][i], rel=1e-9)
    assert metrics.comfort_share(result.metrics["peak_jerk"], result.metrics["success"]) == np.mean(
        result.metrics["comfort"])


def test_the_comfort_front_is_the_least_work_of_the_settings_at_least_as_comfortable():
    from ddct_gym.metrics import comfort_front_work

    comfort, work = np.array([0.5, 0.8, 0.9, 0.7]), np.array([900.0, 1400.0, 2000.0, 1500.0])
    assert comfort_front_work(0.8, comfort, work) == 1400.0  # 0.9 costs more; 0.7 is not enough
    assert comfort_front_work(0.75, comfort, work) == 1400.0  # no interpolation: a setting must reach it
    assert comfort_front_work(0.1, comfort, work) == 900.0
    assert np.isnan(comfort_front_work(0.95, comfort, work))  # more comfortable than every setting
    with pytest.raises(ValueError, match="shape"):
        comfort_front_work(0.5, comfort, work[:2])


def test_shift_groups_split_power_on_shifts_by_pedal_band():
    from ddct_gym.rollout import BANDED_GROUPS, banded_group, shift_group

    assert shift_group(0.05, True) == banded_group(0.05, False) == "power-off"
    assert banded_group(0.1, True) == "power-on upshift, pedal < 0.4"
    assert banded_group(0.4, False) == "power-on downshift, pedal 0.4-0.7"
    assert banded_group(0.7, False) == banded_group(1.0, False) == "power-on downshift, pedal > 0.7"
    assert len(BANDED_GROUPS) == 6 and all(banded_group(p, u) in BANDED_GROUPS for p in (0.2, 0.5, 0.9)
                                           for u in (True, False))
