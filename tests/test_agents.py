"""The residual wrapper: the zero correction is the base controller; bounds; augmented observations."""

import numpy as np
import pytest

from agents.residual import THROTTLE_SHARE, FixedPlans, ResidualVectorEnv
from baselines import PaperController
from ddct_gym import suites
from ddct_gym.env import DDCTShiftVectorEnv
from ddct_gym.rollout import rollout


class _Zero:
    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.zeros((len(obs), 3), dtype=np.float32), state


def test_zero_correction_reproduces_the_base_controller():
    scenarios = suites.load("paper")
    base = rollout(PaperController(), scenarios)
    residual = rollout(_Zero(), scenarios, wrap=lambda venv: ResidualVectorEnv(venv, PaperController(), 0.3))
    for key in ("peak_jerk", "friction_work", "shift_duration"):
        np.testing.assert_array_equal(base.metrics[key], residual.metrics[key])


def test_observation_carries_the_base_action_and_corrections_are_bounded():
    env = ResidualVectorEnv(DDCTShiftVectorEnv(num_envs=2), PaperController(), scale=0.3)
    obs, _ = env.reset(seed=0, options={"shift": "1-2", "pedal": 0.3})
    assert obs.shape == (2, 21) and env.observation_space.contains(obs)
    base_action = obs[:, 18:].copy()
    _, _, _, _, info = env.step(np.full((2, 3), 5.0, dtype=np.float32))  # clipped to +1
    applied = np.clip(base_action + 0.3 * np.array([1.0, 1.0, THROTTLE_SHARE]), -1, 1)
    x = np.clip((applied + 0.9) / 1.9, 0, 1)
    np.testing.assert_allclose(info["F2"], x[:, 1] * 6000.0, rtol=1e-6)
    np.testing.assert_allclose(info["throttle"], x[:, 2], rtol=1e-6)
    with pytest.raises(ValueError, match="residual actions"):
        env.step(np.full((2, 3), np.nan, dtype=np.float32))
    with pytest.raises(ValueError, match="residual scale"):
        ResidualVectorEnv(DDCTShiftVectorEnv(num_envs=1), PaperController(), scale=0.0)


def test_final_observations_of_ended_episodes_are_augmented_too():
    env = ResidualVectorEnv(DDCTShiftVectorEnv(num_envs=2), PaperController(), scale=0.3)
    env.reset(seed=1, options={"shift": "2-1", "pedal": 0.3, "speed_kmh": 7.069})
    for _ in range(300):
        _, _, terminated, truncated, info = env.step(np.zeros((2, 3), dtype=np.float32))
        if (terminated | truncated).any():
            i = int(np.flatnonzero(terminated | truncated)[0])
            assert info["final_obs"][i].shape == (21,)
            assert info["final_info"]["success"][i]
            return
    pytest.fail("no episode ended")


def test_tempo_action_runs_each_shift_at_its_own_time_scale():
    # tempo range (0.25, 1): action -1 -> 0.25, 0 -> 0.5, +1 -> 1.0, all exact in binary
    scenarios = suites.load("paper") * 3
    tempo = np.array([-1.0, -1.0, 0.0, 0.0, 1.0, 1.0])
    wrap = lambda venv: ResidualVectorEnv(venv, PaperController(), 0.3, tempo_range=(0.25, 1.0))  # noqa: E731
    mixed = rollout(FixedPlans(tempo), scenarios, wrap=wrap)
    for k, scale in enumerate((0.25, 0.5, 1.0)):
        alone = rollout(PaperController(time_scale=scale), scenarios[2 * k: 2 * k + 2])
        for key in ("peak_jerk", "friction_work", "shift_duration"):
            np.testing.assert_array_equal(mixed.metrics[key][2 * k: 2 * k + 2], alone.metrics[key])
    assert mixed.metrics["shift_duration"][0] < mixed.metrics["shift_duration"][4]


def test_tempo_observation_and_bad_input():
    env = ResidualVectorEnv(DDCTShiftVectorEnv(num_envs=2), PaperController(), 0.3, tempo_range=(0.3, 2.0))
    assert env.single_action_space.shape == (4,)
    obs, _ = env.reset(seed=0, options={"shift": "1-2", "pedal": 0.3})
    assert obs.shape == (2, 22) and (obs[:, 21] == 0).all()
    obs, *_ = env.step(np.array([[0, 0, 0, -0.5], [0, 0, 0, 0.5]], dtype=np.float32))
    np.testing.assert_array_equal(obs[:, 21], [-0.5, 0.5])
    np.testing.assert_allclose(env.tempo, 0.3 * (2.0 / 0.3) ** np.array([0.25, 0.75]), rtol=1e-6)
    obs, *_ = env.step(np.array([[0, 0, 0, 1], [0, 0, 0, 1]], dtype=np.float32))  # ignored after the first step
    np.testing.assert_array_equal(obs[:, 21], [-0.5, 0.5])
    with pytest.raises(ValueError, match=r"shape \(2, 4\)"):
        env.step(np.zeros((2, 3), dtype=np.float32))
    with pytest.raises(ValueError, match="tempo_range"):
        ResidualVectorEnv(DDCTShiftVectorEnv(num_envs=1), PaperController(), 0.3, tempo_range=(2.0, 0.3))
    with pytest.raises(ValueError, match="time_scale"):
        env.base_policy.replan(env._obs, np.ones(2, dtype=bool), 0.0)


def test_release_action_sets_the_off_going_clutch_release_per_shift():
    # power-on downshifts at pedal 0.9 whose old clutch is weaker than nominal
    scenarios = [suites.load("robust")[i] for i in (113, 117, 119)]
    wrap = lambda venv: ResidualVectorEnv(venv, PaperController(), 0.3, tempo_range=(0.25, 1.0),  # noqa: E731
                                          release_max=0.1)
    for release_action, release in ((-1.0, 0.0), (0.0, 0.05), (1.0, 0.1)):
        plan = FixedPlans(np.stack((np.ones(3), np.full(3, release_action)), axis=1))
        mixed = rollout(plan, scenarios, wrap=wrap)
        alone = rollout(PaperController(t_release=release), scenarios)
        for key in ("peak_jerk", "friction_work", "shift_duration"):
            np.testing.assert_array_equal(mixed.metrics[key], alone.metrics[key])
    # the gentler release is what keeps these shifts within the comfort bound
    assert rollout(PaperController(t_release=0.1), scenarios).metrics["peak_jerk"].max() < 10.0
    with pytest.raises(ValueError, match="release_max needs tempo_range"):
        ResidualVectorEnv(DDCTShiftVectorEnv(num_envs=1), PaperController(), 0.3, release_max=0.1)


def test_peak_jerk_shaping_sums_to_the_peak_cost_of_each_shift():
    from agents.shaping import PeakJerkShaping

    n = 4
    plain = ResidualVectorEnv(DDCTShiftVectorEnv(num_envs=n), PaperController(), 0.3)
    shaped = PeakJerkShaping(ResidualVectorEnv(DDCTShiftVectorEnv(num_envs=n), PaperController(), 0.3), 0.3, 2.0)
    options = {"shift": "2-3", "pedal": 0.3}
    plain.reset(seed=3, options=options)
    shaped.reset(seed=3, options=options)
    rng = np.random.default_rng(0)
    added, finished = np.zeros(n), []
    for _ in range(400):  # random corrections on two sub-envs (peaks above 10 m/s^3), none or tiny on two
        action = (rng.uniform(-1, 1, (n, 3)) * np.array([[1.0], [0.01], [0.0], [1.0]])).astype(np.float32)
        _, r_plain, term, trunc, info = plain.step(action)
        _, r_shaped, *_ = shaped.step(action)
        added += r_shaped - r_plain
        for i in np.flatnonzero(term | trunc):
            peak = info["final_info"]["peak_jerk"][i]
            finished.append((added[i], -(0.3 * peak + 2.0 * max(peak - 10.0, 0.0)), peak))
            added[i] = 0.0
    assert len(finished) >= 8 and any(p > 10 for *_, p in finished) and any(p < 10 for *_, p in finished)
    np.testing.assert_allclose([a for a, *_ in finished], [b for _, b, _ in finished], rtol=1e-9, atol=1e-9)
    with pytest.raises(ValueError, match="shaping weights"):
        PeakJerkShaping(DDCTShiftVectorEnv(num_envs=1), -1.0)


def test_plan_flag_marks_the_first_step_of_each_shift():
    with pytest.raises(ValueError, match="plan_flag"):
        ResidualVectorEnv(DDCTShiftVectorEnv(num_envs=1), PaperController(), plan_flag=True)
    env = ResidualVectorEnv(DDCTShiftVectorEnv(num_envs=2), PaperController(), 0.3, tempo_range=(0.5, 2.0),
                            plan_flag=True)
    obs, _ = env.reset(seed=1, options={"shift": "2-1", "pedal": 0.3, "speed_kmh": 7.069})
    assert obs.shape == (2, 23) and env.observation_space.contains(obs) and (obs[:, -1] == 1).all()
    action = np.zeros((2, 4), dtype=np.float32)
    action[:, 3] = 0.5
    for _ in range(300):
        obs, _, terminated, truncated, info = env.step(action)
        ended = terminated | truncated
        np.testing.assert_array_equal(obs[:, -1], ended.astype(np.float32))  # a new shift starts pending
        np.testing.assert_array_equal(obs[~ended, -2], 0.5)
        if ended.any():
            i = int(np.flatnonzero(ended)[0])
            assert info["final_obs"][i][-1] == 0.0 and info["final_obs"][i][-2] == 0.5
            return
    pytest.fail("no episode ended")


def test_plan_bandit_step_is_one_whole_shift_of_the_controller_with_that_plan():
    from agents.plan_bandit import PlanBanditVectorEnv
    from agents.shaping import PeakJerkShaping

    scenarios = suites.load("paper") * 2
    n = len(scenarios)
    plan = np.array([[-1.0, 0.0], [0.5, 1.0], [0.0, -1.0], [1.0, 0.5]], dtype=np.float32)
    seeds = [int(s.get("seed", i)) for i, s in enumerate(scenarios)]
    options = {"scenarios": [{k: v for k, v in s.items() if k != "seed"} for s in scenarios]}

    def shaped() -> PeakJerkShaping:
        inner = ResidualVectorEnv(DDCTShiftVectorEnv(num_envs=n), PaperController(), 0.3, tempo_range=(0.3, 2.0),
                                  release_max=0.15)
        return PeakJerkShaping(inner, 0.3, 2.0)

    bandit = PlanBanditVectorEnv(shaped())
    first, _ = bandit.reset(seed=seeds, options=options)
    obs, reward, terminated, truncated, info = bandit.step(plan)
    assert terminated.all() and not truncated.any() and obs.shape == first.shape
    np.testing.assert_array_equal(info["final_obs"][0], first[0])
    assert not np.array_equal(obs, first)  # the next shifts are new draws

    # The same shifts step by step: the summed reward and the measured shift agree exactly.
    steps = shaped()
    steps.reset(seed=seeds, options=options)
    total, running = np.zeros(n), np.ones(n, dtype=bool)
    action = np.concatenate((np.zeros((n, 3), np.float32), plan), axis=1)
    while running.any():
        _, r, term, trunc, step_info = steps.step(action)
        total += np.where(running, r, 0.0)
        for i in np.flatnonzero((term | trunc) & running):
            for key in ("friction_work", "peak_jerk", "success"):
                assert info["final_info"][key][i] == step_info["final_info"][key][i]
        running &= ~(term | trunc)
    np.testing.assert_allclose(reward, total, rtol=1e-12)
    measured = rollout(FixedPlans(plan), scenarios, wrap=lambda venv: ResidualVectorEnv(
        venv, PaperController(), 0.3, tempo_range=(0.3, 2.0), release_max=0.15))
    np.testing.assert_array_equal(measured.metrics["friction_work"], info["final_info"]["friction_work"])

    with pytest.raises(ValueError, match="plan actions must be finite"):
        bandit.step(np.full((n, 2), np.nan, dtype=np.float32))
    with pytest.raises(ValueError, match="plan actions must be finite"):
        bandit.step(np.zeros((n, 3), dtype=np.float32))
    with pytest.raises(ValueError, match="plan actions"):
        PlanBanditVectorEnv(ResidualVectorEnv(DDCTShiftVectorEnv(num_envs=1), PaperController()))
