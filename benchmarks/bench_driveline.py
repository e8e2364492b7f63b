"""Speed of the bare physics core: control steps per second at several batch sizes.

Each vehicle runs an open-loop 1-2 clutch-to-clutch crossover (unlock, slip, lock events
included) from a quasi-steady start at 17.51 km/h; the clock covers ``Driveline.step`` only.
Also counts the Python-level C calls (numpy and builtins) of one event-free step at N = 1.

    python benchmarks/bench_driveline.py [--sizes 1 64 1024 4096 16384] [--steps 150]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from ddct_gym.driveline import Driveline


def crossover(k: np.ndarray, clamp: np.ndarray) -> np.ndarray:
    """Open-loop force schedule at control step k (per vehicle, staggered)."""
    a = np.clip(k / 30.0, 0.0, 1.0)
    return np.stack((clamp * (1.0 - a), 3500.0 * np.clip(k / 25.0, 0.0, 1.0)), axis=1)


def run(n: int, steps: int) -> tuple[float, int]:
    dl = Driveline(n)
    init = dl.reset(1, 2, 1, 17.51 / 3.6, 0.3)
    clamp, throttle = init["force"][:, 0], init["throttle"]
    offset = np.arange(n) % 40  # stagger the shifts so events spread over the run
    forces = [crossover(k - offset, clamp) for k in range(steps)]
    dl.step(forces[0], throttle)
    start = time.perf_counter()
    for k in range(1, steps):
        dl.step(forces[k], throttle)
    elapsed = time.perf_counter() - start
    return elapsed / (steps - 1), sum(1 for _ in dl.lock)


def count_calls(steps: int = 5) -> float:
    dl = Driveline(1)
    init = dl.reset(1, 2, 1, 17.51 / 3.6, 0.3)
    calls = 0

    def profiler(frame, event, arg):
        nonlocal calls
        if event == "c_call":
            calls += 1

    sys.setprofile(profiler)
    for _ in range(steps):
        dl.step(init["force"], init["throttle"])
    sys.setprofile(None)
    return calls / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096, 16384])
    parser.add_argument("--steps", type=int, default=150)
    args = parser.parse_args()
    print(f"substeps per 10 ms control step: {Driveline(1).substeps} (physics step 1 ms)")
    print(f"C-level calls per event-free control step at N=1: {count_calls():.0f}")
    print(f"{'N':>7} {'us/step':>10} {'steps/s':>10} {'vehicle-steps/s':>16}")
    for n in args.sizes:
        steps = args.steps if n <= 4096 else max(40, args.steps // 3)
        per_step, _ = run(n, steps)
        print(f"{n:>7} {per_step * 1e6:>10.1f} {1 / per_step:>10.0f} {n / per_step:>16,.0f}")


if __name__ == "__main__":
    main()
