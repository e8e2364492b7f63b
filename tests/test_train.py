"""train.py end to end at smoke scale: PPO and SAC through the SB3 adapter, save/load, resume,
interruptions, and flags that are refused."""

import dataclasses
import json
import os
import shutil
import signal

import numpy as np
import pytest

import train
from agents import config as agent_config
from agents import folder, training
from agents import validation as agent_validation
from agents.folder import RunFolder
from agents.loading import load_agent
from ddct_gym import suites
from ddct_gym.env import TASK_KWARGS, RewardWeights
from ddct_gym.rollout import TRACE_KEYS, rollout
from ddct_gym.scenarios import SHIFTS


def smoke_train(out, *flags, steps=1024, n_envs=8, eval_freq=0, checkpoint_freq=0):
    """train.main at smoke scale on two shift types, one torch thread, no progress bar."""
    train.main([*flags, "--total-timesteps", str(steps), "--n-envs", str(n_envs), "--eval-freq", str(eval_freq),
                "--checkpoint-freq", str(checkpoint_freq), "--out", str(out), "--no-progress-bar",
                "--shifts", "1-2,2-1", "--torch-threads", "1"])


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ppo")
    train.main(["--algo", "ppo", "--total-timesteps", "2048", "--n-envs", "8", "--eval-freq", "1024",
                "--checkpoint-freq", "1024", "--out", str(out), "--no-progress-bar", "--shifts", "1-2,2-1",
                "--torch-threads", "1"])
    return out


@pytest.mark.slow
def test_ppo_smoke_run_writes_an_agent_folder(ppo_run):
    for name in ("policy.pth", "normalization.json", "training_state.pth", "model.zip", "config.json", "progress.csv",
                 "learning_curve.png"):
        assert (ppo_run / name).exists(), name
    assert not list(ppo_run.rglob("*.pkl"))  # no pickles beside SB3's own model.zip
    config = json.loads((ppo_run / "config.json").read_text())
    assert config["algo"] == "ppo" and config["agent"] == "direct"
    assert config["correction"] is None and config["plan"] is None
    assert config["finished"] is True and config["status"] == "finished"
    assert [s["status"] for s in config["sessions"]] == ["finished"]
    assert config["env_kwargs"]["shifts"] == ["1-2", "2-1"]
    assert config["timing"]["steps"] >= 2048 and 0 < config["timing"]["env_share"] < 1
    assert set(config["validation"]) >= {"success_rate", "peak_jerk_mean", "friction_work_mean", "below_front"}
    assert np.isfinite(config["validation"]["below_front"])
    assert "validation/success_rate" in (ppo_run / "progress.csv").read_text()


@pytest.mark.slow
def test_saved_agent_reloads_with_identical_deterministic_predictions(ppo_run):
    from stable_baselines3 import PPO

    from agents.sb3_loading import acting_env_kwargs

    policy, wrap, config = load_agent(ppo_run)
    assert wrap is None and config["env_kwargs"]["action_mode"] == "shift"  # the default agent, scratch
    obs = np.random.default_rng(0).uniform(-1, 1, size=(16, 21)).astype(np.float32)
    again = PPO.load(ppo_run / "model.zip", device="cpu")  # SB3's own format, written for its users
    a1, _ = policy.predict(obs, deterministic=True)
    a2, _ = again.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a1, a2)
    result = rollout(policy, suites.load("paper"), acting_env_kwargs(config))
    assert result.metrics["peak_jerk"].shape == (2,) and np.isfinite(result.metrics["friction_work"]).all()


@pytest.mark.slow
def test_resume_continues_the_run_with_its_own_flags(ppo_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(ppo_run, run)
    before = (run / "progress.csv").read_text().splitlines()
    train.main(["--resume", str(run), "--total-timesteps", "3072", "--no-progress-bar"])
    config = json.loads((run / "config.json").read_text())
    timing = config["timing"]
    assert timing["total_timesteps"] >= 3072
    assert timing["steps"] == timing["total_timesteps"] - 2048  # from the saved model, the latest save
    assert config["args"]["eval_freq"] == 1024 and config["env_kwargs"]["shifts"] == ["1-2", "2-1"]
    assert config["finished"] and [s["start_steps"] for s in config["sessions"]] == [0, 2048]
    after = (run / "progress.csv").read_text().splitlines()
    assert len(after) > len(before) and after[0] == before[0]
    assert after[1:len(before)] == before[1:]  # appended, not truncated
    steps = [int(float(r.split(",")[after[0].split(",").index("time/total_timesteps")])) for r in after[1:]]
    assert steps == sorted(steps) and steps[-1] >= 3072


@pytest.mark.slow
def test_resume_refuses_flags_that_contradict_the_run(ppo_run, capsys):
    args = agent_config.parse_args(["--resume", str(ppo_run), "--algo", "ppo", "--total-timesteps", "9999"])
    assert args.shifts == "1-2,2-1" and args.n_envs == 8 and args.total_timesteps == 9999 and args.out == str(ppo_run)
    for flags, name in ((["--algo", "sac"], "--algo"), (["--seed", "5"], "--seed"), (["--randomize"], "--randomize"),
                        (["--out", "elsewhere"], "--out"), (["--overwrite"], "--overwrite")):
        with pytest.raises(SystemExit) as exit_info:
            agent_config.parse_args(["--resume", str(ppo_run), *flags])
        assert exit_info.value.code == 2
        err = capsys.readouterr().err
        assert name in err and err.count("\n") == 1, err


@pytest.mark.slow
def test_resume_refuses_a_run_with_nothing_to_continue(ppo_run, capsys):
    with pytest.raises(SystemExit) as exit_info:
        train.main(["--resume", str(ppo_run), "--total-timesteps", "1024", "--no-progress-bar"])
    assert exit_info.value.code == 2 and "nothing to continue" in capsys.readouterr().err


@pytest.mark.slow
def test_init_from_starts_a_new_run_from_an_agent_folders_weights(ppo_run, tmp_path):
    """Fine-tuning: the weights come from the folder (a zero learning rate keeps them), the run
    starts in the named curriculum stage and draws from the wide randomization."""
    preset = (agent_config.HYPERPARAMS_DIR / "ppo_scratch.yml").read_text()
    frozen = tmp_path / "frozen.yml"
    frozen.write_text(preset.replace("learning_rate: !!float 3e-4", "learning_rate: 0.0"))
    assert frozen.read_text() != preset
    out = tmp_path / "tuned"
    smoke_train(out, "--init-from", str(ppo_run), "--start-stage", "comfort", "--randomization", "wide",
                "--hyperparams", str(frozen), steps=512)
    obs = np.random.default_rng(1).uniform(-1, 1, size=(32, 21)).astype(np.float32)
    (source, _, _), (tuned, _, config) = load_agent(ppo_run), load_agent(out)
    np.testing.assert_array_equal(source.predict(obs, deterministic=True)[0], tuned.predict(obs, deterministic=True)[0])
    assert config["env_kwargs"]["randomize"] == "wide" and config["timing"]["total_timesteps"] == 512
    from agents.curriculum import CURRICULA

    stages = [stage.name for stage in CURRICULA[config["curriculum"]]]
    state = folder.read_training_state(out / "training_state.pth")
    assert state["extra"]["curriculum_stage"] == stages.index("comfort")
    assert config["args"]["init_from"] == str(ppo_run)


@pytest.mark.parametrize("flags, message", [(["--init-from", "nowhere"], "--init-from nowhere: not an agent folder"),
                                            (["--randomization", "narrow"], "--randomization must be"),
                                            (["--start-stage", "nope"], "--start-stage 'nope' is not a stage"),
                                            (["--pedal-min", "0.5", "--hyperparams",
                                              str(agent_config.HYPERPARAMS_DIR / "ppo_scratch_four_stages.yml")],
                                             "leaves curriculum stage 'light'")])
@pytest.mark.slow
def test_fine_tuning_flags_refuse_bad_values_in_one_line(flags, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        smoke_train(tmp_path / "run", *flags, steps=64)
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and message in err and err.count("\n") == 1, err
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_init_from_refuses_an_agent_of_another_algo_and_resume(ppo_run, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        smoke_train(tmp_path / "run", "--algo", "sac", "--init-from", str(ppo_run), steps=64)
    assert exit_info.value.code == 2 and "holds a 'ppo' agent, this run trains sac" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        agent_config.parse_args(["--resume", str(ppo_run), "--init-from", str(ppo_run)])
    assert "--init-from and --start-stage start new runs only" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["sac", "tqc"])
def test_off_policy_smoke_run(tmp_path, algo):
    hp = tmp_path / f"{algo}.yml"
    hp.write_text("DDCTShift-v0:\n  policy: MlpPolicy\n  learning_starts: 256\n  batch_size: 64\n  buffer_size: 5000\n"
                  "  train_freq: 1\n  gradient_steps: 1\n  normalize: \"{'norm_obs': False, 'norm_reward': True}\"\n"
                  "  policy_kwargs: \"dict(net_arch=[32, 32])\"\n")
    train.main(["--algo", algo, "--total-timesteps", "800", "--n-envs", "8", "--eval-freq", "0",
                "--checkpoint-freq", "0", "--hyperparams", str(hp), "--out", str(tmp_path / algo),
                "--no-progress-bar", "--torch-threads", "1"])
    policy, _, config = load_agent(tmp_path / algo)
    assert config["algo"] == algo and config["timing"]["steps"] >= 800
    action, _ = policy.predict(np.zeros((3, 21), dtype=np.float32))  # the registered task's shift frame
    assert action.shape == (3, 3) and np.all(np.abs(action) <= 1)


def test_training_refuses_evaluation_seeds(tmp_path):
    with pytest.raises(SystemExit):
        agent_config.parse_args(["--seed", str(suites.EVAL_SEED_BASE), "--out", str(tmp_path)])


def test_reward_weight_overrides():
    w = agent_config.reward_weights("time=0.002, friction_work=1.0")
    assert w.time == 0.002 and w.friction_work == 1.0 and w.jerk == RewardWeights().jerk
    assert agent_config.reward_weights("jerk=1", {"jerk": 0.5, "time": 0.01}).jerk == 1.0
    with pytest.raises(ValueError, match="--reward: unknown weight 'speed'"):
        agent_config.reward_weights("speed=3")


@pytest.mark.parametrize("spec, message", [("jerk", "'jerk' is not name=value"), ("speed=3", "unknown weight 'speed'"),
                                           ("jerk=abc", "jerk='abc' is not a number"), ("jerk=-1", "jerk must be"),
                                           ("jerk=nan", "jerk must be")])
def test_bad_reward_weights_are_one_line_errors_naming_the_flag(spec, message, capsys, tmp_path):
    with pytest.raises(SystemExit) as exit_info:
        agent_config.parse_args(["--reward", spec, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and "--reward" in err and message in err and err.count("\n") == 1, err


@pytest.mark.parametrize("flags, name", [(["--checkpoint-freq", "-1"], "--checkpoint-freq"),
                                         (["--total-timesteps", "-5"], "--total-timesteps"),
                                         (["--eval-freq", "-5"], "--eval-freq"),
                                         (["--torch-threads", "0"], "--torch-threads"),
                                         (["--n-envs", "-2"], "--n-envs"), (["--shifts", "1-3"], "--shifts"),
                                         (["--pedal-min", "0.8", "--pedal-max", "0.2"], "--pedal-min"),
                                         (["--action-mode", "relative"], "--action-mode"),
                                         (["--agent", "plan", "--tempo-range", "2,0.5"], "--tempo-range"),
                                         (["--agent", "residual", "--residual-scale", "3"], "--residual-scale"),
                                         (["--agent", "plan", "--release-max", "-1"], "--release-max"),
                                         (["--peak-jerk-weight", "-1"], "--peak-jerk-weight"),
                                         (["--agent", "residual+plan"], "--agent"),
                                         (["--hyperparams", "missing.yml"], "--hyperparams"),
                                         (["--power-off-share", "1.5"], "--power-off-share"),
                                         (["--replay-hard", "-0.5"], "--replay-hard")])
def test_invalid_flags_are_refused_naming_the_flag(flags, name, capsys, tmp_path):
    with pytest.raises(SystemExit) as exit_info:
        agent_config.parse_args([*flags, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and err.startswith("train.py: error: ") and name in err, err


@pytest.mark.slow
def test_a_non_empty_out_is_refused_unless_overwritten(tmp_path, capsys, monkeypatch):
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(SystemExit) as exit_info:
        smoke_train(out, "--algo", "ppo", "--preset", "plain", steps=64)
    assert exit_info.value.code == 2 and "not empty" in capsys.readouterr().err
    assert (out / "notes.txt").read_text() == "mine"
    # --overwrite clears it; a failure inside learn() then still leaves a saved, unfinished run
    monkeypatch.setattr(agent_validation.Validation, "__call__", _raise_boom)
    with pytest.raises(SystemExit) as exit_info:
        smoke_train(out, "--algo", "ppo", "--preset", "plain", "--overwrite", steps=256, eval_freq=64)
    assert exit_info.value.code == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and "RuntimeError: boom" in err, err
    assert not (out / "notes.txt").exists() and "RuntimeError: boom" in (out / "traceback.txt").read_text()
    config = json.loads((out / "config.json").read_text())
    assert config["finished"] is False and config["status"] == "failed"
    assert config["interruption"]["by"] == "error" and "boom" in config["interruption"]["error"]
    policy, _, _ = load_agent(out)
    assert policy.predict(np.zeros((1, 21), dtype=np.float32))[0].shape == (1, 3)


def _raise_boom(self, model, vecnorm):
    raise RuntimeError("boom")


@pytest.mark.slow
@pytest.mark.parametrize("signame, code", [("SIGTERM", 143), ("SIGINT", 130)])
def test_a_signal_saves_the_run_and_resume_continues_it(signame, code, tmp_path, capsys, monkeypatch):
    def send(self, model, vecnorm):
        os.kill(os.getpid(), getattr(signal, signame))
        return {}

    monkeypatch.setattr(agent_validation.Validation, "__call__", send)
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as exit_info:
        smoke_train(out, "--algo", "ppo", "--preset", "plain", steps=2048, eval_freq=512, checkpoint_freq=256)
    err = capsys.readouterr().err
    assert exit_info.value.code == code
    assert err.count("\n") == 1 and f"interrupted by {signame}" in err and f"--resume {out}" in err, err
    assert signal.getsignal(signal.SIGTERM) is not training._interrupt  # handlers restored
    config = json.loads((out / "config.json").read_text())
    stopped_at = config["interruption"]["at_steps"]
    assert config["finished"] is False and config["status"] == "interrupted" and 512 <= stopped_at < 2048
    assert (out / "policy.pth").exists() and (out / "normalization.json").exists()
    assert RunFolder(out).latest_save("ppo")[0] == stopped_at
    monkeypatch.undo()
    train.main(["--resume", str(out), "--total-timesteps", "2048", "--no-progress-bar"])
    config = json.loads((out / "config.json").read_text())
    assert config["finished"] and config["timing"]["steps"] == config["timing"]["total_timesteps"] - stopped_at
    assert [s["status"] for s in config["sessions"]] == ["interrupted", "finished"]


@pytest.mark.slow
def test_plan_residual_smoke_run(tmp_path):
    smoke_train(tmp_path, "--algo", "ppo", "--agent", "plan+residual", "--tempo-range", "0.5,2")
    policy, wrap, config = load_agent(tmp_path)
    assert config["agent"] == "plan+residual" and config["plan"] == {"tempo_range": [0.5, 2.0], "release_max": None}
    assert config["correction"]["scale"] == 0.2  # the preset's
    assert policy.model.action_space.shape == (4,)  # the correction, then the tempo
    result = rollout(policy, suites.load("paper"), wrap=wrap)
    assert result.metrics["success"].all()


@pytest.mark.slow
def test_plan_smoke_run_learns_one_plan_per_shift(tmp_path):
    from agents.sb3_loading import SB3Policy

    smoke_train(tmp_path, "--algo", "ppo", "--agent", "plan", "--reward", "peak_jerk=0.2", steps=64, n_envs=16,
                eval_freq=32)
    policy, wrap, config = load_agent(tmp_path)
    assert config["agent"] == "plan" and isinstance(policy, SB3Policy)
    assert config["plan"] == {"tempo_range": [0.3, 2.0], "release_max": 0.15}  # the preset's
    weights = config["env_kwargs"]["reward_weights"]
    assert weights["peak_jerk"] == 0.2 and weights["comfort_peak"] == 5.0  # a flag over the preset
    assert config["env_kwargs"]["randomize"] and config["env_kwargs"]["reward_weights"]["comfort"] == 2.0
    assert policy.model.action_space.shape == (2,) and policy.model.observation_space.shape == (23,)
    assert config["timing"]["total_timesteps"] == 64  # shifts, one step each
    rows = (tmp_path / "progress.csv").read_text()
    assert "rollout/ep_len_mean" in rows and "validation/friction_work_mean" in rows
    result = rollout(policy, suites.load("paper"), wrap=wrap)
    assert result.metrics["success"].all()


def test_the_run_length_is_the_flag_or_the_hyperparameter_files(tmp_path):
    """--total-timesteps 0 (the default) takes the file's n_timesteps, as rl-zoo3 does; a file
    without one gives agent_config.DEFAULT_TIMESTEPS; a broken one is refused naming the file."""
    args = agent_config.parse_args(["--out", "/nonexistent"])
    assert args.total_timesteps == 0 and agent_config.load_hyperparams(args)["n_timesteps"] == 6_000_000
    bare = tmp_path / "bare.yml"
    bare.write_text("DDCTShift-v0:\n  policy: MlpPolicy\n")
    args = agent_config.parse_args(["--hyperparams", str(bare), "--out", "/nonexistent"])
    assert agent_config.load_hyperparams(args)["n_timesteps"] == agent_config.DEFAULT_TIMESTEPS
    bare.write_text("DDCTShift-v0:\n  policy: MlpPolicy\n  n_timesteps: many\n")
    with pytest.raises(ValueError, match=r"bare\.yml: n_timesteps must be a number"):
        agent_config.load_hyperparams(args)
    out = tmp_path / "run"
    bare.write_text("DDCTShift-v0:\n  n_timesteps: 512\n  n_steps: 64\n  batch_size: 64\n")
    smoke_train(out, "--hyperparams", str(bare), steps=0)
    assert json.loads((out / "config.json").read_text())["timing"]["total_timesteps"] == 512


def test_each_kind_trains_from_its_preset_alone():
    from agents.kinds import KINDS

    for algo in ("ppo", "sac"):
        for kind in KINDS:
            args = agent_config.parse_args(["--algo", algo, "--agent", kind, "--out", "/nonexistent"])
            path = agent_config.hyperparams_path(args)
            assert path == agent_config.preset_path(algo, KINDS[kind].preset) and path.is_file(), path
            hp = agent_config.load_hyperparams(args)
            # the kinds built on the controller's actions name its absolute mode; the others act
            # in the shift mode, the registered task's where the preset leaves it out
            on_controller = KINDS[kind].correction or KINDS[kind].plan
            assert hp["env_kwargs"].get("action_mode", TASK_KWARGS["action_mode"]) == (
                "absolute" if on_controller else "shift"), path
            spec = agent_config.agent_settings(args, hp, path)
            assert spec.kind == kind and (spec.correction is not None) == KINDS[kind].correction
            assert (spec.plan is not None) == KINDS[kind].plan
            assert not {"correction", "plan"} & set(hp)  # the kind's sections are not SB3's
    args = agent_config.parse_args(["--agent", "plan+residual", "--residual-scale", "0.5", "--tempo-range", "0.5,1.5",
                             "--release-max", "0.1", "--out", "/nonexistent"])
    spec = agent_config.agent_settings(args, agent_config.load_hyperparams(args),
                                          agent_config.hyperparams_path(args))
    assert spec.correction.scale == 0.5 and spec.plan.tempo_range == (0.5, 1.5) and spec.plan.release_max == 0.1
    args = agent_config.parse_args(["--agent", "plan", "--release-max", "0", "--out", "/nonexistent"])
    spec = agent_config.agent_settings(args, agent_config.load_hyperparams(args),
                                          agent_config.hyperparams_path(args))
    assert spec.plan.release_max is None and spec.plan.n_actions == 1  # 0: no release action


def test_the_preset_is_the_training_recipe_and_the_kind_what_the_policy_acts_through(tmp_path, capsys):
    plain = agent_config.parse_args(["--preset", "plain", "--out", "/nonexistent"])
    assert plain.agent == "direct" and agent_config.hyperparams_path(plain) == agent_config.HYPERPARAMS_DIR / "ppo.yml"
    default = agent_config.parse_args(["--out", "/nonexistent"])
    assert agent_config.hyperparams_path(default) == agent_config.preset_path("ppo", "scratch")
    assert "plain" in agent_config.presets("sac") and "scratch_four_stages" in agent_config.presets("ppo")
    for flags, message in ((["--preset", "nope"], "--preset nope: no preset ppo_nope.yml for --algo ppo"),
                           (["--preset", "plain", "--hyperparams", str(agent_config.preset_path("ppo", "plain"))],
                            "exclude each other"),
                           (["--agent", "scratch"], "--agent must be one of direct"),
                           (["--algo", "tqc", "--agent", "residual"], "--agent residual trains from its preset "
                            "tqc_residual.yml, which --algo tqc does not have; name one with --preset (scratch)")):
        with pytest.raises(SystemExit):
            agent_config.parse_args([*flags, "--out", str(tmp_path / "o")])
        assert message in capsys.readouterr().err


def test_a_preset_of_another_kind_or_without_a_tempo_range_is_refused(tmp_path):
    args = agent_config.parse_args(["--hyperparams", str(agent_config.preset_path("ppo", "plan")),
                                    "--out", "/nonexistent"])
    with pytest.raises(ValueError, match=r"ppo_plan\.yml: its plan settings do not apply to --agent direct"):
        agent_config.agent_settings(args, agent_config.load_hyperparams(args), agent_config.hyperparams_path(args))
    hp = tmp_path / "plan.yml"
    hp.write_text("DDCTShift-v0:\n  policy: MlpPolicy\n  normalize: \"{'norm_obs': False}\"\n")
    args = agent_config.parse_args(["--agent", "plan", "--hyperparams", str(hp), "--out", "/nonexistent"])
    with pytest.raises(ValueError, match="needs the plan's tempo range"):
        agent_config.agent_settings(args, agent_config.load_hyperparams(args), hp)
    hp.write_text("DDCTShift-v0:\n  policy: MlpPolicy\n  plan: {tempo_range: [2.0, 0.3]}\n")
    with pytest.raises(ValueError, match="tempo_range"):
        agent_config.load_hyperparams(args)


@pytest.mark.parametrize("flags, name", [(["--agent", "residual", "--tempo-range", "0.3,2"], "--tempo-range"),
                                         (["--agent", "plan", "--residual-scale", "0.2"], "--residual-scale"),
                                         (["--preset", "scratch", "--release-max", "0.1"], "--release-max")])
def test_settings_of_another_kind_are_refused(flags, name, capsys, tmp_path):
    with pytest.raises(SystemExit) as exit_info:
        agent_config.parse_args([*flags, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and name in err and "applies to the agent kinds" in err, err


def test_learning_curves_against_steps_or_wall_clock_minutes(tmp_path):
    from agents.learning_curve import plot, series

    run = tmp_path / "run"
    run.mkdir()
    (run / "progress.csv").write_text("time/total_timesteps,time/time_elapsed,validation/peak_jerk_mean\n"
                                      "1000,60,4.0\n2000,120,\n3000,180,3.0\n")
    x, y = series(run / "progress.csv", "validation/peak_jerk_mean")
    np.testing.assert_array_equal(x, [1000, 3000])
    np.testing.assert_array_equal(y, [4.0, 3.0])
    x, _ = series(run / "progress.csv", "validation/peak_jerk_mean", x="time")
    np.testing.assert_array_equal(x, [1.0, 3.0])
    assert plot([run], tmp_path / "curves.png", x="time") and (tmp_path / "curves.png").stat().st_size > 0
    assert not plot([tmp_path / "missing"], tmp_path / "none.png")


@pytest.mark.slow
def test_front_curve_measures_every_checkpoint_against_the_front(tmp_path, monkeypatch, capsys):
    import sys

    from analysis import front_curve

    run = tmp_path / "run"
    smoke_train(run, "--algo", "ppo", "--agent", "plan", "--release-max", "0", steps=128, n_envs=16,
                checkpoint_freq=64)
    found = front_curve.checkpoints(run)
    assert [steps for steps, *_ in found] == [64, 128]
    for _, weights, norm in found:  # the pickle-free files, named by the run folder
        assert weights.suffix == ".pth" and weights.exists() and weights.with_suffix(".zip").exists()
        assert norm.suffix == ".json" and norm.exists()
    assert 0 <= front_curve.minutes_at(run, 64) <= front_curve.minutes_at(run, 128)
    out = tmp_path / "curve.png"
    argv = ["front_curve", str(run), "--suite", "paper", "--labels", "plan", "--out", str(out)]
    monkeypatch.setattr(sys, "argv", argv)
    front_curve.main()
    rows = [line.split() for line in capsys.readouterr().out.splitlines() if line.startswith(" ") and "plan" in line]
    assert [int(r[1]) for r in rows] == [64, 128] and out.stat().st_size > 0
    # a checkpoint measures as evaluating it does
    policy, wrap, _ = front_curve.load_model(found[0][1], found[0][2], json.loads((run / "config.json").read_text()))
    m = rollout(policy, suites.load("paper"), wrap=wrap).metrics
    assert float(rows[0][3]) == pytest.approx(m["peak_jerk"].mean(), abs=0.006)
    assert float(rows[0][4]) == pytest.approx(m["friction_work"].mean(), abs=0.6)


@pytest.mark.slow  # the controller's front over the 200 validation draws: about 20 s
def test_validation_measures_the_paper_controller_on_its_own_front():
    from types import SimpleNamespace

    from baselines import PaperController

    env_kwargs = {"shifts": agent_config.shift_list("all"), "pedal_range": (0.0, 1.0), "randomize": True}
    validation = agent_validation.Validation(env_kwargs, None)
    no_normalization = SimpleNamespace(norm_obs=False, clip_obs=10.0, epsilon=1e-8)
    default = validation(PaperController(), no_normalization)  # time_scale 1 is a point of the front
    assert default["n"] == 200 and default["below_front"] == pytest.approx(0.0, abs=1e-12)
    assert default["groups_behind"] == 0.0 and default["comfort_margin"] <= 0.0  # never behind itself
    faster = validation(PaperController(time_scale=0.7), no_normalization)
    assert faster["below_front"] == pytest.approx(0.0, abs=1e-12)
    assert faster["peak_jerk_mean"] > default["peak_jerk_mean"]


def test_validation_draws_shifts_as_cars_meet_them_and_never_a_test_suite():
    from ddct_gym.scenarios import schedule_speed_kmh

    scen = agent_validation.validation_scenarios(list(SHIFTS), (0.0, 1.0))
    base = agent_validation.VALIDATION_SEED_BASE
    assert len(scen) == 200 and all(base <= s["seed"] < suites.EVAL_SEED_BASE for s in scen)
    pedals = np.array([s["pedal"] for s in scen])
    assert 0.1 < np.mean(pedals == 0.0) < 0.3 and len(set(pedals.tolist())) > 150  # off the grid
    factor = np.array([s["speed_kmh"] / schedule_speed_kmh(s["shift"], s["pedal"]) for s in scen])
    assert factor.min() >= 0.9 and factor.max() <= 1.1 and np.ptp(factor) > 0.15
    ratio = np.array([s["params"]["mu_static"] / s["params"]["mu_kinetic"] for s in scen])
    assert ratio.min() >= 1.0 and ratio.max() > 1.2  # static friction above kinetic
    shipped = {json.dumps({k: v for k, v in s.items() if k != "seed"}, sort_keys=True)
               for name in suites.SUITES for s in suites.load(name)}
    assert not shipped & {json.dumps({k: v for k, v in s.items() if k != "seed"}, sort_keys=True) for s in scen}
    # narrowed to a run's shifts and pedals: a power-on run validates on power-on shifts alone
    power_on = agent_validation.validation_scenarios(["3-2", "4-3"], (0.1, 1.0))
    assert {s["shift"] for s in power_on} == {"3-2", "4-3"} and min(s["pedal"] for s in power_on) >= 0.1


@pytest.mark.slow
def test_a_checkpoint_becomes_an_agent_folder_that_acts_as_the_checkpoint(ppo_run, tmp_path, capsys):
    from agents import loading, sb3_loading
    from analysis import front_curve

    steps = front_curve.checkpoints(ppo_run)[0][0]
    folder = tmp_path / "ck"
    loading.main(["checkpoint", str(ppo_run), str(steps), str(folder)])
    assert f"at {steps} steps" in capsys.readouterr().out
    exported, _, config = load_agent(folder)
    assert config["checkpoint"]["steps"] == steps
    config_run = json.loads((ppo_run / "config.json").read_text())
    direct, _, _ = sb3_loading.load_model(ppo_run / "checkpoints" / f"ppo_{steps}_steps.pth",
                                      ppo_run / "checkpoints" / f"ppo_vecnormalize_{steps}_steps.json", config_run)
    final, _, _ = load_agent(ppo_run)
    obs = np.random.default_rng(2).uniform(-1, 1, size=(32, 21)).astype(np.float32)
    np.testing.assert_array_equal(exported.predict(obs)[0], direct.predict(obs)[0])
    assert not np.array_equal(exported.predict(obs)[0], final.predict(obs)[0])  # not the run's last weights
    with pytest.raises(SystemExit):
        loading.main(["checkpoint", str(ppo_run), str(steps), str(folder)])  # never over an agent
    with pytest.raises(SystemExit):
        loading.main(["checkpoint", str(ppo_run), "7", str(tmp_path / "none")])
    assert "checkpoints at" in capsys.readouterr().err


def _recipe(path, text):
    path.write_text(text)
    return path


SMOKE_FLAGS = ("{total_timesteps: 1024, n_envs: 8, eval_freq: 0, checkpoint_freq: 512, progress_bar: false, "
               "shifts: '1-2,2-1', torch_threads: 1")


@pytest.mark.slow
def test_a_recipe_trains_its_stages_in_order_and_gates_their_agents(tmp_path):
    from agents import recipe

    path = _recipe(tmp_path / "r.yml", f"""
stages:
  first: {{flags: {SMOKE_FLAGS}, seed: 3}}, checkpoint: 512}}
  second: {{flags: {SMOKE_FLAGS}, seed: 4, init_from: first, start_stage: comfort}}}}
gated: {{power_off: first, power_on: second, power_on_down: first, down_pedal_min: 0.5}}
""")
    out = tmp_path / "out"
    train.main(["--recipe", str(path), "--out", str(out)])
    first, second = out / "stages" / "first_at_512", out / "stages" / "second"
    assert json.loads((first / "config.json").read_text())["checkpoint"]["steps"] == 512
    second_config = json.loads((second / "config.json").read_text())
    assert second_config["args"]["init_from"] == str(first)  # the earlier stage's chosen checkpoint
    _, _, config = load_agent(out / "agent")
    assert config["agent"] == "gated" and config["down_pedal_min"] == 0.5
    assert sorted(config["experts"]) == ["power_off", "power_on", "power_on_down"]
    assert (out / "agent" / "power_on" / "policy.pth").read_bytes() == (second / "policy.pth").read_bytes()
    # a second run finds every stage finished and the agent written: it refuses to write it again
    with pytest.raises(SystemExit):
        train.main(["--recipe", str(path), "--out", str(out)])
    with pytest.raises(ValueError, match="does not come before"):
        recipe.load(_recipe(tmp_path / "bad.yml", "stages: {a: {flags: {init_from: b}}, b: {flags: {}}}"),
                    ("init_from",))


@pytest.mark.parametrize("text, message", [
    ("[1, 2]", "a recipe is a mapping"),
    ("stages: {a: {flags: {bogus: 1}}}", "unknown flag"),
    ("stages: {a: {flags: {out: x}}}", "sets \\['out'\\] itself"),
    ("stages: {a: {flags: {}, checkpoint: -3}}", "checkpoint must be"),
    ("stages: {'a b': {flags: {}}}", "a stage name"),
    ("stages: {a: {flags: {}}}\ngated: {power_on: a}", "at least power_off and power_on"),
    ("stages: {a: {flags: {}}}\ngated: {power_off: a, power_on: a, cook: a}", "'gated' maps roles"),
    ("stages: {}", "empty"),
    ("stages: [", "not valid YAML"),
])
def test_a_recipe_that_cannot_run_is_refused_naming_the_file(tmp_path, text, message):
    from agents import recipe

    path = _recipe(tmp_path / "r.yml", text)
    with pytest.raises(ValueError, match=message) as e:
        recipe.load(path, tuple(f.name for f in dataclasses.fields(agent_config.Args)))
    assert str(path) in str(e.value)


@pytest.mark.slow
def test_a_resumed_run_goes_on_with_its_comfort_ramp_where_it_was(tmp_path):
    """The ramped comfort stage's start is saved with the run: a resumed run ramps on from it
    instead of starting the ramp again at the resumed step."""
    preset = (agent_config.HYPERPARAMS_DIR / "ppo_scratch.yml").read_text()
    ramped = tmp_path / "ramped.yml"
    ramped.write_text(preset.replace("curriculum: randomized_then_comfort",
                                     "curriculum: randomized_then_ramped_comfort"))
    assert ramped.read_text() != preset
    out = tmp_path / "run"
    smoke_train(out, "--hyperparams", str(ramped), "--start-stage", "comfort", steps=512, checkpoint_freq=512)
    assert folder.read_training_state(out / "training_state.pth")["extra"] == {"curriculum_stage": 1,
                                                                           "curriculum_stage_start": 0}
    train.main(["--resume", str(out), "--total-timesteps", "1024", "--no-progress-bar"])
    state = folder.read_training_state(out / "training_state.pth")
    assert state["extra"] == {"curriculum_stage": 1, "curriculum_stage_start": 0}
    assert state["num_timesteps"] == 1024


def test_the_launch_preset_trains_on_ddctlaunch_with_launch_arguments(tmp_path):
    """The preset's section names its env: a launch run builds DDCTLaunch-v0 with its own
    arguments, writes env_id into config.json and reads it back; shift flags are refused."""
    cfg = agent_config.RunConfig.build(agent_config.parse_args(["--preset", "launch", "--out", str(tmp_path / "a")]))
    assert cfg.env_id == "DDCTLaunch-v0" and cfg.curriculum is None
    assert set(cfg.env_kwargs) == {"pedal_range", "randomize", "action_mode", "reward_weights"}
    assert cfg.reward_weights.temperature > 0 and cfg.env_kwargs["action_mode"] == "shift"
    data = cfg.to_json()
    assert data["env_id"] == "DDCTLaunch-v0" and "shifts" not in data["env_kwargs"]
    again = agent_config.RunConfig.from_json(json.loads(json.dumps(data)))
    assert again.env_id == cfg.env_id and again.differences(cfg) == []
    shift = agent_config.RunConfig.build(agent_config.parse_args(["--out", str(tmp_path / "b")]))
    assert shift.env_id == "DDCTShift-v0" and "env_id" not in shift.to_json()
    for flags in (["--shifts", "1-2"], ["--power-off-share", "0.2"]):
        with pytest.raises(ValueError, match="shapes DDCTShift-v0's shifts"):
            agent_config.RunConfig.build(agent_config.parse_args(["--preset", "launch", *flags,
                                                                  "--out", str(tmp_path / "c")]))
    replayed = agent_config.RunConfig.build(agent_config.parse_args(["--preset", "launch", "--replay-hard", "0.25",
                                                                     "--out", str(tmp_path / "d")]))
    assert replayed.env_kwargs["replay_hard"] == 0.25  # hard launches come back (DDCTLaunch-v0's vector env)


@pytest.mark.slow
def test_launch_smoke_run_is_a_launch_agent(tmp_path):
    from agents.policies import launch_agent

    out = tmp_path / "launch"
    train.main(["--preset", "launch", "--total-timesteps", "1024", "--n-envs", "8", "--eval-freq", "1024",
                "--checkpoint-freq", "0", "--out", str(out), "--no-progress-bar", "--torch-threads", "1"])
    config = json.loads((out / "config.json").read_text())
    assert config["finished"] and config["env_id"] == "DDCTLaunch-v0" and "below_front" in config["validation"]
    policy, env_kwargs = launch_agent(str(out))
    assert env_kwargs == {"action_mode": "shift"}
    assert policy.model.observation_space.shape == (23,)  # the shift frame with the temperature estimates


def test_launch_suites_refuse_a_shift_agent():
    from agents.policies import launch_agent

    with pytest.raises(ValueError, match="is not a DDCTLaunch-v0 agent"):
        launch_agent(str(agent_config.Path(__file__).parents[1] / "agents" / "pretrained" / "ppo_scratch"))


def test_a_shielded_run_trains_validates_and_acts_through_the_shield(tmp_path):
    """--shield puts the safety shield into the run's env arguments (and only then): the run trains
    and validates through it, and its agent is evaluated through it."""
    from agents.policies import make_policy

    plain = agent_config.RunConfig.build(agent_config.parse_args(["--out", str(tmp_path / "a")]))
    assert "shield" not in plain.env_kwargs and "shield" not in plain.to_json()["env_kwargs"]
    launch = agent_config.RunConfig.build(agent_config.parse_args(["--preset", "launch", "--shield",
                                                                   "--out", str(tmp_path / "b")]))
    assert launch.env_kwargs["shield"] is True
    out = tmp_path / "shielded"
    smoke_train(out, "--shield", steps=512, eval_freq=512)
    config = json.loads((out / "config.json").read_text())
    assert config["env_kwargs"]["shield"] is True and config["args"]["shield"] is True and config["finished"]
    assert agent_config.RunConfig.from_json(config).env_kwargs["shield"] is True
    _, _, env_kwargs = make_policy(str(out))
    assert env_kwargs == {"action_mode": "shift", "shield": True}
    scenarios = suites.load("standard")[:2]
    policy, wrap, _ = make_policy(str(out))
    result = rollout(policy, scenarios, env_kwargs, wrap=wrap, trace_keys=(*TRACE_KEYS, "shield_active"))
    assert np.isfinite(np.nanmean(result.traces["shield_active"]))  # the env ran with the shield on
