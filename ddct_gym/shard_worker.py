"""The worker side of ``ddct_gym.sharded``: shared-memory arrays and the command loop.

A worker holds one native vector env of its shard's sub-envs. Per command it reads the
actions from and writes the observations, rewards, terminations, truncations and the numeric
info from shared memory (its own rows); its pipe carries only the command and what is not a
fixed-size number per sub-env (the shift names, the final observations of ended sub-envs,
errors and warnings).
"""

from __future__ import annotations

import operator
import pickle
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

Field = tuple[str, str, tuple[int, ...]]  # name, NumPy dtype string, shape of one sub-env's entry
ALIGN_BYTES = 64  # each array starts on its own cache line
_FINAL_KEYS = ("final_obs", "final_info")


def block_bytes(fields: Sequence[Field], n: int) -> int:
    """Bytes of a shared block holding ``fields`` for ``n`` sub-envs."""
    total = 0
    for _, dtype, shape in fields:
        total += -total % ALIGN_BYTES
        total += n * int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
    return total


def block_views(buffer: Any, fields: Sequence[Field], n: int) -> dict[str, np.ndarray]:
    """NumPy arrays (n, *shape) over ``buffer`` (a ``RawArray``), one per field."""
    raw = np.frombuffer(buffer, dtype=np.uint8)
    views, offset = {}, 0
    for name, dtype, shape in fields:
        offset += -offset % ALIGN_BYTES
        size = n * int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
        views[name] = raw[offset:offset + size].view(dtype).reshape((n, *shape))
        offset += size
    return views


def numeric(value: Any) -> bool:
    """An info entry that lives in shared memory: a per-sub-env array of numbers or booleans."""
    return isinstance(value, np.ndarray) and value.dtype.kind in "biuf"


class Shard:
    """One worker's env and its rows of the shared arrays."""

    def __init__(self, env: Any, views: dict[str, np.ndarray], rows: slice, info_keys: Sequence[str]) -> None:
        self.env = env
        self.rows = {name: view[rows] for name, view in views.items()}
        self.info_keys = tuple(info_keys)  # the numeric info keys, in shared memory

    def _write_info(self, info: dict[str, Any], prefix: str) -> dict[str, Any]:
        """Numeric entries to shared memory; the others (no ``_`` masks, and not the step's final
        observations and info, which ``step`` sends apart, ended rows only) are returned for the pipe."""
        for key in self.info_keys:
            self.rows[prefix + key][:] = info[key]
        return {k: v for k, v in info.items() if not k.startswith("_") and k not in _FINAL_KEYS and not numeric(v)}

    def reset(self, seed: Any, options: dict[str, Any]) -> dict[str, Any]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.rows["obs"][:] = obs
        return self._write_info(info, "info:")

    def step(self) -> tuple[dict[str, Any], Any]:
        """One step of the shard: the other info entries, and for a shard with ended sub-envs
        their final observations and final info (else None)."""
        obs, reward, terminated, truncated, info = self.env.step(self.rows["actions"].copy())
        rows = self.rows
        rows["obs"][:] = obs
        rows["reward"][:] = reward
        rows["terminated"][:] = terminated
        rows["truncated"][:] = truncated
        others = self._write_info(info, "info:")
        if "final_info" not in info:
            # the durations a final info of the whole batch holds for this shard's rows
            rows["final:shift_duration"][:] = self.env.core.duration
            return others, None
        final_info = info["final_info"]
        final_others = self._write_info(final_info, "final:")
        rows["final:shift_duration"][:] = final_info["shift_duration"]
        ended = np.flatnonzero(info["_final_obs"])
        final_obs = np.stack([info["final_obs"][i] for i in ended.tolist()])
        return others, (ended, final_obs, final_others)

    def gather(self, paths: Sequence[str]) -> list[Any]:
        """Attributes of the env's core (dotted paths), e.g. ``"driveline.ratios"``."""
        return [operator.attrgetter(path)(self.env.core) for path in paths]

    def started(self) -> np.ndarray:
        """The sub-envs that have an episode to step."""
        return self.env.core._started.copy()


def answer(shard: Shard, command: str, args: Any) -> tuple[str, Any, list[tuple[str, type]], int]:
    """Run ``command`` on ``shard``: ``(status, payload, warnings, impossible_redraws)``, an
    exception answered with status ``"error"`` (the parent raises it)."""
    env = shard.env
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            if command == "step":
                payload: Any = shard.step()
            elif command == "reset":
                payload = shard.reset(*args)
            elif command == "started":
                payload = shard.started()
            elif command == "gather":
                payload = shard.gather(args)
            else:  # a method of the env: (name, args, kwargs)
                name, call_args, call_kwargs = args
                payload = getattr(env, name)(*call_args, **call_kwargs)
            status = "ok"
        except Exception as e:  # the parent raises it
            status, payload = "error", e
    return status, payload, [(str(w.message), w.category) for w in caught], getattr(env, "impossible_redraws", 0)


def serve(conn: Any, env_class: type, num_envs: int, kwargs: dict[str, Any], buffer: Any,
          fields: Sequence[Field], total_envs: int, first: int, info_keys: Sequence[str]) -> None:
    """A worker process's loop: build the shard's env, then answer commands (``answer``) until
    ``close``."""
    try:
        env = env_class(num_envs=num_envs, **kwargs)
        shard = Shard(env, block_views(buffer, fields, total_envs), slice(first, first + num_envs), info_keys)
    except Exception as e:  # the parent raises it
        conn.send(("error", e, [], 0))
        return
    conn.send(("ok", None, [], 0))
    while True:
        command, args = conn.recv()
        if command == "close":
            status, payload, sent, redraws = answer(shard, "call", ("close", (), {}))
            conn.send((status, None if status == "ok" else payload, sent, redraws))
            if status == "ok":
                return
            continue
        status, payload, sent, redraws = answer(shard, command, args)
        try:
            conn.send((status, payload, sent, redraws))
        except (pickle.PicklingError, TypeError, AttributeError) as e:  # an answer pickle cannot carry
            conn.send(("error", RuntimeError(f"{command}: the answer cannot be sent to the parent ({e}): "
                                             f"{payload!r}"), sent, redraws))
