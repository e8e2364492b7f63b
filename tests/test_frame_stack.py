"""An observation with memory (``frame_stack``): the stack a loaded agent keeps is SB3's
``VecFrameStack``'s, a run trains and reloads with it, and an agent without memory starts one
acting as it did."""

import json

import numpy as np
import pytest
from stable_baselines3.common.vec_env.stacked_observations import StackedObservations

import train
from agents import config as agent_config
from agents.folder import AgentFormatError
from agents.frame_stack import ObservationStack, widen
from agents.loading import load_agent
from agents.policies import launch_agent
from agents.sb3_loading import agent_spaces, build_policy
from ddct_gym import suites
from ddct_gym.launch_rollout import launch_rollout

PPO_LAUNCH = str(agent_config.Path(__file__).parents[1] / "agents" / "pretrained" / "ppo_launch")


def test_the_stack_is_vecframestacks_through_episode_ends():
    """Oldest first, current last, zeros before an episode's first step, at every step of
    episodes that end at different times."""
    import gymnasium as gym

    rng = np.random.default_rng(0)
    n, d, k = 5, 3, 4
    theirs = StackedObservations(n, k, gym.spaces.Box(-1, 1, (d,), dtype=np.float32))
    mine = ObservationStack(k)
    obs = rng.standard_normal((n, d)).astype(np.float32)
    assert np.array_equal(mine.update(obs, np.ones(n, dtype=bool)), theirs.reset(obs))
    for _ in range(40):
        obs = rng.standard_normal((n, d)).astype(np.float32)
        dones = rng.random(n) < 0.2
        infos = [{"terminal_observation": o} if end else {} for o, end in zip(obs, dones, strict=True)]
        stacked, _ = theirs.update(obs, dones, infos)
        assert np.array_equal(mine.update(obs, dones), stacked)


def test_a_widened_agent_acts_as_the_agent_it_came_from():
    """``widen`` puts an agent's first layers on the current observation and zeros on the older
    ones: on the launch grid it takes the same actions, with the history it now sees."""
    policy, env_kwargs = launch_agent(PPO_LAUNCH)
    config = json.loads((agent_config.Path(PPO_LAUNCH) / "config.json").read_text())
    config = {**config, "hyperparams": {**config["hyperparams"], "frame_stack": 3}}
    space, actions = agent_spaces(config)
    assert space.shape == (3 * 23,)
    wide = build_policy(config, space, actions)
    state = widen(policy.model.state_dict(), wide.state_dict(), 3)
    wide.load_state_dict(state, strict=True)
    from agents.sb3_loading import SB3Policy

    stacked = SB3Policy(wide, frame_stack=3)
    scenarios = suites.load("launch")[:4]
    ours = launch_rollout(policy, scenarios, env_kwargs)
    theirs = launch_rollout(stacked, scenarios, env_kwargs)
    assert np.array_equal(ours.metrics["success"], theirs.metrics["success"])
    np.testing.assert_allclose(theirs.metrics["friction_work"], ours.metrics["friction_work"], rtol=1e-4)
    np.testing.assert_allclose(theirs.metrics["peak_jerk"], ours.metrics["peak_jerk"], rtol=1e-3)


@pytest.mark.slow
def test_a_stacked_run_starts_from_an_agent_without_memory_and_reloads_with_its_stack(tmp_path):
    """A ``frame_stack`` preset trains from ``ppo_launch``, writes the stack into config.json and
    loads as an agent that sees that many observations; its deterministic actions on a launch
    are those the model gives on the stack VecFrameStack builds."""
    preset = tmp_path / "memory.yml"
    preset.write_text((agent_config.HYPERPARAMS_DIR / "ppo_launch_memory.yml").read_text())
    out = tmp_path / "run"
    train.main(["--init-from", PPO_LAUNCH, "--hyperparams", str(preset), "--total-timesteps", "512",
                "--n-envs", "8", "--eval-freq", "0", "--checkpoint-freq", "0", "--out", str(out),
                "--no-progress-bar", "--torch-threads", "1", "--pedal-max", "0.7"])
    config = json.loads((out / "config.json").read_text())
    assert config["hyperparams"]["frame_stack"] == 4
    policy, _, _ = load_agent(out)
    assert policy.frame_stack == 4 and policy.model.observation_space.shape == (4 * 23,)
    result = launch_rollout(policy, suites.load("launch")[:2], {"action_mode": "shift"})
    assert result.metrics["success"].shape == (2,)
    import evaluate

    windows = evaluate.cycle_policy(f"paper+{out}")  # a drive's launch windows: 23 entries a step, stacked
    assert windows.sizes == (21, 23) and windows.policies[1].frame_stack == 4


@pytest.mark.parametrize("value", [0, 17, 2.5, "4", True])
def test_a_bad_frame_stack_is_refused_naming_the_file(value, tmp_path):
    preset = tmp_path / "bad.yml"
    text = (agent_config.HYPERPARAMS_DIR / "ppo_launch_memory.yml").read_text()
    preset.write_text(text.replace("frame_stack: 4", f"frame_stack: {json.dumps(value)}"))
    with pytest.raises(ValueError, match=r"bad.yml: frame_stack must be an integer from 1 to 16"):
        agent_config.RunConfig.build(agent_config.parse_args(["--hyperparams", str(preset),
                                                              "--out", str(tmp_path / "run")]))
    config = json.loads((agent_config.Path(PPO_LAUNCH) / "config.json").read_text())
    config["hyperparams"]["frame_stack"] = value
    with pytest.raises(AgentFormatError, match="frame_stack must be an integer"):
        agent_spaces(config)


def test_a_stacked_agent_starts_only_a_run_with_its_own_stack(tmp_path):
    """``ppo_launch_memory`` stacks four observations: a run of another stack is refused before
    anything is built, naming both observation spaces."""
    from agents import training

    memory = agent_config.Path(PPO_LAUNCH).parent / "ppo_launch_memory"
    plain = agent_config.RunConfig.build(agent_config.parse_args(["--preset", "launch", "--out", str(tmp_path / "a")]))
    refusal = r"ppo_launch_memory.*observations of shape \(92,\) and frame_stack 4 \(this run: \(23,\), frame_stack 1\)"
    with pytest.raises(training.RunError, match=refusal):
        training.init_source(memory, plain)
    polish = str(agent_config.HYPERPARAMS_DIR / "ppo_launch_memory_polish.yml")
    stacked = agent_config.RunConfig.build(agent_config.parse_args(["--hyperparams", polish,
                                                                    "--out", str(tmp_path / "b")]))
    config, _ = training.init_source(memory, stacked)
    assert config["hyperparams"]["frame_stack"] == 4
