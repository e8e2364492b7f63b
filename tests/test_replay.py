"""Hard-shift replay: the vector env starts shifts that failed or peaked too high again."""

from __future__ import annotations

import numpy as np
import pytest

from ddct_gym.env import DDCTShiftVectorEnv
from ddct_gym.params import DDCTParams
from ddct_gym.scenarios import HardShiftReplay, ScenarioDistribution

P = DDCTParams()
STALL = np.array([[1.0, 1.0, 0.0]], dtype=np.float32)  # shift mode: release the old clutch, never close the new one


def _scenarios(n: int) -> list:
    rng = np.random.default_rng(0)
    return [ScenarioDistribution().draw(rng, P) for _ in range(n)]


def test_the_pool_keeps_the_newest_and_gives_each_scenario_out_once():
    replay = HardShiftReplay(1.0, size=3, max_replays=2, seed=0)
    first, *rest = _scenarios(5)
    replay.add([first, *rest], [0, 0, 0, 1, 2])
    # the last has been replayed twice already: dropped; of the others the newest three stay
    expected = [(rest[0], 0), (rest[1], 0), (rest[2], 1)]
    assert replay.pool == expected
    taken = replay.take(5)
    assert sorted((id(s), r) for s, r in taken[:3]) == sorted((id(s), r) for s, r in expected)
    assert taken[3:] == [None, None] and replay.pool == []
    never = HardShiftReplay(0.0, seed=0)
    never.add(rest, [0] * len(rest))
    assert never.take(4) == [None] * 4 and len(never.pool) == len(rest)


def test_failed_shifts_start_again_in_the_next_autoresets():
    env = DDCTShiftVectorEnv(4, replay_hard=1.0, action_mode="shift", randomize=True)
    env.reset(seed=3, options={"shift": "2-1", "pedal": 0.0})  # open clutches stall it within 0.5 s
    restarts, most = 0, 0
    for _ in range(300):
        before, replays_before = list(env.core.scenarios), env._replays.copy()
        _, _, terminated, _, info = env.step(np.repeat(STALL, 4, axis=0))
        most = max(most, int(env._replays.max()))
        idx = np.flatnonzero(terminated)
        if not len(idx):
            continue
        assert not info["final_info"]["success"][idx].any()
        # with share 1 every failed shift starts again at once, in some ended sub-env, until it
        # has been replayed three times
        again = [i for i in idx if env._replays[i] > 0]
        assert sorted(id(env.core.scenarios[i]) for i in again) == \
            sorted(id(before[i]) for i in idx if replays_before[i] < 3)
        assert all(env._replays[i] == replays_before[j] + 1 for i in again for j in idx
                   if env.core.scenarios[i] is before[j])
        restarts += len(idx)
    assert restarts >= 8 and most == 3


def test_replay_off_changes_nothing_and_on_is_seeded():
    def run(**kwargs):
        env = DDCTShiftVectorEnv(6, action_mode="shift", randomize=True, **kwargs)
        obs, _ = env.reset(seed=11)
        rng, out = np.random.default_rng(0), [obs]
        for _ in range(250):
            actions = np.where(np.arange(6)[:, None] < 3, STALL, rng.uniform(-1, 1, (6, 3))).astype(np.float32)
            out.append(env.step(actions)[0])
        return np.array(out)

    np.testing.assert_array_equal(run(), run(replay_hard=0.0))
    on = run(replay_hard=0.5)
    np.testing.assert_array_equal(on, run(replay_hard=0.5))
    assert not np.array_equal(on, run())


@pytest.mark.parametrize("bad", [-0.1, 1.5, float("nan"), "half", None])
def test_replay_share_is_checked(bad):
    with pytest.raises(ValueError, match="replay_hard"):
        DDCTShiftVectorEnv(2, replay_hard=bad)


def test_the_single_env_refuses_replay():
    import gymnasium

    with pytest.raises(ValueError, match="replay_hard is an option of the vector env"):
        gymnasium.make("DDCTShift-v0", replay_hard=0.5)


def test_a_replayed_car_survives_the_table_compaction():
    """A reset batch that starts again a car whose step matrices are in the table, while the
    table is full enough to be compacted, keeps that car's matrices (a replayed shift does this)."""
    env = DDCTShiftVectorEnv(2, action_mode="shift", randomize=True)
    env.reset(seed=0)
    core, rngs = env.core, env.rngs
    while len(core.driveline._keys) < 1024:  # new cars on sub-env 1 fill the table
        core.reset(np.array([1]), rngs[1:], [None])
    again = core.scenarios[1]
    core.reset(np.array([0, 1]), rngs, [None, None], [None, again])  # a new car: the table is compacted
    assert core.scenarios[1] is again and len(core.driveline._keys) < 1024
    fresh = DDCTShiftVectorEnv(1, action_mode="shift", randomize=True)
    fresh.reset(seed=0)
    fresh.core.reset(np.array([0]), fresh.rngs, [None], [again])
    action = np.array([[0.3, -0.2, 0.0]], dtype=np.float32)
    np.testing.assert_array_equal(env.step(np.repeat(action, 2, axis=0))[0][1], fresh.step(action)[0][0])
