"""A whole drive cycle for N cars at once under the paper's controller and the launch controller.

    python benchmarks/drive_cycle.py                          # WLTC 3b, 64 nominal cars
    python benchmarks/drive_cycle.py --randomize default      # 64 cars of the default randomization
    python benchmarks/drive_cycle.py --randomize default --workers 2   # the cars in two processes

Runs the native DDCTDrive-v0 vector env (``ddct_gym.drive_env``) with
``WindowPolicies(InShiftFrame(PaperController(sync_on_crossing=True)), InShiftFrame(LaunchController()))`` until every
car has finished its first cycle, and prints the wall time and its split: the windows' physics
(the shift and launch steps of every car, one batched step each), the cruise between windows,
the policies, and the env layer around them (observations, infos, window bookkeeping), and how
many vector steps have a car in a launch window (the steps the launch controller runs in).

``--workers K`` splits the cars into K shards of consecutive cars (the first shards take the
remainder), each driven in a process of its own with the seeds its cars have in the whole batch
(car i: ``seed + i``). A car's cycle depends on its seed alone, not on the cars beside it, so the
shards' per-car results are those of the one batch (``tests/test_drive.py`` checks it); the wall
time is the pool's, the split sums the shards' parts (CPU-seconds of all processes).
"""

from __future__ import annotations

import argparse
import multiprocessing
import time

import gymnasium as gym
import numpy as np

import ddct_gym  # noqa: F401  (registers DDCTDrive-v0)
from baselines import LaunchController, PaperController
from baselines.shift_frame import InShiftFrame
from ddct_gym.cycle_report import CAR_KEYS
from ddct_gym.cycles import CYCLES
from ddct_gym.drive_policy import WINDOW_INDEX, WindowPolicies

PART_KEYS = ("cpu_s", "windows_s", "cruise_s", "policy_s", "window_car_steps", "cruise_car_steps", "windows",
             "completed")


def run(cars: int, cycle: str, randomize: str | bool, seed: int) -> dict[str, float]:
    """One batch of ``cars`` cars (car i seeded ``seed + i``) over ``cycle``: times, counts and
    each car's cycle figures (``per_car``, ``CAR_KEYS``)."""
    env = gym.make_vec("DDCTDrive-v0", num_envs=cars, vectorization_mode="vector_entry_point", cycle=cycle,
                       randomize=randomize)
    core = env.unwrapped.core if hasattr(env, "unwrapped") else env.core
    policy = WindowPolicies(InShiftFrame(PaperController(sync_on_crossing=True)), InShiftFrame(LaunchController()))
    started, cpu_started = time.perf_counter(), time.process_time()
    obs, _ = env.reset(seed=seed)
    done = np.zeros(cars, dtype=bool)
    steps, policy_s, windows, ok, launching = 0, 0.0, 0, 0, 0
    per_car: list[dict[str, float]] = [{} for _ in range(cars)]
    while not done.all():
        launching += bool((obs[:, WINDOW_INDEX] < 0).any())  # the launch controller runs in this step
        t = time.perf_counter()
        action, _ = policy.predict(obs)
        policy_s += time.perf_counter() - t
        obs, _, terminated, _, info = env.step(action)
        steps += 1
        first = terminated & ~done
        if first.any():
            final = info["final_info"]
            windows += int((final["shifts"][first] + final["launches"][first]).sum())
            ok += int((final["shifts_ok"][first] + final["launches_ok"][first]).sum())
            for i in np.flatnonzero(first).tolist():
                per_car[i] = {k: float(final[k][i]) for k in CAR_KEYS}
            done |= terminated
    total = time.perf_counter() - started
    return {"total_s": total, "cpu_s": time.process_time() - cpu_started, "vector_steps": steps,
            "windows_s": core.window_seconds, "cruise_s": core.cruise_seconds,
            "policy_s": policy_s, "window_car_steps": core.window_steps, "cruise_car_steps": core.cruise_steps,
            "windows": windows, "completed": ok, "launch_steps": launching, "per_car": per_car}


def _run_shard(job: tuple[int, str, str | bool, int]) -> dict[str, float]:
    return run(*job)


def run_sharded(cars: int, cycle: str, randomize: str | bool, seed: int, workers: int) -> dict[str, float]:
    """``run`` with the cars split into ``workers`` shards, each in a process of its own (spawned):
    the pool's wall time, the shards' parts summed, the per-car figures in the whole batch's order."""
    if not 1 <= workers <= cars:
        raise ValueError(f"workers must be in 1..{cars} (one car a shard at least), got {workers}")
    sizes = [cars // workers + (k < cars % workers) for k in range(workers)]
    starts = np.concatenate(([0], np.cumsum(sizes)[:-1])).tolist()
    jobs = [(size, cycle, randomize, seed + start) for size, start in zip(sizes, starts, strict=True)]
    started = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(workers) as pool:
        shards = pool.map(_run_shard, jobs)
    total = time.perf_counter() - started
    out: dict[str, float] = {k: sum(r[k] for r in shards) for k in PART_KEYS}
    out.update(total_s=total, vector_steps=max(r["vector_steps"] for r in shards),
               launch_steps=max(r["launch_steps"] for r in shards),
               per_car=[car for r in shards for car in r["per_car"]])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cars", type=int, default=64)
    parser.add_argument("--cycle", choices=CYCLES, default="wltc_3b")
    parser.add_argument("--randomize", choices=("none", "default", "wide"), default="none")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=1, help="processes the cars are split over (default 1)")
    args = parser.parse_args()
    randomize = False if args.randomize == "none" else args.randomize
    if args.workers == 1:
        r = run(args.cars, args.cycle, randomize, args.seed)
    else:
        try:
            r = run_sharded(args.cars, args.cycle, randomize, args.seed, args.workers)
        except ValueError as e:
            parser.error(str(e))
    # the split is in seconds of the shards' processes: with workers, it adds up to more than the wall time
    whole = r["cpu_s"] if args.workers > 1 else r["total_s"]
    rest = whole - r["windows_s"] - r["cruise_s"] - r["policy_s"]
    print(f"{args.cycle}, {args.cars} cars (randomize {args.randomize}, {args.workers} worker"
          f"{'s' if args.workers > 1 else ''}): {r['total_s']:.1f} s wall "
          f"({r['cpu_s']:.1f} s of CPU), {r['vector_steps']} vector steps ({r['launch_steps']} with a car in a launch "
          f"window), {r['windows']} windows of which {r['completed']} completed")
    print("| part | s | share | car-steps |\n|---|---|---|---|")
    for name, seconds, count in (("windows (physics)", r["windows_s"], r["window_car_steps"]),
                                 ("cruise", r["cruise_s"], r["cruise_car_steps"]), ("policies", r["policy_s"], ""),
                                 ("env layer", rest, "")):
        print(f"| {name} | {seconds:.1f} | {seconds / whole:.0%} | {count} |")


if __name__ == "__main__":
    main()
