"""The shipped agents load and evaluate on the paper suite."""

from pathlib import Path

import numpy as np
import pytest

from agents.loading import load_agent
from ddct_gym import suites
from ddct_gym.rollout import rollout

PRETRAINED = sorted(p.parent for p in (Path(__file__).parents[1] / "agents" / "pretrained").glob("*/config.json"))


@pytest.mark.parametrize("folder", PRETRAINED, ids=[p.name for p in PRETRAINED])
def test_shipped_agent_evaluates_on_the_paper_suite(folder):
    policy, wrap, config = load_agent(folder)
    assert (folder / "README.md").exists() and "python train.py" in config["command"]
    result = rollout(policy, suites.load("paper"), wrap=wrap)
    assert result.metrics["success"].all()
    assert np.all(result.metrics["peak_jerk"] < 10.0)


def test_an_agent_ships():
    assert PRETRAINED, "agents/pretrained/ holds no agent"
