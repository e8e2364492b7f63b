"""The pedal-gated agent: which expert acts, its folder, and what it refuses."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.folder import AgentFormatError
from agents.gated import FIRST_GEAR_RATIO, PEDAL, RATIO_NEW, RATIO_OLD, GatedPolicy, write_gated
from agents.loading import load_agent
from agents.policies import make_policy
from agents.sb3_loading import acting_env_kwargs
from ddct_gym import observation as ob
from ddct_gym.env import DDCTShiftVectorEnv
from ddct_gym.params import DDCTParams

PRETRAINED = Path(__file__).parents[1] / "agents" / "pretrained"
SCRATCH, PLAN = PRETRAINED / "ppo_scratch", PRETRAINED / "ppo_plan"


class Constant:
    def __init__(self, value: float) -> None:
        self.value = value

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.full((len(obs), 3), self.value, dtype=np.float32), state


def test_the_power_off_expert_acts_below_the_threshold_and_the_power_on_one_from_it():
    obs = np.zeros((4, ob.SHIFT_SIZE), dtype=np.float32)
    obs[:, PEDAL] = [0.0, 0.05, 0.1, 0.9]
    action, _ = GatedPolicy(Constant(-0.5), Constant(0.5), pedal_below=0.1).predict(obs)
    np.testing.assert_array_equal(action[:, 0], [-0.5, -0.5, 0.5, 0.5])
    gate = GatedPolicy(Constant(-0.5), Constant(0.5), pedal_below=0.1)
    np.testing.assert_array_equal(gate.predict(obs[:2])[0][:, 0], [-0.5, -0.5])  # one expert for the batch
    np.testing.assert_array_equal(gate.predict(obs[2:])[0][:, 0], [0.5, 0.5])


def test_the_first_gear_expert_takes_power_off_downshifts_into_first_gear_only():
    obs = np.zeros((5, ob.SHIFT_SIZE), dtype=np.float32)
    obs[:, PEDAL] = [0.0, 0.0, 0.0, 0.6, 0.05]
    ratios = [FIRST_GEAR_RATIO, DDCTParams().ratio(2), FIRST_GEAR_RATIO * 1.02, FIRST_GEAR_RATIO, FIRST_GEAR_RATIO]
    obs[:, RATIO_NEW] = np.array(ratios) / ob.SHIFT_SCALE[RATIO_NEW]
    gate = GatedPolicy(Constant(-0.5), Constant(0.5), 0.1, power_off_first=Constant(0.75))
    # Into first at pedal 0 and 0.05; into second; 2 % off first gear's ratio; into first at pedal 0.6.
    np.testing.assert_array_equal(gate.predict(obs)[0][:, 2], [0.75, -0.5, -0.5, 0.5, 0.75])
    np.testing.assert_array_equal(gate.predict(obs[[0, 4]])[0][:, 0], [0.75, 0.75])  # one expert for the batch
    two = GatedPolicy(Constant(-0.5), Constant(0.5), 0.1)  # without it, the power-off expert drives them
    np.testing.assert_array_equal(two.predict(obs)[0][:, 1], [-0.5, -0.5, -0.5, 0.5, -0.5])


def test_the_power_on_downshift_expert_takes_downshifts_from_its_pedal_on():
    obs = np.zeros((5, ob.SHIFT_SIZE), dtype=np.float32)
    obs[:, PEDAL] = [0.0, 0.3, 0.4, 0.9, 0.9]
    p = DDCTParams()
    old_new = [(2, 1), (3, 2), (4, 3), (5, 4), (4, 5)]  # four downshifts, then an upshift at pedal 0.9
    obs[:, RATIO_OLD] = np.array([p.ratio(o) for o, _ in old_new]) / ob.SHIFT_SCALE[RATIO_OLD]
    obs[:, RATIO_NEW] = np.array([p.ratio(n) for _, n in old_new]) / ob.SHIFT_SCALE[RATIO_NEW]
    gate = GatedPolicy(Constant(-0.5), Constant(0.5), 0.1, power_off_first=Constant(0.75),
                       power_on_down=Constant(0.25), down_pedal_min=0.4)
    # power-off into first; a downshift below the expert's pedal; two at and above it; an upshift
    np.testing.assert_array_equal(gate.predict(obs)[0][:, 0], [0.75, 0.5, 0.25, 0.25, 0.5])
    np.testing.assert_array_equal(gate.predict(obs[2:4])[0][:, 0], [0.25, 0.25])  # one expert for the batch


@pytest.fixture()
def other_scratch(tmp_path):
    """A copy of ppo_scratch whose action means are shifted, so that the two experts differ."""
    folder = tmp_path / "other"
    shutil.copytree(SCRATCH, folder)
    state = torch.load(folder / "policy.pth", weights_only=True)
    state["action_net.bias"] = state["action_net.bias"] + 0.3
    torch.save(state, folder / "policy.pth")
    return folder


def test_a_gated_folder_loads_and_acts_as_its_experts(tmp_path, other_scratch):
    gated = write_gated(tmp_path / "gated", SCRATCH, other_scratch, pedal_below=0.1)
    policy, wrap, config = load_agent(gated)
    assert wrap is None and config["agent"] == "gated" and acting_env_kwargs(config) == {"action_mode": "shift"}
    assert make_policy(str(gated))[2] == {"action_mode": "shift"}
    env = DDCTShiftVectorEnv(4, action_mode="shift")
    obs, _ = env.reset(seed=[0, 1, 2, 3], options={"scenarios": [
        {"shift": "2-1", "pedal": 0.0}, {"shift": "3-2", "pedal": 0.05}, {"shift": "4-3", "pedal": 0.6},
        {"shift": "1-2", "pedal": 1.0}]})
    off, on = load_agent(SCRATCH)[0].predict(obs)[0], load_agent(other_scratch)[0].predict(obs)[0]
    assert not np.allclose(off, on)
    np.testing.assert_array_equal(policy.predict(obs)[0], np.concatenate((off[:2], on[2:])))


def test_gated_folders_refuse_what_they_cannot_hold(tmp_path, other_scratch):
    with pytest.raises(AgentFormatError, match="plan"):  # an expert that acts through a wrapper
        write_gated(tmp_path / "a", SCRATCH, PLAN)
    assert not (tmp_path / "a").exists()
    with pytest.raises(ValueError, match="pedal_below"):
        write_gated(tmp_path / "b", SCRATCH, other_scratch, pedal_below=0.0)
    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "keep.txt").write_text("mine")
    with pytest.raises(ValueError, match="not an empty folder"):
        write_gated(taken, SCRATCH, other_scratch)
    assert [p.name for p in taken.iterdir()] == ["keep.txt"]
    gated = write_gated(tmp_path / "gated", SCRATCH, other_scratch)
    shutil.rmtree(gated / "power_on")
    with pytest.raises(AgentFormatError, match="power_on"):
        load_agent(gated)
    (gated / "config.json").write_text(json.dumps({"agent": "gated", "pedal_below": 2}))
    with pytest.raises(AgentFormatError, match="pedal_below"):
        load_agent(gated)


def test_an_expert_with_a_memory_is_refused(tmp_path):
    """An expert is asked only on the steps it is chosen, so a stack of its observations would skip
    steps: an expert with a frame_stack is refused by name."""
    from agents.frame_stack import widen
    from agents.sb3_loading import agent_spaces, build_policy

    folder = tmp_path / "stacked"
    shutil.copytree(SCRATCH, folder)
    config = json.loads((folder / "config.json").read_text())
    config["hyperparams"]["frame_stack"] = 2
    (folder / "config.json").write_text(json.dumps(config))
    space, actions = agent_spaces(config)
    target = build_policy(config, space, actions).state_dict()
    torch.save(widen(torch.load(folder / "policy.pth", weights_only=True), target, 2), folder / "policy.pth")
    assert load_agent(folder)[0].frame_stack == 2
    with pytest.raises(AgentFormatError, match="stacked: a gated agent's experts see one observation a step"):
        write_gated(tmp_path / "gated", SCRATCH, folder)
    assert not (tmp_path / "gated").exists()


def test_a_three_expert_folder_drives_each_shift_with_its_expert(tmp_path, other_scratch):
    third = tmp_path / "third"
    shutil.copytree(SCRATCH, third)
    state = torch.load(third / "policy.pth", weights_only=True)
    state["action_net.bias"] = state["action_net.bias"] - 0.3
    torch.save(state, third / "policy.pth")
    gated = write_gated(tmp_path / "gated", SCRATCH, other_scratch, power_off_first=third)
    policy, _, config = load_agent(gated)
    assert sorted(config["experts"]) == ["power_off", "power_off_first", "power_on"]
    assert config["first_gear_ratio"] == FIRST_GEAR_RATIO
    env = DDCTShiftVectorEnv(4, action_mode="shift")
    obs, _ = env.reset(seed=[0, 1, 2, 3], options={"scenarios": [
        {"shift": "2-1", "pedal": 0.0}, {"shift": "3-2", "pedal": 0.0}, {"shift": "2-1", "pedal": 0.6},
        {"shift": "1-2", "pedal": 0.0}]})
    acts = [load_agent(f)[0].predict(obs)[0] for f in (SCRATCH, other_scratch, third)]
    np.testing.assert_array_equal(policy.predict(obs)[0], np.stack([acts[2][0], acts[0][1], acts[1][2], acts[0][3]]))
    with pytest.raises(ValueError, match="first_gear_ratio"):
        write_gated(tmp_path / "bad", SCRATCH, other_scratch, power_off_first=third, first_gear_ratio=-1.0)
    assert not (tmp_path / "bad").exists()
    shutil.rmtree(gated / "power_off_first")
    with pytest.raises(AgentFormatError, match="power_off_first"):
        load_agent(gated)


def test_a_folder_with_a_power_on_downshift_expert_records_its_pedal_and_refuses_a_bad_one(tmp_path, other_scratch):
    gated = write_gated(tmp_path / "gated", SCRATCH, SCRATCH, power_on_down=other_scratch, down_pedal_min=0.5)
    policy, _, config = load_agent(gated)
    assert sorted(config["experts"]) == ["power_off", "power_on", "power_on_down"] and config["down_pedal_min"] == 0.5
    env = DDCTShiftVectorEnv(3, action_mode="shift")
    obs, _ = env.reset(seed=[0, 1, 2], options={"scenarios": [
        {"shift": "4-3", "pedal": 0.6}, {"shift": "4-3", "pedal": 0.4}, {"shift": "3-4", "pedal": 0.6}]})
    base, down = load_agent(SCRATCH)[0].predict(obs)[0], load_agent(other_scratch)[0].predict(obs)[0]
    np.testing.assert_array_equal(policy.predict(obs)[0], np.stack([down[0], base[1], base[2]]))
    with pytest.raises(ValueError, match="down_pedal_min"):
        write_gated(tmp_path / "bad", SCRATCH, SCRATCH, pedal_below=0.2, power_on_down=other_scratch,
                    down_pedal_min=0.1)
    config = json.loads((gated / "config.json").read_text())
    (gated / "config.json").write_text(json.dumps({**config, "down_pedal_min": 1.5}))
    with pytest.raises(AgentFormatError, match="down_pedal_min"):
        load_agent(gated)


def test_the_first_gear_expert_may_take_downshifts_into_first_up_to_its_own_pedal():
    obs = np.zeros((4, ob.SHIFT_SIZE), dtype=np.float32)
    obs[:, PEDAL] = [0.0, 0.3, 0.5, 0.3]
    p = DDCTParams()
    old_new = [(2, 1), (2, 1), (2, 1), (3, 2)]
    obs[:, RATIO_OLD] = np.array([p.ratio(o) for o, _ in old_new]) / ob.SHIFT_SCALE[RATIO_OLD]
    obs[:, RATIO_NEW] = np.array([p.ratio(n) for _, n in old_new]) / ob.SHIFT_SCALE[RATIO_NEW]
    gate = GatedPolicy(Constant(-0.5), Constant(0.5), 0.1, power_off_first=Constant(0.75),
                       power_on_down=Constant(0.25), down_pedal_min=0.4, first_pedal_below=0.4)
    # into first at pedal 0 and 0.3: the first-gear expert; at 0.5: the downshift expert; 3-2: power-on
    np.testing.assert_array_equal(gate.predict(obs)[0][:, 0], [0.75, 0.75, 0.25, 0.5])


def test_a_first_pedal_beyond_the_downshift_experts_is_refused(tmp_path, other_scratch):
    with pytest.raises(ValueError, match="first_pedal_below"):
        write_gated(tmp_path / "a", SCRATCH, SCRATCH, power_off_first=other_scratch, power_on_down=other_scratch,
                    down_pedal_min=0.4, first_pedal_below=0.5)
    with pytest.raises(ValueError, match="first-gear expert"):
        write_gated(tmp_path / "b", SCRATCH, SCRATCH, first_pedal_below=0.3)
    gated = write_gated(tmp_path / "c", SCRATCH, SCRATCH, power_off_first=other_scratch, first_pedal_below=0.3)
    assert load_agent(gated)[2]["first_pedal_below"] == 0.3
