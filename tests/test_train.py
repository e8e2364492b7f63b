"""train.py end to end at smoke scale: PPO and SAC through the SB3 adapter, save/load, resume."""

import json

import numpy as np
import pytest

import train
from agents.loading import load_agent
from ddct_gym import suites
from ddct_gym.rollout import rollout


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


def test_ppo_smoke_run_writes_an_agent_folder(ppo_run):
    for name in ("model.zip", "vecnormalize.pkl", "config.json", "progress.csv", "learning_curve.png"):
        assert (ppo_run / name).exists(), name
    config = json.loads((ppo_run / "config.json").read_text())
    assert config["algo"] == "ppo" and config["residual"] is False
    assert config["env_kwargs"]["shifts"] == ["1-2", "2-1"]
    assert config["timing"]["steps"] >= 2048 and 0 < config["timing"]["env_share"] < 1
    assert set(config["validation"]) >= {"success_rate", "peak_jerk_mean", "friction_work_mean", "below_front"}
    assert np.isfinite(config["validation"]["below_front"])
    assert "validation/success_rate" in (ppo_run / "progress.csv").read_text()


def test_saved_agent_reloads_with_identical_deterministic_predictions(ppo_run):
    from stable_baselines3 import PPO

    policy, wrap, _ = load_agent(ppo_run)
    assert wrap is None
    obs = np.random.default_rng(0).uniform(-1, 1, size=(16, 18)).astype(np.float32)
    again = PPO.load(ppo_run / "model.zip", device="cpu")
    a1, _ = policy.predict(obs, deterministic=True)
    a2, _ = again.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a1, a2)
    result = rollout(policy, suites.load("paper"))
    assert result.metrics["peak_jerk"].shape == (2,) and np.isfinite(result.metrics["friction_work"]).all()


def test_resume_continues_the_step_count(ppo_run, tmp_path):
    checkpoint = ppo_run / "checkpoints" / "ppo_1024_steps.zip"
    assert checkpoint.exists()
    train.main(["--algo", "ppo", "--total-timesteps", "3072", "--n-envs", "8", "--eval-freq", "0",
                "--checkpoint-freq", "0", "--resume", str(checkpoint), "--out", str(tmp_path), "--no-progress-bar",
                "--shifts", "1-2,2-1", "--torch-threads", "1"])
    timing = json.loads((tmp_path / "config.json").read_text())["timing"]
    assert timing["total_timesteps"] >= 3072
    assert timing["steps"] == timing["total_timesteps"] - 1024


def test_sac_smoke_run(tmp_path):
    hp = tmp_path / "sac.yml"
    hp.write_text("DDCTShift-v0:\n  policy: MlpPolicy\n  learning_starts: 256\n  batch_size: 64\n  buffer_size: 5000\n"
                  "  train_freq: 1\n  gradient_steps: 1\n  normalize: \"{'norm_obs': False, 'norm_reward': True}\"\n"
                  "  policy_kwargs: \"dict(net_arch=[32, 32])\"\n")
    train.main(["--algo", "sac", "--total-timesteps", "800", "--n-envs", "8", "--eval-freq", "0",
                "--checkpoint-freq", "0", "--hyperparams", str(hp), "--out", str(tmp_path / "sac"),
                "--no-progress-bar", "--torch-threads", "1"])
    policy, _, config = load_agent(tmp_path / "sac")
    assert config["algo"] == "sac" and config["timing"]["steps"] >= 800
    action, _ = policy.predict(np.zeros((3, 18), dtype=np.float32))
    assert action.shape == (3, 3) and np.all(np.abs(action) <= 1)


def test_training_refuses_evaluation_seeds():
    with pytest.raises(SystemExit):
        train.parse_args(["--seed", str(suites.EVAL_SEED_BASE)])


def test_reward_weight_overrides():
    w = train.reward_weights("time=0.002, friction_work=1.0")
    assert w.time == 0.002 and w.friction_work == 1.0 and w.jerk == train.RewardWeights().jerk
    with pytest.raises(SystemExit):
        train.reward_weights("speed=3")


def test_residual_tempo_smoke_run(tmp_path):
    smoke_train(tmp_path, "--algo", "ppo", "--residual", "--residual-tempo", "0.5,2")
    policy, wrap, config = load_agent(tmp_path)
    assert config["residual_tempo"] == [0.5, 2.0]
    result = rollout(policy, suites.load("paper"), wrap=wrap)
    assert result.metrics["success"].all()
    with pytest.raises(SystemExit):
        train.parse_args(["--residual-tempo", "0.5,2"])  # needs --residual


def test_plan_masked_policy_scores_plan_actions_only_where_the_plan_is_set(tmp_path):
    import torch as th

    from agents.plan_policy import PlanMaskedPolicy

    smoke_train(tmp_path, "--algo", "ppo", "--residual", "--residual-tempo", "0.5,2", "--residual-release", "0.1",
                "--plan-mask", "--peak-jerk-weight", "0.3")
    policy, wrap, config = load_agent(tmp_path)
    model = policy.model
    assert isinstance(model.policy, PlanMaskedPolicy) and model.policy.n_plan == 2
    assert config["residual_plan_flag"] and config["shaping"]["peak_jerk_weight"] == 0.3
    obs = th.zeros(4, model.observation_space.shape[0])
    obs[:2, -1] = 1.0  # rows 0, 1: the plan is pending
    actions = th.zeros(4, 5)
    moved = actions.clone()
    moved[:, 3:] = 0.7  # other plan entries
    _, logp, entropy = model.policy.evaluate_actions(obs, actions)
    _, logp_moved, _ = model.policy.evaluate_actions(obs, moved)
    assert (logp_moved[:2] != logp[:2]).all()
    assert th.equal(logp_moved[2:], logp[2:])
    log_std = model.policy.log_std.detach()
    per_entry = 0.5 + 0.5 * np.log(2 * np.pi) + log_std.numpy()
    np.testing.assert_allclose(entropy.detach().numpy(), [per_entry.sum()] * 2 + [per_entry[:3].sum()] * 2, rtol=1e-5)
    result = rollout(policy, suites.load("paper"), wrap=wrap)
    assert result.metrics["success"].all()


def test_plan_only_smoke_run_learns_one_plan_per_shift(tmp_path):
    from agents.residual import PlanPolicy

    smoke_train(tmp_path, "--algo", "ppo", "--residual", "--residual-tempo", "0.3,2", "--residual-release", "0.15",
                "--plan-only", "--peak-jerk-weight", "0.3", steps=64, n_envs=16, eval_freq=32)
    policy, wrap, config = load_agent(tmp_path)
    assert config["plan_only"] and isinstance(policy, PlanPolicy)
    assert policy.plan_policy.model.action_space.shape == (2,)
    assert config["timing"]["total_timesteps"] == 64  # shifts, one step each
    rows = (tmp_path / "progress.csv").read_text()
    assert "rollout/ep_len_mean" in rows and "validation/friction_work_mean" in rows
    result = rollout(policy, suites.load("paper"), wrap=wrap)
    assert result.metrics["success"].all()
    with pytest.raises(SystemExit):
        train.parse_args(["--residual", "--plan-only"])  # needs --residual-tempo


def test_learning_curves_against_steps_or_wall_clock_minutes(tmp_path):
    from agents.curves import plot, series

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


def test_correction_on_a_learned_plan(tmp_path):
    from agents.residual import PlannedResidual

    planner = tmp_path / "planner"
    smoke_train(planner, "--algo", "ppo", "--residual", "--residual-tempo", "0.3,2", "--residual-release", "0.15",
                "--plan-only", steps=64, n_envs=16)
    agent = tmp_path / "agent"
    smoke_train(agent, "--algo", "ppo", "--residual", "--residual-planner", str(planner))
    policy, wrap, config = load_agent(agent)
    assert config["residual_tempo"] == [0.3, 2.0] and config["residual_release"] == 0.15
    assert policy.model.action_space.shape == (3,)
    scenarios = suites.load("paper")
    envs = []
    result = rollout(policy, scenarios, wrap=lambda venv: envs.append(wrap(venv)) or envs[-1])
    assert isinstance(envs[0], PlannedResidual) and result.metrics["success"].all()
    # the plan a shift runs with is the planner's choice for its first observation
    from ddct_gym.env import DDCTShiftVectorEnv

    env = wrap(DDCTShiftVectorEnv(num_envs=4))
    first, _ = env.reset(seed=0)
    env.step(np.zeros((4, 3), dtype=np.float32))
    plan_policy, _, _ = load_agent(planner)
    np.testing.assert_array_equal(env.env._plan_action, plan_policy.predict(first)[0][:, 3:])
    with pytest.raises(ValueError, match="residual actions"):
        env.step(np.zeros((4, 5), dtype=np.float32))
    with pytest.raises(SystemExit):
        train.parse_args(["--residual", "--residual-planner", str(planner), "--residual-tempo", "0.3,2"])


def test_front_curve_measures_every_checkpoint_against_the_front(tmp_path, monkeypatch, capsys):
    import sys

    from agents import front_curve

    run = tmp_path / "run"
    smoke_train(run, "--algo", "ppo", "--residual", "--residual-tempo", "0.3,2", "--plan-only", steps=128, n_envs=16,
                checkpoint_freq=64)
    found = front_curve.checkpoints(run)
    assert [steps for steps, *_ in found] == [64, 128] and all(m.exists() and n.exists() for _, m, n in found)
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


def test_validation_measures_the_paper_controller_on_its_own_front():
    from types import SimpleNamespace

    from baselines import PaperController

    env_kwargs = {"shifts": train.shift_list("all"), "pedal_range": (0.0, 1.0), "randomize": True}
    validation = train.Validation(env_kwargs, None, {})
    no_normalization = SimpleNamespace(norm_obs=False, clip_obs=10.0, epsilon=1e-8)
    default = validation(PaperController(), no_normalization)  # time_scale 1 is a point of the front
    assert default["n"] == 40 and default["below_front"] == pytest.approx(0.0, abs=1e-12)
    faster = validation(PaperController(time_scale=0.7), no_normalization)
    assert faster["below_front"] == pytest.approx(0.0, abs=1e-12)
    assert faster["peak_jerk_mean"] > default["peak_jerk_mean"]
