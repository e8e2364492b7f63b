"""Inputs the tools refuse before any work, with one line naming the file, flag or key: output
folders that would delete an input or mix two runs, files that would load as something else."""

from __future__ import annotations

import fcntl
import json
import os
import re
from pathlib import Path

import pytest
from test_agent_loading_safety import make_agent

import evaluate
import train
from agents import config as agent_config
from agents import training
from agents.folder import RunFolder

ROOT = Path(__file__).resolve().parents[1]


def _error(capsys, call, *args) -> str:
    with pytest.raises(SystemExit) as e:
        call(*args)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    return err


def _stub_policies(monkeypatch) -> None:
    """Policy specs that 'load' without RLlib or weights: the checks of --out are what is tested."""
    monkeypatch.setattr(evaluate, "make_policy", lambda spec, trust_pickles=False: (None, None, {}))


# ------------------------------------------------------------------------------- data loss
def test_overwrite_never_clears_an_rllib_checkpoint_it_evaluates(tmp_path, capsys, monkeypatch):
    _stub_policies(monkeypatch)
    run = tmp_path / "run"
    (run / "ckpt").mkdir(parents=True)
    (run / "ckpt" / "ddct_policy.pth").write_text("weights")
    err = _error(capsys, evaluate.main, ["--policy", f"rllib:{run / 'ckpt'}", "--suite", "paper", "--out", str(run),
                                         "--overwrite"])
    assert err.startswith("evaluate.py: error: --out") and str(run / "ckpt") in err and "an input" in err
    assert (run / "ckpt" / "ddct_policy.pth").read_text() == "weights"


def test_overwrite_never_clears_a_suite_file_it_reads(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    suite = out / "mine.json"
    suite.write_text(json.dumps([{"shift": "1-2", "pedal": 0.3, "seed": 1}]))
    err = _error(capsys, evaluate.main, ["--policy", "ramp", "--suite", str(suite), "--out", str(out), "--overwrite"])
    assert str(suite) in err and suite.exists()


def test_train_overwrite_never_clears_the_init_from_folder(tmp_path, capsys):
    start = tmp_path / "o" / "start"
    make_agent(start)
    err = _error(capsys, agent_config.parse_args, ["--preset", "plain", "--init-from", str(start), "--out",
                                            str(tmp_path / "o"), "--overwrite"])
    assert err.startswith("train.py: error: --out") and str(start) in err and "an input" in err
    assert (start / "policy.pth").exists()


def test_train_overwrite_never_clears_its_hyperparameter_file(tmp_path, capsys):
    hp = tmp_path / "o" / "hp.yml"
    hp.parent.mkdir()
    hp.write_text(agent_config.preset_path("ppo", "plain").read_text())
    err = _error(capsys, agent_config.parse_args, ["--hyperparams", str(hp), "--out",
                                                   str(hp.parent), "--overwrite"])
    assert str(hp) in err and hp.exists()


def test_a_second_evaluation_into_a_locked_out_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "metrics.csv").write_text("the first run's")
    fd = os.open(out, os.O_RDONLY)  # as the first run holds it
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    try:
        err = _error(capsys, evaluate.main, ["--policy", "ramp", "--suite", "paper", "--out", str(out), "--overwrite"])
    finally:
        os.close(fd)
    assert "another run is writing into this folder" in err and str(out) in err
    assert (out / "metrics.csv").read_text() == "the first run's"
    evaluate.main(["--policy", "ramp", "--suite", "paper", "--out", str(out), "--overwrite"])  # free again
    assert (out / "report.md").exists() and "the first run's" not in (out / "metrics.csv").read_text()


@pytest.mark.parametrize("tool", ["evaluate", "train"])
def test_an_out_below_a_file_is_a_one_line_error(tmp_path, capsys, tool):
    afile = tmp_path / "afile"
    afile.write_text("x")
    out = str(afile / "sub")
    if tool == "evaluate":
        err = _error(capsys, evaluate.main, ["--policy", "ramp", "--suite", "paper", "--out", out])
    else:
        err = _error(capsys, agent_config.parse_args, ["--out", out])
    assert f"--out {out} lies below the file {afile}" in err
    assert Path(afile).read_text() == "x"


# ------------------------------------------------------------------------------- RLlib checkpoints
def make_rllib_checkpoint(folder: Path, hiddens: tuple[int, ...] = (8, 8)) -> dict:
    """A checkpoint folder as python -m agents.integrations.rllib writes it (random weights, no training)."""
    import dataclasses

    import torch

    pytest.importorskip("ray.rllib")
    from ray.rllib.algorithms.ppo.torch.default_ppo_torch_rl_module import DefaultPPOTorchRLModule
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    from agents.integrations.rllib import META_FILE, POLICY_WEIGHTS
    from ddct_gym.env import ACTION_SPACE, observation_space

    model_config = {"fcnet_hiddens": list(hiddens), "fcnet_activation": "tanh", "vf_share_layers": False}
    module = DefaultPPOTorchRLModule(observation_space=observation_space("shift"), action_space=ACTION_SPACE,
                                     inference_only=False,
                                     model_config=dataclasses.asdict(DefaultModelConfig(**model_config)))
    folder.mkdir(parents=True, exist_ok=True)
    torch.save(module.state_dict(), folder / POLICY_WEIGHTS)
    meta = {"format": "ddct-rllib-ppo", "env_config": {"action_mode": "shift"}, "model_config": model_config}
    (folder / META_FILE).write_text(json.dumps(meta))
    return meta


def test_an_intact_rllib_checkpoint_loads_and_acts(tmp_path):
    import numpy as np

    from agents.integrations.rllib import load_policy

    make_rllib_checkpoint(tmp_path / "ckpt")
    policy, acting = load_policy(tmp_path / "ckpt")
    assert acting == {"action_mode": "shift"}
    assert policy.predict(np.zeros((2, 21), dtype=np.float32))[0].shape == (2, 3)


def _broken_weights(kind: str, path: Path, sentinel: Path) -> None:
    import torch
    from test_agent_loading_safety import payload  # live: test_agent_loading_safety.py::test_payload_is_live

    state = torch.load(path, weights_only=True)
    if kind == "empty":
        torch.save({}, path)
    elif kind == "missing":
        state.pop("pi.net.mlp.0.bias")
        torch.save(state, path)
    elif kind == "renamed":
        state["pi.net.mlp.0.bias_renamed"] = state.pop("pi.net.mlp.0.bias")
        torch.save(state, path)
    elif kind == "shape":
        state["pi.net.mlp.0.bias"] = torch.zeros(7)
        torch.save(state, path)
    else:
        assert kind == "pickle"
        path.write_bytes(payload(sentinel))


@pytest.mark.parametrize("kind", ["empty", "missing", "renamed", "shape", "pickle"])
def test_broken_rllib_weights_are_an_error_naming_the_file(tmp_path, kind):
    from agents.integrations.rllib import POLICY_WEIGHTS, load_policy

    make_rllib_checkpoint(tmp_path / "ckpt")
    weights = tmp_path / "ckpt" / POLICY_WEIGHTS
    _broken_weights(kind, weights, tmp_path / "sentinel")
    with pytest.raises(ValueError, match=str(weights)) as e:
        load_policy(tmp_path / "ckpt")
    assert "\n" not in str(e.value)
    assert not (tmp_path / "sentinel").exists()


@pytest.mark.parametrize("change, message", [
    (lambda m: m.pop("env_config"), "env_config must be a JSON object"),
    (lambda m: m["model_config"].update(fcnet_width=3), "unknown key(s) ['fcnet_width']"),
    (lambda m: m["model_config"].update(fcnet_hiddens=[3000, 3000, 3000, 3000]), "fcnet_hiddens"),
    (lambda m: m["env_config"].update(action_mode="sideways"), "env_config.action_mode"),
])
def test_broken_rllib_metadata_is_an_error_naming_the_file_and_key(tmp_path, change, message):
    import time

    from agents.integrations.rllib import META_FILE, load_policy

    meta = make_rllib_checkpoint(tmp_path / "ckpt")
    change(meta)
    (tmp_path / "ckpt" / META_FILE).write_text(json.dumps(meta))
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=re.escape(message)) as e:
        load_policy(tmp_path / "ckpt")
    assert str(tmp_path / "ckpt") in str(e.value) and time.perf_counter() - t0 < 5


def test_rllib_metadata_that_is_not_json_names_the_file(tmp_path, capsys):
    from agents.integrations.rllib import META_FILE

    make_rllib_checkpoint(tmp_path / "ckpt")
    (tmp_path / "ckpt" / META_FILE).write_text("{not json")
    err = _error(capsys, evaluate.main, ["--policy", f"rllib:{tmp_path / 'ckpt'}", "--out", str(tmp_path / "o")])
    assert str(tmp_path / "ckpt" / META_FILE) in err and "not a readable JSON file" in err


# ------------------------------------------------------------------------------- normalization.json
@pytest.mark.parametrize("key, value", [("clip_obs", -5), ("clip_obs", 0), ("clip_obs", float("nan")),
                                        ("epsilon", -1), ("epsilon", float("nan")), ("gamma", float("nan")),
                                        ("gamma", 1.5), ("clip_reward", float("inf")), ("clip_obs", "5"),
                                        ("clip_obs", True)])
def test_normalization_settings_are_validated_at_load(tmp_path, key, value):
    from agents.folder import AgentFormatError
    from agents.loading import load_agent

    agent = tmp_path / "agent"
    make_agent(agent, norm_obs=True)
    path = agent / "normalization.json"
    data = json.loads(path.read_text())
    path.write_text(json.dumps({**data, key: value}))
    with pytest.raises(AgentFormatError, match=f"{re.escape(str(path))}: {key} must be a finite number"):
        load_agent(agent)


def test_init_from_validates_the_normalization_file_too(tmp_path, capsys):
    start = tmp_path / "start"
    make_agent(start, norm_obs=True)
    path = start / "normalization.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), "gamma": float("nan")}))
    cfg = agent_config.RunConfig.build(agent_config.parse_args(["--preset", "plain", "--action-mode", "absolute",
                                                                "--out", str(tmp_path / "out")]))
    with pytest.raises(training.RunError, match=re.escape(f"--init-from {start}: {path}: gamma must be a finite")):
        training.init_source(start, cfg)


@pytest.mark.parametrize("flags, differs", [(["--agent", "residual"], "agent kind 'direct' (this run: 'residual')"),
                                            (["--agent", "plan"], "agent kind 'direct' (this run: 'plan')"),
                                            (["--preset", "scratch", "--action-mode", "absolute"],
                                             "action_mode 'shift' (this run: 'absolute')")])
def test_init_from_refuses_an_agent_whose_observations_mean_other_things(tmp_path, capsys, flags, differs):
    shipped = ROOT / "agents" / "pretrained" / "ppo_scratch"
    err = _error(capsys, train.main, [*flags, "--init-from", str(shipped), "--out", str(tmp_path / "o"),
                                      "--total-timesteps", "64", "--no-progress-bar"])
    assert f"--init-from {shipped}" in err and differs in err
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------------------- JSON files
def test_json_nested_too_deep_is_an_error_naming_the_file(tmp_path, capsys):
    deep = "[" * 100_000 + "]" * 100_000
    agent = tmp_path / "agent"
    make_agent(agent)
    (agent / "config.json").write_text(deep)
    err = _error(capsys, evaluate.main, ["--policy", str(agent), "--out", str(tmp_path / "o")])
    assert f"{agent / 'config.json'}: nests too deep" in err
    suite = tmp_path / "deep.json"
    suite.write_text(deep)
    err = _error(capsys, evaluate.main, ["--policy", "ramp", "--suite", str(suite), "--out", str(tmp_path / "o")])
    assert f"{suite}: nests too deep" in err


def test_a_local_file_named_like_a_shipped_suite_is_ambiguous(tmp_path, capsys, monkeypatch):
    from ddct_gym import suites

    monkeypatch.chdir(tmp_path)
    Path("paper").write_text(json.dumps([{"shift": "3-4", "pedal": 0.5, "seed": 3}]))
    err = _error(capsys, evaluate.main, ["--policy", "ramp", "--suite", "paper", "--out", "o"])
    assert "--suite paper is ambiguous" in err and "./paper" in err
    assert suites.load("./paper") == [{"shift": "3-4", "pedal": 0.5, "seed": 3}]
    Path("paper").unlink()
    assert suites.load("paper")[0]["shift"] == "1-2"  # the shipped one


def test_duplicate_json_keys_are_refused(tmp_path):
    from agents.folder import AgentFormatError, read_config

    path = tmp_path / "config.json"
    path.write_text('{"agent": "gated", "pedal_below": 0.1, "pedal_below": 0.9}')
    with pytest.raises(AgentFormatError, match=re.escape(f"{path}: not a readable JSON file") + ".*'pedal_below'"):
        read_config(path)


# ------------------------------------------------------------------------------- architecture before building
@pytest.mark.parametrize("algo, net_arch", [("ppo", [3000, 3000, 3000, 3000]), ("ppo", {"pi": [16, 16], "vf": [4096]}),
                                            ("sac", [4096] * 24)])
def test_a_net_arch_that_does_not_fit_the_weights_is_refused_before_building(tmp_path, algo, net_arch, monkeypatch):
    from agents import folder, loading, sb3_loading

    agent = tmp_path / "agent"
    make_agent(agent, algo=algo)
    config = json.loads((agent / "config.json").read_text())
    config["hyperparams"]["policy_kwargs"]["net_arch"] = net_arch
    (agent / "config.json").write_text(json.dumps(config))

    def never(*args, **kwargs):
        raise AssertionError("the policy was built before its architecture was checked")

    monkeypatch.setattr(sb3_loading, "build_policy", never)
    with pytest.raises(folder.AgentFormatError, match=r"policy_kwargs\.net_arch asks for") as e:
        loading.load_agent(agent)
    assert str(agent / "policy.pth") in str(e.value) and "[16, 16]" in str(e.value)


# ------------------------------------------------------------------------------- train.py --resume
@pytest.fixture(scope="module")
def small_run(tmp_path_factory) -> Path:
    """1024 steps in rollouts of 512, a checkpoint every 256 steps (about 5 s)."""
    from test_train import smoke_train

    out = tmp_path_factory.mktemp("run") / "run"
    smoke_train(out, steps=1024, checkpoint_freq=256)
    return out


@pytest.fixture
def run_copy(small_run, tmp_path) -> Path:
    import shutil

    return Path(shutil.copytree(small_run, tmp_path / "run"))


def _steps_column(path: Path) -> list[int]:
    import csv

    with open(path, newline="") as f:
        return [int(r["time/total_timesteps"]) for r in csv.DictReader(f)]


def test_resume_from_an_earlier_checkpoint_trims_the_progress_it_repeats(run_copy):
    for name in ("policy.pth", "training_state.pth"):
        (run_copy / name).unlink()
    for path in (run_copy / "checkpoints").iterdir():
        if "_768_" in path.name or "_1024_" in path.name:
            path.unlink()
    assert _steps_column(run_copy / "progress.csv") == [512, 1024]
    train.main(["--resume", str(run_copy), "--total-timesteps", "1024", "--no-progress-bar"])
    assert _steps_column(run_copy / "progress.csv") == [512, 1024]  # 1024 once: the resumed run's
    assert _steps_column(run_copy / "progress.trimmed.csv") == [1024]  # the first run's, kept aside


@pytest.mark.parametrize("key", ["hyperparams", "env_kwargs", "curriculum"])
def test_resume_refuses_a_config_that_lacks_a_setting(run_copy, capsys, key):
    path = run_copy / "config.json"
    config = json.loads(path.read_text())
    del config[key]
    path.write_text(json.dumps(config))
    err = _error(capsys, train.main, ["--resume", str(run_copy), "--total-timesteps", "2048", "--no-progress-bar"])
    assert f"{path} lacks {key}" in err


@pytest.mark.parametrize("key, value", [("n_envs", "8"), ("seed", None), ("total_timesteps", 1.5),
                                        ("randomize", "yes"), ("pedal_min", float("nan"))])
def test_resume_refuses_args_of_the_wrong_type(run_copy, capsys, key, value):
    path = run_copy / "config.json"
    config = json.loads(path.read_text())
    config["args"][key] = value
    path.write_text(json.dumps(config))
    err = _error(capsys, agent_config.parse_args, ["--resume", str(run_copy), "--total-timesteps", "2048"])
    assert f"{path}: args.{key} is {value!r}" in err


def test_resume_names_a_truncated_training_state_and_the_newest_intact_save(run_copy, capsys):
    state = run_copy / "training_state.pth"
    state.write_bytes(state.read_bytes()[:100])
    err = _error(capsys, train.main, ["--resume", str(run_copy), "--total-timesteps", "2048", "--no-progress-bar"])
    assert f"{state} is truncated" in err and "checkpoints/ppo_1024_steps.pth at 1024 steps" in err
    state.unlink()  # as the message says: then the checkpoint is the latest save
    assert RunFolder(run_copy).latest_save("ppo")[0] == 1024


@pytest.mark.parametrize("key, value", [("hyperparams", ["a"]), ("env_kwargs", "shift"), ("hyperparams", 3)])
def test_config_sections_of_the_wrong_type_are_one_line_errors(tmp_path, capsys, key, value):
    agent = tmp_path / "agent"
    make_agent(agent)
    config = json.loads((agent / "config.json").read_text())
    (agent / "config.json").write_text(json.dumps({**config, key: value}))
    err = _error(capsys, evaluate.main, ["--policy", str(agent), "--out", str(tmp_path / "o")])
    assert f"{agent / 'config.json'}: {key} must be a JSON object" in err


# ------------------------------------------------------------------------------- gated configs, checkpoint export
GATED = ROOT / "agents" / "pretrained" / "ppo_gated"


def _gated_copy(tmp_path: Path, text: str) -> Path:
    import shutil

    folder = Path(shutil.copytree(GATED, tmp_path / "gated"))
    (folder / "config.json").write_text(text)
    return folder


@pytest.mark.parametrize("text, message", [
    ('{"agent": "gated", "pedal_below": 0.1, "first_gear_ratio": 1e308, "algo": "ppo"}', "first_gear_ratio must be"),
    ('{"agent": "gated", "pedal_below": 0.1, "pedal_below": 0.9, "algo": "ppo"}', "['pedal_below'] given twice"),
])
def test_gated_configs_refuse_duplicate_keys_and_absurd_ratios(tmp_path, text, message):
    from agents.folder import AgentFormatError
    from agents.loading import load_agent

    folder = _gated_copy(tmp_path, text)
    with pytest.raises(AgentFormatError, match=re.escape(message)) as e:
        load_agent(folder)
    assert str(folder / "config.json") in str(e.value)


def test_checkpoint_export_refuses_an_algo_that_leaves_the_run(run_copy, tmp_path, capsys):
    from agents import loading

    outside = tmp_path / "x_1024_steps.pth"
    outside.write_bytes((run_copy / "checkpoints" / "ppo_1024_steps.pth").read_bytes())
    config = json.loads((run_copy / "config.json").read_text())
    (run_copy / "config.json").write_text(json.dumps({**config, "algo": "../../x"}))
    out = tmp_path / "exported"
    err = _error(capsys, loading.main, ["checkpoint", str(run_copy), "1024", str(out)])
    assert f"{run_copy / 'config.json'}: algo must be one of ppo, sac, tqc" in err
    assert not out.exists()


def test_a_refused_checkpoint_export_leaves_nothing_behind(run_copy, tmp_path, capsys):
    from agents import loading

    norm = run_copy / "checkpoints" / "ppo_vecnormalize_1024_steps.json"
    norm.write_text(json.dumps({**json.loads(norm.read_text()), "clip_obs": -5}))
    out = tmp_path / "exported"
    err = _error(capsys, loading.main, ["checkpoint", str(run_copy), "1024", str(out)])
    assert "clip_obs must be a finite number" in err and not out.exists()
    out.mkdir()  # an empty folder given: stays, empty
    _error(capsys, loading.main, ["checkpoint", str(run_copy), "1024", str(out)])
    assert out.is_dir() and not any(out.iterdir())


# ------------------------------------------------------------------------------- sweep.py, before Ray starts
@pytest.fixture
def no_ray_start(monkeypatch):
    """sweep.py's checks must all come before Ray starts: starting it fails the test."""
    ray = pytest.importorskip("ray")

    def refuse(*args, **kwargs):
        raise AssertionError("Ray started before the sweep's inputs were checked")

    monkeypatch.setattr(ray, "init", refuse)
    monkeypatch.setattr(ray, "is_initialized", lambda: False)


def _sweep_error(capsys, tmp_path, *argv) -> str:
    import sweep

    return _error(capsys, sweep.main, ["--out", str(tmp_path / "sweep"), *argv])


@pytest.mark.parametrize("argv, message", [
    (["--space", "seed=1", "--metric", "validation/below_frnt"], "--metric 'validation/below_frnt' is not a figure"),
    (["--space", "seed=1", "--cpus-per-trial", "0"], "--cpus-per-trial must be >= 1"),
    (["--space", "seed=1", "--num-samples", "-1"], "--num-samples must be >= 1"),
    (["--space", "seed=1", "--max-concurrent", "-2"], "--max-concurrent must be >= 0"),
    (["--space", "seed=1", "--num-cpus", "-1"], "--num-cpus must be >= 0"),
    (["--space", "seed=1,abc"], "invalid int value: 'abc'"),
    (["--space", "seed=randint(1,600000001)"], "--seed must be in [0, 500000000)"),
    (["--space", "total_timesteps=1000,-5"], "--total-timesteps must be > 0, got -5"),
    (["--space", "agent=choice(scratch,bogus)"], "--agent must be one of"),
    (["--space", "init_from=/nonexistent"], "--init-from /nonexistent: not an agent folder"),
    (["--space", "seed=1", "--train", "--out elsewhere"], "--train: --out is set by each trial"),
])
def test_sweep_inputs_are_checked_before_ray_starts(tmp_path, capsys, no_ray_start, argv, message):
    err = _sweep_error(capsys, tmp_path, *argv)
    assert err.startswith("sweep.py: error: ") and message in err
    assert not (tmp_path / "sweep").exists()


def test_sweep_base_flags_are_not_checked_against_train_py_default_out(tmp_path, monkeypatch):
    from agents.integrations import ray_tune

    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs" / "agent").mkdir(parents=True)
    (tmp_path / "runs" / "agent" / "config.json").write_text("{}")  # an earlier run at train.py's default --out
    ray_tune.check_sweep(["--preset", "scratch"], ray_tune.parse_space(["seed=1,2"]), "validation/below_front")


def test_a_reused_sweep_out_and_an_existing_best_are_refused(tmp_path, capsys, no_ray_start):
    from agents.integrations import ray_tune

    (tmp_path / "sweep" / "best").mkdir(parents=True)
    (tmp_path / "sweep" / "best" / "policy.pth").write_text("an earlier sweep's best")
    assert "is not a new or empty folder" in _sweep_error(capsys, tmp_path, "--space", "seed=1")
    with pytest.raises(ValueError, match="is not an empty folder"):
        ray_tune.copy_best(None, tmp_path / "sweep" / "best", "validation/below_front")
    assert (tmp_path / "sweep" / "best" / "policy.pth").read_text() == "an earlier sweep's best"
