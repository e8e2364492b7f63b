"""The baseline policies: the paper's controller reproduces the paper's shifts and covers the
standard set, beats the open-loop ramp, survives domain randomization, and its time_scale knob
traces a jerk-versus-friction-work front. Every scenario set runs as one batch."""

import gymnasium
import numpy as np
import pytest

import ddct_gym  # noqa: F401
from baselines import OpenLoopRamp, PaperController
from ddct_gym.rollout import rollout
from ddct_gym.scenarios import SHIFTS, scenario_dicts

PAPER = [dict(shift="1-2", pedal=0.3, speed_kmh=17.51), dict(shift="2-1", pedal=0.3, speed_kmh=7.069)]
STANDARD = scenario_dicts(SHIFTS, (0.0, 0.3, 0.6, 0.9))
SCALES = (0.5, 0.6, 0.8, 1.0, 1.25, 1.6, 2.0)


@pytest.fixture(scope="module")
def standard():
    return rollout(PaperController(), STANDARD)


def test_paper_shifts_smooth_fast_and_cheap():
    result = rollout(PaperController(), PAPER)
    out = result.metrics
    assert out["success"].all(), result.failure
    assert (out["peak_jerk"] < 5.0).all(), out["peak_jerk"]
    assert (out["shift_duration"] <= 1.0).all(), out["shift_duration"]
    assert out["friction_work_norm"][0] <= 1.5, out["friction_work_norm"]
    for tr in (result.trace(0), result.trace(1)):
        for key in ("time", "omega_e", "omega_cl1", "omega_cl2", "F1", "F2", "T_out", "jerk", "throttle", "v"):
            assert np.isfinite(tr[key]).all() and tr[key].shape == tr["time"].shape
        # the episode ends after the throttle is back at the driver's pedal
        assert abs(tr["throttle"][-1] - 0.3) <= 0.02


def test_standard_set_all_succeed_within_the_comfort_bound(standard):
    m = standard.metrics
    bad = [(s["shift"], s["pedal"], f) for s, ok, f in zip(STANDARD, m["success"], standard.failure, strict=True)
           if not ok]
    assert not bad
    assert (m["peak_jerk"] <= 10.0).all(), m["peak_jerk"].max()
    assert all(f == "" for f in standard.failure)  # no stall, over-rev or timeout


def test_beats_the_open_loop_ramp(standard):
    ramp = rollout(OpenLoopRamp(), STANDARD).metrics
    assert standard.metrics["peak_jerk"].mean() < 0.5 * ramp["peak_jerk"].mean()


def test_completes_every_shift_under_domain_randomization():
    seeded = [{**s, "seed": 12345 + i} for i, s in enumerate(STANDARD)]
    out = rollout(PaperController(), seeded, env_kwargs={"randomize": True}).metrics
    assert out["success"].all(), [(s["shift"], s["pedal"]) for s, ok in zip(STANDARD, out["success"], strict=True)
                                  if not ok]


def test_time_scale_traces_a_front():
    jerk, work = [], []
    for ts in SCALES:
        result = rollout(PaperController(time_scale=ts), STANDARD)
        out = result.metrics
        assert out["success"].all(), (ts, result.failure)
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
    env = gymnasium.make("DDCTShift-v0", action_mode="absolute", randomize=False)  # as rollout runs it
    policy = PaperController()
    obs, _ = env.reset(seed=3, options=PAPER[0])
    done, info = False, {}
    while not done:
        obs, _, term, trunc, info = env.step(policy.predict(obs)[0])
        done = term or trunc
    batched = rollout(PaperController(), [PAPER[1], PAPER[0], PAPER[1]]).metrics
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


def test_gains_hold_the_phase_thresholds_grid_deadline_margins_and_estimator_bounds():
    """The behaviour-shaping numbers are gains: changing one changes the shifts it shapes."""
    from baselines import PaperGains

    g = PaperGains()
    assert (g.ipn_lock_share, g.ipo_lock_share, g.t_ipo_step, g.t_ipo_count) == (0.3, 0.5, 0.08, 40)
    assert (g.deadline_hb_room, g.deadline_tpl_min, g.deadline_hb_min) == (0.2, 0.15, 0.1)
    assert (g.mu_min_slip, g.mu_ratio_min, g.mu_ratio_max) == (2.0, 0.6, 1.6)
    base = rollout(PaperController(), STANDARD).metrics["friction_work"]
    for name, value in (("ipn_lock_share", 1.2), ("ipo_lock_share", 0.9), ("t_ipo_step", 0.2),
                        ("deadline_hb_room", 0.6), ("mu_ratio_max", 1.0), ("mu_min_slip", 20.0)):
        changed = rollout(PaperController(**{name: value}), STANDARD).metrics["friction_work"]
        assert not np.array_equal(changed, base), name


def test_replan_leaves_the_other_sub_envs_exactly_as_they_were():
    env = gymnasium.make_vec("DDCTShift-v0", num_envs=3)
    obs, _ = env.reset(seed=0, options={"scenarios": [PAPER[0], PAPER[1], PAPER[0]]})
    policy, alone, slow = PaperController(), PaperController(), PaperController(time_scale=0.5)
    policy.predict(obs)
    unchanged = alone.predict(obs)[0]
    slow.predict(obs)
    before = policy.shift.copy()
    first = policy.replan(obs, np.array([True, False, False]), 0.5)
    assert (first[1:] == 0).all() and policy.shift.time_scale.tolist() == [0.5, 1.0, 1.0]
    for name in ("t0", "dur", "Tn1", "integ", "k_mu", "c_grid"):
        np.testing.assert_array_equal(getattr(policy.shift, name)[1:], getattr(before, name)[1:])
    np.testing.assert_array_equal(first[0], PaperController(time_scale=0.5).predict(obs)[0][0])
    obs, *_ = env.step(np.concatenate((first[:1], unchanged[1:])))
    for _ in range(30):  # the sub-envs outside the mask act as if no replan had happened,
        action, unchanged = policy.predict(obs)[0], alone.predict(obs)[0]
        np.testing.assert_array_equal(action[1:], unchanged[1:])
        # and the replanned one as if its plan had been the slower one from the start
        np.testing.assert_array_equal(action[0], slow.predict(obs)[0][0])
        obs, *_ = env.step(action)


def test_sync_on_crossing_closes_a_landing_that_crossed_synchronism_without_locking():
    """A low-pedal 3-2 in the shift frame crosses synchronism too fast for the landing's small
    capacity: the frozen defaults hold the slip off synchronism until the time limit, the gain
    closes the clutch."""
    from ddct_gym.env import DDCTShiftEnv

    outcome = {}
    for crossing in (False, True):
        env, controller = DDCTShiftEnv(action_mode="shift"), PaperController(sync_on_crossing=crossing)
        obs, info = env.reset(seed=0, options={"shift": "3-2", "speed_kmh": 15.49, "pedal": 0.069})
        done = False
        while not done:
            obs, _, done, _, info = env.step(controller.predict(obs)[0])
        outcome[crossing] = (info["success"], info["time"])
    assert outcome[False] == (False, 2.0)
    assert outcome[True][0] and outcome[True][1] < 1.0
