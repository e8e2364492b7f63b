"""The clutch thermal network: parameters, energy balance (alone and in the env), the env's
thermal info and reset option, and the calibration targets of docs/physics.md, Clutch heat."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.thermal import suite_rises
from ddct_gym import observation as ob
from ddct_gym import suites
from ddct_gym.env import THERMAL_KEYS, DDCTShiftEnv, DDCTShiftVectorEnv
from ddct_gym.params import DDCTParams
from ddct_gym.scenarios import ScenarioDistribution
from ddct_gym.thermal import (
    AIR,
    CENTRE,
    INTERFACE,
    PLATE,
    ThermalNetwork,
    ThermalParams,
    bulk_cooling_time_constant,
    launch_peaks,
    launch_series,
    start_temperatures,
)

BALANCE = 1e-9  # relative: |W - stored - lost| over |W| + |stored| + |lost|


def residual(work: np.ndarray, stored: np.ndarray, lost: np.ndarray) -> np.ndarray:
    """The energy account's relative residual."""
    work, stored, lost = (np.asarray(x, dtype=float) for x in (work, stored, lost))
    return np.abs(work - stored - lost) / np.maximum(np.abs(work) + np.abs(stored) + np.abs(lost), 1e-300)


# ---------------------------------------------------------------- parameters
@pytest.mark.parametrize("field, value", [
    ("interface_heat_capacity_j_per_k", 0.0), ("plate_air_w_per_k", -1.0), ("air_heat_capacity_j_per_k", np.nan),
    ("interface_heat_share", 1.5), ("ambient_c", 500.0), ("start_c", np.inf), ("centre_air_w_per_k", True),
])
def test_params_are_validated(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"ThermalParams.{field}"):
        ThermalParams(**{field: value})


def test_network_is_symmetric_and_conducts_to_ambient_only_from_air() -> None:
    p = ThermalParams()
    g = p.conductances()
    assert np.array_equal(g, g.T) and np.all(np.diag(g) == 0)
    np.testing.assert_allclose(p.system_matrix().sum(axis=0), p.ambient_conductances(), atol=1e-12)
    assert np.flatnonzero(p.ambient_conductances()).tolist() == [AIR]
    assert g[INTERFACE[0], PLATE[0]] > 0 and g[INTERFACE[0], CENTRE] > 0 and g[INTERFACE[0], PLATE[1]] == 0


def test_start_temperatures_per_clutch() -> None:
    t = start_temperatures(ThermalParams(), np.array([[100.0, 60.0]]))[0]
    assert t[[INTERFACE[0], PLATE[0]]].tolist() == [100.0, 100.0]
    assert t[[INTERFACE[1], PLATE[1]]].tolist() == [60.0, 60.0]
    assert t[CENTRE] == 80.0 and t[AIR] == ThermalParams().start_c


# ---------------------------------------------------------------- energy balance, the model alone
def test_energy_balance_random_heat_pulses() -> None:
    """Random pulses on both clutches, resets in between and random start temperatures: the
    heat put in equals the heat stored plus the heat lost, per vehicle, at every step."""
    rng = np.random.default_rng(3)
    n = 16
    net = ThermalNetwork(n, ThermalParams(ambient_c=-10.0), dt=0.01)
    net.reset(np.arange(n), rng.uniform(-40.0, 400.0, (n, 2)))
    work_total = np.zeros(n)
    for step in range(3000):
        work = rng.exponential(50.0, (n, 2)) * (rng.random((n, 2)) < 0.2)
        net.step(work)
        work_total += work.sum(axis=1)
        assert residual(work_total, net.heat_stored, net.heat_lost).max() < BALANCE
        if step % 700 == 699:
            idx = rng.choice(n, 5, replace=False)
            net.reset(idx, rng.uniform(20.0, 300.0, (5, 2)))
            work_total[idx] = 0.0
            assert np.all(net.heat_stored[idx] == 0) and np.all(net.heat_lost[idx] == 0)
    assert np.abs(net.heat_lost).min() > 0  # the balance is not trivially closed by a lossless run


def test_steady_state_loses_what_comes_in() -> None:
    """Under a constant friction power the network settles where the ambient takes it all."""
    p = ThermalParams()
    net = ThermalNetwork(1, p, dt=10.0)
    power = 200.0  # W on CL2
    for _ in range(2000):
        net.step(np.array([[0.0, power * 10.0]]))
    before = net.heat_lost[0]
    net.step(np.array([[0.0, power * 10.0]]))
    assert net.heat_lost[0] - before == pytest.approx(power * 10.0, rel=1e-6)
    assert net.temps[0, AIR] == pytest.approx(p.ambient_c + power / p.air_ambient_w_per_k, rel=1e-6)


# ---------------------------------------------------------------- calibration
def test_calibration_standard_engagement_raises_interface_25_to_40_c() -> None:
    r = suite_rises("standard")
    window = (r["work"] >= 500.0) & (r["work"] <= 4000.0)
    assert window.sum() >= 10
    assert 25.0 <= r["rise"][window].mean() <= 40.0
    assert np.max(np.abs(r["residual"]) / r["scale"]) < BALANCE


def test_calibration_a_launch_on_12_percent_stays_below_250_c_and_ten_in_a_row_pass_it() -> None:
    from baselines import LaunchController
    from ddct_gym.launch_rollout import launch_rollout

    peaks = launch_rollout(LaunchController(), suites.load("launch_abuse")).metrics["peak_temp"]
    assert peaks[0] < 250.0 < peaks[-1]
    assert np.all(np.diff(peaks) > 0)


def test_calibration_standard_shifts_stay_below_the_fade_onset_and_launches_below_their_energy_share() -> None:
    """From the default start every standard-suite shift stays below the fade onset; a launch,
    which slips for seconds, raises the interface by less per kJ than a shift does."""
    from baselines import LaunchController
    from ddct_gym.launch_rollout import launch_rollout

    r = suite_rises("standard")
    assert np.max(r["rise"]) + ThermalParams().start_c < DDCTParams().fade_onset_c
    launches = launch_rollout(LaunchController(), suites.load("launch")).metrics
    window = (r["work"] >= 500.0) & (r["work"] <= 4000.0)
    assert np.max(launches["temp_rise"] / launches["friction_work"]) < np.mean(r["rise"][window] / r["work"][window])


def test_emulated_launches_build_up_the_bulk() -> None:
    t, temps, net = launch_series()
    peaks = launch_peaks(t, temps)
    assert peaks[0] < 250.0 < peaks[-1]
    assert np.all(np.diff(peaks) > 0)  # the bulk builds up from launch to launch
    assert temps[:, INTERFACE[1]].max() < peaks[-1]  # CL2 only warms through the centre plate
    assert residual(net.heat_in, net.heat_stored, net.heat_lost)[0] < BALANCE


def test_calibration_bulk_cools_in_minutes() -> None:
    tau = bulk_cooling_time_constant()
    assert 5 * 60 <= tau <= 30 * 60
    fast, *_, slow = ThermalParams().time_constants()
    assert slow == pytest.approx(tau, rel=0.05)
    assert fast < 10.0  # the interface (and air) follow within seconds


# ---------------------------------------------------------------- the env
def test_thermal_info_only_when_on() -> None:
    _, info = DDCTShiftEnv().reset(seed=0)
    assert not set(THERMAL_KEYS) & set(info)
    env = DDCTShiftEnv(thermal=True)
    _, info = env.reset(seed=0)
    start = ThermalParams().start_c
    assert info["temp_cl1"] == info["temp_cl2"] == start and info["heat_stored"] == info["heat_lost"] == 0.0
    _, info = DDCTShiftVectorEnv(3, thermal={"start_c": 60.0}).reset(seed=0)
    assert np.all(info["temp_cl1"] == 60.0) and np.all(info["_heat_lost"])


def test_thermal_leaves_every_other_figure_bit_identical() -> None:
    """Without fade the thermal states only read the friction work: the observation (but for
    the temperature estimates it gains at its end), the rewards and the rest of the info are
    the same to the bit with the network on, though random actions heat the facings far."""
    runs = []
    for thermal in (False, True):
        env = DDCTShiftVectorEnv(8, thermal={"start_c": 150.0} if thermal else False, randomize="wide",
                                 params={"fade_depth": 0.0})
        obs, _ = env.reset(seed=5)
        assert obs.shape == (8, ob.THERMAL_SIZE if thermal else ob.SIZE)
        rng = np.random.default_rng(1)
        trace = [obs[:, :ob.SIZE]]
        for _ in range(120):
            obs, reward, term, _, info = env.step(rng.uniform(-1, 1, (8, 3)).astype(np.float32))
            trace += [obs[:, :ob.SIZE], reward, term, info["friction_work"], info["omega_e"], info["mu_cl1"]]
        runs.append(trace)
        if thermal:
            assert info["temp_cl1"].max() > DDCTParams().fade_onset_c
    assert all(np.array_equal(a, b) for a, b in zip(*runs, strict=True))


def test_shifts_below_the_fade_onset_are_unchanged() -> None:
    """From the default start every standard-suite shift stays below the fade onset: its figures
    are the same to the bit with the thermal network (and its fade) on. From a hot start the
    shifts that pass the onset (the full-pedal low-gear upshifts) lose friction and move."""
    from baselines import PaperController
    from ddct_gym.rollout import rollout

    scenarios = suites.load("standard")
    off, on = (rollout(PaperController(), scenarios, {"thermal": thermal}) for thermal in (False, True))
    for key, value in off.metrics.items():
        assert np.array_equal(value, on.metrics[key], equal_nan=True), key
    hot_start = 150.0
    hot = rollout(PaperController(), scenarios, {"thermal": {"start_c": hot_start}})
    peak = suite_rises(thermal=ThermalParams(start_c=hot_start))["rise"] + hot_start
    cool = peak < DDCTParams().fade_onset_c
    assert 0 < (~cool).sum() < len(scenarios) // 2
    assert np.array_equal(off.metrics["friction_work"][cool], hot.metrics["friction_work"][cool])
    assert not np.array_equal(off.metrics["friction_work"][~cool], hot.metrics["friction_work"][~cool])


@pytest.mark.parametrize("option, expected", [(150.0, (150.0, 150.0)), ([120.0, 40.0], (120.0, 40.0)),
                                              ((-40, 400), (-40.0, 400.0))])
def test_reset_option_clutch_temperature(option: object, expected: tuple[float, float]) -> None:
    env = DDCTShiftEnv(thermal=True)
    _, info = env.reset(seed=0, options={"shift": "1-2", "clutch_temperature": option})
    assert (info["temp_cl1"], info["temp_cl2"]) == expected
    _, info = env.reset(seed=0)  # the option does not outlive its reset
    assert (info["temp_cl1"], info["temp_cl2"]) == (ThermalParams().start_c,) * 2


@pytest.mark.parametrize("option, message", [
    (float("nan"), "finite"), (401.0, "-40..400"), (-41, "-40..400"), ([1.0, 2.0, 3.0], "pair"),
    ("hot", "temperature in C"), ([80.0, None], "CL2"), (True, "finite"), ({"cl1": 80}, "temperature in C"),
])
def test_reset_option_clutch_temperature_is_validated(option: object, message: str) -> None:
    with pytest.raises(ValueError, match="clutch_temperature") as e:
        DDCTShiftEnv(thermal=True).reset(seed=0, options={"clutch_temperature": option})
    assert message in str(e.value)


def test_suites_may_carry_clutch_temperature() -> None:
    scen = [{"shift": "1-2", "pedal": 0.5, "seed": 1, "clutch_temperature": [200.0, 90.0]}]
    assert suites.validate(scen)[0]["clutch_temperature"] == [200.0, 90.0]
    with pytest.raises(ValueError, match=r"scenario 0.*clutch_temperature"):
        suites.validate([{**scen[0], "clutch_temperature": 1000.0}])
    drawn = ScenarioDistribution().draw(np.random.default_rng(0), DDCTParams(), {"clutch_temperature": 30})
    assert drawn.clutch_temperature == (30.0, 30.0)


def test_single_env_energy_balance_over_episodes_wide() -> None:
    """Whole episodes of random actions (clutch events included) under the wide randomization,
    at random start temperatures: the account closes at every step."""
    env = DDCTShiftEnv(thermal=True, randomize="wide")
    rng = np.random.default_rng(2)
    episodes = 0
    for episode in range(12):
        env.reset(seed=episode, options={"clutch_temperature": list(rng.uniform(20, 300, 2))})
        done = False
        while not done:
            action = env.initial_action() if rng.random() < 0.3 else rng.uniform(-1, 1, 3).astype(np.float32)
            _, _, done, _, info = env.step(action)
            assert residual(info["friction_work"], info["heat_stored"], info["heat_lost"]) < BALANCE
        episodes += info["friction_work"] > 0
    assert episodes >= 10


@pytest.mark.parametrize("randomize", [False, "wide"])
def test_vector_env_energy_balance_with_autoresets(randomize: bool | str) -> None:
    """The vector env under the paper controller and random actions, with autoresets: every
    sub-env's account closes at every step and in each ended episode's final info, and the
    next episode's account starts at zero."""
    from baselines import PaperController

    n = 12
    env = DDCTShiftVectorEnv(n, thermal=True, randomize=randomize)
    obs, _ = env.reset(seed=7)
    controller, rng = PaperController(), np.random.default_rng(4)
    ended_total = 0
    for _ in range(500):
        action = controller.predict(obs)[0]
        noisy = rng.random(n) < 0.3
        action[noisy] = rng.uniform(-1, 1, (noisy.sum(), 3))
        obs, _, term, trunc, info = env.step(action)
        assert residual(info["friction_work"], info["heat_stored"], info["heat_lost"]).max() < BALANCE
        ended = term | trunc
        if ended.any():
            final = info["final_info"]
            assert residual(final["friction_work"], final["heat_stored"], final["heat_lost"])[ended].max() < BALANCE
            assert np.all(final["friction_work"][ended] > 0)
            for key in ("friction_work", "heat_stored", "heat_lost"):
                assert np.all(info[key][ended] == 0.0)
            assert np.all(info["temp_cl1"][ended] == ThermalParams().start_c)
            ended_total += ended.sum()
    assert ended_total >= 2 * n
