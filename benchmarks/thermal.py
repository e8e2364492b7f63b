"""Clutch heat: the calibration figures, the launch figure and the thermal network's cost.

    python benchmarks/thermal.py                     # calibration (a)-(c) and energy balances
    python benchmarks/thermal.py --figure benchmarks/figures/thermal_launches.png
    python benchmarks/thermal.py --speed [--sizes 1 1024] [--steps 400] [--repeats 5]

Calibration (docs/physics.md, Clutch heat): (a) the interface temperature rise of the
``standard`` suite's shifts under the paper controller; (b) the interface peaks over ten
emulated launches on a 12 % grade (``ddct_gym.thermal.launch_series``); (c) the bulk's cooling
time constant. ``--speed`` times ``DDCTShiftVectorEnv.step`` (and the single env at N = 1) under
the paper controller with the thermal network off and on, paired in one process: the two envs
take turns in blocks of steps, so that machine load hits both alike, and the controller's own
time is not counted.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from baselines import PaperController
from ddct_gym import suites
from ddct_gym.env import DDCTShiftEnv, DDCTShiftVectorEnv
from ddct_gym.thermal import LAUNCHES, ThermalParams, bulk_cooling_time_constant, figure, launch_peaks, launch_series


def suite_rises(suite: str = "standard", thermal: ThermalParams | None = None) -> dict[str, np.ndarray]:
    """Per shift of ``suite`` under the paper controller: its friction work (J), the peak rise
    of the hotter interface over its start (K), and the episode's energy residual
    ``friction_work - heat_stored - heat_lost`` (J) with its scale (the sum of their magnitudes)."""
    scenarios = suites.load(suite)
    n = len(scenarios)
    env = DDCTShiftVectorEnv(n, thermal=thermal or True)
    obs, info = env.reset(seed=[s["seed"] for s in scenarios],
                          options={"scenarios": [{k: v for k, v in s.items() if k != "seed"} for s in scenarios]})
    start = np.maximum(info["temp_cl1"], info["temp_cl2"])
    controller, done = PaperController(), np.zeros(n, dtype=bool)
    out = {k: np.zeros(n) for k in ("work", "rise", "residual", "scale")}
    while not done.all():
        obs, _, terminated, truncated, info = env.step(controller.predict(obs)[0])
        ended = terminated | truncated
        last = info["final_info"] if ended.any() else info
        hot = np.where(ended, np.maximum(last["temp_cl1"], last["temp_cl2"]),
                       np.maximum(info["temp_cl1"], info["temp_cl2"]))
        live = ~done
        out["rise"][live] = np.maximum(out["rise"][live], (hot - start)[live])
        finished = ended & live
        for key, value in (("work", last["friction_work"]),
                           ("residual", last["friction_work"] - last["heat_stored"] - last["heat_lost"]),
                           ("scale", last["friction_work"] + np.abs(last["heat_stored"]) + np.abs(last["heat_lost"]))):
            out[key][finished] = value[finished]
        done |= ended
    return out


def calibration() -> None:
    p = ThermalParams()
    r = suite_rises()
    window = (r["work"] >= 500.0) & (r["work"] <= 4000.0)
    print("(a) standard suite, paper controller: interface rise over the start, K")
    print(f"    all {r['work'].size} shifts: mean {r['rise'].mean():.1f} (friction work mean {r['work'].mean():.0f} J)")
    print(f"    the {window.sum()} shifts with 0.5-4 kJ: mean {r['rise'][window].mean():.1f}, "
          f"{np.min(r['rise'][window]):.1f}..{np.max(r['rise'][window]):.1f} "
          f"({np.mean(r['rise'][window] / r['work'][window]) * 1e3:.1f} K per kJ)")
    print(f"    energy balance: max |residual| / scale {np.max(np.abs(r['residual']) / r['scale']):.1e}")
    t, temps, net = launch_series(p)
    peaks = launch_peaks(t, temps)
    print(f"(b) {LAUNCHES} launches: interface peaks " + " ".join(f"{x:.0f}" for x in peaks) + " C")
    print(f"    energy balance: residual {net.heat_in[0] - net.heat_stored[0] - net.heat_lost[0]:.1e} J "
          f"of {net.heat_in[0]:.0f} J")
    print(f"(c) bulk cooling time constant {bulk_cooling_time_constant(p) / 60:.1f} min; the network's time "
          "constants " + " ".join(f"{x:.3g}" for x in p.time_constants()) + " s")


def _step_seconds(env: object, controller: PaperController, obs: np.ndarray, steps: int,
                  clock: Callable[[], float] = time.perf_counter) -> tuple[float, np.ndarray]:
    """Seconds of ``steps`` env steps by ``clock`` (the controller not counted) and the last
    observation; the single env is reset where its episode ends."""
    total = 0.0
    for _ in range(steps):
        action = controller.predict(obs if obs.ndim == 2 else obs[None])[0]
        if obs.ndim == 1:
            action = action[0]
        start = clock()
        result = env.step(action)
        total += clock() - start
        obs = result[0]
        if obs.ndim == 1 and (result[2] or result[3]):
            obs = env.reset()[0]
            controller.reset()
    return total, obs


def in_turns(makes: dict[Any, Callable[[], Any]], steps: int, repeats: int, block: int = 50,
             clock: Callable[[], float] = time.perf_counter) -> dict[Any, float]:
    """Steps per second of each env ``makes`` builds, the envs stepped in turns of ``block``
    steps (the fastest of ``repeats`` rounds; seconds by ``clock``, e.g. ``time.process_time``
    for the CPU time of this process); the envs are closed at the end."""
    envs, obs, controllers, seconds = {}, {}, {}, {key: [] for key in makes}
    for key, make in makes.items():
        envs[key] = make()
        obs[key] = envs[key].reset(seed=0)[0]
        controllers[key] = PaperController()
    for _ in range(repeats):
        total = dict.fromkeys(makes, 0.0)
        for _ in range(max(steps // block, 1)):
            for key in makes:
                dt, obs[key] = _step_seconds(envs[key], controllers[key], obs[key], block, clock)
                total[key] += dt
        for key in makes:
            seconds[key].append(total[key])
    per = max(steps // block, 1) * block
    for env in envs.values():
        env.close()
    return {key: per * getattr(envs[key], "num_envs", 1) / min(seconds[key]) for key in makes}


def paired(make: Callable[[bool], Any], steps: int, repeats: int, block: int = 50) -> tuple[float, float]:
    """Steps per second of the env ``make(thermal)`` makes, thermal off and on, in turns."""
    rates = in_turns({on: (lambda on=on: make(on)) for on in (False, True)}, steps, repeats, block)
    return rates[False], rates[True]


def speed(sizes: list[int], steps: int, repeats: int) -> None:
    print("env steps/s under the paper controller, thermal off / on (fastest of each, paired):")
    rows = [("single env", lambda on: DDCTShiftEnv(thermal=on))]
    rows += [(f"vector N={n}", lambda on, n=n: DDCTShiftVectorEnv(n, thermal=on)) for n in sizes]
    for name, make in rows:
        off, on = paired(make, steps, repeats)
        print(f"  {name:14s} {off:10.0f} {on:10.0f}   cost {100 * (off / on - 1):+.1f} % of a step")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--figure", metavar="PNG", help="draw the emulated launches to this file")
    parser.add_argument("--speed", action="store_true", help="time the env with the thermal network off and on")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 1024])
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    if args.figure:
        figure(args.figure)
        print("wrote", args.figure)
    if args.speed:
        speed(args.sizes, args.steps, args.repeats)
    if not (args.figure or args.speed):
        calibration()


if __name__ == "__main__":
    main()
