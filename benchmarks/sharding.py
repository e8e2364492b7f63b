"""Speed of the sharded vector env (``workers=K``) and the costs that bound its scaling.

    python benchmarks/bench_env.py --workers 1 2 [--sizes 4096] [--steps 200] [--repeats 3] [--block 10]
    python benchmarks/bench_env.py --workers 1 2 --costs [--sizes 4096]

    python benchmarks/bench_env.py --workers 1 2 --independent [--sizes 4096]

``--workers`` times ``make_vec("DDCTShift-v0", num_envs=N, workers=K)``'s env (absolute
actions, the bare defaults) under the paper controller for every K, the envs stepped in turns
of ``--block`` steps in one run (the controller's own time not counted), and prints the rates
over the first K's. ``--costs`` measures what a step of K shards adds to a shard's own step:
the per-shard step time at N/K (CPU seconds of one process, what the step takes with a core
of its own), the parent's copy cost per MB and the bytes it copies per step, and the step
barrier (a command to every worker and their answers); from them it estimates the rate up
to 16 workers, one core each. ``--independent`` measures the ceiling of any sharding on this
machine: K processes, each with a one-process env of N/K, stepping at the same time with no
shared memory and no barrier, their env-steps added, over one process of N.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from thermal import in_turns  # benchmarks/thermal.py, beside this script

from ddct_gym.sharded import WORKER_THREADS, ShardedShiftVectorEnv, make_vector_env

ESTIMATED_WORKERS = (1, 2, 4, 8, 16)


def speed(sizes: list[int], workers: list[int], steps: int, repeats: int, block: int) -> None:
    print(f"env steps/s under the paper controller, workers in turns of {block} steps (fastest of {repeats}):")
    for n in sizes:
        rates = in_turns({k: (lambda k=k, n=n: make_vector_env(n, k)) for k in workers}, steps, repeats, block)
        first = rates[workers[0]]
        for k in workers:
            print(f"  N={n:<6d} workers={k:<3d} {rates[k]:12,.0f}   x{rates[k] / first:.2f} of workers={workers[0]}")


def copy_seconds_per_mb(megabytes: int = 16, repeats: int = 20) -> float:
    """Seconds to copy one MB out of a large array (the parent's reads of the shared block)."""
    src = np.ones(megabytes * 2**17)
    dst = np.empty_like(src)
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        np.copyto(dst, src)
        best = min(best, time.perf_counter() - start)
    return best / megabytes


def barrier_seconds(env: ShardedShiftVectorEnv, repeats: int = 500) -> float:
    """Seconds of one command to every worker and the wait for all answers (an empty gather)."""
    env.gather_core()
    start = time.perf_counter()
    for _ in range(repeats):
        env.gather_core()
    return (time.perf_counter() - start) / repeats


def step_bytes(env: ShardedShiftVectorEnv) -> int:
    """Bytes the parent writes and reads in shared memory per step (actions, observations,
    rewards, flags and the numeric info; the final info only on steps where sub-envs end)."""
    return sum(a.nbytes for name, a in env._arrays.items() if not name.startswith("final:"))


def costs(sizes: list[int], steps: int, repeats: int, block: int) -> None:
    per_mb = copy_seconds_per_mb()
    for n in sizes:
        shards = [n // k for k in ESTIMATED_WORKERS]
        # CPU seconds: what a shard's step takes with a core of its own, also on a loaded machine
        rates = in_turns({m: (lambda m=m: make_vector_env(m, 1)) for m in shards}, steps, repeats, block,
                         time.process_time)
        shard_step = {m: m / rates[m] for m in shards}
        env = ShardedShiftVectorEnv(n, 2)
        barrier, moved = barrier_seconds(env), step_bytes(env)
        env.close()
        copy = per_mb * moved / 2**20
        print(f"N={n}: copy {per_mb * 1e6:.0f} us/MB x {moved / 2**20:.2f} MB/step = {copy * 1e6:.0f} us; "
              f"barrier {barrier * 1e6:.0f} us at 2 workers")
        print(f"  {'workers':>7} {'shard N':>8} {'shard CPU us':>12} {'step us':>8} {'env-steps/s':>12} {'x 1':>6}")
        for k, m in zip(ESTIMATED_WORKERS, shards, strict=True):
            # the parent's copies are serial, each worker writes its share; the parent's pipe
            # traffic grows with the workers it waits on
            total = shard_step[m] + (0.0 if k == 1 else copy + copy / k + barrier * k / 2)
            print(f"  {k:>7} {m:>8} {shard_step[m] * 1e6:>12.0f} {total * 1e6:>8.0f} {n / total:>12,.0f} "
                  f"{shard_step[n] / total:>6.2f}")


def _alone(n: int, steps: int, start: Any, rates: Any) -> None:
    """One independent shard: a one-process env of ``n`` under the controller, ``steps`` steps
    from when every shard is ready; its env-steps/s into ``rates``."""
    from thermal import _step_seconds  # benchmarks/thermal.py, beside this script

    from baselines import PaperController

    env = make_vector_env(n, 1)
    obs, controller = env.reset(seed=0)[0], PaperController()
    _, obs = _step_seconds(env, controller, obs, 10)  # warm: the first steps build the tables
    start.wait()
    seconds, _ = _step_seconds(env, controller, obs, steps)
    rates.put(n * steps / seconds)
    env.close()


def independent(sizes: list[int], workers: list[int], steps: int, repeats: int) -> None:
    """For each N and K: K independent processes of N/K envs at once, their added rates over one
    process of N (the best of ``repeats``): what sharding would give with free communication."""
    import multiprocessing as mp
    import os
    import sys

    ctx = mp.get_context("spawn")
    here = os.path.dirname(os.path.abspath(__file__))
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [here, os.environ.get("PYTHONPATH")]))
    os.environ.update({k: v for k, v in WORKER_THREADS.items() if k not in os.environ})
    sys.path.insert(0, here)
    print(f"independent processes of N/K envs at once under the paper controller (best of {repeats}):")
    for n in sizes:
        best: dict[int, float] = {}
        for k in workers:
            for _ in range(repeats):
                start, rates = ctx.Barrier(k), ctx.Queue()
                procs = [ctx.Process(target=_alone, args=(n // k, steps, start, rates)) for _ in range(k)]
                for proc in procs:
                    proc.start()
                total = sum(rates.get() for _ in procs)
                for proc in procs:
                    proc.join()
                best[k] = max(best.get(k, 0.0), total)
        for k in workers:
            print(f"  N={n:<6d} K={k:<3d} {best[k]:12,.0f}   x{best[k] / best[workers[0]]:.2f} of K={workers[0]}")

