"""A sharded native vector env: N sub-envs in K shards, stepped in parallel on K cores.

``gymnasium.make_vec("DDCTShift-v0", num_envs=N, workers=K)`` splits the N sub-envs into K
shards (N // K each, one more for each of the first N % K) and runs each shard as a native
``DDCTShiftVectorEnv``: shard 0 in the calling process, the others in K - 1 worker processes.
The caller sends a command to the workers, runs it on its own shard meanwhile, then waits for
their answers: one process per core, and no idle parent whose wake-ups of its workers stall it.
Actions, observations, rewards, terminations, truncations and every numeric info entry pass
through shared memory (``RawArray``); a pipe per worker carries the commands and the rest of
the info (shift names, final observations). ``workers=1`` (the default) builds the
one-process env itself.

A vehicle's result does not depend on the batch it is stepped in, so the sharded env equals
the one-process env to the bit: sub-env i keeps its seed (``seed + i``) and its reset options,
and every observation, reward, termination, truncation and info entry (``final_obs`` and
``final_info`` included) is the same. Two settings couple sub-envs and are refused or differ:
``replay_hard`` (autoresets draw from the whole batch's pool; refused with ``workers > 1``)
and actuator dynamics set by only some sub-envs' reset options (a shard without them runs
the plain physics substeps: equal to rounding, as a single env is).

The workers start by ``spawn``: a fresh interpreter, safe in a parent that runs torch's
thread pools (a ``fork`` would copy their locks mid-use) and the same on every platform.
A worker that dies or does not answer within ``timeout_s`` raises ``RuntimeError`` naming it.
"""

from __future__ import annotations

import contextlib
import itertools
import multiprocessing as mp
import os
import warnings
from collections.abc import Iterator, Mapping, Sequence
from multiprocessing.connection import wait
from typing import Any, ClassVar

import numpy as np
from gymnasium.vector import VectorEnv
from gymnasium.vector.utils import batch_space

from ddct_gym.env import DDCTShiftVectorEnv, _integer, _seed_list, batch_action, per_env_options, reset_needed
from ddct_gym.shard_worker import Field, Shard, block_bytes, block_views, numeric, serve
from ddct_gym.shard_worker import answer as shard_answer

TIMEOUT_S = 600.0  # a worker silent this long is taken as hung (a reset of 10^5 sub-envs takes seconds)
START_METHOD = "spawn"
# A worker's BLAS runs on one thread: the shards already take the cores, and an idle BLAS thread
# waits for work by spinning on a core, which would take it from the other shards. Variables the
# user set are kept.
WORKER_THREADS = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@contextlib.contextmanager
def _worker_environment() -> Iterator[None]:
    """``os.environ`` with ``WORKER_THREADS`` where unset, for starting workers (a spawned
    process reads its environment when its numpy loads)."""
    added = [k for k in WORKER_THREADS if k not in os.environ]
    os.environ.update({k: WORKER_THREADS[k] for k in added})
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


def shard_sizes(num_envs: int, workers: int) -> list[int]:
    """Sub-envs per worker: ``num_envs // workers``, one more for each of the first remainder."""
    base, extra = divmod(num_envs, workers)
    return [base + (k < extra) for k in range(workers)]


def make_vector_env(num_envs: int = 1, workers: int = 1, **kwargs: Any) -> VectorEnv:
    """The vector entry point of DDCTShift-v0: the one-process env, or ``workers`` shards."""
    if workers == 1 and not isinstance(workers, bool):
        return DDCTShiftVectorEnv(num_envs, **kwargs)
    return ShardedShiftVectorEnv(num_envs, workers, **kwargs)


class ShardedShiftVectorEnv(VectorEnv):
    """``num_envs`` sub-envs of ``env_class`` in ``workers`` processes; see the module docstring."""

    metadata: ClassVar[dict[str, Any]] = DDCTShiftVectorEnv.metadata

    def __init__(self, num_envs: int = 2, workers: int = 2, render_mode: str | None = None,
                 max_episode_steps: int | None = None, replay_hard: float = 0.0,
                 env_class: type = DDCTShiftVectorEnv, timeout_s: float = TIMEOUT_S, **kwargs: Any) -> None:
        self.closed = True  # until the workers run
        self.num_envs = n = _integer(num_envs, "num_envs", 1)
        workers = _integer(workers, "workers", 1)
        if workers > n:
            raise ValueError(f"workers must be at most num_envs ({n}), got {workers}")
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be a number > 0, got {timeout_s!r}")
        kwargs.update(render_mode=render_mode, max_episode_steps=max_episode_steps)
        # The parent's env of one sub-env checks every argument as the one-process env does and
        # answers the checks of reset options and setters that span all sub-envs.
        self._probe = probe = env_class(num_envs=1, replay_hard=replay_hard, **kwargs)
        if probe.replay.share:
            raise ValueError("replay_hard draws autoresets from the whole batch's pool of hard shifts: it needs "
                             f"workers=1, got workers={workers}")
        self.params, self.render_mode, self.timeout_s = probe.params, render_mode, float(timeout_s)
        self.single_observation_space = probe.single_observation_space
        self.single_action_space = probe.single_action_space
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self._template = probe.core.info_arrays()
        self._numeric = [k for k, v in self._template.items() if not k.startswith("_") and numeric(v)]
        self._others = [k for k, v in self._template.items() if not k.startswith("_") and not numeric(v)]
        self._everyone = np.ones(n, dtype=bool)
        self._everyone.flags.writeable = False
        fields: list[Field] = [("actions", "f8", (3,)), ("obs", probe.single_observation_space.dtype.str,
                                                           probe.single_observation_space.shape),
                               ("reward", "f8", ()), ("terminated", "?", ()), ("truncated", "?", ()),
                               *((f"{p}:{k}", self._template[k].dtype.str, ()) for p in ("info", "final")
                                 for k in self._numeric), ("final:shift_duration", "f8", ())]
        ctx = mp.get_context(START_METHOD)
        buffer = ctx.RawArray("b", block_bytes(fields, n))
        self._arrays = block_views(buffer, fields, n)
        sizes = shard_sizes(n, workers)
        starts = np.cumsum([0, *sizes]).tolist()
        self._slices = [slice(a, b) for a, b in itertools.pairwise(starts)]
        self._pending: tuple[str, Any] | None = None
        self._conns, self._procs = [None], [None]  # shard 0 runs in this process
        for k, rows in enumerate(self._slices):
            if k == 0:
                continue
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=serve, name=f"ddct-shard-{k}", daemon=True,
                               args=(child, env_class, sizes[k], kwargs, buffer, fields, n, rows.start,
                                     self._numeric))
            with _worker_environment():
                proc.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(proc)
        try:
            # Shard 0 runs in this process, between the command to the workers and their answers:
            # one process per core, and one wake-up fewer per step (a woken worker can stall its waker).
            self._local = Shard(env_class(num_envs=sizes[0], **kwargs), self._arrays, self._slices[0],
                                self._numeric)
        except BaseException:
            self._terminate()
            raise
        self.closed = False
        self._started = np.zeros(n, dtype=bool)
        self._options: list[Mapping[str, Any] | None] = [None] * n
        self._redraws = [0] * workers
        self._others_now: list[dict[str, Any]] = [{} for _ in range(workers)]
        try:
            ready = self._answers(range(1, workers))
        except RuntimeError as e:
            raise RuntimeError(f"{e}: a worker that dies at its start is often a script that builds the env outside "
                               "`if __name__ == \"__main__\":` (the spawn start method runs the script's top level "
                               "again in every worker)") from None
        for status, payload in ready:
            if status == "error":
                self._terminate()
                raise payload

    # ----------------------------------------------------------------- protocol
    def _fail(self, message: str) -> RuntimeError:
        self._terminate()
        return RuntimeError(message)

    def _worker(self, k: int) -> str:
        rows = self._slices[k]
        return f"worker {k} (pid {self._procs[k].pid}, sub-envs {rows.start}..{rows.stop - 1})"

    def _died(self, k: int) -> RuntimeError:
        """The error of worker ``k`` found dead, at a command or while answering one."""
        self._procs[k].join(1.0)
        return self._fail(f"{self._worker(k)} died (exit code {self._procs[k].exitcode}); the sharded env is closed")

    def _send(self, workers: Sequence[int], command: str, args: Sequence[Any]) -> None:
        """``command`` to ``workers``; shard 0's (this process's) runs in ``_answers``."""
        if self.closed:
            raise RuntimeError("the sharded env is closed (close() was called, or a worker failed)")
        for k, a in zip(workers, args, strict=True):
            if k == 0:
                self._pending = (command, a)
                continue
            try:
                self._conns[k].send((command, a))
            except (BrokenPipeError, ConnectionError, OSError):
                raise self._died(k) from None

    def _answers(self, workers: Sequence[int]) -> list[tuple[str, Any]]:
        """Each worker's ``(status, payload)``, waiting on the pipes and the processes: a worker
        that exits or is silent for ``timeout_s`` raises ``RuntimeError``; warnings are re-issued."""
        pending, out = [k for k in workers if k != 0], {}
        if 0 in workers:
            command, args = self._pending
            self._pending = None
            status, payload, caught, self._redraws[0] = shard_answer(self._local, command, args)
            out[0] = (status, payload)
            for message, category in caught:
                warnings.warn(message, category, stacklevel=4)
        while pending:
            ready = set(wait([*(self._conns[k] for k in pending), *(self._procs[k].sentinel for k in pending)],
                             self.timeout_s))
            if not ready:
                raise self._fail(f"{self._worker(pending[0])} did not answer within {self.timeout_s:g} s")
            for k in [k for k in pending if {self._conns[k], self._procs[k].sentinel} & ready]:
                answer = None
                try:
                    if self._conns[k].poll():  # an answer sent just before an exit still counts
                        answer = self._conns[k].recv()
                except (EOFError, ConnectionError, OSError):
                    pass
                if answer is None:
                    raise self._died(k)
                pending.remove(k)
                status, payload, caught, self._redraws[k] = answer
                out[k] = (status, payload)
                for message, category in caught:
                    warnings.warn(message, category, stacklevel=4)
        return [out[k] for k in workers]

    def _all(self, command: str, args: Sequence[Any] | None = None) -> list[Any]:
        """Run ``command`` on every worker; the first worker error is raised after all answered."""
        workers = range(len(self._procs))
        self._send(workers, command, args if args is not None else [None] * len(workers))
        answers = self._answers(workers)
        for status, payload in answers:
            if status == "error":
                raise payload
        return [payload for _, payload in answers]

    def _call(self, name: str, *args: Any, **kwargs: Any) -> list[Any]:
        return self._all("call", [(name, args, kwargs)] * len(self._procs))

    # ---------------------------------------------------------------- the env
    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        n = self.num_envs
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        chosen = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        if mask is not None and np.shape(mask) != (n,):
            raise ValueError(f"reset_mask must have shape ({n},)")
        seeds = None if seed is None else _seed_list(seed, n)
        per_env = per_env_options(dict(options), n)
        scenarios = options.pop("scenarios", None)
        args = []
        for rows in self._slices:
            shard_options = dict(options) if scenarios is None else {"scenarios": list(scenarios[rows])}
            if mask is not None:
                shard_options["reset_mask"] = chosen[rows]
            args.append((None if seeds is None else seeds[rows], shard_options))
        workers = range(len(self._procs))
        self._send(workers, "reset", args)
        answers = self._answers(workers)
        for k, (status, payload) in enumerate(answers):
            rows = self._slices[k]
            if status == "ok":
                self._others_now[k] = payload
                # only options that a shard's reset accepted are reused by its autoresets
                for i in np.flatnonzero(chosen[rows]).tolist():
                    self._options[rows.start + i] = per_env[rows.start + i]
        self._started[:] = np.concatenate(self._all("started"))
        for status, payload in answers:
            if status == "error":
                raise payload
        return self._arrays["obs"].copy(), self._info(self._others_now)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        a = batch_action(actions, self.num_envs)
        if not self._started.all():
            raise reset_needed(np.flatnonzero(~self._started).tolist())
        arrays = self._arrays
        arrays["actions"][:] = a
        answers = self._all("step")
        self._others_now = [others for others, _ in answers]
        obs, reward = arrays["obs"].copy(), arrays["reward"].copy()
        terminated, truncated = arrays["terminated"].copy(), arrays["truncated"].copy()
        info = self._info(self._others_now)
        ended = terminated | truncated
        if ended.any():
            info.update(self._final(answers, info, ended))
        return obs, reward, terminated, truncated, info

    def _info(self, others: Sequence[dict[str, Any]]) -> dict[str, Any]:
        """The batch's info: numeric entries from shared memory, the rest joined from the shards."""
        out: dict[str, Any] = {}
        for k in self._template:
            if k.startswith("_"):
                out[k] = self._everyone
            elif k in self._others:
                out[k] = np.concatenate([o[k] for o in others])
            else:
                out[k] = self._arrays[f"info:{k}"].copy()
        return out

    def _final(self, answers: Sequence[tuple[dict[str, Any], Any]], info: dict[str, Any], ended: np.ndarray
               ) -> dict[str, Any]:
        """``final_obs`` and ``final_info`` of a step: a shard without ended sub-envs did not reset,
        so its final info is its step info."""
        final_obs = np.full(self.num_envs, None, dtype=object)
        final_info: dict[str, Any] = {}
        for k in self._numeric:
            column = info[k].copy()
            for rows, (_, final) in zip(self._slices, answers, strict=True):
                if final is not None:
                    column[rows] = self._arrays[f"final:{k}"][rows]
            final_info[k] = column
        for k in self._others:
            final_info[k] = np.concatenate([others[k] if final is None else final[2][k]
                                            for others, final in answers])
        for rows, (_, final) in zip(self._slices, answers, strict=True):
            if final is not None:
                for i, row in zip(final[0].tolist(), final[1], strict=True):
                    final_obs[rows.start + i] = row
        final_info = {k: final_info[k] for k in self._template if k in final_info}
        final_info["shift_duration"] = self._arrays["final:shift_duration"].copy()
        final_info.update({f"_{k}": ended for k in list(final_info)})
        return {"final_obs": final_obs, "_final_obs": ended, "final_info": final_info, "_final_info": ended}

    @property
    def impossible_redraws(self) -> int:
        """Autoresets drawn again because the clutches could not start them, over all shards."""
        return sum(self._redraws)

    @property
    def distribution(self) -> Any:
        """The scenario distribution later (auto)resets draw from, the same in every shard."""
        return self._probe.distribution

    def initial_action(self) -> np.ndarray:
        """Actions (N, 3) that hold the states reached by the last reset of each sub-env."""
        return np.concatenate(self._call("initial_action"))

    def render(self) -> np.ndarray | None:
        """The shift so far of sub-environment 0 (worker 0's first)."""
        if self.render_mode != "rgb_array":
            return None
        self._send([0], "call", [("render", (), {})])
        status, payload = self._answers([0])[0]
        if status == "error":
            raise payload
        return payload

    def set_distribution(self, *args: Any, **kwargs: Any) -> None:
        """``DDCTShiftVectorEnv.set_distribution`` on every shard, checked first in the parent
        under every sub-env's reset options (the same refusal as the one-process env's)."""
        self._probe._options = list(self._options)
        self._probe.set_distribution(*args, **kwargs)
        self._call("set_distribution", *args, **kwargs)

    def set_reward_weights(self, weights: Any) -> None:
        """``DDCTShiftVectorEnv.set_reward_weights`` on every shard, checked first in the parent."""
        self._probe.set_reward_weights(weights)
        self._call("set_reward_weights", weights)

    def gather_core(self, *paths: str) -> list[Any]:
        """Attributes of the shards' cores (dotted paths): arrays joined over the sub-envs,
        anything else worker 0's (the same in every shard)."""
        parts = self._all("gather", [paths] * len(self._procs))
        return [np.concatenate(values) if isinstance(values[0], np.ndarray) else values[0]
                for values in zip(*parts, strict=True)]

    # ------------------------------------------------------------------ close
    def _terminate(self) -> None:
        self.closed = True
        procs = self._procs[1:]
        for proc in procs:
            if proc.is_alive():
                proc.terminate()
        for proc in procs:
            proc.join(5.0)
            if proc.is_alive():
                proc.kill()
                proc.join()
        for conn in self._conns[1:]:
            conn.close()

    def close_extras(self, **kwargs: Any) -> None:
        """Ask every worker to close its env and exit, then join them (terminating any that hang)."""
        self._local.env.close()
        for k, conn in enumerate(self._conns):
            if k == 0:
                continue
            try:
                conn.send(("close", None))
            except (BrokenPipeError, ConnectionError, OSError):
                continue
            if conn.poll(min(self.timeout_s, 10.0)):
                with contextlib.suppress(EOFError, ConnectionError, OSError):
                    conn.recv()
            self._procs[k].join(5.0)
        self._terminate()

    def close(self, **kwargs: Any) -> None:
        if self.closed:
            return
        super().close(**kwargs)
