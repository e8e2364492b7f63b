"""The baseline policies: the paper's controller reproduces the paper's shifts and covers the
standard set, beats the open-loop ramp, survives domain randomization, and its time_scale knob
traces a jerk-versus-friction-work front. Every scenario set runs as one batch."""

import gymnasium
import numpy as np
import pytest

import ddct_gym  # noqa: F401
from baselines import OpenLoopRamp, PaperController
from baselines.rollout import rollout
from ddct_gym.scenarios import SHIFTS, scenario_dicts

PAPER = [dict(shift="1-2", pedal=0.3, speed_kmh=17.51), dict(shift="2-1", pedal=0.3, speed_kmh=7.069)]
STANDARD = scenario_dicts(SHIFTS, (0.0, 0.3, 0.6, 0.9))
SCALES = (0.5, 0.6, 0.8, 1.0, 1.25, 1.6, 2.0)


@pytest.fixture(scope="module")
def standard():
    return rollout(PaperController(), STANDARD)


def test_paper_shifts_smooth_fast_and_cheap():
    out = rollout(PaperController(), PAPER, traces=2)
    assert out["success"].all(), out["failure"]
    assert (out["peak_jerk"] < 5.0).all(), out["peak_jerk"]
    assert (out["shift_duration"] <= 1.0).all(), out["shift_duration"]
    assert out["friction_work_norm"][0] <= 1.5, out["friction_work_norm"]
    for tr in out["traces"]:
        for key in ("time", "omega_e", "omega_cl1", "omega_cl2", "F1", "F2", "T_out", "jerk", "throttle", "v"):
            assert np.isfinite(tr[key]).all() and tr[key].shape == tr["time"].shape
        # the episode ends after the throttle is back at the driver's pedal
        assert abs(tr["throttle"][-1] - 0.3) <= 0.02


def test_standard_set_all_succeed_within_the_comfort_bound(standard):
    bad = [(s["shift"], s["pedal"], f) for s, ok, f in zip(STANDARD, standard["success"], standard["failure"],
                                                           strict=True) if not ok]
    assert not bad
    assert (standard["peak_jerk"] <= 10.0).all(), standard["peak_jerk"].max()
    assert all(f == "" for f in standard["failure"])  # no stall, over-rev or timeout


def test_beats_the_open_loop_ramp(standard):
    ramp = rollout(OpenLoopRamp(), STANDARD)
    assert standard["peak_jerk"].mean() < 0.5 * ramp["peak_jerk"].mean()


def test_completes_every_shift_under_domain_randomization():
    out = rollout(PaperController(), STANDARD, seed=12345, env_kwargs={"randomize": True})
    assert out["success"].all(), [(s["shift"], s["pedal"]) for s, ok in zip(STANDARD, out["success"], strict=True)
                                  if not ok]


def test_time_scale_traces_a_front():
    jerk, work = [], []
    for ts in SCALES:
        out = rollout(PaperController(time_scale=ts), STANDARD)
        assert out["success"].all(), (ts, out["failure"])
        jerk.append(out["peak_jerk"].mean())
        work.append(out["friction_work"].mean())
    # more aggressive (smaller time_scale): more jerk, less friction work
    assert all(np.diff(jerk) < 0), jerk
    assert all(np.diff(work) > 0), work


def test_predict_api_single_and_batched():
    env = gymnasium.make("DDCTShift-v0")
    obs, _ = env.reset(seed=0, options=dict(shift="3-4", pedal=0.5))
    for policy in (PaperController(), OpenLoopRamp()):
        action, state = policy.predict(obs)
        assert action.shape == (3,) and action.dtype == np.float32 and state is None
        assert env.action_space.contains(action)
        batch, _ = policy.predict(np.stack([obs] * 5), episode_start=np.ones(5, dtype=bool))
        assert batch.shape == (5, 3) and batch.dtype == np.float32
        np.testing.assert_array_equal(batch, np.broadcast_to(batch[0], batch.shape))
    with pytest.raises(ValueError):
        PaperController(time_scale=0.0)
    with pytest.raises(ValueError):
        PaperController(not_a_gain=1.0)


def test_single_env_episode_matches_the_batched_run():
    """A sub-env's actions depend only on its own observations (per-env state, any batch size)."""
    env = gymnasium.make("DDCTShift-v0")
    policy = PaperController()
    obs, _ = env.reset(seed=3, options=PAPER[0])
    done, info = False, {}
    while not done:
        obs, _, term, trunc, info = env.step(policy.predict(obs)[0])
        done = term or trunc
    batched = rollout(PaperController(), [PAPER[1], PAPER[0], PAPER[1]])
    assert info["success"]
    assert info["peak_jerk"] == pytest.approx(batched["peak_jerk"][1], rel=1e-9)
    assert info["friction_work"] == pytest.approx(batched["friction_work"][1], rel=1e-9)


def test_autoreset_restarts_the_plan():
    """On the native vector env a finished sub-env autoresets; the controller replans it."""
    env = gymnasium.make_vec("DDCTShift-v0", num_envs=2)
    policy = PaperController()
    obs, _ = env.reset(seed=0, options={"scenarios": [PAPER[1], PAPER[0]]})
    ends = np.zeros(2, dtype=int)
    success = np.zeros(2, dtype=int)
    for _ in range(260):
        obs, _, term, trunc, info = env.step(policy.predict(obs)[0])
        ended = term | trunc
        ends += ended
        if ended.any():
            success += ended & info["final_info"]["success"]
    assert ends[0] >= 2 and (success == ends).all()


def test_tempo_oracle_allocations_rank_as_they_must():
    from baselines.tempo_oracle import allocations

    rng = np.random.default_rng(0)
    jerk, work = rng.uniform(0, 12, (5, 30)), rng.uniform(500, 3000, (5, 30))
    groups = [list(range(k, k + 5)) for k in range(0, 30, 5)]
    oracle, by_group = allocations(jerk, work, groups, lam=100.0)
    cost = work + 100.0 * jerk + 1e9 * (jerk > 10.0)
    cols = np.arange(30)
    single = cost.sum(axis=1).min()
    assert cost[oracle, cols].sum() <= cost[by_group, cols].sum() <= single
    for idx in groups:
        assert len(set(by_group[idx])) == 1
