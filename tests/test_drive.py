"""DDCTDrive-v0: the contract (checkers, vector = single envs, seeding, bad input), the energy
account over a cycle, the cycle's peak-temperature term, and the window policies' routing."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from baselines import LaunchController, PaperController
from baselines.shift_frame import InShiftFrame
from ddct_gym import drive as drive_module
from ddct_gym.drive_env import OBSERVATION_SPACE, DDCTDriveEnv, DDCTDriveVectorEnv
from ddct_gym.drive_policy import WINDOW_INDEX, WindowPolicies
from ddct_gym.env import RewardWeights

ENV_ID = "DDCTDrive-v0"
# the first 40 s of WLTC 3b: a launch at 11 s, the upshifts to third and the downshifts to the stop at 44 s
SEGMENT = {"cycle": "wltc_3b", "start_s": 0.0, "duration_s": 40.0}


def controllers() -> WindowPolicies:
    return WindowPolicies(InShiftFrame(PaperController()), InShiftFrame(LaunchController()))


def drive(env: DDCTDriveEnv, policy, seed: int, options: dict | None = None) -> tuple[list, float, dict]:
    """One episode of ``policy``: (observations, return, last info)."""
    obs, info = env.reset(seed=seed, options=options)
    observations, ret, done = [obs], 0.0, False
    while not done:
        obs, reward, done, _, info = env.step(policy.predict(obs)[0])
        observations.append(obs)
        ret += reward
    return observations, ret, info


def test_gymnasium_checker_and_spaces() -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gymnasium.make(ENV_ID, **SEGMENT).unwrapped)
    assert {str(w.message) for w in caught} == set()
    env = gymnasium.make(ENV_ID, **SEGMENT)
    obs, info = env.reset(seed=0)
    assert env.observation_space == OBSERVATION_SPACE and obs.shape == (27,) and OBSERVATION_SPACE.contains(obs)
    # the first window of a cycle from a stop is its launch: the window entry says so
    assert info["shift"] == "launch" and obs[WINDOW_INDEX] == -1.0 and info["cycle_time"] > 10.0


def test_vector_env_equals_single_envs_and_autoresets_same_step() -> None:
    n, segment = 2, {**SEGMENT, "duration_s": 25.0}  # a launch and two upshifts, then the next car
    venv = gymnasium.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", randomize=True, **segment)
    singles = [gymnasium.make(ENV_ID, randomize=True, **segment) for _ in range(n)]
    vobs, _ = venv.reset(seed=5)
    obs = [env.reset(seed=5 + i)[0] for i, env in enumerate(singles)]
    np.testing.assert_allclose(vobs, np.stack(obs), rtol=1e-6, atol=1e-6)
    vpolicy, policies = controllers(), [controllers() for _ in range(n)]
    ended = np.zeros(n, dtype=int)
    while ended.min() < 1:
        vobs, vrew, vterm, _, vinfo = venv.step(vpolicy.predict(vobs)[0])
        for i, env in enumerate(singles):
            o, r, term, _, info = env.step(policies[i].predict(obs[i])[0])
            assert term == bool(vterm[i]) and r == pytest.approx(vrew[i], rel=1e-9, abs=1e-9)
            if term:
                np.testing.assert_allclose(vinfo["final_obs"][i], o, rtol=1e-6, atol=1e-6)
                for key in ("shifts", "launches", "cycle_friction_work", "peak_clutch_temp", "trace_rmse_kmh"):
                    assert vinfo["final_info"][key][i] == pytest.approx(info[key], rel=1e-9)
                o, _ = env.reset()
                ended[i] += 1
            obs[i] = o
            np.testing.assert_allclose(vobs[i], o, rtol=1e-6, atol=1e-6)


def test_seeded_drives_repeat_exactly() -> None:
    runs = []
    for _ in range(2):
        env = DDCTDriveVectorEnv(2, randomize="wide", **SEGMENT)
        obs, _ = env.reset(seed=3)
        trace, policy = [obs], controllers()
        for _ in range(300):
            obs, reward, *_ = env.step(policy.predict(obs)[0])
            trace += [obs, reward]
        runs.append(trace)
    assert all(np.array_equal(a, b) for a, b in zip(*runs, strict=True))


@pytest.mark.parametrize("start_c", [70.0, 240.0])
def test_a_car_drives_bit_for_bit_alike_cruising_alone_or_in_a_batch(monkeypatch, start_c: float) -> None:
    """Cruises of a few cars run in Python floats (ddct_gym.cruise_alone), of many in numpy: the
    same drive bit for bit on randomized cars, with the cooling waiting (calm) or stepped (hot)."""
    runs = []
    for alone_max in (drive_module.ALONE_MAX, 0):
        monkeypatch.setattr(drive_module, "ALONE_MAX", alone_max)
        env = DDCTDriveVectorEnv(3, randomize=True, clutch_temperature=start_c, cycle="wltc_3b", duration_s=90.0)
        obs, _ = env.reset(seed=4)
        trace, policy, done, hot_s = [obs], controllers(), np.zeros(3, dtype=bool), 0.0
        while not done.all():
            obs, reward, terminated, _, info = env.step(policy.predict(obs)[0])
            trace += [obs, reward]
            if terminated.any():
                trace += [np.asarray(v) for k, v in sorted(info["final_info"].items()) if not k.startswith("_")]
                hot_s += info["final_info"]["hot_mode_s"][terminated].sum()
            done |= terminated
        runs.append(trace)
        assert (hot_s > 0) == (start_c > 200.0) and env.core.cruise_steps > 500
    assert len(runs[0]) == len(runs[1]) and all(np.array_equal(a, b) for a, b in zip(*runs, strict=True))


def test_the_controllers_complete_every_window_and_follow_the_trace() -> None:
    env = DDCTDriveEnv(randomize=True, **SEGMENT)
    _, _, info = drive(env, controllers(), seed=1)
    assert info["cycle_ended"] and info["launches"] == 1 and info["shifts"] >= 3
    assert info["shifts_ok"] == info["shifts"] and info["launches_ok"] == info["launches"]
    assert info["trace_rmse_kmh"] < 2.0 and info["cycle_time"] == pytest.approx(40.0)


@pytest.mark.parametrize("start_c", [80.0, 245.0])
def test_the_cycles_heat_account_closes(start_c: float) -> None:
    """Friction work of every window = heat stored since the cycle's start + heat lost to the
    ambient in the windows and the cruise, with the facings fading above 250 C."""
    env = DDCTDriveEnv(randomize=True, clutch_temperature=start_c, **SEGMENT)
    _, _, info = drive(env, controllers(), seed=2)
    work, stored, lost = info["cycle_friction_work"], info["cycle_heat_stored"], info["cycle_heat_lost"]
    assert work > 1e4 and lost > 0.0
    assert abs(work - stored - lost) <= 1e-9 * (abs(work) + abs(stored) + abs(lost))


def test_the_peak_temperature_term_sums_to_the_capped_excess_of_the_cycles_peak() -> None:
    returns, infos = [], []
    for weight in (0.0, 2.0):
        env = DDCTDriveEnv(clutch_temperature=240.0, peak_temperature=weight, **SEGMENT)
        _, ret, info = drive(env, controllers(), seed=4)
        returns.append(ret)
        infos.append(info)
    w = RewardWeights()
    peak = infos[1]["peak_clutch_temp"]
    assert peak > w.temperature_threshold_c and peak == infos[0]["peak_clutch_temp"]
    excess = float(w.temperature_excess(np.array(peak)))
    assert returns[0] - returns[1] == pytest.approx(2.0 * excess, rel=1e-9)


@pytest.mark.parametrize("kwargs, match", [
    ({"cycle": "wltc_9"}, "unknown drive cycle"), ({"thermal": False}, "thermal"),
    ({"driver": {"gain": 1.0}}, "driver"), ({"schedule": {"min_dwell_s": -1.0}}, "min_dwell_s"),
    ({"start_s": 1790.0, "duration_s": 20.0}, "segment"), ({"cruise_dt": 2.0}, "cruise_dt"),
    ({"peak_temperature": -1.0}, "peak_temperature"), ({"clutch_temperature": 900.0}, "clutch_temperature"),
])
def test_bad_constructor_arguments_are_refused(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        DDCTDriveEnv(**kwargs)


def test_bad_resets_actions_and_steps_are_refused() -> None:
    env = DDCTDriveEnv(**SEGMENT)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(seed=0, options={"shift": "1-2"})
    with pytest.raises(ValueError, match="no shift or launch"):
        DDCTDriveEnv(cycle="wltc_3b", duration_s=8.0).reset(seed=0)  # the car stands until 11 s
    env.reset(seed=0)
    for bad in (np.full(3, np.nan), np.zeros(4)):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)


class _Constant:
    """A policy that answers every row with ``value`` and remembers what it saw."""

    def __init__(self, value: float) -> None:
        self.value, self.seen = value, []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.seen.append(np.array(observation))
        self.starts = None if episode_start is None else np.array(episode_start)
        return np.full((len(observation), 3), self.value, dtype=np.float32), state


def test_window_policies_route_each_kind_and_hold_the_other_kinds_rows() -> None:
    shift, launch = _Constant(0.25), _Constant(-0.5)
    policy = WindowPolicies(shift, launch)
    obs = np.zeros((3, 27), dtype=np.float32)
    obs[:, 15] = [0.1, 0.2, 0.3]  # time
    obs[:, WINDOW_INDEX] = [1.0, -1.0, 1.0]
    action, _ = policy.predict(obs)
    np.testing.assert_array_equal(action[:, 0], [0.25, -0.5, 0.25])
    assert shift.seen[-1].shape == (3, 21)
    obs2 = obs.copy()
    obs2[:, 15] = [0.4, 0.5, 0.6]
    obs2[:, WINDOW_INDEX] = [-1.0, -1.0, 1.0]
    action, _ = policy.predict(obs2)
    np.testing.assert_array_equal(action[:, 0], [-0.5, -0.5, 0.25])
    # row 0 left its shift window: the shift policy sees its last shift observation there, unchanged
    np.testing.assert_array_equal(shift.seen[-1][:, 15], np.array([0.1, 0.1, 0.6], dtype=np.float32))
    with pytest.raises(ValueError, match="shift_size"):
        WindowPolicies(shift, launch, shift_size=18)


def test_window_policies_flag_each_windows_first_step_to_its_policy() -> None:
    """So that a policy with memory (a frame_stack) starts a new stack in each window: at the drive's
    first step, where a sub-env changes kind, and where a window follows one of its own kind."""
    shift, launch = _Constant(0.25), _Constant(-0.5)
    policy = WindowPolicies(shift, launch)
    obs = np.zeros((3, 27), dtype=np.float32)
    obs[:, WINDOW_INDEX] = [1.0, -1.0, 1.0]
    policy.predict(obs)
    np.testing.assert_array_equal(shift.starts, [True, False, True])
    np.testing.assert_array_equal(launch.starts, [False, True, False])
    obs[:, 15] = 0.01  # one step on in every window
    policy.predict(obs)
    assert not shift.starts.any() and not launch.starts.any()
    obs[:, WINDOW_INDEX] = [-1.0, -1.0, 1.0]  # row 0 enters a launch window
    obs[:, 15] = [0.0, 0.02, 0.0]  # row 2 begins a new shift window after its last
    policy.predict(obs)
    np.testing.assert_array_equal(launch.starts, [True, False, False])
    np.testing.assert_array_equal(shift.starts, [False, False, True])


def test_the_shield_guards_every_window_and_counts_what_it_changed() -> None:
    """shield=True on DDCTDrive-v0: every window's commands go through the safety shield, whose
    per-step keys the info holds; clamping both clutches at once (a tie-up) is opened by it and
    counted, and the engine never stalls; without the shield the info has no shield keys."""
    plain = DDCTDriveVectorEnv(num_envs=1, **SEGMENT)
    _, info = plain.reset(seed=0)
    assert not any(k.startswith("shield") for k in info)
    env = DDCTDriveVectorEnv(num_envs=2, shield=True, **SEGMENT)
    env.reset(seed=0)
    acted = reasons = 0
    for _ in range(150):
        _, _, terminated, _, info = env.step(np.tile([1.0, 1.0, 0.0], (2, 1)))  # both clutches closing, shift frame
        acted += int(np.count_nonzero(info["shield_active"]))
        reasons |= int(np.bitwise_or.reduce(info["shield_reason"]))
        assert np.all(info["shield_interventions"] >= info["shield_active"])
        assert not terminated.any()
    assert acted > 0 and reasons & 1  # the tie-up bound acted
    assert info["shield_delta"].dtype == float


def test_the_drive_benchmarks_shards_give_each_car_the_cycle_of_the_whole_batch():
    from benchmarks.drive_cycle import run, run_sharded

    whole = run(5, "wltc_3b[0:150]", "default", 3)
    sharded = run_sharded(5, "wltc_3b[0:150]", "default", 3, workers=2)  # cars 0-2 and 3-4
    assert whole["windows"] > 5 and sharded["windows"] == whole["windows"]
    assert sharded["per_car"] == whole["per_car"]
    assert len({car["cycle_friction_work"] for car in whole["per_car"]}) == 5  # five different cars
    with pytest.raises(ValueError, match="workers"):
        run_sharded(2, "wltc_3b[0:150]", "default", 3, workers=3)
