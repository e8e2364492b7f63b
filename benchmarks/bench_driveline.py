"""Speed of the bare physics core: control steps per second at several batch sizes.

Each vehicle runs an open-loop 1-2 clutch-to-clutch crossover (unlock, slip, lock events
included) from a quasi-steady start at 17.51 km/h; the clock covers ``Driveline.step`` only.
Also counts the operations of one event-free step at N = 1: the calls, operators and
subscripts the Python code executes (each one a NumPy call when it acts on arrays).

    python benchmarks/bench_driveline.py [--sizes 1 64 1024 4096 16384] [--steps 150] [--reference]
"""

from __future__ import annotations

import argparse
import dis
import sys
import time

import numpy as np

from ddct_gym.driveline import Driveline


def crossover(k: np.ndarray, clamp: np.ndarray) -> np.ndarray:
    """Open-loop force schedule at control step k (per vehicle, staggered)."""
    a = np.clip(k / 30.0, 0.0, 1.0)
    return np.stack((clamp * (1.0 - a), 3500.0 * np.clip(k / 25.0, 0.0, 1.0)), axis=1)


def run(n: int, steps: int, reference: bool = False) -> float:
    """Seconds per control step of ``n`` vehicles."""
    dl = Driveline(n, reference=reference)
    init = dl.reset(1, 2, 1, 17.51 / 3.6, 0.3)
    clamp, throttle = init["force"][:, 0], init["throttle"]
    offset = np.arange(n) % 40  # stagger the shifts so events spread over the run
    forces = [crossover(k - offset, clamp) for k in range(steps)]
    dl.step(forces[0], throttle)
    start = time.perf_counter()
    for k in range(1, steps):
        dl.step(forces[k], throttle)
    return (time.perf_counter() - start) / (steps - 1)


def count_operations(steps: int = 5, reference: bool = False) -> float:
    """Calls, operators and subscripts executed per event-free control step at N = 1."""
    dl = Driveline(1, reference=reference)
    init = dl.reset(1, 2, 1, 17.51 / 3.6, 0.3)
    dl.step(init["force"], init["throttle"])
    wanted = {dis.opmap[name] for name in ("CALL", "CALL_FUNCTION_EX", "BINARY_OP", "BINARY_SUBSCR",
                                           "STORE_SUBSCR", "COMPARE_OP") if name in dis.opmap}
    count = 0

    def tracer(frame, event, arg):
        nonlocal count
        frame.f_trace_opcodes = True
        if event == "opcode" and frame.f_code.co_code[frame.f_lasti] in wanted:
            count += 1
        return tracer

    sys.settrace(tracer)
    for _ in range(steps):
        dl.step(init["force"], init["throttle"])
    sys.settrace(None)
    return count / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096, 16384])
    parser.add_argument("--steps", type=int, default=150)
    parser.add_argument("--reference", action="store_true", help="time the per-vehicle reference products")
    args = parser.parse_args()
    print(f"substeps per 10 ms control step: {Driveline(1).substeps} (physics step 1 ms)")
    print(f"operations (calls, operators, subscripts) per event-free control step at N=1: "
          f"{count_operations():.0f} (per-vehicle reference products: {count_operations(reference=True):.0f})")
    print(f"{'N':>7} {'us/step':>10} {'steps/s':>10} {'vehicle-steps/s':>16}")
    for n in args.sizes:
        steps = args.steps if n <= 4096 else max(40, args.steps // 3)
        per_step = run(n, steps, args.reference)
        print(f"{n:>7} {per_step * 1e6:>10.1f} {1 / per_step:>10.0f} {n / per_step:>16,.0f}")


if __name__ == "__main__":
    main()
