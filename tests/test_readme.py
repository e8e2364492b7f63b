"""The README's Python blocks run as written: the quick start prints what its comment says, the
vector-env loop runs, and the training script, with a few steps, trains PPO with the
hyperparameters of ``agents/hyperparams/ppo.yml`` on the registered task."""

from __future__ import annotations

import ast
import contextlib
import io
import re
from pathlib import Path

import yaml

from agents.config import parse_policy_kwargs

ROOT = Path(__file__).resolve().parents[1]
BLOCKS = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
LEARN_STEPS = 4096  # one rollout of 64 sub-envs: the script's loop, not its result


def run_block(code: str, namespace: dict) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "README.md", "exec"), namespace)
    return out.getvalue()


def test_the_readme_has_the_quick_start_the_vector_loop_and_the_training_script():
    assert len(BLOCKS) == 3 and "model.learn(2_000_000)" in BLOCKS[2]


def test_quick_start_prints_its_comment_and_the_vector_loop_runs():
    namespace: dict = {}
    printed = run_block(BLOCKS[0], namespace)
    expected = re.search(r"^# (True .*)$", BLOCKS[0], flags=re.M).group(1)
    assert printed.strip() == expected
    run_block(BLOCKS[1], namespace)
    assert namespace["venv"].num_envs == 1024 and namespace["starts"].shape == (1024,)


def test_training_script_uses_the_shipped_ppo_hyperparameters():
    namespace: dict = {}
    printed = run_block(BLOCKS[2].replace("model.learn(2_000_000)", f"model.learn({LEARN_STEPS})"), namespace)
    assert re.fullmatch(r"\d+\.\d% of the robust shifts completed\n", printed)
    model = namespace["model"]
    hp = yaml.safe_load((ROOT / "agents" / "hyperparams" / "ppo.yml").read_text())["DDCTShift-v0"]
    assert "env_kwargs" not in hp  # the registered task, as the script meets it
    assert model.num_timesteps >= LEARN_STEPS and model.env.num_envs == hp["n_envs"]
    for key in ("n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "ent_coef"):
        assert getattr(model, key) == hp[key], key
    assert model.learning_rate == hp["learning_rate"] and model.clip_range(1.0) == hp["clip_range"]
    policy = parse_policy_kwargs(hp["policy_kwargs"], "ppo.yml")
    assert model.policy.net_arch == policy["net_arch"]
    assert abs(float(model.policy.log_std.detach().mean()) - policy["log_std_init"]) < 0.05  # one update away
    normalize = ast.literal_eval(hp["normalize"])
    assert model.env.norm_obs == normalize["norm_obs"] and model.env.norm_reward == normalize["norm_reward"]
