"""A whole drive cycle for N cars at once under the paper's controller and the launch controller.

    python benchmarks/drive_cycle.py                          # WLTC 3b, 64 nominal cars
    python benchmarks/drive_cycle.py --randomize default      # 64 cars of the default randomization

Runs the native DDCTDrive-v0 vector env (``ddct_gym.drive_env``) with
``WindowPolicies(InShiftFrame(PaperController(sync_on_crossing=True)), InShiftFrame(LaunchController()))`` until every
car has finished its first cycle, and prints the wall time and its split: the windows' physics
(the shift and launch steps of every car, one batched step each), the cruise between windows,
the policies, and the env layer around them (observations, infos, window bookkeeping), and how
many vector steps have a car in a launch window (the steps the launch controller runs in).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import ddct_gym  # noqa: F401  (registers DDCTDrive-v0)
from baselines import LaunchController, PaperController
from baselines.shift_frame import InShiftFrame
from ddct_gym.cycles import CYCLES
from ddct_gym.drive_policy import WINDOW_INDEX, WindowPolicies


def run(cars: int, cycle: str, randomize: str | bool, seed: int) -> dict[str, float]:
    env = gym.make_vec("DDCTDrive-v0", num_envs=cars, vectorization_mode="vector_entry_point", cycle=cycle,
                       randomize=randomize)
    core = env.unwrapped.core if hasattr(env, "unwrapped") else env.core
    policy = WindowPolicies(InShiftFrame(PaperController(sync_on_crossing=True)), InShiftFrame(LaunchController()))
    started, cpu_started = time.perf_counter(), time.process_time()
    obs, _ = env.reset(seed=seed)
    done = np.zeros(cars, dtype=bool)
    steps, policy_s, windows, ok, launching = 0, 0.0, 0, 0, 0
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
            done |= terminated
    total = time.perf_counter() - started
    return {"total_s": total, "cpu_s": time.process_time() - cpu_started, "vector_steps": steps,
            "windows_s": core.window_seconds, "cruise_s": core.cruise_seconds,
            "policy_s": policy_s, "window_car_steps": core.window_steps, "cruise_car_steps": core.cruise_steps,
            "windows": windows, "completed": ok, "launch_steps": launching}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cars", type=int, default=64)
    parser.add_argument("--cycle", choices=CYCLES, default="wltc_3b")
    parser.add_argument("--randomize", choices=("none", "default", "wide"), default="none")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    r = run(args.cars, args.cycle, False if args.randomize == "none" else args.randomize, args.seed)
    rest = r["total_s"] - r["windows_s"] - r["cruise_s"] - r["policy_s"]
    print(f"{args.cycle}, {args.cars} cars (randomize {args.randomize}): {r['total_s']:.1f} s wall "
          f"({r['cpu_s']:.1f} s of CPU), {r['vector_steps']} vector steps ({r['launch_steps']} with a car in a launch "
          f"window), {r['windows']} windows of which {r['completed']} completed")
    print("| part | s | share | car-steps |\n|---|---|---|---|")
    for name, seconds, count in (("windows (physics)", r["windows_s"], r["window_car_steps"]),
                                 ("cruise", r["cruise_s"], r["cruise_car_steps"]), ("policies", r["policy_s"], ""),
                                 ("env layer", rest, "")):
        print(f"| {name} | {seconds:.1f} | {seconds / r['total_s']:.0%} | {count} |")


if __name__ == "__main__":
    main()
