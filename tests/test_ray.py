"""Ray Tune sweeps of train.py and RLlib PPO on the native vector env (agents/integrations/ray_tune.py,
agents/integrations/rllib.py, sweep.py), on a local Ray instance of 2 CPUs that the tests start.

The tests that need Ray skip when it is not installed (``pip install -e '.[ray]'``); the ones that
check that the rest of the project does without it run everywhere.
"""

from __future__ import annotations

import ast
import importlib.util
import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import ddct_gym  # noqa: F401
from agents.integrations.rllib import NextStepAutoreset, make_env

pytestmark = pytest.mark.slow  # Ray Tune and RLlib start a cluster
ROOT = Path(__file__).resolve().parents[1]
HAVE_RAY = importlib.util.find_spec("ray") is not None
needs_ray = pytest.mark.skipif(not HAVE_RAY, reason="ray is not installed (pip install -e '.[ray]')")
NO_RAY_PACKAGES = ("ddct_gym", "baselines")


def _imports_ray(path: Path) -> bool:
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import) and any(a.name.split(".")[0] == "ray" for a in node.names):
            return True
        if isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").split(".")[0] == "ray":
            return True
    return False


def test_the_env_baselines_and_train_py_never_import_ray():
    files = [ROOT / "train.py", *(p for pkg in NO_RAY_PACKAGES for p in (ROOT / pkg).rglob("*.py"))]
    assert [str(p.relative_to(ROOT)) for p in files if _imports_ray(p)] == []
    modules = ["train", "evaluate", "agents.integrations.rllib", "agents.integrations.ray_tune"]
    for pkg in NO_RAY_PACKAGES:
        modules += [pkg, *(m.name for m in pkgutil.walk_packages([str(ROOT / pkg)], prefix=pkg + "."))]
    code = ("import sys; sys.modules['ray'] = None\n"
            f"import importlib\nfor m in {modules!r}: importlib.import_module(m)\n"
            "import gymnasium; gymnasium.make_vec('DDCTShift-v0', num_envs=2).reset(seed=0)\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr


def test_next_step_autoreset_returns_the_last_observation_then_the_next_episodes_first():
    """What RLlib's env runner reads: an ended sub-env's row is its final observation; the step
    after is the first observation of a new episode (reward 0, not done) and ignores its action."""
    raw = gym.make_vec("DDCTShift-v0", num_envs=4, action_mode="shift")
    env = make_env({"num_envs": 4, "action_mode": "shift"})
    assert isinstance(env, NextStepAutoreset)
    assert env.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    obs, _ = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    again, _ = make_env({"num_envs": 4, "action_mode": "shift"}).reset(seed=3)
    np.testing.assert_array_equal(obs, again)
    seeds_differ = make_env({"num_envs": 4, "action_mode": "shift"}).reset(seed=4)[0]
    assert not np.array_equal(obs[1], seeds_differ[0])  # runner seed + 1 is not a shifted copy
    rng = np.random.default_rng(0)
    pending = np.zeros(4, dtype=bool)
    ends = 0
    for _ in range(600):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, (4, 3)).astype(np.float32))
        assert env.observation_space.contains(obs)
        assert not (terminated | truncated)[pending].any() and (reward[pending] == 0).all()
        ended = terminated | truncated
        if ended.any():
            ends += int(ended.sum())
            assert info["_success"].tolist() == ended.tolist() and set(info) >= {"peak_jerk", "friction_work"}
        else:
            assert info == {}
        pending = ended
    assert ends >= 4
    raw.close()


@pytest.fixture(scope="module")
def ray_local():
    ray = pytest.importorskip("ray", reason="ray is not installed (pip install -e '.[ray]')")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@needs_ray
def test_search_space_entries_are_checked():
    from agents.integrations import ray_tune

    space = ray_tune.parse_space(["seed=1,2", "hp.learning_rate=loguniform(1e-5,1e-3)", "randomize=true,false"])
    assert space["train"]["seed"] == {"grid_search": [1, 2]}
    assert ray_tune.trial_argv(["--preset", "scratch"], {"seed": 2, "randomize": False}) == [
        "--preset", "scratch", "--seed", "2", "--no-randomize"]
    for bad, why in [("seed", "NAME=VALUES"), ("sed=1,2", "not a train.py flag"), ("out=x", "not a train.py flag"),
                     ("hp.lr=loguniform(0,1)", "0 < lo < hi")]:
        with pytest.raises(ValueError, match=why):
            ray_tune.parse_space([bad])
    with pytest.raises(ValueError, match="learning_rat"):
        ray_tune.check_hyperparams(["--preset", "scratch"], ray_tune.parse_space(["hp.learning_rat=1e-4"]))


@needs_ray
def test_a_two_trial_sweep_writes_its_table_and_best_agent_which_evaluates(ray_local, tmp_path):
    import evaluate
    from agents.integrations import ray_tune

    out = tmp_path / "sweep"
    space = ray_tune.parse_space(["seed=1,2"])
    flags = ["--preset", "scratch", "--total-timesteps", "2048", "--n-envs", "8", "--checkpoint-freq", "0",
             "--shifts", "1-2"]  # a validation of 4 scenarios
    metric = "validation/below_front"
    results = ray_tune.run_sweep(out, flags, space, metric=metric)
    assert len(results) == 2 and not [r.error for r in results if r.error]
    csv_path, md_path = ray_tune.write_table(results, out, space, metric)
    rows = ray_tune.trial_rows(results, space, metric)
    assert sorted(r["seed"] for r in rows) == [1, 2] and rows[0][metric] >= rows[1][metric]
    assert all(isinstance(r["validation/success_rate"], float) for r in rows)
    assert csv_path.read_text().count("\n") == 3 and "validation/below_front" in md_path.read_text()
    best = ray_tune.copy_best(results, out / "best", metric)
    config = json.loads((best / "config.json").read_text())
    assert config["seed"] == rows[0]["seed"] and config["validation"]["below_front"] == rows[0][metric]
    evaluate.main(["--policy", str(best), "--suite", "paper", "--out", str(tmp_path / "eval")])
    assert "| best | paper |" in (tmp_path / "eval" / "report.md").read_text()


@needs_ray
def test_rllib_ppo_on_the_native_vector_env_and_its_checkpoint_evaluates(ray_local, tmp_path, capsys):
    import evaluate
    from agents.integrations import rllib

    ckpt = tmp_path / "rllib"
    args = rllib.Args(out=str(ckpt), total_timesteps=1024, num_env_runners=1, num_envs_per_env_runner=8,
                      rollout_fragment_length=64, minibatch_size=256, num_epochs=1, hiddens="32,32")
    row = rllib.train(args)
    assert row["env_steps"] >= 1024 and row["iteration"] == 2
    meta = json.loads((ckpt / rllib.META_FILE).read_text())
    assert meta["env_config"]["action_mode"] == "shift"
    assert (ckpt / "rllib_checkpoint.json").exists() and (ckpt / "progress.csv").exists()

    policy, wrap, env_kwargs = evaluate.make_policy(f"rllib:{ckpt}")
    assert wrap is None and env_kwargs == {"action_mode": "shift"}
    obs, _ = gym.make_vec("DDCTShift-v0", num_envs=5, action_mode="shift").reset(seed=0)
    action, _ = policy.predict(obs)
    assert action.shape == (5, 3) and np.all(np.abs(action) <= 1)
    # The pickle-free copy of the weights acts as RLlib's own checkpoint of the module does.
    from ray.rllib.core.rl_module.rl_module import RLModule

    from agents.integrations.rllib import RLlibPolicy

    module = RLModule.from_checkpoint(ckpt / "learner_group" / "learner" / "rl_module" / rllib.MODULE_ID)
    np.testing.assert_allclose(RLlibPolicy(module, {}).predict(obs)[0], action, atol=1e-6)
    (ckpt / rllib.META_FILE).unlink()
    with pytest.raises(ValueError, match="--trust-pickles"):
        evaluate.make_policy(f"rllib:{ckpt}")
    (ckpt / rllib.META_FILE).write_text(json.dumps(meta))

    evaluate.main(["--policy", f"rllib:{ckpt}", "--suite", "paper", "--out", str(tmp_path / "eval")])
    assert f"| rllib:{ckpt} | paper |" in (tmp_path / "eval" / "report.md").read_text()
