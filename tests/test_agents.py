"""The controller-in-the-loop layers: the residual correction (the zero correction is the base
controller; bounds; augmented observations), the plan layer (each shift at its own plan), the
plan bandit (one step is one shift), and the agent kinds."""

import numpy as np
import pytest

from agents.kinds import KINDS, AgentSpec
from agents.plan_residual import FixedPlans, PlanSpace, PlanVectorEnv
from agents.residual import THROTTLE_SHARE, Correction, ResidualVectorEnv
from baselines import PaperController
from ddct_gym import suites
from ddct_gym.env import DDCTShiftVectorEnv, RewardWeights
from ddct_gym.rollout import rollout

MEASURED = ("peak_jerk", "friction_work", "shift_duration")
# the peak terms of agents/hyperparams/ppo_plan.yml's weights, for rewards that depend on the peak
PEAK_TERMS = RewardWeights(peak_jerk=0.3, comfort_peak=2.0, comfort_peak_cap=100.0)


class _Zero:
    def __init__(self, width: int = 3) -> None:
        self.width = width

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.zeros((len(obs), self.width), dtype=np.float32), state


def _same_measurements(a, b):
    for key in MEASURED:
        np.testing.assert_array_equal(a.metrics[key], b.metrics[key])


def test_zero_correction_reproduces_the_base_controller():
    scenarios = suites.load("paper")
    base = rollout(PaperController(), scenarios)
    residual = rollout(_Zero(), scenarios, wrap=lambda venv: ResidualVectorEnv(venv, PaperController(), 0.3))
    _same_measurements(base, residual)


def test_observation_carries_the_base_action_and_corrections_are_bounded():
    env = ResidualVectorEnv(DDCTShiftVectorEnv(num_envs=2), PaperController(), scale=0.3)
    obs, _ = env.reset(seed=0, options={"shift": "1-2", "pedal": 0.3})
    assert obs.shape == (2, 21) and env.observation_space.contains(obs)
    assert env.single_action_space.shape == (3,)
    base_action = obs[:, 18:].copy()
    _, _, _, _, info = env.step(np.full((2, 3), 5.0, dtype=np.float32))  # clipped to +1
    applied = np.clip(base_action + 0.3 * np.array([1.0, 1.0, THROTTLE_SHARE]), -1, 1)
    x = np.clip((applied + 0.9) / 1.9, 0, 1)
    np.testing.assert_allclose(info["F2"], x[:, 1] * 6000.0, rtol=1e-6)
    np.testing.assert_allclose(info["throttle"], x[:, 2], rtol=1e-6)
    with pytest.raises(ValueError, match="residual actions"):
        env.step(np.full((2, 3), np.nan, dtype=np.float32))
    with pytest.raises(ValueError, match=r"residual actions must be finite with shape \(2, 3\)"):
        env.step(np.zeros((2, 4), dtype=np.float32))
    with pytest.raises(ValueError, match="residual scale"):
        ResidualVectorEnv(DDCTShiftVectorEnv(num_envs=1), PaperController(), scale=0.0)
    with pytest.raises(ValueError, match="throttle_share"):
        Correction(0.3, throttle_share=-1.0)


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


def test_plan_space_maps_actions_to_time_scale_and_release():
    space = PlanSpace((0.25, 1.0), release_max=0.1)
    actions = np.array([[-1.0, -1.0], [0.0, 0.0], [1.0, 1.0]])
    np.testing.assert_array_equal(space.time_scale(actions), [0.25, 0.5, 1.0])  # log-uniform, exact in binary
    np.testing.assert_allclose(space.release(actions), [0.0, 0.05, 0.1], rtol=1e-15)
    assert space.n_actions == 2 and PlanSpace((0.3, 2.0)).n_actions == 1
    assert PlanSpace((0.3, 2.0)).release(actions) is None
    for bad in ((2.0, 0.3), (0.0, 1.0), (0.3, float("inf")), (1.0,)):
        with pytest.raises(ValueError, match="tempo_range"):
            PlanSpace(bad)
    with pytest.raises(ValueError, match="release_max"):
        PlanSpace((0.3, 2.0), release_max=0.0)


def test_plan_layer_runs_each_shift_at_its_own_time_scale():
    # tempo range (0.25, 1): action -1 -> 0.25, 0 -> 0.5, +1 -> 1.0, all exact in binary
    scenarios = suites.load("paper") * 3
    tempo = np.array([-1.0, -1.0, 0.0, 0.0, 1.0, 1.0])
    mixed = rollout(FixedPlans(tempo), scenarios, wrap=lambda venv: PlanVectorEnv(venv, PlanSpace((0.25, 1.0))))
    for k, scale in enumerate((0.25, 0.5, 1.0)):
        alone = rollout(PaperController(time_scale=scale), scenarios[2 * k: 2 * k + 2])
        for key in MEASURED:
            np.testing.assert_array_equal(mixed.metrics[key][2 * k: 2 * k + 2], alone.metrics[key])
    assert mixed.metrics["shift_duration"][0] < mixed.metrics["shift_duration"][4]


def test_plan_layer_observation_action_layout_and_bad_input():
    plan_only = PlanVectorEnv(DDCTShiftVectorEnv(num_envs=2), PlanSpace((0.3, 2.0)))
    with_correction = PlanVectorEnv(DDCTShiftVectorEnv(num_envs=2), PlanSpace((0.3, 2.0)), Correction(0.3))
    assert plan_only.single_action_space.shape == (1,) and with_correction.single_action_space.shape == (4,)
    for env, width in ((plan_only, 1), (with_correction, 4)):
        obs, _ = env.reset(seed=0, options={"shift": "1-2", "pedal": 0.3})
        # the env's 18 entries, the controller's action for the coming step, the plan (0 before the choice)
        assert obs.shape == (2, 22) and env.observation_space.contains(obs) and (obs[:, 21] == 0).all()
        first = PaperController().predict(obs[:, :18])[0]
        np.testing.assert_array_equal(obs[:, 18:21], first)
        action = np.zeros((2, width), dtype=np.float32)
        action[:, -1] = [-0.5, 0.5]
        obs, *_ = env.step(action)
        np.testing.assert_array_equal(obs[:, 21], [-0.5, 0.5])
        np.testing.assert_allclose(env.tempo, 0.3 * (2.0 / 0.3) ** np.array([0.25, 0.75]), rtol=1e-6)
        action[:, -1] = 1.0
        obs, *_ = env.step(action)  # the plan is read at a shift's first step only
        np.testing.assert_array_equal(obs[:, 21], [-0.5, 0.5])
        np.testing.assert_array_equal(env.plan_actions[:, 0], [-0.5, 0.5])
        with pytest.raises(ValueError, match=rf"actions must be finite with shape \(2, {width}\)"):
            env.step(np.zeros((2, width + 1), dtype=np.float32))
    with pytest.raises(ValueError, match="time_scale"):
        plan_only.controller.replan(plan_only._obs, np.ones(2, dtype=bool), 0.0)
    with pytest.raises(ValueError, match="replan"):
        PlanVectorEnv(DDCTShiftVectorEnv(num_envs=1), PlanSpace((0.3, 2.0)), controller=_Zero())


def test_release_action_sets_the_off_going_clutch_release_per_shift():
    # power-on downshifts at pedal 0.9 whose old clutch is weaker than nominal
    scenarios = [suites.load("robust")[i] for i in (113, 117, 119)]
    space = PlanSpace((0.25, 1.0), release_max=0.1)
    for release_action, release in ((-1.0, 0.0), (0.0, 0.05), (1.0, 0.1)):
        plan = FixedPlans(np.stack((np.ones(3), np.full(3, release_action)), axis=1))
        mixed = rollout(plan, scenarios, wrap=lambda venv: PlanVectorEnv(venv, space))
        _same_measurements(mixed, rollout(PaperController(t_release=release), scenarios))
    # the gentler release is what keeps these shifts within the comfort bound
    assert rollout(PaperController(t_release=0.1), scenarios).metrics["peak_jerk"].max() < 10.0


def test_plan_and_residual_compose_the_zero_correction_is_the_plan_alone():
    scenarios = suites.load("paper") * 2
    plan = np.array([[-1.0, 0.0], [0.5, 1.0], [0.0, -1.0], [1.0, 0.5]], dtype=np.float32)
    space = PlanSpace((0.3, 2.0), release_max=0.15)

    class ZeroCorrectionAndPlan:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.concatenate((np.zeros((len(obs), 3), np.float32), plan), axis=1), state

    alone = rollout(FixedPlans(plan), scenarios, wrap=lambda venv: PlanVectorEnv(venv, space))
    both = rollout(ZeroCorrectionAndPlan(), scenarios, wrap=lambda venv: PlanVectorEnv(venv, space, Correction(0.3)))
    _same_measurements(alone, both)
    # a correction changes the shift: plan+residual is more than the plan
    moved = rollout(FixedPlans(np.concatenate((np.full((4, 3), 0.5, np.float32), plan), axis=1)), scenarios,
                    wrap=lambda venv: PlanVectorEnv(venv, space, Correction(0.3)))
    assert not np.array_equal(moved.metrics["friction_work"], alone.metrics["friction_work"])


def test_plan_bandit_step_is_one_whole_shift_of_the_controller_with_that_plan():
    from agents.plan import PlanBanditVectorEnv

    scenarios = suites.load("paper") * 2
    n = len(scenarios)
    plan = np.array([[-1.0, 0.0], [0.5, 1.0], [0.0, -1.0], [1.0, 0.5]], dtype=np.float32)
    space = PlanSpace((0.3, 2.0), release_max=0.15)
    seeds = [int(s.get("seed", i)) for i, s in enumerate(scenarios)]
    options = {"scenarios": [{k: v for k, v in s.items() if k != "seed"} for s in scenarios]}

    def shaped() -> DDCTShiftVectorEnv:
        return DDCTShiftVectorEnv(num_envs=n, reward_weights=PEAK_TERMS)

    bandit = PlanBanditVectorEnv(shaped(), space)
    assert bandit.single_action_space.shape == (2,) and bandit.single_observation_space.shape == (23,)
    first, _ = bandit.reset(seed=seeds, options=options)
    assert (first[:, 21:] == 0).all()  # the plan not yet chosen
    obs, reward, terminated, truncated, info = bandit.step(plan)
    assert terminated.all() and not truncated.any() and obs.shape == first.shape
    np.testing.assert_array_equal(info["final_obs"][0], first[0])
    assert not np.array_equal(obs, first)  # the next shifts are new draws

    # The same shifts step by step in the plan layer: the summed reward and the measured shift agree exactly.
    steps = PlanVectorEnv(shaped(), space)
    np.testing.assert_array_equal(steps.reset(seed=seeds, options=options)[0], first)
    total, running = np.zeros(n), np.ones(n, dtype=bool)
    while running.any():
        _, r, term, trunc, step_info = steps.step(plan)
        total += np.where(running, r, 0.0)
        for i in np.flatnonzero((term | trunc) & running):
            for key in ("friction_work", "peak_jerk", "success"):
                assert info["final_info"][key][i] == step_info["final_info"][key][i]
        running &= ~(term | trunc)
    np.testing.assert_allclose(reward, total, rtol=1e-12)
    measured = rollout(FixedPlans(plan), scenarios, wrap=lambda venv: PlanVectorEnv(venv, space))
    np.testing.assert_array_equal(measured.metrics["friction_work"], info["final_info"]["friction_work"])

    with pytest.raises(ValueError, match="plan actions must be finite"):
        bandit.step(np.full((n, 2), np.nan, dtype=np.float32))
    with pytest.raises(ValueError, match="plan actions must be finite"):
        bandit.step(np.zeros((n, 3), dtype=np.float32))


def _plan_shift_alone(env_kwargs: dict, space: PlanSpace, seed: int, plan: np.ndarray,
                      scenario: dict | None = None) -> tuple[float, dict]:
    """The return and final info of one shift run alone in the plan layer, from its seed."""

    env = PlanVectorEnv(DDCTShiftVectorEnv(num_envs=1, **env_kwargs, reward_weights=PEAK_TERMS), space)
    env.reset(seed=[seed], options=None if scenario is None else {"scenarios": [scenario]})
    total = 0.0
    for _ in range(400):
        _, reward, terminated, truncated, info = env.step(plan[None])
        total += float(reward[0])
        if terminated[0] or truncated[0]:
            return total, {k: info["final_info"][k][0] for k in ("friction_work", "peak_jerk", "success",
                                                                 "shift_duration")}
    raise AssertionError("the shift did not end")


def test_plan_bandit_shifts_equal_their_runs_alone_over_steps_with_stragglers():
    # Randomized scenarios and plans from the fastest to the slowest tempo: in each bandit step
    # most sub-envs end long before the last one and hold a discarded shift until it does. Every
    # shift of the next steps, started after that, still equals its run alone from its seed.
    from agents.plan import PlanBanditVectorEnv

    n, env_kwargs = 6, {"randomize": True}
    space = PlanSpace((0.3, 2.0), release_max=0.15)
    plans = np.random.default_rng(3).uniform(-1, 1, (3, n, 2)).astype(np.float32)
    plans[:, 0, 0], plans[:, 1, 0] = -1.0, 1.0

    def bandit() -> PlanBanditVectorEnv:
        return PlanBanditVectorEnv(DDCTShiftVectorEnv(num_envs=n, **env_kwargs, reward_weights=PEAK_TERMS), space)

    env = bandit()
    obs, _ = env.reset(seed=11)
    np.testing.assert_array_equal(env.shift_seeds, 11 + np.arange(n))
    history = []
    for plan in plans:
        seeds = env.shift_seeds.copy()
        next_obs, reward, _, _, info = env.step(plan)
        history.append((obs, reward))
        durations = np.asarray(info["final_info"]["shift_duration"])
        assert durations.max() - durations.min() > 0.3  # stragglers: sub-envs held for > 30 steps
        for i in range(n):
            alone, final = _plan_shift_alone(env_kwargs, space, int(seeds[i]), plan[i])
            assert reward[i] == alone
            for key, value in final.items():
                assert info["final_info"][key][i] == value, (key, i)
        assert not (env.shift_seeds == seeds).any()  # each step's shifts are new draws
        obs = next_obs

    # Same seed, same scenarios and results.
    again = bandit()
    obs, _ = again.reset(seed=11)
    for plan, (first_obs, first_reward) in zip(plans, history, strict=True):
        np.testing.assert_array_equal(obs, first_obs)
        obs, reward, *_ = again.step(plan)
        np.testing.assert_array_equal(reward, first_reward)


def test_agent_kinds_and_their_settings():
    assert set(KINDS) == {"direct", "residual", "plan", "plan+residual"}
    plan, correction = PlanSpace((0.3, 2.0), 0.15), Correction(0.2)
    spec = AgentSpec("plan+residual", correction, plan)
    assert AgentSpec.from_config(spec.to_config()) == spec
    assert spec.to_config() == {"agent": "plan+residual",
                                "correction": {"scale": 0.2, "throttle_share": THROTTLE_SHARE},
                                "plan": {"tempo_range": [0.3, 2.0], "release_max": 0.15}}
    assert AgentSpec("direct").wrapper() is None
    for kind, width, obs_size in (("residual", 3, 21), ("plan", 2, 23), ("plan+residual", 5, 23)):
        settings = {"correction": correction if KINDS[kind].correction else None,
                    "plan": plan if KINDS[kind].plan else None}
        env = AgentSpec(kind, **settings).wrapper()(DDCTShiftVectorEnv(num_envs=1))
        assert env.single_action_space.shape == (width,) and env.single_observation_space.shape == (obs_size,)
    for bad in (("residual", None, None), ("plan", correction, plan), ("direct", None, plan), ("mixed", None, None)):
        with pytest.raises(ValueError):
            AgentSpec(*bad)


def test_configs_are_read_into_the_kinds():
    from agents.folder import AgentFormatError
    from agents.sb3_loading import normalized_config

    base = {"algo": "ppo", "env_kwargs": {}}
    cases = [({}, "direct", None, None), ({"agent": "direct"}, "direct", None, None),
             ({"agent": "residual", "correction": {"scale": 0.2, "throttle_share": 0.5}}, "residual", 0.2, None),
             ({"agent": "plan", "plan": {"tempo_range": [0.3, 2.0], "release_max": 0.15}}, "plan", None, [0.3, 2.0])]
    for keys, kind, scale, tempo in cases:
        config = normalized_config({**base, **keys})
        assert config["agent"] == kind
        assert (config["correction"] or {}).get("scale") == scale
        assert (config["plan"] or {}).get("tempo_range") == tempo
        assert normalized_config(config) == config  # the kinds' layout reads as itself
    for keys, message in (({"agent": "plan", "plan": None}, "needs its plan"),
                          ({"agent": "direct", "correction": {"scale": 0.3}}, "has no correction"),
                          ({"agent": "scratch"}, "unknown agent kind"),
                          ({"agent": "flying"}, "unknown agent kind")):
        with pytest.raises(AgentFormatError, match=message):
            normalized_config({**base, **keys}, "my/config.json")
