"""The learnable task: the shift action mode, the progress potential, the curriculum, and the
presets' reward weights."""

from __future__ import annotations

from pathlib import Path

import gymnasium
import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

import ddct_gym  # noqa: F401  (registers DDCTShift-v0)
from agents.curriculum import (
    RANDOMIZED_THEN_RAMPED_COMFORT,
    SCRATCH,
    Ramp,
    Schedule,
    apply,
    ramped_weights,
    stage_pedal_range,
)
from baselines import PaperController
from baselines.shift_frame import InShiftFrame
from ddct_gym import observation as ob
from ddct_gym import suites
from ddct_gym.env import (
    EPISODE_LIMIT,
    PROGRESS_HAND_BACK,
    PROGRESS_LOCK,
    SHIFT_FORCE_RATE,
    SHIFT_HAND_BACK_RATE,
    SHIFT_THROTTLE_RATE,
    SLIP_SCALE,
    TASK_REWARD_WEIGHTS,
    DDCTShiftVectorEnv,
    RewardWeights,
)
from ddct_gym.params import DDCTParams
from ddct_gym.rollout import rollout
from ddct_gym.scenarios import SHIFTS, Randomization, ScenarioDistribution

FMAX = DDCTParams().clutch_force_max
HYPERPARAMS = Path(__file__).resolve().parents[1] / "agents" / "hyperparams"


def potential(info: dict, i: int, progress: float) -> float:
    """The progress potential as the env docstring defines it, from the info truth alone."""
    new = 2 if info["gear_even"][i] == int(info["shift"][i][-1]) else 1
    slip = info["omega_in"][i] - info[f"omega_cl{new}"][i]
    locked = info["lock"][i] == new
    off_force = info[f"F{3 - new}"][i] / FMAX
    hand_back = abs(info["throttle"][i] - info["pedal"][i]) + off_force
    return -progress * (abs(slip) / SLIP_SCALE + (PROGRESS_HAND_BACK * hand_back if locked else PROGRESS_LOCK))


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10_000), discount=st.sampled_from([0.9, 0.99, 0.995, 1.0]),
       bias=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)))
def test_progress_term_telescopes(seed, discount, bias):
    """Over a whole episode the progress term sums to gamma^T Phi(s_T) - Phi(s_0)."""
    w = RewardWeights(progress=300.0, progress_discount=discount)
    env = DDCTShiftVectorEnv(2, action_mode="shift", randomize=True, reward_weights=w)
    _, info = env.reset(seed=seed)
    phi0 = [potential(info, i, w.progress) for i in range(2)]
    rng = np.random.default_rng(seed)
    total, gamma_t, done = np.zeros(2), np.ones(2), np.zeros(2, dtype=bool)
    phi_end = np.zeros(2)
    for _ in range(round(EPISODE_LIMIT / 0.01)):
        action = np.clip(np.array(bias) + 0.5 * rng.standard_normal((2, 3)), -1, 1).astype(np.float32)
        _, _, terminated, _, info = env.step(action)
        final = info.get("final_info", info)
        step_info = {k: np.where(terminated, final[k], info[k]) if k in final else info[k] for k in info}
        total += np.where(done, 0.0, gamma_t * step_info["reward_progress"])
        gamma_t = np.where(done, gamma_t, gamma_t * discount)
        for i in np.flatnonzero(terminated & ~done):
            phi_end[i] = potential(step_info, i, w.progress)
        done |= terminated
        if done.all():
            break
    assert done.all()
    np.testing.assert_allclose(total, gamma_t * phi_end - np.array(phi0), rtol=1e-9, atol=1e-9)


def _comfort_reward_of_random_shifts(w: RewardWeights, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(each of 3 random-action shifts' summed comfort reward, its final peak |jerk|, its peak at
    reset) on randomized cars under the weights ``w``."""
    env = DDCTShiftVectorEnv(3, action_mode="shift", randomize=True, reward_weights=w)
    _, info0 = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    total, done, peak = np.zeros(3), np.zeros(3, dtype=bool), np.zeros(3)
    for _ in range(round(EPISODE_LIMIT / 0.01)):
        _, _, terminated, _, info = env.step(rng.uniform(-1, 1, (3, 3)).astype(np.float32))
        final = info.get("final_info", info)
        comfort = np.where(terminated, final["reward_comfort"], info["reward_comfort"])
        total += np.where(done, 0.0, comfort)
        peak = np.where(done, peak, np.where(terminated, final["peak_jerk"], info["peak_jerk"]))
        done |= terminated
        if done.all():
            break
    assert done.all()
    return total, peak, np.asarray(info0["peak_jerk"], dtype=float)


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10_000), threshold=st.sampled_from([4.0, 8.0, 10.0]),
       cap=st.sampled_from([2.0, 10.0, 1e6]))
def test_peak_term_sums_to_the_capped_excess_of_the_shifts_peak(seed, threshold, cap):
    """Over a shift the peak term charges w * min(max(peak - comfort_jerk, 0), cap), once."""
    w = RewardWeights(comfort=0.0, comfort_jerk=threshold, comfort_peak=50.0, comfort_peak_cap=cap)
    total, peak, _ = _comfort_reward_of_random_shifts(w, seed)
    assert (peak > threshold).any()  # random actions exceed the bound
    np.testing.assert_allclose(total, -50.0 * np.minimum(np.maximum(peak - threshold, 0.0), cap), rtol=1e-12)


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 10_000), cap=st.sampled_from([5.0, 100.0]))
def test_whole_peak_term_sums_to_the_capped_peak_of_the_shift(seed, cap):
    """Over a shift the whole-peak term charges w * min(peak, cap), once, however the peak rose
    (less the peak at reset, which no step caused)."""
    total, peak, start = _comfort_reward_of_random_shifts(RewardWeights(comfort=0.0, peak_jerk=3.0,
                                                                        peak_jerk_cap=cap), seed)
    assert (peak > 0).all()
    np.testing.assert_allclose(total, -3.0 * (np.minimum(peak, cap) - np.minimum(start, cap)), rtol=1e-12,
                               atol=1e-12)


def test_progress_is_off_by_default_and_zero_when_synchronized():
    env = DDCTShiftVectorEnv(1)
    env.reset(seed=0, options={"shift": "1-2", "pedal": 0.3})
    _, _, _, _, info = env.step(env.initial_action())
    assert info["reward_progress"][0] == 0.0


def test_shift_mode_force_rates():
    env = DDCTShiftVectorEnv(1, action_mode="shift")
    _, info = env.reset(seed=0, options={"shift": "2-1", "pedal": 0.6})  # off-going clutch is CL2
    clamp = info["F2"][0]
    _, _, _, _, info = env.step(env.initial_action())  # the zero action holds
    assert (info["F2"][0], info["F1"][0], info["throttle"][0]) == (clamp, 0.0, 0.6)
    _, _, _, _, info = env.step(np.array([[-0.25, 0.5, 0.0]], np.float32))
    assert info["F2"][0] == pytest.approx(clamp - 0.25 * SHIFT_FORCE_RATE)
    assert info["F1"][0] == pytest.approx(0.5 * SHIFT_FORCE_RATE)
    # a held negative action opens the clutch fully, and the force stays exactly 0
    for _ in range(int(clamp / (0.4 * SHIFT_FORCE_RATE)) + 2):
        _, _, terminated, _, info = env.step(np.array([[-0.4, 0.0, 0.3]], np.float32))
    assert info["F2"][0] == 0.0 and not terminated[0]
    _, _, _, _, info = env.step(np.array([[-1.0, 0.0, 0.0]], np.float32))
    assert info["F2"][0] == 0.0 and info["F1"][0] == pytest.approx(0.5 * SHIFT_FORCE_RATE)


def test_shift_mode_throttle_intervention_and_hand_back():
    env = DDCTShiftVectorEnv(1, action_mode="shift")
    env.reset(seed=0, options={"shift": "1-2", "pedal": 0.5})
    throttles = []
    for _ in range(8):  # a full cut moves at the intervention rate
        _, _, _, _, info = env.step(np.array([[0.0, 0.0, -1.0]], np.float32))
        throttles.append(info["throttle"][0])
    assert throttles[0] == pytest.approx(0.5 - SHIFT_THROTTLE_RATE) and throttles[-1] == 0.0
    for k in range(30):  # anywhere in the band: back to exactly the pedal, at the hand-back rate
        _, _, _, _, info = env.step(np.array([[0.0, 0.0, 0.5 * np.sin(k)]], np.float32))
        throttles.append(info["throttle"][0])
    steps = np.diff(throttles[7:])
    assert np.all(steps >= 0) and np.all(steps <= SHIFT_HAND_BACK_RATE + 1e-12)
    assert throttles[-1] == 0.5


def test_shift_frame_observation_swaps_the_clutches():
    up = DDCTShiftVectorEnv(1, action_mode="shift")
    obs, info = up.reset(seed=0, options={"shift": "2-3", "pedal": 0.5})  # off-going CL2, oncoming CL1
    assert obs.shape == (1, ob.SHIFT_SIZE) and up.single_observation_space.contains(obs[0])
    i = ob.SHIFT_INDEX
    assert obs[0, i["F_off"]] == pytest.approx(info["F2"][0] / ob.SHIFT_SCALE[i["F_off"]], rel=1e-6)
    assert obs[0, i["F_on"]] == 0.0
    assert obs[0, i["omega_on"]] == pytest.approx(info["omega_cl1"][0] / ob.SHIFT_SCALE[i["omega_on"]], rel=1e-6)
    assert obs[0, i["locked_off"]] == 1.0 and obs[0, i["locked_on"]] == 0.0


def test_vector_equals_singles_shift_mode():
    """The native vector env in the shift mode equals single envs step for step, across
    autoresets with successes (the controller in the shift frame, noisy) and failures."""
    n, kwargs = 4, {"action_mode": "shift", "randomize": True, "reward_weights": TASK_REWARD_WEIGHTS}
    venv = DDCTShiftVectorEnv(n, **kwargs)
    singles = [gymnasium.make("DDCTShift-v0", **kwargs) for _ in range(n)]
    vobs, _ = venv.reset(seed=7)
    for i, env in enumerate(singles):
        obs, _ = env.reset(seed=7 + i)
        np.testing.assert_array_equal(vobs[i], obs)
    policy, rng = InShiftFrame(PaperController()), np.random.default_rng(1)
    outcomes = set()
    for k in range(400):
        actions, _ = policy.predict(vobs)
        noise = (0.05 if k < 200 else 0.8) * rng.standard_normal(actions.shape)  # late: some failures
        actions = np.clip(actions + noise, -1, 1).astype(np.float32)
        vobs, vrew, vterm, _, vinfo = venv.step(actions)
        for i, env in enumerate(singles):
            obs, reward, terminated, _, info = env.step(actions[i])
            assert terminated == bool(vterm[i]) and reward == pytest.approx(vrew[i], rel=1e-9, abs=1e-9)
            if terminated:
                np.testing.assert_array_equal(vinfo["final_obs"][i], obs)
                outcomes.add(info["success"])
                obs, _ = env.reset()
            np.testing.assert_array_equal(vobs[i], obs)
    assert outcomes == {True, False}


def test_single_env_spaces_follow_the_action_mode():
    env = gymnasium.make("DDCTShift-v0", action_mode="shift")
    obs, _ = env.reset(seed=3)
    assert env.observation_space.shape == (ob.SHIFT_SIZE,) and env.observation_space.contains(obs)


def test_controller_in_the_shift_frame_tolerates_action_noise():
    """Exploration tolerance: the paper controller acting in the shift mode, with Gaussian noise of
    std 0.2 on every action, still completes at least 90 % of the standard shifts."""

    class Noisy:
        def __init__(self) -> None:
            self.policy, self.rng = InShiftFrame(PaperController()), np.random.default_rng(0)

        def predict(self, obs, **kwargs):
            action, state = self.policy.predict(obs, **kwargs)
            return np.clip(action + 0.2 * self.rng.standard_normal(action.shape), -1, 1).astype(np.float32), state

    scenarios = suites.load("standard")
    clean = rollout(InShiftFrame(PaperController()), scenarios, {"action_mode": "shift"})
    assert clean.metrics["success"].all()
    noisy = rollout(Noisy(), scenarios, {"action_mode": "shift"})
    assert noisy.metrics["success"].mean() >= 0.9, noisy.failure


def test_curriculum_reaches_the_full_distribution():
    schedule = Schedule(SCRATCH, window=50)
    env = DDCTShiftVectorEnv(4, action_mode="shift")
    learning, comfort = RewardWeights(progress=300.0), RewardWeights(progress=300.0, comfort=1.0)
    apply(env, schedule.stage, learning, comfort)
    assert env.core.distribution.pedal_range == (0.0, 0.3) and env.core.distribution.randomization is None
    seen = [schedule.stage.name]
    schedule.record(np.zeros(500, dtype=bool))  # failures never advance it
    assert schedule.index == 0
    while schedule.index < len(SCRATCH) - 1:
        assert schedule.record(np.ones(50, dtype=bool))
        apply(env, schedule.stage, learning, comfort)
        seen.append(schedule.stage.name)
    assert seen == [s.name for s in SCRATCH]
    assert env.core.distribution == ScenarioDistribution(SHIFTS, (0.0, 1.0), Randomization())
    assert env.core.reward_weights == comfort
    assert not schedule.record(np.ones(500, dtype=bool))  # the last stage never ends


def test_the_curriculum_stays_within_the_runs_pedal_range():
    env = DDCTShiftVectorEnv(4, action_mode="shift", pedal_range=(0.5, 1.0), power_off_share=0.2)
    learning, comfort = RewardWeights(progress=300.0), RewardWeights(progress=300.0, comfort=1.0)
    apply(env, SCRATCH[-1], learning, comfort, pedal_range=(0.5, 1.0))
    assert env.core.distribution.pedal_range == (0.5, 1.0) and env.core.distribution.power_off_share == 0.2
    assert stage_pedal_range(SCRATCH[0], (0.2, 0.8)) == (0.2, 0.3)
    with pytest.raises(ValueError, match="light"):
        stage_pedal_range(SCRATCH[0], (0.5, 1.0))


def test_a_wide_curriculum_draws_its_randomized_stages_from_the_wide_ranges():
    env = DDCTShiftVectorEnv(4, action_mode="shift")
    learning, comfort = RewardWeights(progress=300.0), RewardWeights(progress=300.0, comfort=1.0)
    apply(env, SCRATCH[1], learning, comfort, randomization="wide")
    assert env.core.distribution.randomization is None  # the nominal stage stays nominal
    apply(env, SCRATCH[-1], learning, comfort, randomization="wide")
    assert env.core.distribution.randomization == Randomization.wide() != Randomization()
    assert env.core.reward_weights == comfort


def test_a_ramped_comfort_stage_moves_the_weights_from_the_learning_to_the_comfort_ones():
    env = DDCTShiftVectorEnv(4, action_mode="shift")
    learning = RewardWeights(progress=300.0, comfort_peak=5.0, failure_penalty=150.0)
    comfort = RewardWeights(progress=300.0, comfort_peak=30.0, comfort_jerk=8.5, failure_penalty=2500.0)
    stage = RANDOMIZED_THEN_RAMPED_COMFORT[-1]
    apply(env, stage, learning, comfort)
    assert env.core.reward_weights == learning  # the ramp starts where the learning stage ended
    ramp = Ramp(learning, comfort, ramp_steps=1000, start_step=2000, every=100)
    assert ramp.update(env, 2000) and env.core.reward_weights == learning
    assert not ramp.update(env, 2050)  # fewer than `every` steps since the last setting
    assert ramp.update(env, 2500)
    half = env.core.reward_weights
    assert (half.comfort_peak, half.comfort_jerk, half.failure_penalty) == pytest.approx((17.5, 9.25, 1325.0))
    assert half.progress == 300.0
    assert ramp.update(env, 2990) and ramp.update(env, 3000)  # the ramp's end is set at once
    assert env.core.reward_weights == comfort and ramp.share == 1.0
    assert not ramp.update(env, 9000)  # nothing left to move
    assert ramped_weights(learning, comfort, -1.0) == learning and ramped_weights(learning, comfort, 2.0) == comfort
    with pytest.raises(ValueError, match="ramp_steps"):
        Ramp(learning, comfort, ramp_steps=0, start_step=0)


def _preset_weights() -> list[tuple[str, RewardWeights]]:
    out = []
    for path in sorted(HYPERPARAMS.glob("*.yml")):
        hp = next(iter(yaml.safe_load(path.read_text()).values()))  # the one section, named by its env
        base = RewardWeights(**hp.get("env_kwargs", {}).get("reward_weights", {}))
        out.append((path.name, base))
        if "comfort_reward_weights" in hp:
            out.append((f"{path.name} comfort", RewardWeights(**hp["comfort_reward_weights"])))
    return out


@pytest.mark.parametrize(("name", "w"), _preset_weights(), ids=[n for n, _ in _preset_weights()])
def test_every_preset_keeps_failure_the_most_expensive_outcome(name, w):
    """The worst step cost of a 2 s success (200 steps of the capped jerk, the comfort and time
    costs, the capped peak and temperature excesses, 100 kJ of friction work) stays below the
    failure penalty."""
    steps = round(EPISODE_LIMIT / 0.01)
    worst = (steps * (w.jerk * w.jerk_cap + w.time + w.comfort) + w.comfort_peak * w.comfort_peak_cap
             + w.peak_jerk * w.peak_jerk_cap + w.temperature * w.temperature_cap_c + w.friction_work * 100.0)
    assert w.worst_success_cost() == pytest.approx(worst)
    assert worst < w.failure_penalty, (name, worst)
