"""SB3VecEnv (ddct_gym.sb3): the adapter from a same-step-autoreset Gymnasium VectorEnv to SB3's VecEnv.

Every check compares the adapter with a second, identically seeded copy of the raw vector env driven
by the same actions, so it holds for any vector env that follows the contract in ddct_gym/sb3.py's docstring.
To run the suite on the project's env, change only the `make_venv` fixture, e.g.::

    def factory(num_envs=4, max_episode_steps=40):
        return gymnasium.make_vec("DDCTShift-v0", num_envs=num_envs, max_episode_steps=max_episode_steps)

(episodes that end naturally must do so within MAX_STEPS). Until then the fixture builds a
SyncVectorEnv (AutoresetMode.SAME_STEP) over CartPole-v1 cut at 25 steps by default, with a
Box(-1, 1, (3,)) action and the DDCT info keys, so that both endings occur within a few dozen steps.
"""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorWrapper
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize
from stable_baselines3.common.vec_env.util import obs_space_info

from ddct_gym.sb3 import SB3VecEnv

EPISODE_KEYS = ("friction_work", "peak_jerk", "success")  # episode figures, read from final_info
STEP_KEY = "accel"  # a per-step info key
MAX_STEPS = 600  # cap on vector steps when waiting for enough episode ends
TRUNCATE_AT = 5  # a max_episode_steps that cuts every episode before it can terminate
SEED = 11


# ---------------------------------------------------------------------------- the vector env under test
class _ToyShift(gymnasium.Wrapper):
    """CartPole with a continuous 3-d action (push right iff a[0] > 0) and DDCT-like info keys.

    The reset info carries the same keys with reset values, so an adapter that reads episode figures
    from the top-level info of an ended env (the new episode's) instead of final_info gets them wrong.
    """

    def __init__(self, env):
        super().__init__(env)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (3,), np.float32)

    def _info(self, obs, success):
        return {"accel": float(obs[1]), "friction_work": self._work, "peak_jerk": self._peak, "success": success}

    def reset(self, *, seed=None, options=None):
        obs, _ = self.env.reset(seed=seed, options=options)
        self._work, self._peak = 0.0, 0.0
        return obs, self._info(obs, False)

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        obs, reward, terminated, truncated, _ = self.env.step(int(a[0] > 0.0))
        self._work += float(np.abs(a).sum())
        self._peak = max(self._peak, abs(float(obs[3])))
        return obs, reward, terminated, truncated, self._info(obs, bool(truncated and not terminated))


def _toy_env():
    return _ToyShift(gymnasium.make("CartPole-v1", max_episode_steps=25))


@pytest.fixture
def make_venv():
    """Factory `(num_envs, max_episode_steps) -> gymnasium VectorEnv` with same-step autoreset.

    The default `max_episode_steps` keeps episodes short for speed; `None` must mean no extra limit,
    so that episodes end by termination; TRUNCATE_AT must cut every episode before it can terminate.
    """

    def factory(num_envs: int = 4, max_episode_steps: int | None = 40):
        return gymnasium.make_vec("DDCTShift-v0", num_envs=num_envs, max_episode_steps=max_episode_steps)

    return factory


@pytest.fixture
def one_thread():
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


class _Spy(VectorWrapper):
    """Records reset kwargs (options are recorded, not forwarded), offers an attribute, a method and frames."""

    spy_value = 7

    def __init__(self, env):
        super().__init__(env)
        self.resets: list[dict] = []

    def reset(self, *, seed=None, options=None):
        self.resets.append({"seed": seed, "options": options})
        return self.env.reset(seed=seed)

    def spy_double(self, x):
        return 2 * x


# ---------------------------------------------------------------------------- helpers
def _lockstep(make_venv, n, adapter_fn=lambda v: SB3VecEnv(v), seed=SEED):
    """Yield (raw step, adapter step) for the raw vector env and the adapted copy, same seeds and actions."""
    raw = make_venv(n)
    adapted = adapter_fn(make_venv(n))
    raw_obs, _ = raw.reset(seed=[seed + i for i in range(n)])
    adapted.seed(seed)
    obs = adapted.reset()
    assert np.array_equal(obs, raw_obs)
    raw.action_space.seed(seed)
    try:
        for _ in range(MAX_STEPS):
            action = raw.action_space.sample()
            raw_step = raw.step(action)
            yield raw_step, adapted.step(action)
    finally:
        raw.close()
        adapted.close()


def _row(batched: dict, key: str, i: int):
    """Row i of a batched info entry, None where its mask says absent."""
    mask = batched.get(f"_{key}")
    if key not in batched or (mask is not None and not mask[i]):
        return None
    return batched[key][i]


# ---------------------------------------------------------------------------- tests
def test_spaces_shapes_dtypes(make_venv):
    n = 3
    raw = make_venv(n)
    venv = SB3VecEnv(make_venv(n))
    assert isinstance(venv, VecEnv)
    assert venv.num_envs == n
    assert venv.observation_space == raw.single_observation_space
    assert venv.action_space == raw.single_action_space
    assert venv.render_mode == raw.render_mode
    keys, shapes, dtypes = obs_space_info(venv.observation_space)
    assert keys == [None]
    obs = venv.reset()
    assert isinstance(obs, np.ndarray) and obs.shape == (n, *shapes[None]) and obs.dtype == dtypes[None]
    assert all(venv.observation_space.contains(o) for o in obs)
    assert len(venv.reset_infos) == n and all(isinstance(d, dict) for d in venv.reset_infos)
    assert STEP_KEY in venv.reset_infos[0]
    actions = np.stack([venv.action_space.sample() for _ in range(n)])
    obs, rewards, dones, infos = venv.step(actions)
    assert obs.shape == (n, *shapes[None]) and obs.dtype == dtypes[None]
    assert rewards.shape == (n,) and rewards.dtype == np.float32
    assert dones.shape == (n,) and dones.dtype == np.bool_
    assert isinstance(infos, list) and len(infos) == n and all(isinstance(d, dict) for d in infos)
    venv.close()
    raw.close()


def test_autoreset_matches_raw_vector_env(make_venv):
    """terminal_observation = the ended episode's last obs, returned obs = the next episode's first."""
    n, ended = 4, 0
    for (r_obs, r_rew, r_term, r_trunc, r_info), (obs, rew, dones, infos) in _lockstep(make_venv, n):
        assert np.array_equal(obs, r_obs)
        assert np.array_equal(rew, r_rew.astype(np.float32))
        assert np.array_equal(dones, r_term | r_trunc)
        for i in range(n):
            if dones[i]:
                ended += 1
                assert np.array_equal(infos[i]["terminal_observation"], r_info["final_obs"][i])
                assert not np.array_equal(infos[i]["terminal_observation"], obs[i])
                for key in EPISODE_KEYS:
                    assert infos[i][key] == _row(r_info["final_info"], key, i), key
            else:
                assert infos[i] == {}, "running sub-envs get empty info dicts by default"
        if ended >= 12:
            break
    assert ended >= 12, f"only {ended} episodes ended in {MAX_STEPS} steps"


class _ReusedBuffers(VectorWrapper):
    """Returns the same observation buffer every step and final_obs rows that are views into another
    one, as a native batched env may do; the adapter must copy."""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._obs = np.array(obs)
        self._final = np.zeros_like(self._obs)
        return self._obs, info

    def step(self, actions):
        obs, rew, term, trunc, info = self.env.step(actions)
        self._obs[...] = obs
        if "final_obs" in info:
            final = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(info["_final_obs"]):
                self._final[i] = info["final_obs"][i]
                final[i] = self._final[i]
            info = {**info, "final_obs": final}
        return self._obs, rew, term, trunc, info


def test_returned_observations_are_copies(make_venv):
    """What the adapter returns must not change when the vector env reuses its buffers."""
    n = 2
    venv = SB3VecEnv(_ReusedBuffers(make_venv(n)))
    kept = [venv.reset()]
    snapshots = [kept[0].copy()]
    terminal = []
    venv.action_space.seed(0)
    for _ in range(MAX_STEPS):
        obs, _, dones, infos = venv.step(np.stack([venv.action_space.sample() for _ in range(n)]))
        kept.append(obs)
        snapshots.append(obs.copy())
        terminal += [(infos[i]["terminal_observation"], infos[i]["terminal_observation"].copy())
                     for i in np.flatnonzero(dones)]
        if len(terminal) >= 3:
            break
    assert len(terminal) >= 3, "too few episodes ended"
    for o, snap in zip(kept, snapshots, strict=True):
        np.testing.assert_array_equal(o, snap)
    for t, snap in terminal:
        np.testing.assert_array_equal(t, snap)
    venv.close()


class _AlsoTruncated(VectorWrapper):
    """Flags every termination as a truncation too (an episode that fails on its last allowed step)."""

    def step(self, actions):
        obs, rew, term, trunc, info = self.env.step(actions)
        return obs, rew, term, trunc | term, info


class _NoFinalStepKey(VectorWrapper):
    """Masks STEP_KEY out of final_info, as an env that does not report it on the last step would."""

    def step(self, actions):
        obs, rew, term, trunc, info = self.env.step(actions)
        if "final_info" in info and STEP_KEY in info["final_info"]:
            final = dict(info["final_info"])
            final[f"_{STEP_KEY}"] = np.zeros(self.num_envs, dtype=bool)
            info = {**info, "final_info": final}
        return obs, rew, term, trunc, info


class _MaskStepKeyOfEnv0(VectorWrapper):
    """Masks STEP_KEY out of sub-env 0's top-level info."""

    def step(self, actions):
        obs, rew, term, trunc, info = self.env.step(actions)
        mask = np.array(info[f"_{STEP_KEY}"], dtype=bool)
        mask[0] = False
        return obs, rew, term, trunc, {**info, f"_{STEP_KEY}": mask}


@pytest.mark.parametrize("regime", ["truncated", "terminated", "both_flags"])
def test_timelimit_truncated_flag(make_venv, regime):
    """TimeLimit.truncated = truncated and not terminated: cut at TRUNCATE_AT steps, natural ends, and
    ends flagged both ways (failing on the last allowed step)."""
    if regime == "truncated":
        factory = lambda k: make_venv(k, max_episode_steps=TRUNCATE_AT)  # noqa: E731
    elif regime == "terminated":
        factory = lambda k: make_venv(k, max_episode_steps=None)  # noqa: E731
    else:
        factory = lambda k: _AlsoTruncated(make_venv(k, max_episode_steps=None))  # noqa: E731
    n, ended = 4, 0
    for (_, _, r_term, r_trunc, _), (_, _, dones, infos) in _lockstep(factory, n):
        for i in np.flatnonzero(dones):
            expected = bool(r_trunc[i] and not r_term[i])
            assert expected is (regime == "truncated"), "the fixture env does not end as this regime needs"
            assert infos[i]["TimeLimit.truncated"] is expected
            ended += 1
        if ended >= 4:
            break
    assert ended >= 4, f"only {ended} episodes ended in {MAX_STEPS} steps"


def test_info_keys_copied_every_step(make_venv):
    """info_keys: every env every step; for an ended env the value of the step taken (final_info)."""
    n, ended = 4, 0
    # final_info_keys restricts the episode keys, but the info_keys still come from final_info
    adapter = lambda v: SB3VecEnv(v, info_keys=(STEP_KEY,), final_info_keys=EPISODE_KEYS[:1])  # noqa: E731
    for (_, _, _, _, r_info), (_, _, dones, infos) in _lockstep(make_venv, n, adapter):
        for i in range(n):
            if dones[i]:
                ended += 1
                assert infos[i][STEP_KEY] == _row(r_info["final_info"], STEP_KEY, i)
                assert infos[i][STEP_KEY] != _row(r_info, STEP_KEY, i)  # not the new episode's reset value
                assert set(infos[i]) == {STEP_KEY, EPISODE_KEYS[0], "terminal_observation", "TimeLimit.truncated"}
            else:
                assert infos[i] == {STEP_KEY: _row(r_info, STEP_KEY, i)}
                assert isinstance(infos[i][STEP_KEY], float)
        if ended >= 4:
            break
    assert ended >= 4
    # Absent from final_info: an ended env gets no value, in particular not the new episode's.
    ended = 0
    masked = lambda k: _NoFinalStepKey(make_venv(k))  # noqa: E731
    for _, (_, _, dones, infos) in _lockstep(masked, n, adapter):
        for i in range(n):
            assert (STEP_KEY in infos[i]) is not bool(dones[i])
        ended += int(dones.sum())
        if ended >= 2:
            break
    assert ended >= 2


def test_several_info_keys_with_masks(make_venv):
    n, ended, keys = 3, 0, (STEP_KEY, EPISODE_KEYS[1], EPISODE_KEYS[0])
    masked = lambda k: _MaskStepKeyOfEnv0(make_venv(k))  # noqa: E731
    adapter = lambda v: SB3VecEnv(v, info_keys=keys, final_info_keys=())  # noqa: E731
    for (_, _, _, _, r_info), (_, _, dones, infos) in _lockstep(masked, n, adapter):
        for i in np.flatnonzero(~dones):
            expected = {k: _row(r_info, k, i) for k in keys if _row(r_info, k, i) is not None}
            assert infos[i] == expected
            assert (STEP_KEY in infos[i]) == bool(i != 0)
        for i in np.flatnonzero(dones):
            assert {k: infos[i][k] for k in keys} == {k: _row(r_info["final_info"], k, i) for k in keys}
        ended += int(dones.sum())
        if ended >= 3:
            break
    assert ended >= 3


@pytest.mark.parametrize("refresh", [False, True])
def test_reset_infos(make_venv, refresh):
    """Filled by reset(); refreshed on autoreset only with refresh_reset_infos=True."""
    n = 4
    raw, venv = make_venv(n), SB3VecEnv(make_venv(n), refresh_reset_infos=refresh)
    _, r_reset_info = raw.reset(seed=[5 + i for i in range(n)])
    venv.seed(5)
    venv.reset()
    for i in range(n):
        assert venv.reset_infos[i][STEP_KEY] == _row(r_reset_info, STEP_KEY, i)
    first = [dict(d) for d in venv.reset_infos]
    raw.action_space.seed(5)
    for _ in range(MAX_STEPS):
        action = raw.action_space.sample()
        _, _, _, _, r_info = raw.step(action)
        _, _, dones, _ = venv.step(action)
        if dones.any():
            for i in np.flatnonzero(dones):
                if refresh:
                    assert venv.reset_infos[i][STEP_KEY] == _row(r_info, STEP_KEY, i)
                    assert "final_obs" not in venv.reset_infos[i] and "final_info" not in venv.reset_infos[i]
                else:
                    assert venv.reset_infos[i] == first[i]
            return
    pytest.fail("no episode ended")


@pytest.mark.parametrize("final_info_keys", [None, EPISODE_KEYS])
def test_vecmonitor_records_final_info(make_venv, final_info_keys):
    n, episodes = 4, 0
    ret, length = np.zeros(n, np.float32), np.zeros(n, int)
    adapter = lambda v: VecMonitor(SB3VecEnv(v, final_info_keys=final_info_keys), info_keywords=EPISODE_KEYS)  # noqa: E731
    for (_, r_rew, r_term, r_trunc, r_info), (_, _, dones, infos) in _lockstep(make_venv, n, adapter):
        ret += r_rew.astype(np.float32)
        length += 1
        for i in np.flatnonzero(r_term | r_trunc):
            assert dones[i]
            ep = infos[i]["episode"]
            assert ep["r"] == pytest.approx(ret[i], rel=1e-6) and ep["l"] == length[i]
            for key in EPISODE_KEYS:
                assert ep[key] == _row(r_info["final_info"], key, i), key
            copied = set(infos[i]) - {"episode", "terminal_observation", "TimeLimit.truncated"}
            all_keys = {k for k in r_info["final_info"] if not k.startswith("_")}
            wanted = all_keys if final_info_keys is None else set(EPISODE_KEYS)
            assert copied == wanted
            ret[i], length[i] = 0.0, 0
            episodes += 1
        if episodes >= 8:
            break
    assert episodes >= 8


def test_vecnormalize_statistics_roundtrip(make_venv, tmp_path):
    n = 4
    vn = VecNormalize(SB3VecEnv(make_venv(n)))
    vn.seed(SEED)
    vn.reset()
    vn.action_space.seed(0)
    saw_done = False
    for _ in range(60):
        obs, _, dones, infos = vn.step(np.stack([vn.action_space.sample() for _ in range(n)]))
        assert np.all(np.isfinite(obs))
        for i in np.flatnonzero(dones):
            saw_done = True
            term = infos[i]["terminal_observation"]
            assert term.shape == obs[i].shape and np.all(np.isfinite(term))
    assert saw_done
    assert vn.obs_rms.count > n and np.any(vn.obs_rms.mean != 0.0)
    path = tmp_path / "vecnormalize.pkl"
    vn.save(path)
    loaded = VecNormalize.load(path, SB3VecEnv(make_venv(n)))
    np.testing.assert_array_equal(loaded.obs_rms.mean, vn.obs_rms.mean)
    np.testing.assert_array_equal(loaded.obs_rms.var, vn.obs_rms.var)
    assert loaded.obs_rms.count == vn.obs_rms.count
    np.testing.assert_array_equal(loaded.ret_rms.var, vn.ret_rms.var)
    probe = vn.get_original_obs()
    np.testing.assert_array_equal(loaded.normalize_obs(probe), vn.normalize_obs(probe))
    vn.close()
    loaded.close()


@pytest.mark.slow
@pytest.mark.parametrize("order", ["monitor_outside", "normalize_outside"])
def test_ppo_short_run(make_venv, order, one_thread):
    """VecMonitor(VecNormalize(.)) as requested, and VecNormalize(VecMonitor(.)), which logs raw returns."""
    base = SB3VecEnv(make_venv(8))
    if order == "monitor_outside":
        env = VecMonitor(VecNormalize(base), info_keywords=EPISODE_KEYS)
    else:
        env = VecNormalize(VecMonitor(base, info_keywords=EPISODE_KEYS))
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=128, n_epochs=2, seed=0, device="cpu",
                policy_kwargs={"net_arch": [32, 32]})
    model.learn(2048)
    assert model.num_timesteps >= 2048
    assert len(model.ep_info_buffer) > 0
    assert set(EPISODE_KEYS) <= set(model.ep_info_buffer[-1])
    env.close()


@pytest.mark.slow
def test_sac_replay_buffer_gets_terminal_observations(make_venv, one_thread):
    """Off-policy path: next_obs of an ended transition is terminal_observation, not the reset obs."""
    n = 4
    env = VecMonitor(SB3VecEnv(make_venv(n)), info_keywords=EPISODE_KEYS)
    model = SAC("MlpPolicy", env, learning_starts=64, train_freq=8, gradient_steps=1, buffer_size=1000,
                batch_size=32, seed=0, device="cpu", policy_kwargs={"net_arch": [16]})
    model.learn(400)
    rb = model.replay_buffer
    t_max = rb.pos - 1  # transitions 0 .. pos-1 (the buffer did not wrap)
    assert not rb.full and t_max > 50
    nxt, cur, dones = rb.next_observations[:t_max], rb.observations[1 : t_max + 1], rb.dones[:t_max].astype(bool)
    assert dones.any() and len(model.ep_info_buffer) > 0
    same = np.all(nxt == cur, axis=-1)
    assert np.all(same[~dones]) and not np.any(same[dones])
    env.close()


@pytest.mark.slow
def test_model_save_load_same_predictions(make_venv, tmp_path, one_thread):
    n = 4
    env = VecNormalize(SB3VecEnv(make_venv(n)))
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu",
                policy_kwargs={"net_arch": [16]})
    model.learn(256)
    model.save(tmp_path / "ppo")
    env.save(tmp_path / "vn.pkl")

    env2 = VecNormalize.load(tmp_path / "vn.pkl", SB3VecEnv(make_venv(n)))
    loaded = PPO.load(tmp_path / "ppo", env=env2, device="cpu")
    env.training = env2.training = False
    env.seed(SEED)
    env2.seed(SEED)
    obs, obs2 = env.reset(), env2.reset()
    np.testing.assert_array_equal(obs, obs2)
    for _ in range(20):
        a, _ = model.predict(obs, deterministic=True)
        a2, _ = loaded.predict(obs2, deterministic=True)
        np.testing.assert_array_equal(a, a2)
        obs, obs2 = env.step(a)[0], env2.step(a2)[0]
        np.testing.assert_array_equal(obs, obs2)
    env.close()
    env2.close()


def test_seed_gives_reproducible_first_observations(make_venv):
    n = 4
    a, b, c = (SB3VecEnv(make_venv(n)) for _ in range(3))
    assert a.seed(3) == [3, 4, 5, 6]
    b.seed(3)
    c.seed(4)
    obs_a, obs_b, obs_c = a.reset(), b.reset(), c.reset()
    np.testing.assert_array_equal(obs_a, obs_b)
    assert not np.array_equal(obs_a, obs_c)
    np.testing.assert_array_equal(obs_c[:-1], obs_a[1:])  # sub-env i gets seed + i
    assert len({o.tobytes() for o in obs_a}) == n
    for v in (a, b, c):
        v.close()


def test_seeds_and_options_reach_the_vector_env_once(make_venv):
    n = 3
    spy = _Spy(make_venv(n))
    venv = SB3VecEnv(spy)
    venv.reset()
    assert spy.resets[-1] == {"seed": None, "options": None}
    scenarios = {"scenarios": [{"speed_kmh": 20.0 + i, "gain": np.arange(2) + i} for i in range(n)]}
    venv.seed(8)
    venv.set_options(scenarios)
    venv.reset()
    got = spy.resets[-1]
    assert got["seed"] == [8, 9, 10]
    assert [s["speed_kmh"] for s in got["options"]["scenarios"]] == [20.0, 21.0, 22.0]
    np.testing.assert_array_equal(got["options"]["scenarios"][2]["gain"], [2, 3])
    venv.reset()  # consumed: neither seeds nor options are reused
    assert spy.resets[-1] == {"seed": None, "options": None}
    venv.set_options([{"pedal": np.array([0.5])} for _ in range(n)])  # equal, though not identical
    venv.reset()
    np.testing.assert_array_equal(spy.resets[-1]["options"]["pedal"], [0.5])
    venv.set_options([{"pedal": 0.1 * i} for i in range(n)])
    with pytest.raises(ValueError, match="scenarios"):
        venv.reset()
    venv.close()


def test_attributes_methods_and_render(make_venv):
    n = 4

    class _Frames(_Spy):
        render_mode = "rgb_array"

        def render(self):
            return tuple(np.full((2, 3, 3), i, np.uint8) for i in range(n))

    spy = _Frames(make_venv(n))
    venv = SB3VecEnv(spy)
    assert venv.get_attr("spy_value") == [7] * n
    assert venv.get_attr("num_envs", indices=[0, 2]) == [n, n]
    assert venv.has_attr("spy_value") and not venv.has_attr("no_such_attribute")
    assert venv.env_method("spy_double", 21, indices=[1]) == [42]
    venv.set_attr("spy_value", 9)
    assert spy.spy_value == 9 and venv.get_attr("spy_value", indices=3) == [9]
    venv.set_attr("brand_new", 1)
    assert spy.unwrapped.brand_new == 1
    with pytest.raises(ValueError):
        venv.set_attr("spy_value", 1, indices=[0])
    assert venv.env_is_wrapped(gymnasium.Wrapper) == [False] * n
    assert venv.render_mode == "rgb_array"
    images = venv.get_images()
    assert len(images) == n and images[3][0, 0, 0] == 3
    assert venv.render().shape == (4, 6, 3)  # 2 x 2 tiles of 2 x 3
    venv.close()


def test_rejects_other_autoreset_modes():
    for mode in (AutoresetMode.NEXT_STEP, AutoresetMode.DISABLED):
        with pytest.raises(ValueError, match="SAME_STEP"):
            SB3VecEnv(SyncVectorEnv([_toy_env, _toy_env], autoreset_mode=mode))
