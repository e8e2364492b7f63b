"""Adapter from a native Gymnasium 1.x ``VectorEnv`` to stable-baselines3's ``VecEnv``.

Usage::

    import gymnasium
    import ddct_gym  # registers DDCTShift-v0
    from ddct_gym.sb3 import SB3VecEnv
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    keys = ("friction_work", "peak_jerk", "success")
    venv = SB3VecEnv(gymnasium.make_vec("DDCTShift-v0", num_envs=16), final_info_keys=keys)
    venv = VecNormalize(VecMonitor(venv, info_keywords=keys))  # VecMonitor inside: logs raw returns
    model = PPO("MlpPolicy", venv).learn(100_000)

Why an adapter and not ``DummyVecEnv`` / ``SubprocVecEnv``: the DDCT physics is batched, one
``VectorEnv.step`` advances all N shifts with a few array operations. SB3's own vector envs loop
over N single environments in Python (or in N processes), which would throw that away. This
adapter runs the batched env in the calling process (no subprocesses, no pickling) and only
translates the calling convention; ``make_vec(..., workers=K)`` shards the env itself over K
processes (``ddct_gym.sharded``), to the same results.

Semantics (the contract the wrapped vector env must follow):

* The vector env autoresets in the same step (``AutoresetMode.SAME_STEP``, declared in
  ``venv.metadata["autoreset_mode"]``; anything else is rejected in the constructor, because with
  ``NEXT_STEP`` the translation below would silently be wrong). When sub-env ``i`` ends, row ``i``
  of the returned observation is already the first observation of its next episode, the last
  observation is ``infos["final_obs"][i]`` and the ended episode's info is row ``i`` of
  ``infos["final_info"]``. That is exactly SB3's convention, so the translation is:

  - ``dones = terminated | truncated``, ``rewards`` as ``float32``, observations copied (so an env
    that returns its internal buffer cannot alias SB3's ``_last_obs``);
  - for each ended sub-env, ``infos[i]`` holds ``terminal_observation`` (a copy of
    ``final_obs[i]``), ``TimeLimit.truncated = truncated[i] and not terminated[i]`` (what SB3 uses
    to bootstrap the value of a time-limit cut) and every entry of the ended episode's
    ``final_info`` row (respecting the ``_key`` masks; scalars become Python scalars), so that
    ``VecMonitor(..., info_keywords=(...))`` records the episode figures;
  - ``infos[i]`` of a sub-env that did not end is an empty dict, unless the constructor is given
    ``info_keys``: those keys are then copied for every sub-env at every step (for an ended
    sub-env the values come from ``final_info``, i.e. they belong to the step just taken, as with
    ``DummyVecEnv``, never from the new episode's reset info).
  - ``final_info_keys`` (default: all) restricts which ``final_info`` entries are copied;
  - ``reset_infos`` holds the infos of the last explicit ``reset()``; with
    ``refresh_reset_infos=True`` entry ``i`` is also refreshed from the top-level info of an ended
    sub-env (which under ``SAME_STEP`` is the new episode's reset info), as ``DummyVecEnv`` does.

* Cost: SB3 wants a list of N dicts per step; beyond building them, the adapter loops only over
  the ended sub-envs (one fancy-index and ``tolist()`` per ``final_info`` key taken) and over the
  requested ``info_keys`` (one ``tolist()`` per key), never over every sub-env and key.

* ``reset()`` uses SB3's pending seeds and options (``seed()`` / ``set_options()``), then clears
  them, as SB3 does:

  - seeds: ``seed(s)`` sets sub-env ``i`` to ``s + i`` (SB3's rule, which is also Gymnasium's
    rule for an ``int`` vector seed); the list is passed as ``reset(seed=[...])``, or
    ``seed=None`` when no seed is pending;
  - options: SB3 stores one options dict per sub-env, but a vector env takes one ``options`` dict
    for the whole batch. If all per-env dicts are equal (always the case after
    ``set_options(dict)``) that dict is passed as ``options`` (``None`` if it is empty). Different
    per-env dicts raise ``ValueError``: per-sub-env scenarios go through the vector env's own
    batch form, ``set_options({"scenarios": [one dict per sub-env]})``.

  SB3 forgets the options after that ``reset()``; what the vector env's automatic resets inside
  ``step`` do with them is its own business (``DDCTShift-v0`` re-applies the options of the last
  explicit reset, so a scenario set with ``set_options`` repeats until the next ``reset()``, which
  then passes ``options=None`` unless set again).

* ``get_attr`` / ``set_attr`` / ``env_method`` act on the vector env (the first object in its
  wrapper chain that has the attribute, else ``venv.unwrapped``), not on sub-environments: a
  native vector env is one object. They return one entry per requested index, the same value
  repeated. ``env_method`` calls the method once. ``set_attr`` on a strict subset of the indices
  raises ``ValueError`` since it would change all sub-envs. ``env_is_wrapped`` is all ``False``
  (there are no per-env gymnasium wrappers to inspect).
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

__all__ = ["SB3VecEnv"]

def _copy_obs(obs: Any) -> Any:
    """Copy a (batched or single) observation: array, dict of arrays or tuple of arrays."""
    if isinstance(obs, dict):
        return {k: _copy_obs(v) for k, v in obs.items()}
    if isinstance(obs, tuple):
        return tuple(_copy_obs(v) for v in obs)
    return np.array(obs, copy=True)


def _options_equal(a: Any, b: Any) -> bool:
    """Structural equality that tolerates numpy arrays inside option dicts."""
    if a is b:
        return True
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_options_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(_options_equal(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and np.array_equal(a, b)
    try:
        return bool(a == b)
    except Exception:  # objects whose == is not a plain bool
        return False


def _unbatch_into(batched: dict, idx: np.ndarray, out: list[dict], num_envs: int, skip: tuple = (),
                  only: tuple | None = None) -> None:
    """Write rows ``idx`` of a Gymnasium batched info dict into the dicts ``out`` (``len(out) == len(idx)``).

    All keys but ``skip``, or only the keys ``only`` (those present).

    Per key one fancy-index and one ``tolist()``, then one dict store per selected row. ``_key``
    masks are honoured (a masked-out row does not get the key); nested dicts recurse; a value that
    is not a batched array is given to every row as is.
    """
    mask_cache: dict[int, list[bool] | None] = {}  # id(mask) -> None if all selected rows set, else the rows
    items = batched.items() if only is None else [(k, batched[k]) for k in only if k in batched]
    for key, value in items:
        mask = None
        if type(key) is str:
            if key[:1] == "_" and key[1:] in batched:  # a mask, handled with its key
                continue
            mask = batched.get("_" + key)
        if key in skip:
            continue
        if type(value) is np.ndarray and value.ndim and value.shape[0] == num_envs:
            picked = value[idx]
            rows: list[Any] = picked.tolist() if picked.ndim == 1 else list(picked)
        elif isinstance(value, dict):
            rows = [{} for _ in out]
            _unbatch_into(value, idx, rows, num_envs)
        else:
            rows = [value] * len(out)
        if mask is not None:
            mid = id(mask)  # Gymnasium envs may share one mask array between keys
            if mid in mask_cache:
                keep = mask_cache[mid]
            else:
                keep = np.asarray(mask)[idx].tolist()
                keep = mask_cache[mid] = None if all(keep) else keep
            if keep is not None:
                for d, v, k in zip(out, rows, keep, strict=True):
                    if k:
                        d[key] = v
                continue
        for d, v in zip(out, rows, strict=True):
            d[key] = v


class SB3VecEnv(VecEnv):
    """Expose a Gymnasium 1.x ``VectorEnv`` with same-step autoreset as an SB3 ``VecEnv``.

    :param venv: the vector env, e.g. ``gymnasium.make_vec("DDCTShift-v0", num_envs=N)``. It must
        declare ``metadata["autoreset_mode"] == AutoresetMode.SAME_STEP``.
    :param info_keys: info keys to copy into every sub-env's info dict at every step (scalars or
        array rows). Default: none, so the info dicts of running sub-envs stay empty and cheap.
        A key absent from a step's info is skipped for that step.
    :param final_info_keys: the keys of ``final_info`` copied into an ended sub-env's info dict.
        Default ``None``: all of them. Naming the few that are logged (e.g. the ``info_keywords`` of
        ``VecMonitor``) makes the ended-env path cheaper at large N. ``info_keys`` are always
        taken from ``final_info`` for an ended sub-env.
    :param refresh_reset_infos: also refresh ``reset_infos[i]`` from the new episode's reset info
        when sub-env ``i`` is reset automatically, as ``DummyVecEnv`` does. Off by default: SB3's
        algorithms never read ``reset_infos`` and it doubles the cost of the ended-env path; when
        off, ``reset_infos`` holds the infos of the last explicit ``reset()``.

    See the module docstring for the exact semantics of infos, seeds and options.
    """

    def __init__(self, venv: VectorEnv, info_keys: Sequence[str] = (), final_info_keys: Sequence[str] | None = None,
                 refresh_reset_infos: bool = False) -> None:
        mode = venv.metadata.get("autoreset_mode", None)
        if mode is None:
            raise ValueError("SB3VecEnv needs a vector env that autoresets in the same step, declared as "
                             "metadata['autoreset_mode'] = gymnasium.vector.AutoresetMode.SAME_STEP; "
                             f"{type(venv).__name__} declares no autoreset_mode.")
        with contextlib.suppress(ValueError):  # also accept the enum's string value
            mode = AutoresetMode(mode)
        if mode != AutoresetMode.SAME_STEP:
            raise ValueError(f"SB3VecEnv needs AutoresetMode.SAME_STEP (SB3 expects the returned observation of an "
                             f"ended sub-env to be the next episode's first one), but the vector env uses {mode!r}. "
                             "For a SyncVectorEnv pass autoreset_mode=gymnasium.vector.AutoresetMode.SAME_STEP.")
        if isinstance(info_keys, str):
            info_keys = (info_keys,)
        if isinstance(final_info_keys, str):
            final_info_keys = (final_info_keys,)
        self.venv = venv
        self.info_keys: tuple[str, ...] = tuple(info_keys)
        self.final_info_keys: tuple[str, ...] | None = (
            None if final_info_keys is None else tuple(dict.fromkeys((*final_info_keys, *self.info_keys))))
        self.refresh_reset_infos = bool(refresh_reset_infos)
        self.num_envs = venv.num_envs  # get_attr (called by VecEnv.__init__) needs it
        self.spec = getattr(venv, "spec", None)  # VecMonitor reads venv.spec.id
        self._actions: np.ndarray | None = None
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)

    # ------------------------------------------------------------------ reset / step
    def _reset_kwargs(self) -> dict[str, Any]:
        seeds = list(self._seeds)
        seed = None if all(s is None for s in seeds) else [None if s is None else int(s) for s in seeds]
        first = self._options[0] if self._options else {}
        if not all(_options_equal(first, o) for o in self._options[1:]):
            raise ValueError("SB3VecEnv passes one options dict to the whole vector env, but set_options() was given "
                             "different options per sub-env. Pass per-sub-env scenarios in the vector env's batch "
                             "form instead: venv.set_options({'scenarios': [scenario_0, ..., scenario_{N-1}]}).")
        return {"seed": seed, "options": first or None}

    def reset(self) -> VecEnvObs:
        obs, infos = self.venv.reset(**self._reset_kwargs())
        self.reset_infos = [{} for _ in range(self.num_envs)]
        _unbatch_into(infos, np.arange(self.num_envs), self.reset_infos, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return _copy_obs(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without a pending step_async()")
        actions, self._actions = self._actions, None
        obs, rewards, terminated, truncated, vinfo = self.venv.step(actions)
        terminated = np.asarray(terminated, dtype=bool)
        truncated = np.asarray(truncated, dtype=bool)
        dones = terminated | truncated
        n = self.num_envs

        # Requested per-step keys: one tolist() per key; the dicts are built with them in one pass.
        full_keys: list[str] = []
        full_cols: list[list[Any]] = []
        partial: list[tuple[str, list[Any], list[int]]] = []
        for key in self.info_keys:
            if key not in vinfo:
                continue
            value = np.asarray(vinfo[key])
            rows = value.tolist() if value.ndim == 1 else list(value)
            mask = vinfo.get(f"_{key}")
            if mask is None or np.all(mask):
                full_keys.append(key)
                full_cols.append(rows)
            else:
                partial.append((key, rows, np.flatnonzero(mask).tolist()))
        if full_keys:  # (faster than dict(zip(keys, row)) per row)
            key = full_keys[0]
            infos: list[dict[str, Any]] = [{key: v} for v in full_cols[0]]
            for key, rows in zip(full_keys[1:], full_cols[1:], strict=True):
                for d, v in zip(infos, rows, strict=True):
                    d[key] = v
        else:
            infos = [{} for _ in range(n)]
        for key, rows, where in partial:
            for i in where:
                infos[i][key] = rows[i]

        ended = np.flatnonzero(dones)
        if ended.size:
            ended_l = ended.tolist()
            out = [infos[i] for i in ended_l]
            if self.info_keys:  # the top-level rows of ended envs belong to the new episode: drop them
                for d in out:
                    for key in self.info_keys:
                        d.pop(key, None)
            final_info = vinfo.get("final_info")
            if final_info is not None:
                _unbatch_into(final_info, ended, out, n, only=self.final_info_keys)
            final_obs = vinfo.get("final_obs")
            if final_obs is None:
                raise RuntimeError("sub-envs ended but the vector env's info has no 'final_obs' (is it really "
                                   "AutoresetMode.SAME_STEP?)")
            time_limit = (truncated[ended] & ~terminated[ended]).tolist()
            for d, i, tl in zip(out, ended_l, time_limit, strict=True):
                d["terminal_observation"] = _copy_obs(final_obs[i])
                d["TimeLimit.truncated"] = tl
            if self.refresh_reset_infos:
                new_reset_infos: list[dict[str, Any]] = [{} for _ in ended_l]
                _unbatch_into(vinfo, ended, new_reset_infos, n, skip=("final_obs", "final_info"))
                for i, d in zip(ended_l, new_reset_infos, strict=True):
                    self.reset_infos[i] = d

        return _copy_obs(obs), np.array(rewards, dtype=np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    # ------------------------------------------------------------------ rendering
    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            warnings.warn(f"The render mode is {self.render_mode}, but this method assumes it is `rgb_array` to "
                          "obtain images.", stacklevel=2)
            return [None for _ in range(self.num_envs)]
        frames = self.venv.render()
        if frames is None:
            return [None for _ in range(self.num_envs)]
        if isinstance(frames, np.ndarray):
            return [frames] if frames.ndim == 3 else list(frames)
        return list(frames)

    # ------------------------------------------------------------------ attributes
    def _holder(self, name: str) -> Any:
        """The first object in the vector env's wrapper chain that has ``name``."""
        env: Any = self.venv
        while env is not None:
            if hasattr(env, name):
                return env
            env = getattr(env, "env", None)
        raise AttributeError(f"{type(self.venv).__name__} (and its wrapped envs) has no attribute {name!r}")

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self._holder(attr_name), attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        idx = set(self._get_indices(indices))
        if idx != set(range(self.num_envs)):
            raise ValueError("SB3VecEnv wraps one vector env object, so set_attr would change all sub-envs; "
                             f"got indices {sorted(idx)} of {self.num_envs}.")
        try:
            holder = self._holder(attr_name)
        except AttributeError:
            holder = self.venv.unwrapped
        setattr(holder, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        result = getattr(self._holder(method_name), method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
