"""Loading agents never runs code from their folders; hyperparameter files are parsed, never evaluated.

Every crafted file here would create a side-effect file when unpickled or evaluated (each test
first shows that its payload is live); the loaders must refuse or ignore it, and the file must
not appear.
"""

from __future__ import annotations

import base64
import json
import pickle
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from agents import config as agent_config
from agents import folder, loading, sb3_loading
from agents.folder import AgentFormatError
from agents.loading import load_agent
from agents.sb3_loading import Normalization, RunningStats


class _Touch:
    """Unpickling this creates the file ``path`` (as any code could)."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))

ROOT = Path(__file__).resolve().parents[1]


def payload(path: Path) -> bytes:
    return pickle.dumps(_Touch(path))


def test_payload_is_live(tmp_path):
    control = tmp_path / "control"
    pickle.loads(payload(control))
    assert control.exists()


def make_agent(folder: Path, *, algo: str = "ppo", norm_obs: bool = False, seed: int = 0,
               **config_extra) -> dict:
    """A small agent folder in the pickle-free format, random weights (no training)."""
    config = {"algo": algo, "residual": False, "env_kwargs": {}, "command": "python train.py (test agent)",
              "hyperparams": {"policy": "MlpPolicy", "policy_kwargs": {"net_arch": [16, 16]},
                              "normalize": {"norm_obs": norm_obs, "norm_reward": False}}, **config_extra}
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "config.json").write_text(json.dumps(config))
    obs_space, action_space = sb3_loading.agent_spaces(config)
    torch.manual_seed(seed)
    policy = sb3_loading.build_policy(config, obs_space, action_space)
    torch.save(policy.state_dict(), folder / "policy.pth")
    if norm_obs:
        n = obs_space.shape[0]
        stats = RunningStats(np.linspace(-0.5, 0.5, n), np.linspace(0.5, 2.0, n), 1000.0)
        Normalization(stats, None, norm_obs=True, norm_reward=False).write(folder / "normalization.json")
    return config


def crafted_model_zip(path: Path, sentinel: Path) -> None:
    """An SB3-style model.zip whose 'data' has a ':serialized:' entry that SB3 would unpickle."""
    data = {"policy_class": {":type:": "<class 'abc.ABCMeta'>",
                             ":serialized:": base64.b64encode(payload(sentinel)).decode()}}
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("data", json.dumps(data))
        z.writestr("_stable_baselines3_version", "2.9.2")


def test_new_format_ignores_crafted_pickles_beside_it(tmp_path):
    agent = tmp_path / "agent"
    make_agent(agent)
    crafted_model_zip(agent / "model.zip", tmp_path / "from_zip")
    (agent / "vecnormalize.pkl").write_bytes(payload(tmp_path / "from_pkl"))
    policy, wrap, config = load_agent(agent)
    action, _ = policy.predict(np.zeros((2, 18), dtype=np.float32))
    assert action.shape == (2, 3) and wrap is None and config["algo"] == "ppo"
    assert not (tmp_path / "from_zip").exists() and not (tmp_path / "from_pkl").exists()


def test_a_config_with_pickles_and_no_policy_weights_is_refused_even_trusted(tmp_path):
    agent = tmp_path / "pickled"
    agent.mkdir()
    (agent / "config.json").write_text(json.dumps({"algo": "ppo", "residual": False, "env_kwargs": {}}))
    crafted_model_zip(agent / "model.zip", tmp_path / "from_zip")
    (agent / "vecnormalize.pkl").write_bytes(payload(tmp_path / "from_pkl"))
    for trust in (False, True):
        with pytest.raises(AgentFormatError, match=r"pickled: policy\.pth is missing"):
            load_agent(agent, trust_pickles=trust)
    assert not (tmp_path / "from_zip").exists() and not (tmp_path / "from_pkl").exists()


def test_rl_zoo_folder_is_refused_unless_trusted(tmp_path):
    run = tmp_path / "logs" / "ppo" / "DDCTShift-v0_1"
    (run / "DDCTShift-v0").mkdir(parents=True)
    crafted_model_zip(run / "DDCTShift-v0.zip", tmp_path / "from_zip")
    (run / "DDCTShift-v0" / "vecnormalize.pkl").write_bytes(payload(tmp_path / "from_pkl"))
    with pytest.raises(AgentFormatError, match=r"rl-zoo3 run folder .* holds pickles.*agents.loading convert"):
        load_agent(run)
    assert not (tmp_path / "from_zip").exists() and not (tmp_path / "from_pkl").exists()
    # Trusted explicitly, the same folder does run its code: the gate is what kept it from running.
    with pytest.warns(UserWarning, match="trust_pickles"), pytest.raises(Exception):  # noqa: B017
        load_agent(run, trust_pickles=True)
    assert (tmp_path / "from_zip").exists()


def test_rl_zoo_saved_hyperparameters_give_the_action_mode_and_run_no_code(tmp_path):
    """rl-zoo3's config.yml (an OrderedDict under a Python tag) is read as data: its env_kwargs
    set the run's action mode over the registered task's; any other Python tag is refused unrun."""
    from agents.sb3_loading import _zoo_config

    run = tmp_path / "logs" / "ppo" / "DDCTShift-v0_1"
    (run / "DDCTShift-v0").mkdir(parents=True)
    assert _zoo_config(run)["env_kwargs"] == {"action_mode": "shift"}  # no config.yml: the registered task
    saved = run / "DDCTShift-v0" / "config.yml"
    saved.write_text("!!python/object/apply:collections.OrderedDict\n- - - gamma\n    - 0.995\n  - - policy\n"
                     "    - MlpPolicy\n")
    assert _zoo_config(run)["env_kwargs"] == {"action_mode": "shift"}
    saved.write_text("!!python/object/apply:collections.OrderedDict\n- - - env_kwargs\n    - action_mode: absolute\n")
    assert _zoo_config(run)["env_kwargs"] == {"action_mode": "absolute"}
    marker = tmp_path / "ran"
    saved.write_text(f"!!python/object/apply:os.system ['touch {marker}']\n")
    with pytest.raises(AgentFormatError, match="not rl-zoo3's saved hyperparameters"):
        _zoo_config(run)
    assert not marker.exists()


def test_crafted_policy_weights_are_refused(tmp_path):
    agent = tmp_path / "agent"
    make_agent(agent)
    (agent / "policy.pth").write_bytes(payload(tmp_path / "from_pth"))
    with pytest.raises(AgentFormatError, match="weights_only"):
        load_agent(agent)
    assert not (tmp_path / "from_pth").exists()


def test_checkpoint_loading_never_opens_the_pickles_beside_it(tmp_path):
    """A run's checkpoint loads from its .pth and .json; SB3's zip beside them stays unopened."""
    run = tmp_path / "run"
    config = make_agent(run)
    ckpt = run / "checkpoints"
    ckpt.mkdir()
    crafted_model_zip(ckpt / "ppo_64_steps.zip", tmp_path / "from_zip")
    (ckpt / "ppo_vecnormalize_64_steps.pkl").write_bytes(payload(tmp_path / "from_pkl"))
    with pytest.raises(AgentFormatError, match=r"ppo_64_steps\.pth: missing"):
        sb3_loading.load_model(ckpt / "ppo_64_steps.pth", ckpt / "ppo_vecnormalize_64_steps.json", config, run)
    (ckpt / "ppo_64_steps.pth").write_bytes((run / "policy.pth").read_bytes())
    policy, _, _ = sb3_loading.load_model(ckpt / "ppo_64_steps.pth", ckpt / "ppo_vecnormalize_64_steps.json", config,
                                          run)
    assert policy.predict(np.zeros((1, 18), dtype=np.float32))[0].shape == (1, 3)
    assert not (tmp_path / "from_zip").exists() and not (tmp_path / "from_pkl").exists()


def test_sac_and_tqc_weights_are_told_apart_by_their_critics(tmp_path):
    # both name their parameters actor.* and critic.qf<i>.*; a TQC critic puts out its quantiles
    for algo, other in (("tqc", "sac"), ("sac", "tqc")):
        agent = tmp_path / algo
        config = make_agent(agent, algo=algo, env_kwargs={"action_mode": "shift"})
        policy, _, _ = load_agent(agent)
        assert policy.predict(np.zeros((2, 21), dtype=np.float32))[0].shape == (2, 3)
        (agent / "config.json").write_text(json.dumps({**config, "algo": other}))
        with pytest.raises(AgentFormatError, match=rf"says algo '{other}', but .*policy\.pth holds {algo.upper()} "):
            load_agent(agent)


def test_missing_weights_and_disagreeing_algo_say_what_is_wrong(tmp_path):
    agent = tmp_path / "agent"
    make_agent(agent)
    (agent / "policy.pth").unlink()
    with pytest.raises(AgentFormatError, match=r"policy\.pth is missing"):
        load_agent(agent)
    make_agent(agent)
    config = json.loads((agent / "config.json").read_text())
    (agent / "config.json").write_text(json.dumps({**config, "algo": "sac"}))
    with pytest.raises(AgentFormatError, match=r"says algo 'sac', but .*policy\.pth holds PPO weights"):
        load_agent(agent)
    (agent / "config.json").write_text(json.dumps({**config, "env_kwargs": {"action_mode": "shift"}}))
    with pytest.raises(AgentFormatError, match=r"has shape \(16, 18\) in the weights, \(16, 21\) from the config"):
        load_agent(agent)
    config["hyperparams"]["policy_kwargs"]["net_arch"] = [32, 32]
    (agent / "config.json").write_text(json.dumps(config))
    with pytest.raises(AgentFormatError, match=r"net_arch asks for pi layers \[32, 32\], but .*policy\.pth holds "
                                               r"\[16, 16\]"):
        load_agent(agent)


def test_missing_observation_statistics_are_an_error(tmp_path):
    agent = tmp_path / "agent"
    make_agent(agent, norm_obs=True)
    policy, _, _ = load_agent(agent)
    assert policy.obs_rms is not None and policy.obs_rms.mean.shape == (18,)
    (agent / "normalization.json").unlink()
    with pytest.raises(AgentFormatError, match="trained with observation normalization"):
        load_agent(agent)


def test_converting_a_trusted_rl_zoo_folder_keeps_its_actions(tmp_path, capsys):
    import gymnasium as gym
    import torch.nn as nn
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    import ddct_gym  # noqa: F401

    folder = tmp_path / "logs" / "ppo" / "DDCTShift-v0_1"
    (folder / "DDCTShift-v0").mkdir(parents=True)
    venv = VecNormalize(DummyVecEnv([lambda: gym.make("DDCTShift-v0", action_mode="absolute")]), norm_obs=True,
                        norm_reward=True)
    venv.obs_rms.mean = np.linspace(-1, 1, 18)
    venv.obs_rms.var = np.linspace(0.2, 3.0, 18)
    model = PPO("MlpPolicy", venv, seed=3, device="cpu",
                policy_kwargs={"net_arch": {"pi": [8], "vf": [8]}, "activation_fn": nn.ReLU, "log_std_init": -1.0})
    model.save(folder / "DDCTShift-v0.zip")
    venv.save(str(folder / "DDCTShift-v0" / "vecnormalize.pkl"))
    (folder / "DDCTShift-v0" / "config.yml").write_text(  # as rl-zoo3 saves the run's hyperparameters
        "!!python/object/apply:collections.OrderedDict\n- - - env_kwargs\n    - action_mode: absolute\n")
    with pytest.raises(AgentFormatError, match="convert"):
        load_agent(folder)
    with pytest.warns(UserWarning):
        legacy, _, _ = load_agent(folder, trust_pickles=True)
    loading.main(["convert", str(folder), "--delete-pickles"])
    assert "converted" in capsys.readouterr().out
    assert not (folder / "DDCTShift-v0.zip").exists() and not (folder / "DDCTShift-v0" / "vecnormalize.pkl").exists()
    converted, _, config = load_agent(folder)
    assert config["hyperparams"]["policy_kwargs"]["activation_fn"] == "ReLU"
    assert isinstance(converted.model.mlp_extractor.policy_net[1], nn.ReLU)
    obs = np.random.default_rng(1).normal(size=(64, 18)).astype(np.float32)
    np.testing.assert_array_equal(converted.predict(obs)[0], legacy.predict(obs)[0])


# ---------------------------------------------------------------------------------------------
# Hyperparameter files

ESCAPE = ("dict(x=[c for c in ().__class__.__base__.__subclasses__() if c.__name__ == '_wrap_close'][0]"
          ".__init__.__globals__['open']({path!r}, 65))")


def test_escape_payload_is_live_under_restricted_eval(tmp_path):
    control = tmp_path / "control"
    eval(ESCAPE.format(path=str(control)), {"__builtins__": {}, "dict": dict})  # what train.py used to do
    assert control.exists()


def _args_with(tmp_path, policy_kwargs: str):
    path = tmp_path / "evil.yml"
    path.write_text("DDCTShift-v0:\n  policy: MlpPolicy\n  normalize: \"{'norm_obs': False}\"\n"
                    f"  policy_kwargs: {json.dumps(policy_kwargs)}\n")
    return agent_config.parse_args(["--hyperparams", str(path), "--out", str(tmp_path / "out")]), path


def test_crafted_policy_kwargs_are_refused_naming_the_file(tmp_path):
    sentinel = tmp_path / "sentinel"
    args, path = _args_with(tmp_path, ESCAPE.format(path=str(sentinel)))
    with pytest.raises(ValueError, match=re.escape(f"{path}: policy_kwargs")):
        agent_config.load_hyperparams(args)
    assert not sentinel.exists()


@pytest.mark.parametrize("text", ["__import__('os').system('true')", "dict(activation_fn=nn.Module)",
                                  "dict(net_arch=lambda: 1)", "dict(**{'a': 1})", "dict(x=open)",
                                  "dict(net_arch=nn.ReLU)", "[1, 2]", "dict(a=1"])
def test_only_whitelisted_policy_kwargs_parse(text):

    with pytest.raises(ValueError, match=r"my\.yml: policy_kwargs"):
        agent_config.parse_policy_kwargs(text, "my.yml")


def test_policy_kwargs_parse_into_json_data():
    import torch.nn as nn


    kwargs = agent_config.parse_policy_kwargs("dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-1.0, "
                                       "activation_fn=nn.ReLU, ortho_init=False, optimizer_kwargs={'eps': 1e-5})",
                                       "x.yml")
    assert kwargs == {"net_arch": {"pi": [128, 128], "vf": [128, 128]}, "log_std_init": -1.0,
                      "activation_fn": "ReLU", "ortho_init": False, "optimizer_kwargs": {"eps": 1e-5}}
    assert sb3_loading.policy_kwargs_for_sb3(kwargs)["activation_fn"] is nn.ReLU
    assert agent_config.parse_policy_kwargs("dict(activation_fn=torch.nn.Tanh)", "x.yml") == {"activation_fn": "Tanh"}


def test_shipped_hyperparameter_files_all_parse():

    files = sorted((ROOT / "agents" / "hyperparams").glob("*.yml"))
    assert files
    for path in files:
        algo = path.stem.split("_")[0]
        args = agent_config.parse_args(["--hyperparams", str(path), "--algo", algo, "--out", "/nonexistent"])
        hp = agent_config.load_hyperparams(args)
        assert isinstance(hp.get("policy_kwargs", {}), dict) and json.loads(json.dumps(hp)) == hp, path


@pytest.mark.parametrize("body, message", [
    ("  normalize: \"{'norm_obs': __import__('os')}\"\n", "normalize"),
    ("  normalize: \"{'clip': 1}\"\n", "normalize must be a dict with keys among"),
    ("  env_kwargs: {obs_noise: 0.1}\n", "env_kwargs must be a dict with keys among"),
    ("  env_kwargs: {reward_weights: {speed: 1}}\n", "env_kwargs.reward_weights"),
    ("  curriculum: nope\n", "unknown curriculum"),
    ("  n_envs: -3\n", "n_envs must be an integer"),
    ("  policy_kwargs: {activation_fn: Softmax}\n", "activation_fn 'Softmax'"),
])
def test_malformed_hyperparameter_files_name_the_file(tmp_path, body, message):

    path = tmp_path / "bad.yml"
    path.write_text("DDCTShift-v0:\n  policy: MlpPolicy\n" + body)
    with pytest.raises(ValueError, match=message) as err:
        agent_config.load_hyperparams(agent_config.parse_args(["--hyperparams", str(path), "--out",
                                                               str(tmp_path / "out")]))
    assert str(path) in str(err.value)


def test_unparsable_yaml_names_the_file(tmp_path):

    path = tmp_path / "broken.yml"
    path.write_text("DDCTShift-v0: [unclosed\n")
    args = agent_config.parse_args(["--hyperparams", str(path), "--out", str(tmp_path / "out")])
    with pytest.raises(ValueError, match=re.escape(f"{path}: not valid YAML")):
        agent_config.load_hyperparams(args)
    path.write_text("Other-v0: {}\n")
    with pytest.raises(ValueError, match="needs one mapping of hyperparameters named by its env, 'DDCTShift-v0:' or"):
        agent_config.load_hyperparams(args)


# ---------------------------------------------------------------------------------------------
# Output folders


def test_clear_folder_refuses_folders_whose_loss_hurts(tmp_path, monkeypatch):
    out = tmp_path / "out"
    (out / "sub").mkdir(parents=True)
    (out / "sub" / "f").write_text("x")
    (out / "g").write_text("y")
    monkeypatch.chdir(out / "sub")
    with pytest.raises(ValueError, match="current directory"):
        folder.clear_folder(out, "--out")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match="an input of this command"):
        folder.clear_folder(out, "--out", keep=(out / "sub" / "f",))
    folder.clear_folder(out, "--out")
    assert out.is_dir() and not any(out.iterdir())
