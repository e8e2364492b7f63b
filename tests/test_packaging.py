"""The wheel ships what the package needs: built from a copy of the sources, installed into a
fresh venv outside the checkout, it makes the env, loads a shipped suite, a hyperparameter
file and the shipped agent from the installed package, evaluates the agent on ``paper``, and
trains a Ray Tune trial's run through the library (``agents.integrations.ray_tune``).

The fresh venv sees the project venv's site-packages (torch, gymnasium, SB3, ...) through a
plain path entry, after its own; the checkout is never on its path, which the test checks.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from agents.loading import load_agent
from ddct_gym import suites
from ddct_gym.rollout import rollout, summarize

pytestmark = pytest.mark.slow  # a wheel built and installed in a fresh venv

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "README.md", "ddct_gym", "baselines", "agents")

CHECK = """
import json, sys
from importlib.resources import files
from pathlib import Path

import gymnasium as gym
import yaml

import agents, baselines, ddct_gym
from agents.loading import load_agent
from ddct_gym import suites
from ddct_gym.rollout import rollout, summarize

venv = Path(sys.argv[1]).resolve()
modules = {m.__name__: str(Path(m.__file__).resolve()) for m in (ddct_gym, baselines, agents)}
env = gym.make("DDCTShift-v0")
obs, _ = env.reset(seed=0)
paper = suites.load("paper")
hyperparams = files("agents") / "hyperparams" / "ppo_plan.yml"
preset = yaml.safe_load(hyperparams.read_text())["DDCTShift-v0"]
folder = Path(str(files("agents") / "pretrained" / "ppo_plan"))
policy, wrap, config = load_agent(folder)
summary = summarize(rollout(policy, paper, wrap=wrap))
# a Ray Tune trial's run, through the library alone: the flags parsed as a trial parses them, then train
import dataclasses
from agents.config import RunConfig
from agents.integrations import ray_tune
from agents.training import train
args = ray_tune.parse_trial_flags(["--preset", "plain", "--total-timesteps", "64", "--n-envs", "2", "--eval-freq", "0",
                                   "--checkpoint-freq", "0"])
cfg = RunConfig.build(dataclasses.replace(args, out=str(Path(sys.argv[2]) / "trial")))
run = train(cfg)
print(json.dumps({"trial": {"finished": run["finished"], "hyperparams_file": cfg.hyperparams_file},
                  "modules": modules, "inside": all(Path(f).is_relative_to(venv) for f in modules.values()),
                  "obs": list(obs.shape), "paper": len(paper), "preset_plan": preset["plan"],
                  "agent_folder": str(folder.resolve()), "agent": config["agent"], "summary": summary}))
"""


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(the fresh venv, the JSON the check printed in it)."""
    tmp = tmp_path_factory.mktemp("packaging")
    source = tmp / "source"
    source.mkdir()
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, source / name, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        else:
            shutil.copy2(ROOT / name, source / name)
    wheels = tmp / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
                    "-w", str(wheels), str(source)], check=True, cwd=tmp, capture_output=True, text=True)
    wheel = next(wheels.glob("ddct_gym-*.whl"))
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, cwd=tmp)
    python = venv / "bin" / "python"
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index", "-q",
                    str(wheel)], check=True, cwd=tmp, capture_output=True, text=True)
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, cwd=tmp, capture_output=True, text=True).stdout.strip())
    # A path line, not an addsitedir: the project venv's .pth files (its editable install of the
    # checkout among them) are not run.
    (site / "project_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp)}
    run = subprocess.run([str(python), "-c", CHECK, str(venv), str(tmp)], cwd=tmp, env=env, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    return venv, json.loads(run.stdout.strip().splitlines()[-1])


def test_the_wheel_holds_the_suites_hyperparameters_and_pretrained_agent(installed):
    import zipfile

    venv, _ = installed
    wheel = next((venv.parent / "wheels").glob("ddct_gym-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    for name in ("ddct_gym/suites/paper.json", "ddct_gym/suites/robust.json", "agents/hyperparams/ppo_plan.yml",
                 "agents/hyperparams/ppo_scratch.yml", "agents/pretrained/ppo_plan/config.json",
                 "agents/pretrained/ppo_plan/policy.pth", "agents/pretrained/ppo_plan/normalization.json",
                 "agents/kinds.py", "baselines/paper_controller.py", "ddct_gym/cycle_data/wltc_3b.csv"):
        assert name in names, name
    shipped = {p.relative_to(ROOT).as_posix() for p in (ROOT / "agents" / "hyperparams").glob("*.yml")}
    assert shipped <= names


def test_the_installed_package_runs_the_shipped_agent_outside_the_checkout(installed):
    venv, out = installed
    assert out["inside"], out["modules"]  # imported from the fresh venv, not from the checkout
    assert not any(Path(f).is_relative_to(ROOT) for f in out["modules"].values())
    assert Path(out["agent_folder"]).is_relative_to(venv.resolve())
    assert out["obs"] == [21] and out["paper"] == 2  # the registered task: the shift frame and out["agent"] == "plan"
    assert out["preset_plan"] == {"tempo_range": [0.3, 2.0], "release_max": 0.15}
    policy, wrap, _ = load_agent(ROOT / "agents" / "pretrained" / "ppo_plan")
    assert out["summary"] == summarize(rollout(policy, suites.load("paper"), wrap=wrap))
    assert out["summary"]["success_rate"] == 1.0


def test_a_tune_trials_run_trains_from_the_installed_package(installed):
    venv, out = installed
    assert out["trial"]["finished"]
    assert Path(out["trial"]["hyperparams_file"]).resolve().is_relative_to(venv.resolve())  # the wheel's preset
