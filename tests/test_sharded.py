"""The sharded vector env (``workers=K``) equals the one-process env to the bit, forwards its
setters, refuses bad input as the one-process env does and fails loudly, never hangs, when a
worker dies."""

import os
import signal
import time

import gymnasium as gym
import numpy as np
import pytest

import ddct_gym  # noqa: F401  (registers DDCTShift-v0)
from ddct_gym.env import DDCTShiftVectorEnv, ResetNeededError
from ddct_gym.sharded import ShardedShiftVectorEnv, shard_sizes


def assert_same(x, y, path="out"):
    """``x`` and ``y`` equal exactly: dict keys in order, array dtypes, shapes and values."""
    if isinstance(x, dict):
        assert list(x) == list(y), path
        for k in x:
            assert_same(x[k], y[k], f"{path}[{k!r}]")
    elif isinstance(x, tuple | list):
        assert len(x) == len(y), path
        for i, (u, v) in enumerate(zip(x, y, strict=True)):
            assert_same(u, v, f"{path}[{i}]")
    elif isinstance(x, np.ndarray) and x.dtype == object:
        assert isinstance(y, np.ndarray) and y.dtype == object and x.shape == y.shape, path
        for i, (u, v) in enumerate(zip(x, y, strict=True)):
            assert_same(u, v, f"{path}[{i}]")
    elif isinstance(x, np.ndarray):
        assert isinstance(y, np.ndarray), path
        assert (x.dtype, x.shape) == (y.dtype, y.shape), path
        assert np.array_equal(x, y, equal_nan=True), path
    else:
        assert type(x) is type(y) and x == y, path


def run_both(one, sharded, steps, seed, options=None, action_seed=0):
    """Reset both envs alike, step them with the same random actions, compare every output;
    the number of sub-env episodes that ended."""
    assert_same(one.reset(seed=seed, options=options), sharded.reset(seed=seed, options=options))
    rng = np.random.default_rng(action_seed)
    ended = 0
    for _ in range(steps):
        action = rng.uniform(-1.1, 1.1, size=(one.num_envs, 3)).astype(np.float32)
        out = one.step(action)
        assert_same(out, sharded.step(action))
        ended += int(np.count_nonzero(out[2] | out[3]))
    return ended


@pytest.fixture(scope="module")
def randomized():
    """The registered task with randomized cars, in one process and in two shards (7 = 4 + 3)."""
    kwargs = {"randomize": True, "max_episode_steps": 60}
    one = gym.make_vec("DDCTShift-v0", num_envs=7, **kwargs)
    sharded = gym.make_vec("DDCTShift-v0", num_envs=7, workers=2, **kwargs)
    yield one, sharded
    sharded.close()


def test_shard_sizes_give_the_remainder_to_the_first_shards():
    assert shard_sizes(7, 2) == [4, 3]
    assert shard_sizes(10, 4) == [3, 3, 2, 2]
    assert sum(shard_sizes(4096, 3)) == 4096


def test_workers_one_is_the_one_process_env():
    env = gym.make_vec("DDCTShift-v0", num_envs=3, workers=1)
    assert type(env.unwrapped) is DDCTShiftVectorEnv


def test_sharded_equals_one_process_over_autoresets_randomized(randomized):
    one, sharded = randomized
    assert isinstance(sharded.unwrapped, ShardedShiftVectorEnv)
    assert sharded.metadata["autoreset_mode"] == one.metadata["autoreset_mode"]
    assert sharded.observation_space == one.observation_space and sharded.action_space == one.action_space
    ended = run_both(one, sharded, 320, seed=11)
    assert ended > 30  # successes, failures and truncations at 60 steps: many autoresets


def test_sharded_equals_one_process_with_options_seed_list_and_reset_mask(randomized):
    one, sharded = randomized
    scenarios = [{"shift": s, "pedal": p} for s, p in zip(("1-2", "3-2", "2-3", "6-5", "4-5", "2-1", "5-6"),
                                                           (0.3, 0.0, 0.8, 0.5, 0.2, 0.6, 1.0), strict=True)]
    scenarios[4] = None  # drawn
    run_both(one, sharded, 300, seed=[5, 4, 7, 2, 9, 8, 1], options={"scenarios": scenarios}, action_seed=1)
    # every sub-env's autoresets reuse its own scenario: sub-env 6 (worker 1) always shifts 5-6
    run_both(one, sharded, 0, seed=None, options={"reset_mask": [False, True, False, False, True, True, False]})
    run_both(one, sharded, 120, seed=3, options={"shift": "2-3"}, action_seed=2)


def test_registered_default_task_is_bit_identical():
    one = gym.make_vec("DDCTShift-v0", num_envs=5)
    sharded = gym.make_vec("DDCTShift-v0", num_envs=5, workers=3)  # 2 + 2 + 1
    try:
        assert run_both(one, sharded, 300, seed=0) > 0
        assert sharded.unwrapped.impossible_redraws == one.unwrapped.impossible_redraws
        assert_same(one.unwrapped.initial_action(), sharded.unwrapped.initial_action())
    finally:
        sharded.close()


def test_setters_are_forwarded_to_every_shard(randomized):
    one, sharded = randomized
    for env in (one, sharded):
        env.reset(seed=2)
        env.unwrapped.set_distribution(shifts=("2-1",), pedal_range=(0.5, 0.6))
        env.unwrapped.set_reward_weights({"progress": 100.0, "jerk": 0.5})
    run_both(one, sharded, 200, seed=4, action_seed=3)
    shifts = sharded.reset(seed=1)[1]["shift"]
    assert set(shifts.tolist()) == {"2-1"}  # both shards draw the new distribution
    for env in (one, sharded):
        env.unwrapped.set_distribution(shifts=("1-2", "4-3"), pedal_range=(0.0, 1.0))
        env.unwrapped.set_reward_weights({})


def errors(call):
    with pytest.raises(Exception) as caught:
        call()
    return type(caught.value), str(caught.value)


def test_bad_input_raises_the_one_process_error_in_the_parent(randomized):
    one, sharded = randomized
    n = one.num_envs
    bad_calls = [
        lambda env: env.step(np.zeros((n - 1, 3))),
        lambda env: env.step(np.full((n, 3), np.nan)),
        lambda env: env.reset(seed=-1),
        lambda env: env.reset(seed=[1, 2]),
        lambda env: env.reset(options={"scenarios": [None] * (n - 1)}),
        lambda env: env.reset(options={"reset_mask": [True]}),
        lambda env: env.reset(options={"shift": "7-8"}),
        lambda env: env.reset(options={"shift": "3-4", "pedal": 1.0,
                                       "params": {"mu_kinetic": 0.05, "mu_static": 0.05}}),
        lambda env: env.unwrapped.set_reward_weights({"temperature": 1.0}),
        lambda env: env.unwrapped.set_reward_weights({"no_such_weight": 1.0}),
        lambda env: env.unwrapped.set_distribution(pedal_range=(0.5, 0.1)),
    ]
    for call in bad_calls:
        one.reset(seed=0)
        sharded.reset(seed=0)
        assert errors(lambda call=call: call(one)) == errors(lambda call=call: call(sharded))
    one.reset(seed=0)
    sharded.reset(seed=0)
    # a refused distribution names the reset options of every sub-env, on both shards
    options = {"scenarios": [{"params": {"mu_static": 0.13, "mu_kinetic": 0.13}}] + [None] * (n - 1)}
    one.reset(seed=0, options=options)
    sharded.reset(seed=0, options=options)
    assert errors(lambda: one.unwrapped.set_distribution(randomize="wide")) == \
        errors(lambda: sharded.unwrapped.set_distribution(randomize="wide"))
    run_both(one, sharded, 50, seed=6)  # both still work, on their old distribution


def test_constructor_errors_are_the_one_process_errors():
    for kwargs in ({"action_mode": "nope"}, {"obs_noise": -1.0}, {"randomize": "sideways"},
                   {"max_episode_steps": 0}, {"render_mode": "human"}):
        assert errors(lambda kwargs=kwargs: DDCTShiftVectorEnv(4, **kwargs)) == \
            errors(lambda kwargs=kwargs: ShardedShiftVectorEnv(4, 2, **kwargs))
    with pytest.raises(ValueError, match="workers must be an integer >= 1"):
        ShardedShiftVectorEnv(4, 0)
    with pytest.raises(ValueError, match="at most num_envs"):
        ShardedShiftVectorEnv(2, 3)
    with pytest.raises(ValueError, match=r"replay_hard .* needs workers=1"):
        ShardedShiftVectorEnv(4, 2, replay_hard=0.2)


def test_step_before_reset_names_the_sub_envs_without_an_episode():
    env = ShardedShiftVectorEnv(3, 2)
    try:
        with pytest.raises(ResetNeededError, match=r"sub-env\(s\) \[0, 1, 2\]"):
            env.step(np.zeros((3, 3)))
        with pytest.raises(ValueError):
            env.reset(options={"scenarios": [None, None, {"shift": "3-4", "pedal": 1.0,
                                                          "params": {"mu_kinetic": 0.05, "mu_static": 0.05}}]})
        with pytest.raises(ResetNeededError, match=r"sub-env\(s\) \[2\]"):  # a global index, worker 1's first
            env.step(np.zeros((3, 3)))
    finally:
        env.close()


@pytest.mark.parametrize("reaped", [False, True], ids=["while-answering", "at-the-command"])
def test_a_killed_worker_raises_within_seconds_and_close_leaves_no_child(reaped):
    """A worker killed before the step is found dead at the step's command (its pipe is broken) or
    while the parent waits for its answer; either way the same error names it."""
    env = ShardedShiftVectorEnv(4, 2)
    env.reset(seed=0)
    procs = env._procs[1:]  # the worker processes (shard 0 runs in this one)
    os.kill(procs[0].pid, signal.SIGKILL)
    if reaped:
        procs[0].join(5.0)
    start = time.monotonic()
    with pytest.raises(RuntimeError, match=r"worker 1 \(pid \d+, sub-envs 2\.\.3\) died"):
        env.step(np.zeros((4, 3)))
    assert time.monotonic() - start < 5.0
    assert not any(p.is_alive() for p in procs)
    with pytest.raises(RuntimeError, match="closed"):
        env.reset(seed=0)
    env.close()


def test_close_joins_every_worker():
    env = gym.make_vec("DDCTShift-v0", num_envs=4, workers=2)
    env.reset(seed=0)
    procs = env.unwrapped._procs[1:]
    assert procs and all(p.is_alive() for p in procs)
    env.close()
    assert all(p.exitcode == 0 for p in procs)  # each left its loop on the close command
    env.close()  # closing twice is harmless


def test_sb3_adapter_sees_the_same_steps():
    from ddct_gym.sb3 import SB3VecEnv

    adapters = [SB3VecEnv(gym.make_vec("DDCTShift-v0", num_envs=6, workers=k, max_episode_steps=40),
                          final_info_keys=("success", "peak_jerk", "shift_duration")) for k in (1, 2)]
    try:
        for adapter in adapters:
            adapter.seed(7)
        assert_same(adapters[0].reset(), adapters[1].reset())
        rng = np.random.default_rng(4)
        for _ in range(100):
            action = rng.uniform(-1, 1, size=(6, 3)).astype(np.float32)
            out = [adapter.step(action) for adapter in adapters]
            assert_same(out[0][:3], out[1][:3])
            assert_same(out[0][3], out[1][3])  # the per-sub-env info dicts, terminal observations included
    finally:
        for adapter in adapters:
            adapter.close()


def test_rollout_metrics_are_identical_with_workers():
    from baselines import PaperController
    from ddct_gym import suites
    from ddct_gym.rollout import rollout

    scenarios = suites.load("standard")
    one, sharded = (rollout(PaperController(), scenarios, workers=k) for k in (1, 3))
    assert_same(one.metrics, sharded.metrics)
    assert_same(one.traces, sharded.traces)
    assert (one.failure, one.groups, one.bands) == (sharded.failure, sharded.groups, sharded.bands)


@pytest.mark.slow  # two trainings
def test_train_with_workers_trains_the_same_policy(tmp_path):
    import json

    import torch

    import train

    runs = []
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        train.main(["--algo", "ppo", "--total-timesteps", "256", "--n-envs", "4", "--eval-freq", "0",
                    "--checkpoint-freq", "0", "--out", str(out), "--no-progress-bar", "--shifts", "1-2,2-1",
                    "--torch-threads", "1", "--workers", str(workers)])
        runs.append(out)
    assert json.loads((runs[1] / "config.json").read_text())["args"]["workers"] == 2
    weights = [torch.load(run / "policy.pth", weights_only=True) for run in runs]
    flat = [{k: v for k, v in w.items() if isinstance(v, torch.Tensor)} for w in weights]
    assert flat[0] and list(flat[0]) == list(flat[1])
    assert all(torch.equal(flat[0][k], flat[1][k]) for k in flat[0])


def test_rllib_env_creator_with_workers_gives_the_same_samples():
    from agents.integrations.rllib import make_env

    envs = [make_env({"num_envs": 6, "action_mode": "shift", "randomize": True, "max_episode_steps": 30,
                      **({"workers": 2} if k == 2 else {})}) for k in (1, 2)]
    try:
        assert_same(envs[0].reset(seed=9), envs[1].reset(seed=9))
        rng = np.random.default_rng(5)
        for _ in range(90):  # three episodes each: the pending resets of NextStepAutoreset go to the shards
            action = rng.uniform(-1, 1, size=(6, 3)).astype(np.float32)
            assert_same(envs[0].step(action), envs[1].step(action))
    finally:
        envs[1].close()


@pytest.mark.parametrize("kwargs", [{"thermal": True, "clutch_temperature_range": (40.0, 160.0)},
                                    {"shield": True, "randomize": "wide"},
                                    {"obs_noise": 0.01, "obs_delay": True, "action_mode": "delta"}])
def test_sharded_equals_one_process_with_thermal_shield_and_noise(kwargs):
    one = DDCTShiftVectorEnv(5, max_episode_steps=50, **kwargs)
    sharded = ShardedShiftVectorEnv(5, 2, max_episode_steps=50, **kwargs)
    try:
        assert run_both(one, sharded, 120, seed=21) > 5
    finally:
        sharded.close()


def test_render_draws_sub_env_zero_as_the_one_process_env_does():
    one = DDCTShiftVectorEnv(3, render_mode="rgb_array")
    sharded = ShardedShiftVectorEnv(3, 2, render_mode="rgb_array")
    try:
        run_both(one, sharded, 30, seed=1)
        frame = one.render()
        assert frame.ndim == 3 and frame.size > 0
        assert_same(frame, sharded.render())
    finally:
        sharded.close()


def test_plan_bandit_over_shards_equals_the_one_process_bandit():
    from agents.plan import PlanBanditVectorEnv
    from agents.plan_residual import PlanSpace

    space = PlanSpace((0.3, 2.0), release_max=0.15)
    envs = [gym.make_vec("DDCTShift-v0", num_envs=5, randomize=True, **({"workers": 2} if k == 2 else {}))
            for k in (1, 2)]
    bandits = [PlanBanditVectorEnv(env, space) for env in envs]
    try:
        assert_same(bandits[0].reset(seed=4), bandits[1].reset(seed=4))
        rng = np.random.default_rng(2)
        for _ in range(3):  # every bandit step runs each sub-env's shift to its end, then starts the next
            plan = rng.uniform(-1, 1, size=(5, space.n_actions)).astype(np.float32)
            out = bandits[0].step(plan)
            assert_same(out, bandits[1].step(plan))
            assert out[2].all()
        assert envs[1].distribution.randomization == envs[0].distribution.randomization is not None
    finally:
        envs[1].close()


def test_a_shard_sends_the_final_observations_and_info_once():
    """On a step where sub-envs end, the pipe carries their final observations and info apart
    (ended rows only), not also the whole batch's copies inside the step's other info."""
    import multiprocessing as mp

    from ddct_gym.shard_worker import Shard, block_bytes, block_views, numeric

    env = DDCTShiftVectorEnv(4, max_episode_steps=3)
    env.reset(seed=0)
    template = env.core.info_arrays()
    keys = [k for k, v in template.items() if not k.startswith("_") and numeric(v)]
    fields = [("actions", "f8", (3,)), ("obs", "<f4", env.single_observation_space.shape), ("reward", "f8", ()),
              ("terminated", "?", ()), ("truncated", "?", ()),
              *((f"{p}:{k}", template[k].dtype.str, ()) for p in ("info", "final") for k in keys),
              ("final:shift_duration", "f8", ())]
    views = block_views(mp.RawArray("b", block_bytes(fields, 4)), fields, 4)
    shard = Shard(env, views, slice(0, 4), keys)
    views["actions"][:] = env.initial_action()
    finals = [shard.step() for _ in range(3)]
    others, final = finals[-1]
    assert final is not None and final[0].tolist() == [0, 1, 2, 3]  # every sub-env truncated at step 3
    assert set(others) == {"shift"}
    assert all(set(o) == {"shift"} for o, _ in finals)
