"""The env refuses what it cannot simulate honestly: stepping without an episode, impossible
starts, malformed constructor arguments; and property-based tests over constructor arguments,
reset options and actions (any result is a ValueError naming the offending input, or a finite,
in-bounds step).
"""

from __future__ import annotations

import dataclasses
import math
import re

import gymnasium
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ddct_gym  # noqa: F401  (registers DDCTShift-v0)
from ddct_gym import suites
from ddct_gym.driveline import ActuatorConfig, Driveline, StartError
from ddct_gym.env import (
    DDCTShiftEnv,
    DDCTShiftVectorEnv,
    ResetNeededError,
    RewardWeights,
    action_from_commands,
    start_corners,
)
from ddct_gym.params import DDCTParams, with_overrides
from ddct_gym.sb3 import SB3VecEnv
from ddct_gym.scenarios import SHIFTS, WIDE, Randomization
from tests.bare_env import BARE_ENV_ID

ENV_ID = BARE_ENV_ID  # the contract as the classes build it; the registered task below
P = DDCTParams()
SLIPPING_START = {"shift": "3-4", "pedal": 1.0, "params": {"mu_kinetic": 0.05, "mu_static": 0.05}}


def stall_action() -> np.ndarray:
    """Both clutches open, throttle closed: the engine stalls or the time limit ends the shift."""
    return action_from_commands(np.zeros(2), np.array(0.0), P.clutch_force_max)


# ------------------------------------------------------------------------------ step without an episode
@pytest.mark.parametrize("make", [lambda: DDCTShiftEnv(), lambda: gymnasium.make(ENV_ID)], ids=["raw", "made"])
def test_single_env_step_before_reset_raises(make):
    env = make()
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros(3, dtype=np.float32))
    env.reset(seed=0)
    assert env.step(np.zeros(3, dtype=np.float32))[4]["time"] == pytest.approx(0.01)


def test_raw_step_before_reset_is_a_runtime_error_too():
    with pytest.raises(RuntimeError, match="reset"):
        DDCTShiftEnv().step(np.zeros(3, dtype=np.float32))
    assert issubclass(ResetNeededError, gymnasium.error.ResetNeeded) and issubclass(ResetNeededError, RuntimeError)


def test_vector_env_step_before_reset_raises():
    venv = DDCTShiftVectorEnv(3)
    with pytest.raises(ResetNeededError, match="reset"):
        venv.step(np.zeros((3, 3), dtype=np.float32))
    venv.reset(seed=0)
    obs = venv.step(np.zeros((3, 3), dtype=np.float32))[0]
    assert obs.shape == (3, 18)


def test_sb3_adapter_step_before_reset_raises():
    vec = SB3VecEnv(DDCTShiftVectorEnv(2))
    with pytest.raises(ResetNeededError):
        vec.step(np.zeros((2, 3), dtype=np.float32))
    vec.reset()
    obs, rewards, _dones, _infos = vec.step(np.zeros((2, 3), dtype=np.float32))
    assert obs.shape == (2, 18) and np.isfinite(rewards).all()


@pytest.mark.parametrize("make", [lambda: DDCTShiftEnv(), lambda: gymnasium.make(ENV_ID)], ids=["raw", "made"])
def test_single_env_step_after_termination_raises(make):
    env = make()
    env.reset(seed=0, options={"shift": "1-2", "pedal": 0.3})
    for _ in range(250):
        _, reward, terminated, _truncated, info = env.step(stall_action())
        if terminated:
            break
    assert terminated and not info["success"] and reward < -100  # the failure penalty, once
    for _ in range(2):
        with pytest.raises(ResetNeededError, match="terminated"):
            env.step(stall_action())
    _, info = env.reset(seed=1)
    assert info["time"] == 0.0
    assert env.step(stall_action())[4]["time"] == pytest.approx(0.01)


# ------------------------------------------------------------------------------------- impossible starts
def _numbers(message: str) -> dict[str, float]:
    torque = re.search(r"carry a torque of ([\d.]+) N m", message)
    capacity = re.search(r"is ([\d.]+) N m", message)
    assert torque and capacity, message
    return {"torque": float(torque.group(1)), "capacity": float(capacity.group(1))}


def test_a_start_the_old_clutch_cannot_hold_is_refused_with_torque_and_capacity():
    env = DDCTShiftEnv()
    with pytest.raises(ValueError, match="capacity") as caught:
        env.reset(seed=0, options=SLIPPING_START)
    got = _numbers(str(caught.value))
    # the capacity: clutch_force_max x surfaces x mu_static x CL1's friction radius
    assert got["capacity"] == pytest.approx(P.clutch_force_max * P.n_surfaces * 0.05 * P.friction_radius_cl1, abs=0.05)
    # the torque: what the old clutch carries in the same start with friction enough to hold it
    _, info = env.reset(seed=0, options={"shift": "3-4", "pedal": 1.0})
    assert got["torque"] == pytest.approx(abs(info["T_cl1"]), abs=0.05)
    assert got["torque"] > 3 * got["capacity"]
    assert "3-4" in str(caught.value) and "pedal 1" in str(caught.value)


def test_after_a_refused_start_the_env_needs_a_reset():
    env = DDCTShiftEnv()
    env.reset(seed=0, options={"shift": "1-2", "pedal": 0.3})
    with pytest.raises(ValueError, match="impossible start"):
        env.reset(seed=0, options=SLIPPING_START)
    with pytest.raises(ResetNeededError):
        env.step(stall_action())
    venv = DDCTShiftVectorEnv(2)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="impossible start"):
        venv.reset(seed=0, options={"scenarios": [{"shift": "1-2", "pedal": 0.3}, SLIPPING_START]})
    with pytest.raises(ResetNeededError):
        venv.step(np.zeros((2, 3), dtype=np.float32))
    venv.reset(seed=0)
    venv.step(np.zeros((2, 3), dtype=np.float32))


def test_a_start_the_static_friction_just_holds_is_accepted_and_quiet():
    # kinetic friction too low for the reset clamp, static friction enough: the clutch holds
    capacity = P.clutch_force_max * P.n_surfaces * 0.17 * P.friction_radius_cl1
    env = DDCTShiftEnv()
    _, info = env.reset(seed=0, options={"shift": "3-4", "pedal": 1.0,
                                         "params": {"mu_kinetic": 0.05, "mu_static": 0.17}})
    assert info["F1"] == P.clutch_force_max and abs(info["T_cl1"]) < capacity
    info = env.step(env.initial_action())[4]
    assert info["lock"] == 1 and abs(info["jerk"]) < 0.05


def test_driveline_refuses_the_start_with_its_numbers():
    dl = Driveline(2)
    weak = P.replace(mu_kinetic=0.05, mu_static=0.05)
    with pytest.raises(StartError) as caught:
        dl.reset(odd_gear=3, even_gear=4, locked_clutch=1, speed=75 / 3.6, throttle=1.0, params=[P, weak])
    e = caught.value
    assert isinstance(e, ValueError) and (e.vehicle, e.position, e.clutch) == (1, 1, 1)
    assert e.capacity == pytest.approx(P.clutch_force_max * 2 * 0.05 * P.friction_radius_cl1)
    assert e.torque > e.capacity
    with pytest.raises(RuntimeError, match="reset"):
        dl.step(np.zeros((2, 2)), np.zeros(2))


def test_shipped_suites_start_possible():
    for name in suites.SHIFT_SUITES:
        scenarios = suites.load(name)
        venv = DDCTShiftVectorEnv(len(scenarios))
        venv.reset(seed=[s["seed"] for s in scenarios],
                   options={"scenarios": [{k: v for k, v in s.items() if k != "seed"} for s in scenarios]})


@pytest.mark.parametrize("rnd", [Randomization(), WIDE], ids=["default", "wide"])
def test_randomization_ranges_never_give_an_impossible_start(rnd):
    """Every shift at pedal 0 and 1 at the corners of the ranges that load the old clutch most
    (lowest friction, smallest radius, strongest engine; both ends of mass and grade)."""
    mu = P.mu_kinetic * rnd.mu_kinetic[0]
    radius = rnd.friction_radius[0] if rnd.friction_radius else 1.0
    engine = rnd.engine_torque[1] if rnd.engine_torque else 1.0
    scenarios = []
    for shift in SHIFTS:
        for pedal in (0.0, 1.0):
            for mass in rnd.mass:
                for grade in rnd.grade:
                    params = {"vehicle_mass": P.vehicle_mass * mass, "mu_kinetic": mu, "mu_static": mu,
                              "friction_radius_cl1": P.friction_radius_cl1 * radius,
                              "friction_radius_cl2": P.friction_radius_cl2 * radius, "engine_torque_factor": engine}
                    scenarios.append({"shift": shift, "pedal": pedal, "grade": grade, "params": params})
    venv = DDCTShiftVectorEnv(len(scenarios))
    _, info = venv.reset(seed=0, options={"scenarios": scenarios})
    capacity = P.clutch_force_max * P.n_surfaces * mu * P.friction_radius_cl2 * radius
    carried = np.maximum(np.abs(info["T_cl1"]), np.abs(info["T_cl2"]))
    assert carried.max() < 0.95 * capacity  # with margin
    # and the draws themselves: many resets of the randomized env
    env = DDCTShiftVectorEnv(64, randomize=rnd)
    for seed in range(5):
        env.reset(seed=1000 * seed)


# ------------------------------------------------------------------------------- constructor arguments
def test_params_and_reward_weights_as_dicts():
    env = DDCTShiftEnv(params={"vehicle_mass": 1500.0, "mu_static": 0.33}, reward_weights={"jerk": 0.05})
    assert env.params == DDCTParams(vehicle_mass=1500.0, mu_static=0.33)
    assert env.core.reward_weights == RewardWeights(jerk=0.05)
    venv = DDCTShiftVectorEnv(2, params={"vehicle_mass": 1500.0}, reward_weights={"failure_penalty": 200})
    assert venv.params.vehicle_mass == 1500.0 and venv.core.reward_weights.failure_penalty == 200.0
    made = gymnasium.make(ENV_ID, params={"clutch_force_max": 7000.0})
    assert made.unwrapped.params.clutch_force_max == 7000.0
    for kwargs, names in (({"params": {"vehicle_mas": 1.0}}, ("params", "vehicle_mas")),
                          ({"reward_weights": {"jrk": 1.0, "bonus": 2.0}}, ("reward_weights", "jrk", "bonus")),
                          ({"params": {"vehicle_mass": -1.0}}, ("params", "vehicle_mass")),
                          ({"reward_weights": {"jerk": float("nan")}}, ("reward_weights", "jerk")),
                          ({"params": 1660.0}, ("params",)), ({"reward_weights": [0.1]}, ("reward_weights",))):
        for make in (DDCTShiftEnv, lambda **kw: DDCTShiftVectorEnv(2, **kw)):
            with pytest.raises(ValueError) as caught:
                make(**kwargs)
            assert all(name in str(caught.value) for name in names), (kwargs, caught.value)


def test_randomize_and_actuators_arguments():
    assert DDCTShiftEnv(randomize=True).core.distribution.randomization == Randomization()
    assert DDCTShiftEnv(randomize="wide").core.distribution.randomization == WIDE
    assert DDCTShiftEnv(randomize={"mass": (0.9, 1.1), "grade": None}).core.distribution.randomization == \
        Randomization(mass=(0.9, 1.1), grade=None)
    assert DDCTShiftEnv(randomize=np.bool_(False)).core.distribution.randomization is None
    env = DDCTShiftEnv(actuators={"clutch_time_constant": 0.02, "clutch_rate_limit": 5e4})
    assert env.core.actuators == ActuatorConfig(clutch_time_constant=0.02, clutch_rate_limit=5e4)
    assert env.core.driveline.actuators == env.core.actuators
    for kwargs, name in (({"randomize": "yes"}, "randomize"), ({"randomize": 1}, "randomize"),
                         ({"randomize": {"mas": (0.9, 1.1)}}, "mas"), ({"randomize": {"mass": (1.2, 0.9)}}, "mass"),
                         ({"actuators": {"clutch_tau": 0.02}}, "clutch_tau"), ({"actuators": "fast"}, "actuators"),
                         ({"actuators": {"clutch_time_constant": float("nan")}}, "clutch_time_constant"),
                         ({"obs_delay": "no"}, "obs_delay"), ({"obs_noise": "a"}, "obs_noise"),
                         ({"substeps": 2.5}, "substeps"), ({"substeps": 5}, "substeps"),
                         ({"pedal_range": ("a", 1.0)}, "pedal_range"), ({"shifts": 12}, "shifts"),
                         ({"action_mode": 3}, "action_mode")):
        for make in (DDCTShiftEnv, lambda **kw: DDCTShiftVectorEnv(2, **kw)):
            with pytest.raises(ValueError, match=name):
                make(**kwargs)
    for kwargs, name in (({"num_envs": 2.5}, "num_envs"), ({"num_envs": 0}, "num_envs"),
                         ({"num_envs": 2, "max_episode_steps": 1.5}, "max_episode_steps"),
                         ({"num_envs": 2, "render_mode": "human"}, "render_mode")):
        with pytest.raises(ValueError, match=name):
            DDCTShiftVectorEnv(**kwargs)


def test_numpy_scalars_are_numbers():
    p = DDCTParams(vehicle_mass=np.float32(1500.0), n_surfaces=np.int64(2), mu_kinetic=np.float64(0.3),
                   gear_ratios=tuple(np.array(P.gear_ratios, dtype=np.float32)))
    assert type(p.vehicle_mass) is float and p.vehicle_mass == 1500.0
    assert type(p.n_surfaces) is int and p.n_surfaces == 2
    assert all(type(r) is float for r in p.gear_ratios)
    assert ActuatorConfig(clutch_time_constant=np.float32(0.01)).clutch_time_constant == pytest.approx(0.01)
    env = DDCTShiftEnv(params={"vehicle_mass": np.float32(1500.0)}, obs_noise=np.float32(0.01))
    _, info = env.reset(seed=0, options={"shift": "1-2", "pedal": np.float32(0.3), "speed_kmh": np.int64(18),
                                         "params": {"mu_kinetic": np.float32(0.25)}})
    assert info["pedal"] == pytest.approx(0.3)


@pytest.mark.parametrize(("field", "value"), [
    ("engine_speed_nodes_rpm", (0.0, float("nan"), *P.engine_speed_nodes_rpm[2:])),
    ("engine_throttle_nodes", (0.0, float("nan"))),
    ("engine_torque_table", ((float("nan"), 45.0), *P.engine_torque_table[1:])),
    ("gear_ratios", (4.2, 2.5, float("inf"), 1.2, 1.0, 0.9)),
    ("gear_ratios", (4.2, 2.5, 1.6, 1.7, 1.0, 0.9)),
    ("gear_ratios", (4.2, 2.5, 1.6, 1.6, 1.0, 0.9)),
    ("gear_ratios", (4.2, 2.5, "x", 1.2, 1.0, 0.9)),
    ("n_surfaces", 2.5),
    ("n_surfaces", 0),
    ("vehicle_mass", True),
    ("vehicle_mass", "1660"),
    ("engine_torque_factor", 0.0),
    ("road_grade", float("nan")),
])
def test_bad_parameter_values_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        DDCTParams(**{field: value})
    with pytest.raises(ValueError, match=field):
        DDCTShiftEnv(params={field: value})
    env = DDCTShiftEnv()
    with pytest.raises(ValueError, match=field):
        env.reset(seed=0, options={"params": {field: value}})


@pytest.mark.parametrize("overrides", [
    {"vehicle_mass": 1700},
    {"mu_kinetic": np.float32(0.31), "mu_static": 0.33},
    {"n_surfaces": 3.0, "road_grade": np.float64(-0.1)},
    {"engine_stall_rpm": 300, "engine_torque_factor": 1.1, "friction_radius_cl2": 0.09},
])
def test_scalar_overrides_equal_a_fully_checked_construction(overrides):
    # with_overrides checks scalar-only overrides (every randomized draw) without the tables
    fast, full = with_overrides(P, overrides), dataclasses.replace(P, **overrides)
    assert fast == full and hash(fast) == hash(full)
    assert {k: type(v) for k, v in vars(fast).items()} == {k: type(v) for k, v in vars(full).items()}


@pytest.mark.parametrize(("overrides", "message"), [
    ({"mu_static": 0.2}, "mu_static .* must be >= mu_kinetic"),
    ({"engine_stall_rpm": 6600.0}, "engine_stall_rpm < engine_fuel_cut_rpm"),
    ({"road_grade": 0.6}, "road_grade"),
    ({"vehicle_mass": 1700.0, "damping_input": -1.0}, "damping_input"),
])
def test_scalar_overrides_keep_the_checks_between_fields(overrides, message):
    for build in (lambda: with_overrides(P, overrides), lambda: dataclasses.replace(P, **overrides)):
        with pytest.raises(ValueError, match=message):
            build()


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"clutch_time_constant": float("nan")}, "clutch_time_constant"),
    ({"engine_time_constant": float("inf")}, "engine_time_constant"),
    ({"clutch_rate_limit": float("nan")}, "clutch_rate_limit"),
    ({"clutch_rate_limit": float("inf")}, "clutch_rate_limit"),
    ({"clutch_time_constant": "0.01"}, "clutch_time_constant"),
])
def test_bad_actuator_values_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ActuatorConfig(**kwargs)


# ----------------------------------------------------------------------------- property-based tests
NAN, INF = float("nan"), float("inf")


def _case(valid: st.SearchStrategy, invalid: st.SearchStrategy) -> st.SearchStrategy:
    """(value, is_valid) pairs."""
    return st.one_of(valid.map(lambda v: (v, True)), invalid.map(lambda v: (v, False)))


mu_pairs = st.tuples(st.floats(0.2, 0.4), st.floats(1.0, 1.3)).map(lambda t: {"mu_kinetic": t[0],
                                                                             "mu_static": t[0] * t[1]})
ARGUMENTS = {
    "params": _case(st.one_of(st.none(), st.just(P), mu_pairs,
                              st.floats(1200, 2200).map(lambda m: {"vehicle_mass": np.float32(m)})),
                    st.sampled_from(["heavy", 5, {"vehicle_mas": 1.0}, {"vehicle_mass": -1.0},
                                     {"vehicle_mass": NAN}, {"n_surfaces": 2.5}, {"gear_ratios": (1, 2, 3, 4, 5, 6)}])),
    "shifts": _case(st.one_of(st.sampled_from(SHIFTS), st.lists(st.sampled_from(SHIFTS), min_size=1, max_size=3)),
                    st.sampled_from([[], ["1-3"], 5, [1], "7-8"])),
    "pedal_range": _case(st.tuples(st.floats(0, 1), st.floats(0, 1)).map(lambda t: (min(t), max(t))),
                         st.sampled_from([(0.5, 0.2), (-0.1, 0.5), ("a", 1), 3, (NAN, 1.0), (0.0, 1.0, 2.0)])),
    "randomize": _case(st.sampled_from([True, False, None, "wide", "default", Randomization(), WIDE,
                                        {"mass": (0.9, 1.1)}, {"engine_torque": (0.9, 1.1), "grade": None}]),
                       st.sampled_from(["yes", 3, {"mas": (1, 2)}, {"mass": (1.2, 0.9)}, {"obs_noise": (-1, 0)},
                                        {"mu_static_ratio": (0.9, 1.0)}])),
    "power_off_share": _case(st.one_of(st.floats(0, 1), st.floats(0, 1).map(np.float32)),
                             st.sampled_from([-0.1, 1.5, NAN, "a", None])),
    "action_mode": _case(st.sampled_from(["absolute", "delta", "shift"]), st.sampled_from(["relative", 3, None])),
    "reward_weights": _case(st.one_of(st.none(), st.just(RewardWeights()),
                                      st.floats(0, 1).map(lambda x: {"jerk": x, "progress": 10 * x})),
                            st.sampled_from([{"jrk": 1.0}, {"jerk": -1.0}, {"jerk": NAN}, "x",
                                             {"progress_discount": 0.0}])),
    "obs_noise": _case(st.one_of(st.floats(0, 0.05), st.floats(0, 0.05).map(np.float32)),
                       st.sampled_from([-0.1, NAN, INF, "a", None])),
    "obs_delay": _case(st.booleans(), st.sampled_from(["no", 2, None])),
    "actuators": _case(st.one_of(st.none(), st.builds(dict, clutch_time_constant=st.floats(0, 0.05),
                                                      clutch_rate_limit=st.one_of(st.none(), st.floats(2e4, 2e5)))),
                       st.sampled_from([5, {"clutch_tc": 1.0}, {"clutch_time_constant": NAN},
                                        {"clutch_rate_limit": 0.0}, {"engine_time_constant": -1.0}])),
    "substeps": _case(st.sampled_from([10, 20, np.int64(10)]), st.sampled_from([2.5, 0, "10", 5, True])),
}
OPTIONS = {
    "shift": _case(st.sampled_from(SHIFTS), st.sampled_from(["1-3", 7, None, ["1-2"]])),
    "pedal": _case(st.floats(0, 1), st.sampled_from([-0.1, 1.5, NAN, "x", None])),
    "speed_kmh": _case(st.floats(3, 150), st.sampled_from([0.0, -5.0, NAN, INF, "fast"])),
    "grade": _case(st.floats(-0.1, 0.1), st.sampled_from([0.6, NAN, "x"])),
    "params": _case(st.one_of(mu_pairs, st.floats(1200, 2200).map(lambda m: {"vehicle_mass": m})),
                    st.sampled_from([5, {"vehicle_mas": 1.0}, {"vehicle_mass": -1.0}, {"mu_static": 0.1}])),
    "actuators": _case(st.builds(dict, clutch_time_constant=st.floats(0, 0.05)),
                       st.sampled_from([{"engine_time_constant": 0.1}, {"clutch_rate_limit": -1.0}, 3])),
    "obs_noise": _case(st.floats(0, 0.05), st.sampled_from([-1.0, "x"])),
    "gear": _case(st.nothing(), st.just(2)),
}
# A scenario of valid parts the env may still refuse: an engine speed outside its range at the
# start (named by speed_kmh) or a start the old clutch cannot hold (named by its capacity).
REFUSALS = (("speed_kmh", "rpm"), ("impossible start", "capacity"))


def _subset(table: dict) -> st.SearchStrategy:
    return st.fixed_dictionaries({}, optional=table)


def _finite_step(env, obs, reward, info) -> None:
    assert env.observation_space.contains(obs) if obs.ndim == 1 else \
        all(env.single_observation_space.contains(o) for o in obs)
    assert np.isfinite(reward).all()
    for key, value in info.items():
        if key.startswith("_") or key in ("shift", "final_obs", "final_info"):
            continue
        assert np.isfinite(np.asarray(value, dtype=float)).all(), key


def _expect(error: ValueError, invalid: list[str]) -> None:
    message = str(error)
    if invalid:
        assert any(name in message for name in invalid), (invalid, message)
    else:
        assert any(all(word in message for word in words) for words in REFUSALS), message


def _actions(n: int):
    finite = st.floats(-3, 3, width=32)
    row = st.one_of(st.lists(finite, min_size=3, max_size=3).map(lambda a: (a, True)),
                    st.lists(st.one_of(finite, st.sampled_from([NAN, INF, -INF])), min_size=3, max_size=3)
                    .map(lambda a: (a, all(math.isfinite(x) for x in a))),
                    st.lists(finite, min_size=2, max_size=4).filter(lambda a: len(a) != 3).map(lambda a: (a, False)))
    return st.lists(st.lists(row, min_size=n, max_size=n), min_size=1, max_size=6)


def _run(make, kwargs_cases, options_cases, action_batches, single: bool) -> None:
    kwargs = {k: v for k, (v, _) in kwargs_cases.items()}
    invalid = [k for k, (_, ok) in kwargs_cases.items() if not ok]
    try:
        env = make(**kwargs)
    except ValueError as e:
        _expect(e, invalid)
        return
    assert not invalid, f"accepted invalid constructor argument(s) {invalid}: {kwargs}"
    options = {k: v for k, (v, _) in options_cases.items()}
    bad_options = [k for k, (_, ok) in options_cases.items() if not ok]
    try:
        obs, info = env.reset(seed=7, options=options)
    except ValueError as e:
        _expect(e, bad_options)
        return
    assert not bad_options, f"accepted invalid reset option(s) {bad_options}: {options}"
    _finite_step(env, obs, np.zeros(1), info)
    for batch in action_batches:
        rows = [np.array(a, dtype=np.float32) for a, _ in batch]
        ok = all(valid for _, valid in batch)
        action = rows[0] if single else (np.stack(rows) if len({r.shape for r in rows}) == 1 else rows)
        try:
            obs, reward, terminated, _truncated, info = env.step(action)
        except ValueError as e:
            assert not ok and "action" in str(e), (batch, e)
            continue
        assert ok, f"accepted invalid action {batch}"
        _finite_step(env, obs, np.asarray(reward), info)
        if single and terminated:
            obs, info = env.reset()


PROPERTY = settings(max_examples=400, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow])


@PROPERTY
@given(kwargs=_subset(ARGUMENTS), options=_subset(OPTIONS), actions=_actions(1))
def test_single_env_accepts_valid_inputs_and_names_invalid_ones(kwargs, options, actions):
    _run(DDCTShiftEnv, kwargs, options, actions, single=True)


VECTOR_ARGUMENTS = {**ARGUMENTS,
                    "num_envs": _case(st.just(2), st.sampled_from([0, 2.5, "2"])),
                    "max_episode_steps": _case(st.one_of(st.none(), st.integers(1, 5)), st.sampled_from([0, 1.5]))}


@PROPERTY
@given(kwargs=_subset(VECTOR_ARGUMENTS), options=_subset(OPTIONS), actions=_actions(2))
def test_vector_env_accepts_valid_inputs_and_names_invalid_ones(kwargs, options, actions):
    kwargs.setdefault("num_envs", (2, True))
    if not kwargs["num_envs"][1]:  # the actions are drawn for two sub-envs
        with pytest.raises(ValueError, match="num_envs"):
            DDCTShiftVectorEnv(**{k: v for k, (v, _) in kwargs.items()})
        return
    _run(DDCTShiftVectorEnv, kwargs, options, actions, single=False)


# ------------------------------------------------------------------------------- distributions set mid-run
def _run_steps(venv, steps: int) -> None:
    for _ in range(steps):
        venv.step(venv.initial_action())


def test_a_distribution_that_cannot_start_under_the_options_is_refused_when_set():
    venv = DDCTShiftVectorEnv(4)
    venv.reset(seed=0, options={"shift": "3-4", "pedal": 1.0})
    before = venv.core.distribution
    with pytest.raises(ValueError, match=r"set_distribution: .*impossible.*'shift': '3-4'.*narrow the randomization"):
        venv.set_distribution(randomize={"mu_kinetic": (0.15, 0.2)})
    assert venv.core.distribution == before  # the old one kept
    _run_steps(venv, 250)  # past the autoresets at step 199: nothing raises, no sub-env lost
    assert venv.impossible_redraws == 0
    venv.set_distribution(randomize={"mu_kinetic": (0.9, 1.1)})  # a possible one is taken
    assert venv.core.distribution.randomization.mu_kinetic == (0.9, 1.1)


def test_a_distribution_is_checked_once_per_set_of_reset_options(monkeypatch):
    """Switching back and forth between distributions checks each once; new reset options check
    it again, and a start they make impossible is refused."""
    import ddct_gym.env as env_module

    calls = []
    monkeypatch.setattr(env_module, "start_corners", lambda *args: calls.append(1) or start_corners(*args))
    venv = DDCTShiftVectorEnv(4)
    venv.reset(seed=0, options={"shift": "1-2", "pedal": 0.0})
    low = {"mu_kinetic": (0.15, 0.2)}
    for _ in range(3):
        venv.set_distribution(randomize=low)
        venv.set_distribution(randomize=False)
    assert len(calls) == 2
    venv.reset(seed=0, options={"shift": "3-4", "pedal": 1.0})
    with pytest.raises(ValueError, match=r"set_distribution: .*impossible.*'shift': '3-4'"):
        venv.set_distribution(randomize=low)
    assert len(calls) == 3 and venv.core.distribution.randomization is None


def test_the_shipped_randomizations_are_accepted_mid_run():
    venv = DDCTShiftVectorEnv(2)
    venv.reset(seed=0)
    for rnd in ("default", "wide"):
        venv.set_distribution(randomize=rnd, power_off_share=0.3)
    venv.set_distribution(randomize="wide", power_off_share=0.2, speed_spread=0.1)  # shifts as cars meet them
    assert venv.core.distribution.speed_spread == 0.1


def test_a_speed_spread_that_starts_the_engine_below_stall_is_refused_when_set():
    venv = DDCTShiftVectorEnv(2)
    venv.reset(seed=0, options={"shift": "2-1", "pedal": 0.0})  # 5 km/h: the engine in second near its stall
    with pytest.raises(ValueError, match=r"set_distribution.*rpm"):
        venv.set_distribution(speed_spread=0.5)
    assert venv.core.distribution.speed_spread == 0.0  # the old distribution kept
    venv.set_distribution(speed_spread=0.1)


def test_an_impossible_autoreset_is_drawn_again_with_a_counted_warning(monkeypatch):
    import ddct_gym.env as env_module

    venv = DDCTShiftVectorEnv(2)
    venv.reset(seed=0, options={"shift": "3-4"})
    monkeypatch.setattr(env_module, "start_corners", lambda *args: [])  # as if a corner slipped through
    venv.set_distribution(randomize={"mu_kinetic": (0.15, 1.0)})
    with pytest.warns(RuntimeWarning, match="autoreset drew an impossible start and draws again"):
        _run_steps(venv, 600)
    assert venv.impossible_redraws > 0
    assert venv.core._started.all()


# ------------------------------------------------------------------------------- seeds, actions, weights
@pytest.mark.parametrize("seed", [1.5, "3", [1, 2.5], [1], True, -1, [1, -2]])
def test_a_vector_reset_refuses_seeds_that_are_not_ints(seed):
    venv = DDCTShiftVectorEnv(2)
    with pytest.raises(ValueError, match="seed must be an int >= 0"):
        venv.reset(seed=seed)


def test_a_vector_reset_takes_int_seeds_of_every_kind():
    venv = DDCTShiftVectorEnv(2)
    a, _ = venv.reset(seed=np.int64(3))
    b, _ = venv.reset(seed=[3, np.uint32(4)])
    c, _ = venv.reset(seed=[3, None])
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a[0], c[0])


@pytest.mark.parametrize("make", [lambda: DDCTShiftEnv(), lambda: DDCTShiftVectorEnv(1)], ids=["single", "vector"])
def test_complex_actions_are_refused(make):
    env = make()
    env.reset(seed=0)
    action = np.asarray(env.initial_action(), dtype=complex) + 0.5j
    with pytest.raises(ValueError, match="action must be a real numeric array"):
        env.step(action)


@pytest.mark.parametrize("weights", [{"jerk": 1e308}, {"friction_work": 1e307}, {"failure_penalty": 1e308,
                                                                                  "success_bonus": 1e308}])
def test_reward_weights_that_overflow_the_reward_are_refused(weights):
    with pytest.raises(ValueError, match="overflow a shift's reward to -inf"):
        RewardWeights(**weights)
    with pytest.raises(ValueError, match="reward_weights: RewardWeights"):
        DDCTShiftVectorEnv(1, reward_weights=weights)
