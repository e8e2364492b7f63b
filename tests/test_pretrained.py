"""The shipped agents load and evaluate on the paper suite."""

import json
from pathlib import Path

import numpy as np
import pytest

from agents.loading import load_agent
from agents.sb3_loading import acting_env_kwargs
from ddct_gym import suites
from ddct_gym.rollout import rollout

SHIPPED = sorted(p.parent for p in (Path(__file__).parents[1] / "agents" / "pretrained").glob("*/config.json"))


def _launch_agent(folder: Path) -> bool:
    return json.loads((folder / "config.json").read_text()).get("env_id") == "DDCTLaunch-v0"


PRETRAINED = [p for p in SHIPPED if not _launch_agent(p)]  # the shift agents
LAUNCH_AGENTS = [p for p in SHIPPED if _launch_agent(p)]


@pytest.mark.parametrize("folder", PRETRAINED, ids=[p.name for p in PRETRAINED])
def test_shipped_agent_evaluates_on_the_paper_suite(folder):
    policy, wrap, config = load_agent(folder)
    trained = config["experts"].values() if config["agent"] == "gated" else [config]
    assert (folder / "README.md").exists() and all("python train.py" in c["command"] for c in trained)
    result = rollout(policy, suites.load("paper"), acting_env_kwargs(config), wrap=wrap)
    assert result.metrics["success"].all()
    assert np.all(result.metrics["peak_jerk"] < 10.0)


@pytest.fixture(scope="module")
def standard_front():
    from baselines import controller_front

    return controller_front(suites.load("standard"))


@pytest.mark.parametrize("folder", PRETRAINED, ids=[p.name for p in PRETRAINED])
def test_shipped_agent_does_less_friction_work_than_the_controllers_front_on_standard(folder, standard_front):
    """On nominal cars every shipped agent completes each shift and is below the controller's
    time_scale front at its own mean peak jerk (the controller's default setting is on the
    front, not below it)."""
    from ddct_gym.metrics import front_work

    policy, wrap, config = load_agent(folder)
    m = rollout(policy, suites.load("standard"), acting_env_kwargs(config), wrap=wrap).metrics
    assert m["success"].all()
    assert m["friction_work"].mean() < front_work(m["peak_jerk"].mean(), *standard_front)


def test_a_from_scratch_agent_ships():
    """At least one shipped agent learned from random weights on the env's own shift mode."""
    kinds = {p.name: load_agent(p)[2] for p in PRETRAINED}
    scratch = [name for name, config in kinds.items() if config.get("agent") == "direct"]
    assert scratch and all(kinds[n]["env_kwargs"]["action_mode"] == "shift" for n in scratch)


def test_an_agent_ships():
    assert PRETRAINED, "agents/pretrained/ holds no agent"


def test_a_launch_agent_ships():
    assert LAUNCH_AGENTS, "agents/pretrained/ holds no DDCTLaunch-v0 agent"


@pytest.mark.parametrize("folder", LAUNCH_AGENTS, ids=[p.name for p in LAUNCH_AGENTS])
def test_shipped_launch_agent_completes_the_launch_suite(folder):
    from agents.policies import launch_agent
    from ddct_gym.launch_rollout import launch_rollout

    policy, env_kwargs = launch_agent(str(folder))
    config = json.loads((folder / "config.json").read_text())
    assert (folder / "README.md").exists() and "python train.py" in config["command"]
    assert launch_rollout(policy, suites.load("launch"), env_kwargs).metrics["success"].all()


def test_the_nominal_launch_agent_completes_the_launch_suite_below_the_launch_front():
    """``ppo_launch``: every launch of the ``launch`` suite succeeds within 10 m/s^3 (the model
    card's floor is 95 %: all 14), with at least 10 % less friction work than the launch
    controller's time_scale front at its own mean peak jerk."""
    from agents.policies import launch_agent
    from baselines.launch_controller import LAUNCH_TIME_SCALES, LaunchController
    from ddct_gym.launch_rollout import launch_rollout, summarize_launches
    from ddct_gym.metrics import front_work

    policy, env_kwargs = launch_agent(str(Path(__file__).parents[1] / "agents" / "pretrained" / "ppo_launch"))
    scenarios = suites.load("launch")
    m = launch_rollout(policy, scenarios, env_kwargs).metrics
    assert m["success"].all()
    assert m["comfort"].mean() >= 0.95 and m["peak_jerk"].max() <= 10.0
    front = [summarize_launches(launch_rollout(LaunchController(time_scale=x), scenarios)) for x in LAUNCH_TIME_SCALES]
    at = front_work(m["peak_jerk"].mean(), np.array([r["peak_jerk_mean"] for r in front]),
                    np.array([r["friction_work_mean"] for r in front]))
    assert m["friction_work"].mean() <= 0.9 * at


def test_the_memory_launch_agent_launches_randomized_cars_from_warm_clutches():
    """``ppo_launch_memory`` (four stacked observations) on the default held-out draw of
    randomized cars from 30-150 C: at least 95 % succeed (its model card: 95 %), with less friction
    work than the launch controller's default setting on the same launches; ``ppo_launch``
    completes fewer of them."""
    from agents.policies import launch_agent, launch_policy
    from ddct_gym.launch_rollout import launch_rollout

    scenarios = suites.holdout("launch_randomized")
    root = Path(__file__).parents[1] / "agents" / "pretrained"
    memory, nominal = (launch_rollout(policy, scenarios, env_kwargs).metrics
                       for policy, env_kwargs in (launch_agent(str(root / name)) for name in ("ppo_launch_memory",
                                                                                             "ppo_launch")))
    controller = launch_rollout(launch_policy("launch"), scenarios).metrics
    assert memory["success"].mean() >= 0.95 > nominal["success"].mean()
    assert memory["friction_work"].mean() < controller["friction_work"].mean()


def test_shipped_plan_agent_keeps_its_observation_layout_and_its_plans():
    """ppo_plan decides from [the env's 18 entries, the controller's first action (3), zeros for
    its 2 plan actions] at a shift's first step; its plans for the paper suite's two shifts are
    pinned (its deterministic action, to float32 round-off)."""
    from baselines import PaperController
    from ddct_gym.env import DDCTShiftVectorEnv

    folder = Path(__file__).parents[1] / "agents" / "pretrained" / "ppo_plan"
    policy, wrap, config = load_agent(folder)
    assert config["agent"] == "plan" and config["plan"] == {"tempo_range": [0.3, 2.0], "release_max": 0.15}
    scenarios = suites.load("paper")
    env = wrap(DDCTShiftVectorEnv(num_envs=len(scenarios)))
    options = {"scenarios": [{k: v for k, v in s.items() if k != "seed"} for s in scenarios]}
    obs, _ = env.reset(seed=[s["seed"] for s in scenarios], options=options)
    assert obs.shape == (2, 23) and (obs[:, 21:] == 0).all()
    np.testing.assert_array_equal(obs[:, 18:21], PaperController().predict(obs[:, :18])[0])
    plan, _ = policy.predict(obs)
    # to float32 round-off: BLAS kernels differ between machines in the last bits of a product
    np.testing.assert_allclose(plan, np.array([[0.4223004877567291, -0.372414767742157],
                                               [0.990148663520813, -0.6564626693725586]]), rtol=0, atol=1e-6)


@pytest.mark.slow
def test_gated_agent_keeps_more_wide_shifts_within_the_bound_than_any_controller_setting():
    """On ``robust_wide`` the shipped gated agent completes more shifts within 10 m/s^3 than the
    paper controller at any ``time_scale`` of its sweep (failed shifts never count)."""
    from baselines import FRONT_TIME_SCALES, PaperController

    scenarios = suites.load("robust_wide")
    policy, wrap, config = load_agent(Path(__file__).parents[1] / "agents" / "pretrained" / "ppo_gated")
    gated = rollout(policy, scenarios, acting_env_kwargs(config), wrap=wrap).metrics["comfort"].sum()
    sweep = {x: rollout(PaperController(time_scale=x), scenarios).metrics["comfort"].sum() for x in FRONT_TIME_SCALES}
    assert gated > max(sweep.values()), (gated, sweep)


def test_realistic_agent_completes_the_realistic_suite_and_is_behind_the_controller_in_no_group():
    """On shifts as cars meet them the shipped realistic agent completes every shift, and in
    every kind of shift and pedal band keeps at least the controller's share (time_scale 1.0)
    within 10 m/s^3."""
    from baselines import PaperController
    from ddct_gym.rollout import summarize_groups

    scenarios = suites.load("realistic")
    policy, wrap, config = load_agent(Path(__file__).parents[1] / "agents" / "pretrained" / "ppo_realistic")
    agent = rollout(policy, scenarios, acting_env_kwargs(config), wrap=wrap)
    controller = summarize_groups(rollout(PaperController(), scenarios))
    assert agent.metrics["success"].all()
    behind = {g: (s["comfort_share"], controller[g]["comfort_share"]) for g, s in summarize_groups(agent).items()
              if s["comfort_share"] < controller[g]["comfort_share"]}
    assert not behind, behind
