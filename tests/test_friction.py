"""Friction that moves: mu(T) and the slip-speed table, their parameters and randomization,
the env's mu info, the control unit's temperature estimates and the temperature reward."""

from __future__ import annotations

import numpy as np
import pytest

from ddct_gym.env import DDCTShiftEnv, DDCTShiftVectorEnv, RewardWeights
from ddct_gym.friction import fade_curve, slip_factor
from ddct_gym.launch import DDCTLaunchEnv
from ddct_gym.params import DDCTParams
from ddct_gym.scenarios import Randomization, ScenarioDistribution, randomized_options
from ddct_gym.thermal import ThermalParams


def test_fade_is_flat_to_the_onset_then_loses_its_depth_at_350_c() -> None:
    p = DDCTParams()
    f = fade_curve(p, np.array([25.0, 200.0, 250.0, 300.0, 350.0, 400.0, 1000.0]))
    np.testing.assert_allclose(f, [1.0, 1.0, 1.0, 0.85, 0.7, 0.55, 0.4])
    assert fade_curve(p.replace(fade_depth=0.0), np.array([390.0]))[0] == 1.0
    deep = p.replace(fade_onset_c=300.0, fade_depth=0.4)
    assert fade_curve(deep, np.array([299.0, 350.0]))[1] == pytest.approx(0.6)


@pytest.mark.parametrize("field, value", [("fade_onset_c", 0.0), ("fade_onset_c", 350.0), ("fade_depth", 0.7),
                                          ("fade_depth", float("nan"))])
def test_fade_parameters_are_validated(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        DDCTParams(**{field: value})


def test_slip_table_interpolates_and_is_validated() -> None:
    nodes, factors = (0.0, 10.0, 100.0), (1.0, 0.9, 0.8)
    np.testing.assert_allclose(slip_factor(np.array([0.0, -5.0, 55.0, 500.0]), nodes, factors), [1, 0.95, 0.85, 0.8])
    assert np.all(slip_factor(np.array([3.0]), (), ()) == 1.0)
    for bad in ({"slip_speed_nodes_rad_s": (1.0, 2.0), "slip_friction_factors": (1.0, 1.0)},
                {"slip_speed_nodes_rad_s": (0.0,), "slip_friction_factors": (1.0,)},
                {"slip_speed_nodes_rad_s": (0.0, 5.0), "slip_friction_factors": (1.0, 0.0)},
                {"slip_speed_nodes_rad_s": (0.0, 5.0), "slip_friction_factors": (1.0, 1.2)}):
        with pytest.raises(ValueError, match="slip"):
            DDCTParams(**bad)


def test_hot_start_fades_the_locked_clutch_and_info_shows_it() -> None:
    """A 350 C start takes the depth off both coefficients of the hot clutch from the start;
    its clamp is set from the faded friction, so the start still holds."""
    env = DDCTShiftEnv(thermal=True)
    _, info = env.reset(seed=0, options={"shift": "1-2", "pedal": 0.6, "clutch_temperature": [350.0, 80.0]})
    assert info["mu_cl1"] == pytest.approx(0.3 * 0.7) and info["mu_cl2"] == 0.3 and info["lock"] == 1
    cold = DDCTShiftEnv(thermal=True)
    _, cold_info = cold.reset(seed=0, options={"shift": "1-2", "pedal": 0.6})
    assert info["F1"] == pytest.approx(cold_info["F1"] / 0.7)
    _, _, _, _, info = env.step(env.initial_action())
    assert info["lock"] == 1


def test_slip_table_moves_the_kinetic_coefficient_without_thermal() -> None:
    table = {"slip_speed_nodes_rad_s": [0.0, 100.0], "slip_friction_factors": [1.0, 0.8]}
    env = DDCTShiftVectorEnv(2, params=table)
    env.reset(seed=0, options={"shift": "1-2", "pedal": 0.5})
    _, _, _, _, info = env.step(np.tile(np.array([[-1.0, 0.2, 0.0]], dtype=np.float32), (2, 1)))
    slip2 = np.abs(info["omega_in"] - info["omega_cl2"])
    np.testing.assert_allclose(info["mu_cl2"], 0.3 * (1.0 - 0.2 * np.minimum(slip2 / 100.0, 1.0)))
    with pytest.raises(ValueError, match="slip-speed table"):
        env.reset(seed=0, options={"params": {"slip_speed_nodes_rad_s": [0.0, 10.0],
                                              "slip_friction_factors": [1.0, 0.9]}})


def test_randomized_fade_draws_only_when_on() -> None:
    """Streams stay aligned: a randomization without the fade factors draws what it drew before."""
    nominal, base = DDCTParams(), Randomization()
    a = randomized_options(base, np.random.default_rng(5), nominal)
    rng = np.random.default_rng(5)
    b = randomized_options(Randomization(fade_onset=(220.0, 280.0), fade_depth=(0.2, 0.4)), rng, nominal)
    assert {k: v for k, v in b["params"].items() if not k.startswith("fade")} == a["params"]
    assert 220.0 <= b["params"]["fade_onset_c"] <= 280.0 and 0.2 <= b["params"]["fade_depth"] <= 0.4
    d = ScenarioDistribution(randomization=Randomization(fade_onset=(220.0, 280.0), fade_depth=(0.2, 0.4)))
    onsets = {d.draw(np.random.default_rng(k), nominal).params.fade_onset_c for k in range(20)}
    assert len(onsets) == 20 and min(onsets) >= 220.0
    with pytest.raises(ValueError, match="fade_onset"):
        Randomization(fade_onset=(200.0, 360.0))


def test_distribution_draws_start_temperatures() -> None:
    d = ScenarioDistribution(clutch_temperature_range=(50.0, 250.0))
    temps = np.array([d.draw(np.random.default_rng(k), DDCTParams()).clutch_temperature for k in range(50)])
    assert temps.min() >= 50.0 and temps.max() <= 250.0 and np.ptp(temps[:, 0] - temps[:, 1]) > 50.0
    env = DDCTShiftEnv(thermal=True, clutch_temperature_range=(150.0, 150.0))
    assert env.reset(seed=0)[1]["temp_cl2"] == 150.0
    assert env.reset(seed=0, options={"clutch_temperature": 60.0})[1]["temp_cl2"] == 60.0
    with pytest.raises(ValueError, match="clutch_temperature_range"):
        ScenarioDistribution(clutch_temperature_range=(100.0, 500.0))


def test_temperature_estimate_tracks_nominal_friction_and_drifts_off_it() -> None:
    """On the nominal car the control unit's estimate follows the true interface temperature
    closely through a launch; with 20 % more friction than it assumes, it reads cold."""
    from baselines.launch_controller import LaunchController

    gaps, rises = [], []
    for mu in (0.3, 0.36):
        env = DDCTLaunchEnv()
        obs, info = env.reset(seed=0, options={"pedal": 0.6, "grade": 0.0,
                                               "params": {"mu_kinetic": mu, "mu_static": mu}})
        controller, done = LaunchController(), False
        peak_true = peak_est = 0.0
        while not done:
            obs, _, done, _, info = env.step(controller.predict(obs)[0])
            peak_true = max(peak_true, info["temp_cl1"])
            peak_est = max(peak_est, float(obs[-2]) * 300.0)
        gaps.append(peak_est - peak_true)
        rises.append(peak_true - ThermalParams().start_c)
    assert abs(gaps[0]) < 5.0 and gaps[1] < -0.1 * rises[1]  # the estimate misses a tenth of the rise or more


def test_temperature_reward_sums_to_the_weight_times_the_peak_excess() -> None:
    w = RewardWeights(temperature=0.1, temperature_threshold_c=150.0)
    from baselines.launch_controller import LaunchController

    env = DDCTLaunchEnv(reward_weights=w)
    obs, _ = env.reset(seed=0, options={"pedal": 0.8, "grade": 0.0})
    controller, total, peak, done = LaunchController(), 0.0, 0.0, False
    while not done:
        obs, _, done, _, info = env.step(controller.predict(obs)[0])
        total += info["reward_temperature"]
        peak = max(peak, info["temp_cl1"], info["temp_cl2"])
    assert peak > 160.0
    assert total == pytest.approx(-0.1 * min(peak - 150.0, w.temperature_cap_c), rel=1e-9)
    with pytest.raises(ValueError, match="thermal"):
        DDCTShiftEnv(reward_weights={"temperature": 0.1})
