"""DDCTLaunch-v0: the contract (checkers, autoreset, determinism, bad input), the standstill
start, the energy account with fading friction, the launch suites and the launch controller."""

from __future__ import annotations

import math

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from baselines.launch_controller import LaunchController
from ddct_gym import observation as ob
from ddct_gym import suites
from ddct_gym.launch import LAUNCH_LIMIT, DDCTLaunchEnv, DDCTLaunchVectorEnv
from ddct_gym.launch_rollout import launch_rollout, summarize_launches
from ddct_gym.launch_scenarios import IDLE_RPM, LaunchDistribution, grade_rad, least_pedal
from ddct_gym.params import RPM_TO_RAD_S, DDCTParams
from ddct_gym.thermal import ThermalParams, cooled

ENV_ID = "DDCTLaunch-v0"


def residual(info: dict) -> np.ndarray:
    w, stored, lost = (np.asarray(info[k], dtype=float) for k in ("friction_work", "heat_stored", "heat_lost"))
    return np.abs(w - stored - lost) / np.maximum(np.abs(w) + np.abs(stored) + np.abs(lost), 1e-300)


def test_gymnasium_checker_and_spaces() -> None:
    check_env(gymnasium.make(ENV_ID).unwrapped)
    env = gymnasium.make(ENV_ID)
    assert env.observation_space.shape == (ob.THERMAL_SIZE,)
    assert gymnasium.make(ENV_ID, action_mode="shift").observation_space.shape == (ob.SHIFT_THERMAL_SIZE,)
    assert gymnasium.make(ENV_ID, thermal=False).observation_space.shape == (ob.SIZE,)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)


def test_standstill_start_holds_idle() -> None:
    """The car stands, both clutches open, the engine at idle on the throttle that holds it; on
    the flat holding the initial action keeps all of it (and fails at the time limit)."""
    env = DDCTLaunchEnv()
    _, info = env.reset(seed=0, options={"pedal": 0.5, "grade": 0.0})
    assert info["v"] == 0.0 and info["lock"] == 0 and info["F1"] == info["F2"] == 0.0
    assert info["omega_e"] == pytest.approx(IDLE_RPM * RPM_TO_RAD_S) and 0.0 < info["throttle"] < 0.2
    assert info["shift"] == "launch" and info["ratio_old"] == 0.0 and info["direction"] == 1.0
    done, steps = False, 0
    while not done:
        _, _, done, _, info = env.step(env.initial_action())
        steps += 1
    assert not info["success"] and steps == round(LAUNCH_LIMIT / 0.01)
    assert info["omega_e"] == pytest.approx(IDLE_RPM * RPM_TO_RAD_S, rel=1e-6) and abs(info["v"]) < 1e-9


def test_car_rolls_back_on_a_grade_until_cl1_carries_it() -> None:
    env = DDCTLaunchEnv()
    env.reset(seed=0, options={"pedal": 0.8, "grade": grade_rad(12.0)})
    for _ in range(20):
        _, _, _, _, info = env.step(env.initial_action())
    # the grade less the rolling resistance, on the car and its rotating parts (the discs reflected
    # through first and second gear add about 13 % to the car's inertia)
    p, angle = DDCTParams(), grade_rad(12.0)
    net = p.gravity * (math.sin(angle) - p.rolling_resistance * math.cos(angle))
    assert -net * 0.2 < info["v"] < -0.8 * net * 0.2 and info["lock"] == 0


def test_vector_env_equals_single_envs_and_autoresets_same_step() -> None:
    n, steps = 3, 700
    venv = gymnasium.make_vec(ENV_ID, num_envs=n, randomize=True, clutch_temperature_range=(40.0, 200.0))
    singles = [gymnasium.make(ENV_ID, randomize=True, clutch_temperature_range=(40.0, 200.0)) for _ in range(n)]
    vobs, _ = venv.reset(seed=11)
    obs = [env.reset(seed=11 + i)[0] for i, env in enumerate(singles)]
    np.testing.assert_allclose(vobs, np.stack(obs), rtol=1e-6, atol=1e-6)
    controller, ended = LaunchController(), 0
    for _ in range(steps):
        actions = controller.predict(vobs)[0]
        vobs, vrew, vterm, _, vinfo = venv.step(actions)
        for i, env in enumerate(singles):
            o, r, term, _, info = env.step(actions[i])
            assert term == bool(vterm[i]) and r == pytest.approx(vrew[i], rel=1e-9, abs=1e-9)
            if term:
                np.testing.assert_allclose(vinfo["final_obs"][i], o, rtol=1e-6, atol=1e-6)
                assert vinfo["final_info"]["temp_cl1"][i] == pytest.approx(info["temp_cl1"], rel=1e-9)
                o, _ = env.reset()
                assert vinfo["time"][i] == 0.0  # the new launch's reset info, same step
                ended += 1
            np.testing.assert_allclose(vobs[i], o, rtol=1e-6, atol=1e-6)
    assert ended >= n


def test_seeded_launches_repeat_exactly() -> None:
    runs = []
    for _ in range(2):
        env = DDCTLaunchVectorEnv(2, randomize="wide")
        obs, _ = env.reset(seed=3)
        trace = [obs]
        controller = LaunchController()
        for _ in range(100):
            obs, reward, *_ = env.step(controller.predict(obs)[0])
            trace += [obs, reward]
        runs.append(trace)
    assert all(np.array_equal(a, b) for a, b in zip(*runs, strict=True))


@pytest.mark.parametrize("options, match", [
    ({"pedal": 0.0}, "pedal"), ({"pedal": 1.5}, "pedal"), ({"grade": 0.6}, "grade"), ({"shift": "1-2"}, "unknown"),
    ({"clutch_temperature": 500.0}, "clutch_temperature"), ({"thermal_nodes": [80.0] * 5}, "thermal_nodes"),
    ({"params": {"fade_onset_c": 400.0}}, "fade_onset_c"),
])
def test_bad_reset_options_are_refused(options: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        DDCTLaunchEnv().reset(seed=0, options=options)


@pytest.mark.parametrize("kwargs, match", [
    ({"shifts": ["1-2"]}, "shifts"), ({"grade_percent_range": (0.0, 40.0)}, "grade_percent_range"),
    ({"randomize": {"grade": (0.0, 0.1)}}, "grade"), ({"thermal": False, "reward_weights": {"temperature": 0.1}},
                                                      "thermal"),
])
def test_bad_constructor_arguments_are_refused(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        DDCTLaunchEnv(**kwargs)


def test_bad_actions_and_steps_are_refused() -> None:
    env = DDCTLaunchEnv()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(3))
    env.reset(seed=0)
    for bad in (np.full(3, np.nan), np.zeros(4)):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)


def test_distribution_draws_pedals_that_climb_and_temperatures() -> None:
    d = LaunchDistribution(clutch_temperature_range=(30.0, 250.0))
    rng = np.random.default_rng(0)
    draws = [d.draw(rng, DDCTParams()) for _ in range(300)]
    grades = np.array([math.tan(s.grade) for s in draws])
    assert grades.min() >= 0.0 and grades.max() > 0.18 and grades.max() <= 0.2 + 1e-12
    assert all(s.pedal >= least_pedal(s.grade) - 1e-12 for s in draws)
    temps = np.array([s.clutch_temperature for s in draws])
    assert temps.min() >= 30.0 and temps.max() <= 250.0 and np.ptp(temps) > 150.0


def test_energy_account_closes_with_fade_and_slip_table() -> None:
    """Random actions from hot starts, the friction fading and a slip-speed table on: the
    thermal account closes to 1e-9 at every step, and the coefficient moves."""
    table = {"slip_speed_nodes_rad_s": [0.0, 50.0, 200.0], "slip_friction_factors": [1.0, 0.9, 0.85]}
    env = DDCTLaunchVectorEnv(4, params=table, clutch_temperature_range=(200.0, 320.0))
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    mus = []
    for _ in range(300):
        _, _, _, _, info = env.step(rng.uniform(-1, 1, (4, 3)).astype(np.float32))
        assert residual(info).max() < 1e-9
        mus.append(info["mu_cl1"])
    assert np.ptp(mus) > 0.05


def test_launch_controller_completes_the_launch_suite() -> None:
    result = launch_rollout(LaunchController(), suites.load("launch"))
    summary = summarize_launches(result)
    assert summary["success_rate"] == 1.0 and summary["peak_jerk_max"] <= 10.0
    work = result.metrics["friction_work"]
    flat = np.array([s["grade"] == 0.0 for s in result.scenarios])
    assert work[~flat].min() > work[flat].max() * 0.9 and result.metrics["temp_rise"].min() > 50.0


def test_launch_controller_finds_the_lock_through_sensor_noise() -> None:
    # with noise the observed slip of a locked clutch is never zero: the filter's sign finds it
    scenarios = [{**s, "obs_noise": 0.002} for s in suites.load("launch")[::3]]
    result = launch_rollout(LaunchController(), scenarios)
    assert result.metrics["success"].all(), result.failure
    clean = launch_rollout(LaunchController(), suites.load("launch")[::3])
    duration, clean_duration = result.metrics["launch_duration"], clean.metrics["launch_duration"]
    assert np.all(np.abs(duration / clean_duration - 1.0) < 0.2)  # the hand-back starts near the true lock


def test_abuse_chain_starts_each_launch_from_the_last_ones_heat() -> None:
    scenarios = suites.load("launch_abuse")[:3]
    result = launch_rollout(LaunchController(), scenarios)
    nodes = result.final_nodes
    start = result.metrics["start_temp"]
    for k in (1, 2):
        expected = cooled(ThermalParams(), nodes[k - 1], scenarios[k]["after_previous_s"])[0]
        assert start[k] == pytest.approx(max(expected[0], expected[2]), abs=1e-6)
    assert np.all(np.diff(result.metrics["end_bulk_temp"]) > 0.5)  # the bulk heats launch by launch
    assert np.all(np.diff(result.metrics["peak_temp"]) > 0)  # ... and so does the interface


def test_a_held_out_launch_suite_is_drawn_from_its_own_seed(tmp_path):
    import subprocess
    import sys

    path = tmp_path / "holdout.json"
    subprocess.run([sys.executable, "-m", "ddct_gym.suites", "--holdout", str(path), "--distribution", "launch",
                    "--generator-seed", "7", "--draws", "12"], check=True, capture_output=True)
    held = suites.load(str(path))
    assert len(held) == 12 and suites.is_launch_suite(held)
    assert held == suites.drawn_launches(7, 12, suites.EVAL_SEED_BASE + suites.HOLDOUT_SEED_OFFSETS["launch"])
    grades = np.tan([s["grade"] for s in held]) * 100.0
    assert grades.min() >= 0.0 and grades.max() <= 20.0 and np.ptp(grades) > 5.0
    assert all(s["pedal"] >= least_pedal(s["grade"]) - 1e-5 for s in held)  # to the written rounding
    assert {s["seed"] for s in held}.isdisjoint(s["seed"] for s in suites.load("launch"))


def test_a_randomized_held_out_launch_suite_draws_cars_and_start_temperatures_the_env_resets_on(tmp_path):
    import subprocess
    import sys

    path = tmp_path / "holdout.json"
    subprocess.run([sys.executable, "-m", "ddct_gym.suites", "--holdout", str(path), "--distribution",
                    "launch_randomized", "--generator-seed", "7", "--draws", "12"], check=True, capture_output=True)
    held = suites.load(str(path))  # load validates: the launch env resets on every scenario
    plain = suites.drawn_launches(7, 12, 0)
    assert len(held) == 12 and suites.is_launch_suite(held)
    assert [s["grade"] for s in held] != [s["grade"] for s in plain]  # the cars' draws interleave
    low, high = suites.LAUNCH_RANDOMIZED_TEMPERATURE_C
    temperatures = np.array([s["clutch_temperature"] for s in held])
    assert temperatures.min() >= low and temperatures.max() <= high and np.ptp(temperatures) > 30.0
    masses = np.array([s["params"]["vehicle_mass"] for s in held]) / DDCTParams().vehicle_mass
    assert masses.min() >= 0.85 and masses.max() <= 1.15 and np.ptp(masses) > 0.05
    assert all(s["params"]["mu_static"] >= s["params"]["mu_kinetic"] for s in held)
    assert {s["seed"] for s in held}.isdisjoint(s["seed"] for s in suites.holdout("launch"))


def test_the_launch_validation_holds_the_distributions_ends_and_randomized_cars_on_seeds_of_its_own():
    import math

    from agents.launch_validation import PARTS, VALIDATION_LAUNCHES, LaunchValidation
    from ddct_gym import suites
    from ddct_gym.launch_scenarios import least_pedal

    scenarios = LaunchValidation({}).scenarios
    light, steep = scenarios[VALIDATION_LAUNCHES:VALIDATION_LAUNCHES + 10], scenarios[VALIDATION_LAUNCHES + 10:][:10]
    randomized = scenarios[VALIDATION_LAUNCHES + 20:]
    assert len(scenarios) == sum(n for _, n in PARTS) and len({s["seed"] for s in scenarios}) == len(scenarios)
    assert all(0.1 <= s["pedal"] <= 0.3 and 0.0 <= math.tan(s["grade"]) < 0.03 for s in light)
    assert all(0.17 <= math.tan(s["grade"]) <= 0.2 and 0.0 <= s["pedal"] - least_pedal(s["grade"]) <= 0.03 + 1e-6
               for s in steep)
    assert len(randomized) == PARTS[-1][1] and all("params" in s and "clutch_temperature" in s for s in randomized)
    assert not any("params" in s or "clutch_temperature" in s for s in scenarios[:VALIDATION_LAUNCHES + 20])
    tested = {s["seed"] for s in suites.load("launch") + suites.holdout("launch") + suites.holdout("launch_randomized")}
    assert not tested & {s["seed"] for s in scenarios}


def test_the_launch_checkpoint_choice_keeps_every_part_comfortable_before_it_saves_work():
    from agents.launch_validation import PARTS
    from analysis.launch_checkpoints import choose

    def row(success: bool, within: list[float], below: float, work: float) -> dict:
        r = {"all_success": success, "all_within": float(np.mean(within)), "below_front": below,
             "friction_work_mean": work}
        r.update({f"{name}_within": w for (name, _), w in zip(PARTS, within, strict=True)})
        return r

    saving_but_rough = row(True, [1.0, 1.0, 0.9], 0.3, 9000.0)
    smooth = row(True, [1.0, 0.95, 0.95], 0.12, 12000.0)
    smoother = row(True, [1.0, 1.0, 1.0], 0.05, 14000.0)
    failing = row(False, [1.0, 1.0, 1.0], 0.5, 8000.0)
    assert choose([(1, saving_but_rough), (2, smooth), (3, smoother), (4, failing)])[0] == 2
    assert choose([(1, saving_but_rough), (4, failing)])[0] == 1  # none comfortable: the most within
    assert choose([(4, failing)]) is None
