"""Acceptance tests of DDCTShift-v0 (the contract is ddct_gym/env.py's docstring; docs/environment.md).

All fast: the whole module runs in well under a minute on two cores. Physics values are never
compared with today's floats; every check is a behaviour of the contract (equalities between
two ways of computing the same thing, bounds, signs, the ending of open-loop shifts).
"""

from __future__ import annotations

import copy
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import ddct_gym  # noqa: F401  (registers DDCTShift-v0)
from benchmarks.soak_env import MixedPolicy, soak
from ddct_gym import observation as ob
from ddct_gym.env import (
    CONTROL_DT,
    DELTA_FORCE,
    DELTA_THROTTLE,
    EPISODE_LIMIT,
    DDCTShiftEnv,
    DDCTShiftVectorEnv,
    RewardWeights,
    action_from_commands,
)
from ddct_gym.params import DDCTParams
from ddct_gym.scenarios import SHIFTS, Randomization, schedule_speed_kmh
from tests.bare_env import BARE_ENV_ID

ENV_ID = BARE_ENV_ID  # the contract as the classes build it; the registered task below
P = DDCTParams()
FMAX = P.clutch_force_max
RPM = 2 * np.pi / 60
STALL, OVERREV = P.engine_stall_rpm * RPM, P.engine_overrev_rpm * RPM
LIMIT_STEPS = round(EPISODE_LIMIT / CONTROL_DT)
CASE_12 = {"shift": "1-2", "speed_kmh": 17.51, "pedal": 0.3}  # the paper's upshift
CASE_21 = {"shift": "2-1", "speed_kmh": 7.069, "pedal": 0.3}  # the paper's downshift
REWARD_KEYS = ("reward_jerk", "reward_work", "reward_time", "reward_comfort", "reward_terminal")
CONTRACT_INFO_KEYS = ("omega_e", "omega_in", "omega_cl1", "omega_cl2", "omega_out", "omega_w", "v", "accel", "jerk",
                      "T_e", "T_in", "T_cl1", "T_cl2", "T_out", "F1", "F2", "throttle", "lock", "friction_work",
                      "peak_jerk", "gear_odd", "gear_even", "shift", "phase", "success", *REWARD_KEYS)


def act(f1: float, f2: float, throttle: float) -> np.ndarray:
    return action_from_commands(np.array([f1, f2]), np.array(throttle), FMAX)


def crossover_12(f0: float, k: int, f2_hold: float = 2000.0) -> np.ndarray:
    """Open-loop 1-2 power-on shift, step k (0-based): CL1 ramps from its clamp f0 to 0 and CL2 to
    750 N over 150 ms, CL2 then holds ``f2_hold`` (inertia phase) and clamps at 3000 N from 0.7 s;
    the throttle stays at the pedal 0.3."""
    f1 = max(f0 * (1 - (k + 1) / 15), 0.0)
    f2 = 750.0 * (k + 1) / 15 if k < 15 else (f2_hold if k < 70 else 3000.0)
    return act(f1, f2, 0.3)


def run(env, actions, options, seed=0, max_steps=LIMIT_STEPS + 5):
    """Episode with ``actions(k, reset_info)``; returns (obs list, rewards, infos, terminated, truncated)."""
    obs, info = env.reset(seed=seed, options=options)
    first = info
    observations, rewards, infos = [obs], [], [info]
    for k in range(max_steps):
        obs, reward, terminated, truncated, info = env.step(actions(k, first))
        observations.append(obs)
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated:
            return observations, rewards, infos, terminated, truncated
    raise AssertionError(f"episode did not end within {max_steps} steps")


# ---------------------------------------------------------------------------------------------- checkers
def _recorded(fn):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fn()
    return {str(w.message) for w in caught}


def test_gymnasium_check_env_unwrapped_and_wrapped():
    assert _recorded(lambda: gym_check_env(gymnasium.make(ENV_ID).unwrapped)) == set()
    assert _recorded(lambda: gym_check_env(gymnasium.make(ENV_ID, render_mode="rgb_array").unwrapped)) == set()
    # On the made env the only warning allowed is the checker's own note that a wrapper
    # (OrderEnforcing, PassiveEnvChecker from gymnasium.make) is applied: it recommends env.unwrapped.
    messages = _recorded(lambda: gym_check_env(gymnasium.make(ENV_ID)))
    assert len(messages) <= 1
    assert all("is different from the unwrapped version" in m for m in messages), messages


def test_sb3_check_env_unwrapped_and_wrapped():
    for env in (gymnasium.make(ENV_ID).unwrapped, gymnasium.make(ENV_ID), DDCTShiftEnv(action_mode="delta")):
        assert _recorded(lambda env=env: sb3_check_env(env, warn=True)) == set()


def test_the_registered_task_is_the_classes_with_the_task_arguments():
    """DDCTShift-v0 is the shift mode, the default randomized cars and the task's reward; given
    arguments override them; the classes keep their own defaults."""
    from ddct_gym.env import TASK_KWARGS, TASK_REWARD_WEIGHTS

    assert gymnasium.spec("DDCTShift-v0").kwargs == TASK_KWARGS
    for core in (gymnasium.make("DDCTShift-v0").unwrapped.core, gymnasium.make_vec("DDCTShift-v0", 3).core):
        assert core.action_mode == "shift" and core.reward_weights == TASK_REWARD_WEIGHTS
        assert core.distribution.randomization == Randomization()
    assert TASK_REWARD_WEIGHTS.progress > 0 and TASK_REWARD_WEIGHTS.progress_discount == 1.0
    env = gymnasium.make("DDCTShift-v0", randomize=False, action_mode="absolute")
    assert env.unwrapped.core.distribution.randomization is None and env.observation_space.shape == (ob.SIZE,)
    bare = DDCTShiftVectorEnv(2).core
    assert bare.action_mode == "absolute" and bare.distribution.randomization is None
    assert bare.reward_weights == RewardWeights()
    obs, _ = gymnasium.make("DDCTShift-v0").reset(seed=0, options={"shift": "1-2", "pedal": 0.3})
    assert obs.shape == (ob.SHIFT_SIZE,)
    assert _recorded(lambda: gym_check_env(gymnasium.make("DDCTShift-v0").unwrapped)) == set()


def test_the_registered_task_vector_env_equals_its_single_envs():
    """On the registered task (randomized cars, the potential) the native vector env equals
    single envs seeded seed + i, rewards included."""
    n = 3
    venv = gymnasium.make_vec("DDCTShift-v0", num_envs=n)
    singles = [gymnasium.make("DDCTShift-v0") for _ in range(n)]
    vobs, _ = venv.reset(seed=11)
    for i, env in enumerate(singles):
        np.testing.assert_array_equal(vobs[i], env.reset(seed=11 + i)[0])
    rng = np.random.default_rng(0)
    for _ in range(60):
        actions = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
        vobs, vrew, vterm, _, _ = venv.step(actions)
        for i, env in enumerate(singles):
            obs, reward, terminated, _, _ = env.step(actions[i])
            assert reward == pytest.approx(vrew[i], rel=1e-9, abs=1e-9) and terminated == bool(vterm[i])
            if terminated:
                obs, _ = env.reset()
            np.testing.assert_array_equal(vobs[i], obs)


def test_registration_and_return_types():
    venv = gymnasium.make_vec(ENV_ID, num_envs=3)
    assert isinstance(venv, DDCTShiftVectorEnv)  # the native vector env, not a SyncVectorEnv
    assert venv.num_envs == 3
    env = gymnasium.make(ENV_ID)
    assert isinstance(env.unwrapped, DDCTShiftEnv)
    obs, info = env.reset(seed=1)
    assert obs.dtype == np.float32 and obs.shape == (ob.SIZE,)
    assert set(CONTRACT_INFO_KEYS) <= set(info)
    assert "shift_duration" not in info
    obs, reward, terminated, truncated, info = env.step(env.unwrapped.initial_action())
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    assert "shift_duration" not in info  # only once ended


# ---------------------------------------------------------------------------------- vector == N singles
def _assert_info_row(vinfo, i, info, where):
    keys = {k for k in vinfo if not k.startswith("_") and k not in ("final_obs", "final_info") and vinfo[f"_{k}"][i]}
    assert keys == set(info), f"{where}: info keys differ: {keys ^ set(info)}"
    floats = [k for k, v in info.items() if isinstance(v, float)]
    for key in info.keys() - set(floats):  # bool, int, str: exactly
        assert vinfo[key][i] == info[key], f"{where}: info[{key!r}] {vinfo[key][i]!r} != {info[key]!r}"
    got = np.array([vinfo[k][i] for k in floats], dtype=float)
    expected = np.array([info[k] for k in floats])
    close = np.isclose(got, expected, rtol=1e-9, atol=1e-9)
    bad = [(k, g, e) for k, g, e, c in zip(floats, got, expected, close, strict=True) if not c]
    assert close.all(), f"{where}: info differs: {bad}"


def _assert_obs(got, expected, where):
    assert got.dtype == expected.dtype == np.float32
    np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-6, err_msg=f"{where}: observation")


def _vector_vs_singles(n, seed, make_kwargs, vec_options, single_options, steps=450, policy_seed=0):
    venv = gymnasium.make_vec(ENV_ID, num_envs=n, **make_kwargs)
    singles = [gymnasium.make(ENV_ID, **make_kwargs) for _ in range(n)]
    seeds = [seed + i for i in range(n)] if isinstance(seed, int) else list(seed)
    vobs, vinfo = venv.reset(seed=seed, options=vec_options)
    for i, env in enumerate(singles):
        obs, info = env.reset(seed=seeds[i], options=single_options[i])
        _assert_obs(vobs[i], obs, f"reset env {i}")
        _assert_info_row(vinfo, i, info, f"reset env {i}")
    policy = MixedPolicy(n, np.random.default_rng(policy_seed), FMAX, delta=make_kwargs.get("action_mode") == "delta")
    ends = np.zeros(n, dtype=int)
    outcomes = set()
    for k in range(steps):
        actions = policy(vobs, vinfo)
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(actions)
        ended = vterm | vtrunc
        assert vobs.dtype == np.float32 and vrew.shape == (n,)
        if ended.any():
            assert np.array_equal(vinfo["_final_obs"], ended) and np.array_equal(vinfo["_final_info"], ended)
        else:
            assert "final_obs" not in vinfo and "final_info" not in vinfo
        for i, env in enumerate(singles):
            where = f"step {k} env {i}"
            obs, reward, terminated, truncated, info = env.step(actions[i])
            assert (terminated, truncated) == (bool(vterm[i]), bool(vtrunc[i])), where
            np.testing.assert_allclose(vrew[i], reward, rtol=1e-9, atol=1e-9, err_msg=where)
            if terminated or truncated:
                _assert_obs(vinfo["final_obs"][i], obs, where + " final_obs")
                _assert_info_row(vinfo["final_info"], i, info, where + " final_info")
                outcomes.add(info["success"])
                ends[i] += 1
                obs, info = env.reset(options=single_options[i])  # as the autoreset: no seed, same options
            else:
                if ended.any():
                    assert vinfo["final_obs"][i] is None
            _assert_obs(vobs[i], obs, where)
            _assert_info_row(vinfo, i, info, where)
        policy.restart(np.flatnonzero(ended))
    # the comparison must have crossed autoresets, with both kinds of ending
    assert (ends >= 2).any() and ends.sum() >= n, ends
    assert outcomes == {True, False}, outcomes


def test_vector_equals_singles_partial_options():
    opts = {"shift": "1-2", "pedal": 0.3}
    _vector_vs_singles(5, 3, {}, opts, [opts] * 5)


def test_vector_equals_singles_distribution_randomized():
    kwargs = {"shifts": ("2-1", "3-4", "6-5"), "pedal_range": (0.2, 0.7), "randomize": True}
    _vector_vs_singles(6, 100, kwargs, None, [None] * 6)


def test_vector_equals_singles_seed_list_noise_delay():
    # sensor noise draws from the sub-env generators, so this also checks the order of draws
    kwargs = {"randomize": True, "obs_noise": 0.02, "obs_delay": True}
    _vector_vs_singles(4, [5, 17, 2, 9], kwargs, None, [None] * 4, policy_seed=1)


def test_vector_equals_singles_per_env_scenarios():
    scenarios = [CASE_12, CASE_21, {"shift": "4-5", "pedal": 0.0},
                 {"pedal": 0.8, "params": {"vehicle_mass": 1800.0}}]
    _vector_vs_singles(4, 0, {"randomize": True}, {"scenarios": scenarios}, scenarios, policy_seed=2)


def test_vector_equals_singles_delta_mode():
    _vector_vs_singles(4, 21, {"action_mode": "delta", "randomize": True}, None, [None] * 4, steps=420,
                       policy_seed=3)


def test_autoreset_semantics():
    """final_obs/final_info hold the ended episode; the row itself is the new episode's reset."""
    scenarios = [CASE_12, {"shift": "2-1", "speed_kmh": 7.069, "pedal": 0.3}, CASE_12]
    venv = gymnasium.make_vec(ENV_ID, num_envs=3, randomize=True)
    obs, info = venv.reset(seed=4, options={"scenarios": scenarios})
    f0 = info["F1"].copy()
    start = np.zeros(3, dtype=int)
    seen = {"success": 0, "failure": 0}
    for k in range(LIMIT_STEPS + 20):
        # env 0: the crossover, env 1: both clutches open and no throttle (stall), env 2: hold
        a = np.stack([crossover_12(f0[0], k - start[0]), act(0, 0, 0), act(f0[2], 0, 0.3)])
        rngs_before = [copy.deepcopy(g) for g in venv.unwrapped.rngs]
        prev_time = obs[:, ob.INDEX["time"]].copy()
        obs, _reward, terminated, truncated, info = venv.step(a)
        ended = terminated | truncated
        assert not truncated.any()
        if not ended.any():
            assert "final_obs" not in info and "shift_duration" not in info
            continue
        assert np.array_equal(info["_final_obs"], ended) and np.array_equal(info["_final_info"], ended)
        fin = info["final_info"]
        for i in range(3):
            if not ended[i]:
                assert info["final_obs"][i] is None
                assert not fin["_success"][i]
                continue
            last = info["final_obs"][i]
            # the ended episode: its time went on by one step, its info is the step's
            assert last[ob.INDEX["time"]] == pytest.approx(prev_time[i] + CONTROL_DT / 2.0, abs=1e-6)
            assert fin["time"][i] == pytest.approx((k - start[i] + 1) * CONTROL_DT)
            assert fin["shift_duration"][i] <= EPISODE_LIMIT and fin["_shift_duration"][i]
            seen["success" if fin["success"][i] else "failure"] += 1
            np.testing.assert_allclose(last[ob.INDEX["F1"]] * 6000.0, fin["F1"][i], rtol=1e-6)
            # the row: the new episode's first observation and its reset info
            assert obs[i, ob.INDEX["time"]] == 0.0
            assert obs[i, ob.INDEX["pedal"]] == np.float32(0.3)
            old, new = (1, 2) if scenarios[i]["shift"] == "1-2" else (2, 1)
            np.testing.assert_allclose(obs[i, ob.INDEX["ratio_old"]] * 15.0, P.ratio(old), rtol=1e-6)
            np.testing.assert_allclose(obs[i, ob.INDEX["ratio_new"]] * 15.0, P.ratio(new), rtol=1e-6)
            assert info["time"][i] == 0.0 and info["jerk"][i] == 0.0 and info["friction_work"][i] == 0.0
            assert not info["success"][i] and all(info[r][i] == 0.0 for r in REWARD_KEYS)
            assert not info.get("_shift_duration", np.zeros(3, bool))[i]
            assert info["shift"][i] == scenarios[i]["shift"]
            # ... equal to a fresh reset from the same generator state with the same options
            single = DDCTShiftEnv(randomize=True)
            single.reset(seed=0)
            single.np_random = rngs_before[i]
            fresh_obs, fresh_info = single.reset(options=scenarios[i])
            np.testing.assert_array_equal(obs[i], fresh_obs)
            assert info["v"][i] == fresh_info["v"] and info["F1"][i] == fresh_info["F1"]
            f0[i] = info["F1"][i] if scenarios[i]["shift"] == "1-2" else f0[i]
            start[i] = k + 1
    assert seen["success"] >= 1 and seen["failure"] >= 2, seen


def test_vector_max_episode_steps_truncates():
    venv = gymnasium.make_vec(ENV_ID, num_envs=2, max_episode_steps=30)
    venv.reset(seed=0, options=CASE_12)
    hold = venv.unwrapped.initial_action()
    for _ in range(29):
        _, _, terminated, truncated, _ = venv.step(hold)
        assert not (terminated | truncated).any()
    obs, _, terminated, truncated, info = venv.step(hold)
    assert truncated.all() and not terminated.any()
    assert info["final_info"]["time"] == pytest.approx([0.3, 0.3])
    assert (obs[:, ob.INDEX["time"]] == 0).all()


# -------------------------------------------------------------------------------------------- episode end
def test_open_loop_crossover_succeeds():
    env = gymnasium.make(ENV_ID)
    _obs, _rewards, infos, terminated, truncated = run(env, lambda k, i0: crossover_12(i0["F1"], k), CASE_12)
    last = infos[-1]
    assert terminated and not truncated and last["success"]
    assert last["lock"] == 2 and last["gear_even"] == 2 and last["phase"] == 2
    assert 0 < last["shift_duration"] <= EPISODE_LIMIT
    # the success window (oncoming clutch locked, CL1 open, throttle at pedal) began at shift_duration
    # and was held for 200 ms up to the end
    t_end = last["time"]
    assert last["shift_duration"] == pytest.approx(t_end - 0.19)
    window = [i for i in infos if i["time"] >= last["shift_duration"] - 1e-9]
    held = [i["lock"] == 2 and i["F1"] < 0.01 * FMAX and abs(i["throttle"] - 0.3) <= 0.02 for i in infos]
    assert len(window) == 20 and all(held[-20:])
    assert not held[-21]  # the window did not start earlier
    assert last["reward_terminal"] == RewardWeights().success_bonus
    assert all(not i["success"] and i["reward_terminal"] == 0 for i in infos[:-1])


def test_holding_the_initial_action_fails_at_the_limit():
    env = gymnasium.make(ENV_ID)
    env.reset(seed=0, options=CASE_12)
    hold = env.unwrapped.initial_action()
    obs, rewards, infos, terminated, truncated = run(env, lambda k, i0: hold, CASE_12)
    assert len(rewards) == LIMIT_STEPS
    assert terminated is True and truncated is False
    last = infos[-1]
    assert not last["success"] and last["shift_duration"] == EPISODE_LIMIT
    assert last["time"] == pytest.approx(EPISODE_LIMIT)
    assert last["reward_terminal"] == -RewardWeights().failure_penalty
    assert last["lock"] == 1  # never shifted
    assert obs[-1][ob.INDEX["time"]] == pytest.approx(1.0)  # time observed, 2 s scale


def test_stall_ends_as_failure():
    # 2-1 at 7 km/h, both clutches open and no throttle: the free engine runs down below 250 rpm
    env = gymnasium.make(ENV_ID)
    _obs, rewards, infos, terminated, truncated = run(env, lambda k, i0: act(0, 0, 0), CASE_21)
    last = infos[-1]
    assert terminated and not truncated and not last["success"]
    assert len(rewards) < LIMIT_STEPS  # ended by the stall, not by the time limit
    assert last["omega_e"] < STALL <= infos[-2]["omega_e"]
    assert last["lock"] == 0 and last["shift_duration"] == EPISODE_LIMIT
    assert last["reward_terminal"] == -RewardWeights().failure_penalty


def test_over_rev_ends_as_failure():
    # 2-1 at 90 km/h with CL1 clamped: the vehicle drags the engine towards the 1st gear speed
    # (~9600 rpm), past the 7000 rpm over-rev limit while CL1 still slips
    opts = {"shift": "2-1", "speed_kmh": 90.0, "pedal": 0.3}
    env = gymnasium.make(ENV_ID)
    _obs, rewards, infos, terminated, _truncated = run(env, lambda k, i0: act(FMAX, 0, 0.3), opts)
    last = infos[-1]
    assert terminated and not last["success"] and len(rewards) < LIMIT_STEPS
    assert last["omega_e"] > OVERREV >= infos[-2]["omega_e"]
    assert last["reward_terminal"] == -RewardWeights().failure_penalty


def test_stall_and_over_rev_thresholds_follow_params():
    # the same stall run with a higher stall speed ends earlier, at the new threshold
    env = gymnasium.make(ENV_ID)
    _, r_default, *_ = run(env, lambda k, i0: act(0, 0, 0), CASE_21)
    opts = {**CASE_21, "params": {"engine_stall_rpm": 400.0}}
    _, r_high, infos, *_ = run(env, lambda k, i0: act(0, 0, 0), opts)
    assert len(r_high) < len(r_default)
    assert infos[-1]["omega_e"] < 400.0 * RPM <= infos[-2]["omega_e"]
    # and the over-rev run with a lower limit
    opts = {"shift": "2-1", "speed_kmh": 90.0, "pedal": 0.3}
    _, r_default, *_ = run(env, lambda k, i0: act(FMAX, 0, 0.3), opts)
    _, r_low, infos, *_ = run(env, lambda k, i0: act(FMAX, 0, 0.3), {**opts, "params": {"engine_overrev_rpm": 6800.0}})
    assert len(r_low) < len(r_default)
    assert infos[-1]["omega_e"] > 6800.0 * RPM >= infos[-2]["omega_e"]


# ------------------------------------------------------------------------------------------------ reward
def test_reward_components_sum_and_formula():
    w = RewardWeights(jerk=0.03, friction_work=0.5, time=0.02, comfort=0.3, jerk_cap=9.0, success_bonus=2.0,
                      failure_penalty=80.0)
    env = gymnasium.make(ENV_ID, reward_weights=w, randomize=True)
    rng = np.random.default_rng(5)
    policy = MixedPolicy(1, rng, FMAX)
    checked, capped, comfort = 0, 0, 0
    terminal = set()
    for episode in range(6):
        obs, info = env.reset(seed=episode)
        policy.restart(np.array([0]))
        prev_work = info["friction_work"]
        done = False
        while not done:
            a = policy(obs[None], {k: np.array([v]) for k, v in info.items()})[0]
            obs, reward, terminated, truncated, info = env.step(a)
            done = terminated or truncated
            assert sum(info[k] for k in REWARD_KEYS) == pytest.approx(reward, rel=1e-12, abs=1e-12)
            j = info["jerk"]
            assert info["reward_jerk"] == pytest.approx(-w.jerk * min((j / 10.0) ** 2, w.jerk_cap), rel=1e-12)
            assert info["reward_comfort"] == (-w.comfort if abs(j) > 10.0 else 0.0)
            assert info["reward_time"] == -w.time
            dw = info["friction_work"] - prev_work
            assert dw >= -1e-9 * max(1.0, prev_work)  # cumulative (up to rounding)
            assert info["reward_work"] == pytest.approx(-w.friction_work * dw / 1e3, rel=1e-9, abs=1e-12)
            prev_work = info["friction_work"]
            expected_terminal = (w.success_bonus if info["success"] else -w.failure_penalty) if terminated else 0.0
            assert info["reward_terminal"] == expected_terminal
            terminal.add(info["reward_terminal"])
            capped += (j / 10.0) ** 2 > w.jerk_cap
            comfort += abs(j) > 10.0
            checked += 1
    assert checked > 300 and capped > 0 and comfort > 0  # the cap and the comfort term were exercised
    assert -w.failure_penalty in terminal and 0.0 in terminal


def test_failure_penalty_exceeds_the_step_cost_of_a_slow_success():
    w = RewardWeights()
    # the documented bound: 200 steps of the worst capped jerk, the comfort penalty and the time cost
    worst_steps = LIMIT_STEPS * (w.jerk * w.jerk_cap + w.time + w.comfort)
    assert worst_steps == pytest.approx(122.0)
    assert worst_steps + w.friction_work * 140.0 <= w.failure_penalty  # any friction work up to 140 kJ
    # a real slow success: the crossover with a weak CL2 in the inertia phase, lock after 1.5 s
    env = gymnasium.make(ENV_ID)
    _, info = env.reset(seed=0, options=CASE_12)
    f0, info = info["F1"], None
    steps, cost = 0, 0.0
    while True:
        if info is not None and info["lock"] == 2:
            a = act(0, 3000, 0.3)
        else:
            a = crossover_12(f0, steps, f2_hold=1000.0) if steps < 15 else act(0, 1000.0, 0.3)
        _, reward, terminated, _, info = env.step(a)
        cost -= reward - info["reward_terminal"]
        steps += 1
        if terminated:
            break
    assert info["success"] and info["shift_duration"] > 1.0, info["shift_duration"]
    W = info["friction_work"]
    assert cost <= steps * (w.jerk * w.jerk_cap + w.time + w.comfort) + w.friction_work * W / 1e3
    assert cost < w.failure_penalty
    # so the slow success returns more than holding (a failure at the limit)
    env.reset(seed=0, options=CASE_12)
    hold = env.unwrapped.initial_action()
    _, hold_rewards, *_ = run(env, lambda k, i0: hold, CASE_12)
    assert w.success_bonus - cost > sum(hold_rewards)


def test_reward_weights_validation():
    with pytest.raises(ValueError, match="failure_penalty"):
        RewardWeights(failure_penalty=-1.0)
    with pytest.raises(ValueError, match="jerk"):
        RewardWeights(jerk=float("nan"))


# --------------------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("make", [lambda: gymnasium.make(ENV_ID), lambda: DDCTShiftEnv()], ids=["made", "raw"])
def test_bad_actions_single(make):
    env = make()
    env.reset(seed=0, options=CASE_12)
    reference = DDCTShiftEnv()
    reference.reset(seed=0, options=CASE_12)
    for bad, match in (([np.nan, 0, 0], "finite"), ([0, np.inf, 0], "finite"), ([0, 0, -np.inf], "finite"),
                       ([0, 0], "shape"), ([[0, 0, 0]], "shape"), ([0, 0, 0, 0], "shape"), (0.0, "shape")):
        with pytest.raises(ValueError, match=match):
            env.step(np.array(bad, dtype=np.float32))
    # a rejected action changes nothing: the env goes on exactly like one that never saw it
    a = np.array([-0.5, 0.2, 0.1], dtype=np.float32)
    np.testing.assert_array_equal(env.step(a)[0], reference.step(a)[0])


def test_bad_actions_vector():
    venv = gymnasium.make_vec(ENV_ID, num_envs=3)
    venv.reset(seed=0)
    good = np.zeros((3, 3), dtype=np.float32)
    for bad, match in ((np.zeros((3, 2)), "shape"), (np.zeros(3), "shape"), (np.zeros((2, 3)), "shape"),
                       (np.zeros((3, 3, 1)), "shape")):
        with pytest.raises(ValueError, match=match):
            venv.step(bad)
    for value in (np.nan, np.inf, -np.inf):
        bad = good.copy()
        bad[1, 2] = value
        with pytest.raises(ValueError, match="finite"):
            venv.step(bad)
    obs = venv.step(good)[0]
    assert obs[:, ob.INDEX["time"]] == pytest.approx(CONTROL_DT / 2.0)  # one step, the bad ones did not count


def test_actions_outside_the_box_are_clipped():
    envs = [DDCTShiftEnv() for _ in range(2)]
    for env in envs:
        env.reset(seed=7, options=CASE_12)
    for a_out, a_in in (([5.0, -3.0, 1.5], [1.0, -1.0, 1.0]), ([-7.0, 2.0, -1e9], [-1.0, 1.0, -1.0])):
        o1, r1, *_, i1 = envs[0].step(np.array(a_out, dtype=np.float32))
        o2, r2, *_, i2 = envs[1].step(np.array(a_in, dtype=np.float32))
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2 and i1 == i2
    assert i1["F1"] == 0.0 and i1["F2"] == pytest.approx(FMAX, rel=1e-12) and i1["throttle"] == 0.0


@pytest.mark.parametrize(("options", "match"), [
    ({"shift": "1-3"}, "shift"),
    ({"shift": "7-6"}, "shift"),
    ({"speed_kmh": 0.0}, "speed_kmh"),
    ({"speed_kmh": -5.0}, "speed_kmh"),
    ({"speed_kmh": float("nan")}, "speed_kmh"),
    ({"pedal": 1.2}, "pedal"),
    ({"pedal": -0.1}, "pedal"),
    ({"pedal": float("nan")}, "pedal"),
    ({"gear": 2}, "gear"),
    ({"shift": "1-2", "sped_kmh": 10.0}, "sped_kmh"),
    ({"params": {"vehicle_mas": 1500.0}}, "vehicle_mas"),
    ({"params": {"mu_static": 0.1}}, "mu_static"),
    ({"params": 5}, "params"),
    ({"params": ["mu_static", 0.4]}, "params"),
    ({"grade": 0.7}, "grade"),
])
def test_bad_reset_options(options, match):
    env = gymnasium.make(ENV_ID)
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)
    venv = gymnasium.make_vec(ENV_ID, num_envs=2)
    with pytest.raises(ValueError, match=match):
        venv.reset(seed=0, options=options)
    with pytest.raises(ValueError, match=match):
        venv.reset(seed=0, options={"scenarios": [CASE_12, options]})


def test_bad_vector_reset_arguments():
    venv = gymnasium.make_vec(ENV_ID, num_envs=3)
    with pytest.raises(ValueError, match="scenarios"):
        venv.reset(seed=0, options={"scenarios": [CASE_12, CASE_21]})
    with pytest.raises(ValueError, match="scenarios"):
        venv.reset(seed=0, options={"scenarios": [CASE_12] * 4})
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=[1, 2])


def test_failed_vector_reset_keeps_the_autoreset_options():
    venv = gymnasium.make_vec(ENV_ID, num_envs=2)
    venv.reset(seed=0, options=CASE_21)
    with pytest.raises(ValueError):
        venv.reset(options={"shift": "9-9"})
    # the env still runs, and autoresets with the options of the last reset that succeeded
    for _ in range(LIMIT_STEPS):
        _, _, terminated, _, info = venv.step(np.array([act(0, 0, 0)] * 2))  # stall within 2 s
        if terminated.any():
            break
    assert terminated.any()
    assert all(info["shift"][terminated] == "2-1")


def test_bad_constructor_arguments():
    for kwargs, match in (({"action_mode": "relative"}, "action_mode"), ({"shifts": ("1-2", "2-4")}, "shift"),
                          ({"pedal_range": (0.5, 1.2)}, "pedal_range"), ({"obs_noise": -0.1}, "obs_noise")):
        with pytest.raises(ValueError, match=match):
            gymnasium.make(ENV_ID, **kwargs)
        with pytest.raises(ValueError, match=match):
            gymnasium.make_vec(ENV_ID, num_envs=2, **kwargs)


# ------------------------------------------------------------------------------------------ action modes
def test_delta_mode_zero_action_holds_and_steps_add():
    env = gymnasium.make(ENV_ID, action_mode="delta")
    _, info = env.reset(seed=2, options=CASE_12)
    assert np.array_equal(env.unwrapped.initial_action(), np.zeros(3, np.float32))
    f0 = info["F1"]
    commands = (info["F1"], info["F2"], info["throttle"])
    for _ in range(30):
        *_, info = env.step(np.zeros(3, dtype=np.float32))
        assert (info["F1"], info["F2"], info["throttle"]) == commands
    *_, info = env.step(np.array([-1.0, 1.0, 0.5], dtype=np.float32))
    assert info["F1"] == pytest.approx(f0 - DELTA_FORCE)
    assert info["F2"] == pytest.approx(DELTA_FORCE)
    assert info["throttle"] == pytest.approx(0.3 + 0.5 * DELTA_THROTTLE)
    for _ in range(10):  # clipped to the ranges
        *_, info = env.step(np.array([-1.0, 0.0, -1.0], dtype=np.float32))
    assert info["F1"] == 0.0 and info["throttle"] == 0.0
    *_, info = env.step(np.array([0.0, 0.0, 0.0], dtype=np.float32))
    assert info["F1"] == 0.0 and info["F2"] == pytest.approx(DELTA_FORCE)


def test_absolute_mode_round_trip_and_dead_band():
    env = gymnasium.make(ENV_ID)
    _, info = env.reset(seed=3, options=CASE_21)
    # initial_action reproduces the reset clamp and the pedal, and keeps doing so after steps
    a0 = env.unwrapped.initial_action()
    *_, info = env.step(a0)
    assert info["F2"] == pytest.approx(env.unwrapped.core._init_force[0, 1], abs=1e-3)
    assert info["F1"] == 0.0 and info["throttle"] == pytest.approx(0.3, abs=1e-6)
    rng = np.random.default_rng(0)
    for _ in range(15):
        force, throttle = rng.uniform(0, FMAX, 2), rng.uniform(0, 1)
        *_, info = env.step(action_from_commands(force, np.array(throttle), FMAX))
        assert info["F1"] == pytest.approx(force[0], abs=1e-3) and info["F2"] == pytest.approx(force[1], abs=1e-3)
        assert info["throttle"] == pytest.approx(throttle, abs=1e-6)
    np.testing.assert_array_equal(env.unwrapped.initial_action(), a0)
    for a, expected in ((-1.0, 0.0), (-0.95, 0.0), (1.0, 1.0), (0.05, 0.5)):  # the dead band: a <= -0.9
        *_, info = env.step(np.full(3, a, dtype=np.float32))
        assert info["F1"] == pytest.approx(expected * FMAX, abs=1e-3) and info["throttle"] == pytest.approx(expected)
    zero = action_from_commands(np.zeros(2), np.array(0.0), FMAX)
    assert (zero <= -0.9).all()
    *_, info = env.step(zero)
    assert (info["F1"], info["F2"], info["throttle"]) == (0.0, 0.0, 0.0)  # exactly open, no float32 residue


# --------------------------------------------------------------------------------------------- seeding
def _trajectory(env, seed, steps=260):
    policy = MixedPolicy(1, np.random.default_rng(9), FMAX)
    obs, info = env.reset(seed=seed)
    out = [obs]
    infos = [info]
    for _ in range(steps):
        a = policy(obs[None], {k: np.array([v]) for k, v in info.items()})[0]
        obs, _reward, terminated, truncated, info = env.step(a)
        out.append(obs)
        infos.append(info)
        if terminated or truncated:
            obs, info = env.reset()
            policy.restart(np.array([0]))
            out.append(obs)
    return np.array(out), [i["friction_work"] for i in infos]


def test_same_seed_bit_identical_trajectories():
    kwargs = {"randomize": True, "obs_noise": 0.01}
    a, wa = _trajectory(gymnasium.make(ENV_ID, **kwargs), seed=42)
    b, wb = _trajectory(gymnasium.make(ENV_ID, **kwargs), seed=42)
    c, _ = _trajectory(gymnasium.make(ENV_ID, **kwargs), seed=43)
    assert a.shape[0] > 261  # crossed at least one reset
    assert np.array_equal(a, b) and wa == wb
    assert a.shape != c.shape or not np.array_equal(a, c)
    # and the vector env
    runs = []
    for _ in range(2):
        venv = gymnasium.make_vec(ENV_ID, num_envs=3, randomize=True)
        obs, info = venv.reset(seed=8)
        policy = MixedPolicy(3, np.random.default_rng(1), FMAX)
        rows = [obs]
        for _ in range(230):
            obs, *_, info = venv.step(policy(obs, info))
            rows.append(obs)
        runs.append(np.array(rows))
    assert np.array_equal(runs[0], runs[1])


def test_a_batched_reset_equals_resets_one_sub_env_at_a_time():
    """Sub-envs started in one reset call (one scenario draw per generator, one driveline reset)
    step exactly as when each is started on its own, in another order and after other cars."""
    n, seeds = 8, list(range(20, 28))
    batched = DDCTShiftVectorEnv(num_envs=n, randomize=True)
    first, info = batched.reset(seed=seeds)
    single = DDCTShiftVectorEnv(num_envs=n, randomize=True)
    single.reset(seed=list(range(100, 100 + n)))  # other cars in the driveline's table first
    for i in reversed(range(n)):
        obs, _ = single.reset(seed=seeds, options={"reset_mask": np.arange(n) == i})
    np.testing.assert_array_equal(obs, first)
    policy = MixedPolicy(n, np.random.default_rng(2), FMAX)
    obs_b, ends = first, 0
    for _ in range(120):  # through episode ends: the autoresets are batched in both envs
        action = policy(obs_b, info)
        obs_b, reward_b, term_b, trunc_b, info = batched.step(action)
        obs_s, reward_s, term_s, trunc_s, _ = single.step(action)
        np.testing.assert_array_equal(obs_s, obs_b)
        np.testing.assert_array_equal(reward_s, reward_b)
        np.testing.assert_array_equal(term_s | trunc_s, term_b | trunc_b)
        ends += int((term_b | trunc_b).sum())
    assert ends >= 2


# ------------------------------------------------------------------------------------- observation, render
def test_observation_layout_at_reset():
    env = gymnasium.make(ENV_ID)
    for shift, pedal in (("1-2", 0.3), ("4-3", 0.0), ("5-6", 0.9)):
        obs, info = env.reset(seed=0, options={"shift": shift, "pedal": pedal})
        old, new = (int(g) for g in shift.split("-"))
        assert obs in env.observation_space and obs.dtype == np.float32
        assert obs[ob.INDEX["time"]] == 0.0 and obs[ob.INDEX["pedal"]] == np.float32(pedal)
        assert obs[ob.INDEX["throttle"]] == np.float32(pedal)
        assert obs[ob.INDEX["direction"]] == (1.0 if new > old else -1.0)
        raw = ob.decode(obs)
        np.testing.assert_allclose(raw[ob.INDEX["ratio_old"]], P.ratio(old), rtol=1e-6)
        np.testing.assert_allclose(raw[ob.INDEX["ratio_new"]], P.ratio(new), rtol=1e-6)
        np.testing.assert_allclose(raw[ob.INDEX["omega_e"]], info["omega_e"], rtol=1e-6)
        np.testing.assert_allclose(raw[ob.INDEX["v"]], info["v"], rtol=1e-6)
        np.testing.assert_allclose(raw[ob.INDEX["slip1"]], info["omega_in"] - info["omega_cl1"], atol=1e-3)
        f_old = info["F1"] if old % 2 else info["F2"]
        assert f_old > 0 and (info["F2"] if old % 2 else info["F1"]) == 0.0


def test_observation_hides_mass_friction_and_grade():
    # the same scenario with another mass, friction and grade: the first observation differs
    # only in the measured acceleration (the truth itself is not observed)
    env = gymnasium.make(ENV_ID)
    a, _ = env.reset(seed=0, options=CASE_12)
    b, _ = env.reset(seed=0, options={**CASE_12, "grade": 0.03,
                                      "params": {"vehicle_mass": 1700.0, "mu_kinetic": 0.33, "mu_static": 0.35}})
    assert not any(word in name for name in ob.NAMES for word in ("mass", "mu", "grade"))
    differ = {ob.NAMES[i] for i in np.flatnonzero(a != b)}
    # the kinematic speeds, the engine estimate, pedal, ratios and time are the same; the measured
    # acceleration and the reset clamp (1.3 x the carried torque) with its torque estimate are not
    assert "accel" in differ and differ <= {"accel", "F1", "T_cl1_est"}, differ


def test_render_rgb_array():
    env = gymnasium.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0, options=CASE_12)
    for _ in range(5):
        env.step(env.unwrapped.initial_action())
    img = env.render()
    assert isinstance(img, np.ndarray) and img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert img.shape[0] > 100 and img.shape[1] > 100 and img.std() > 0
    venv = gymnasium.make_vec(ENV_ID, num_envs=2, render_mode="rgb_array")
    venv.reset(seed=0)
    venv.step(venv.unwrapped.initial_action())
    vimg = venv.render()
    assert isinstance(vimg, np.ndarray) and vimg.dtype == np.uint8 and vimg.ndim == 3 and vimg.shape[2] == 3
    assert DDCTShiftEnv().render() is None


# ----------------------------------------------------------------------------------- scenarios, start
def test_reset_without_speed_uses_the_schedule():
    env = gymnasium.make(ENV_ID)
    _, info = env.reset(seed=0, options={"shift": "1-2", "pedal": 0.3})
    assert info["v"] == pytest.approx(17.5 / 3.6, rel=1e-12)
    _, info = env.reset(seed=0, options={"shift": "2-1", "pedal": 0.3})
    assert info["v"] == pytest.approx(7.1 / 3.6, rel=1e-12)
    _, info = env.reset(seed=0, options=CASE_21)
    assert info["v"] == pytest.approx(7.069 / 3.6, rel=1e-12)
    for seed in range(10):  # drawn scenarios too
        _, info = env.reset(seed=seed)
        scenario = env.unwrapped.core.scenarios[0]
        assert info["shift"] == scenario.shift
        assert info["v"] == pytest.approx(schedule_speed_kmh(scenario.shift, scenario.pedal) / 3.6, rel=1e-12)


@pytest.mark.parametrize("shift", SHIFTS)
def test_quasi_steady_start(shift):
    """Holding initial_action shows no start-up transient: |jerk| <= 0.5 m/s^3 over the first 0.2 s."""
    env = DDCTShiftEnv()
    for pedal in (0.0, 0.3, 0.6):
        _, _info0 = env.reset(seed=0, options={"shift": shift, "pedal": pedal})
        hold = env.initial_action()
        jerks = [env.step(hold)[4]["jerk"] for _ in range(20)]
        assert max(map(abs, jerks)) <= 0.5, (shift, pedal, jerks)
        # a wrong initial twist or speed would show at once, in the first step
        assert abs(jerks[0]) < 0.05, (shift, pedal, jerks[0])
    # at full pedal the steep engine map makes a slow drift; the first step is still quiet
    env.reset(seed=0, options={"shift": shift, "pedal": 1.0})
    assert abs(env.step(env.initial_action())[4]["jerk"]) < 0.05


def test_quasi_steady_start_is_tight():
    # the quasi-steady check can fail: a start whose clamp slips at once is not quasi-steady
    env = DDCTShiftEnv()
    env.reset(seed=0, options={"shift": "1-2", "pedal": 0.9})
    _, _, _, _, info = env.step(act(0.2 * env.core._init_force[0, 0], 0, 0.9))
    assert abs(info["jerk"]) > 0.5


# ------------------------------------------------------------------------------------------------ soak
def test_soak_no_nan_over_1e5_random_steps():
    """SOAK (~1e5 env-steps, ~5 s): N=256 x 400 steps, the wide randomization (every factor), all ten
    shifts, mixed random policies; benchmarks/soak_env.py checks every step (finite, in bounds, reward
    sums, endings) and runs the 1e6-step version."""
    report = soak(num_envs=256, steps=400, seed=0)
    assert report["env_steps"] >= 100_000
    assert report["nonfinite"] == 0 and report["exceptions"] == 0
    for name, (lo, hi) in report["factor_ranges"].items():  # every randomized quantity varied
        assert lo < hi, name
    ends = report["ends"]
    assert ends["success"] > 0 and ends["stall"] > 0 and ends["time_limit"] > 0, ends
    assert report["shifts_seen"] == set(SHIFTS)
    assert report["jerk_cap_hits"] > 0
