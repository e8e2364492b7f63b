"""Launches from standstill under the launch controller: the figures and numbers of docs/physics.md.

    python benchmarks/launch.py                    # the numbers (temperature rises, the controller's launches)
    python benchmarks/launch.py --trace benchmarks/figures/launch_trace.png \\
                                --abuse benchmarks/figures/launch_abuse.png

Numbers: the interface temperature rise of the ``standard`` suite's shifts under the paper
controller (per shift: mean, median, max), of the ``launch`` suite's launches on the flat and on
12 % at each pedal, over the ``launch_abuse`` suite (each launch's start and peak interface, the
CL1 pressure plate and centre plate at its end, its lowest friction coefficient), the launch
controller's summaries on both launch suites, and how far the control unit's CL1 temperature
estimate reads below the truth at the peak when the clutches grip 20 % more than nominal.
``--trace`` draws one launch (12 %, pedal 0.6): speeds, clutch forces and throttle, interface
temperatures and the CL1 coefficient.
``--abuse`` draws the ten abuse launches and their pauses on one time axis: the interface, the
CL1 pressure plate and the centre plate, with the CL1 coefficient.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from thermal import suite_rises  # benchmarks/thermal.py, beside this script

from baselines.launch_controller import LaunchController
from ddct_gym import suites
from ddct_gym.launch import DDCTLaunchEnv
from ddct_gym.launch_rollout import CHAIN_KEY, launch_rollout, summarize_launches
from ddct_gym.launch_scenarios import grade_rad
from ddct_gym.params import DDCTParams
from ddct_gym.thermal import CENTRE, INTERFACE, PLATE, StepMatrices, ThermalParams, thermal_step

PAUSE_DT = 0.1  # s: the steps of a pause's cooling in the abuse figure
ESTIMATE_FRICTION_FACTOR = 1.2  # a clutch gripping 20 % more than the control unit's nominal model


def one_launch(options: dict, nodes: list[float] | None = None) -> dict[str, np.ndarray]:
    """Per step of one launch under the controller: time, speeds, forces, throttle, every node
    temperature and the CL1 coefficient (from the env's thermal network)."""
    env = DDCTLaunchEnv()
    run = dict(options, **({"thermal_nodes": nodes} if nodes is not None else {}))
    obs, info = env.reset(seed=0, options=run)
    controller, rows, done = LaunchController(), [], False
    while True:
        rows.append([info["time"], info["omega_e"], info["omega_cl1"], info["F1"], info["F2"], info["throttle"],
                     info["mu_cl1"], *env.core.thermal.temps[0]])
        if done:
            break
        obs, _, done, _, info = env.step(controller.predict(obs)[0])
    a = np.array(rows)
    out = {k: a[:, i] for i, k in enumerate(("time", "omega_e", "omega_cl1", "F1", "F2", "throttle", "mu_cl1"))}
    out["nodes"] = a[:, 7:]
    out["success"] = np.array(info["success"])
    return out


def estimate_peaks(options: dict, friction_factor: float) -> tuple[float, float]:
    """(true, estimated) peak CL1 interface temperature (C) of one launch under the controller,
    both clutches' coefficients ``friction_factor`` times nominal: the control unit's estimate
    runs on the nominal friction model, so it drifts as the real friction does."""
    mu = {k: friction_factor * getattr(DDCTParams(), k) for k in ("mu_kinetic", "mu_static")}
    env = DDCTLaunchEnv()
    obs, info = env.reset(seed=0, options=dict(options, params=mu))
    controller, true_c, estimated_c, done = LaunchController(), [], [], False
    while not done:
        obs, _, done, _, info = env.step(controller.predict(obs)[0])
        true_c.append(info["temp_cl1"])
        estimated_c.append(float(env.core.estimate.interface_c[0, 0]))
    return max(true_c), max(estimated_c)


def abuse_series(params: ThermalParams | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
    """The ``launch_abuse`` suite as one time series: time (s), node temperatures (C) and the CL1
    coefficient (NaN in the pauses), and each launch's trace."""
    p = params or ThermalParams()
    m = StepMatrices.of(p, PAUSE_DT)
    t0, times, temps, mus, launches, nodes = 0.0, [], [], [], [], None
    for s in suites.load("launch_abuse"):
        if CHAIN_KEY in s and nodes is not None:
            state = nodes[None]
            for k in range(round(s[CHAIN_KEY] / PAUSE_DT)):
                state = thermal_step(m, state, np.zeros((1, 2)))[0]
                times.append(t0 + (k + 1) * PAUSE_DT)
                temps.append(state[0])
                mus.append(np.nan)
            t0 += s[CHAIN_KEY]
            nodes = state[0]
        run = one_launch({k: v for k, v in s.items() if k not in ("seed", CHAIN_KEY)},
                         None if nodes is None else [float(x) for x in nodes])
        times += list(t0 + run["time"])
        temps += list(run["nodes"])
        mus += list(run["mu_cl1"])
        t0 += float(run["time"][-1])
        nodes = run["nodes"][-1]
        launches.append(run)
    return np.array(times), np.array(temps), np.array(mus), launches


def trace_figure(path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run = one_launch({"pedal": 0.6, "grade": grade_rad(12.0)})
    t = run["time"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    axes[0].plot(t, run["omega_e"], label="engine")
    axes[0].plot(t, run["omega_cl1"], label="CL1 disc")
    axes[0].set_ylabel("speed (rad/s)")
    axes[1].plot(t, run["F1"], label="CL1 force")
    axes[1].plot(t, run["F2"], label="CL2 force")
    axes[1].set_ylabel("force (N)")
    throttle = axes[1].twinx()
    throttle.plot(t, run["throttle"], "k:", label="throttle")
    throttle.set_ylabel("throttle")
    axes[2].plot(t, run["nodes"][:, INTERFACE[0]], label="CL1 interface")
    axes[2].plot(t, run["nodes"][:, INTERFACE[1]], label="CL2 interface")
    axes[2].plot(t, run["nodes"][:, PLATE[0]], label="CL1 pressure plate")
    axes[2].set_ylabel("temperature (C)")
    mu = axes[2].twinx()
    mu.plot(t, run["mu_cl1"], "k:", label="CL1 mu")
    mu.set_ylabel("CL1 kinetic friction coefficient")
    axes[2].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    fig.suptitle("a launch on a 12 % grade at pedal 0.6 under the launch controller")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def abuse_figure(path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, temps, mus, _ = abuse_series()
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for node, label in ((INTERFACE[0], "CL1 interface"), (PLATE[0], "CL1 pressure plate"), (CENTRE, "centre plate")):
        ax.plot(t, temps[:, node], label=label, lw=1.0)
    ax.axhline(250.0, color="k", ls=":", lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("temperature (C)")
    mu = ax.twinx()
    mu.plot(t, mus, "k.", ms=1.5, label="CL1 mu (while launching)")
    mu.set_ylabel("CL1 kinetic friction coefficient")
    ax.legend(fontsize=8, loc="upper left")
    mu.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
    ax.set_title(f"launch_abuse: ten launches on 12 % at pedal 0.6, {suites.ABUSE_PAUSE_S:g} s apart")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def numbers() -> None:
    rise = suite_rises()["rise"]
    print(f"standard suite, paper controller, interface rise per shift: mean {rise.mean():.1f} C, median "
          f"{np.median(rise):.1f} C, max {rise.max():.1f} C (from {ThermalParams().start_c:g} C)")
    launch = launch_rollout(LaunchController(), suites.load("launch"))
    print("launch suite, launch controller: grade, pedal, friction work (J), interface rise (C), peak (C), "
          "duration (s)")
    for i, s in enumerate(launch.scenarios):
        m = launch.metrics
        print(f"  {100 * math.tan(s['grade']):4.0f} % {s['pedal']:4.1f}  {m['friction_work'][i]:8.0f} "
              f"{m['temp_rise'][i]:6.1f} {m['peak_temp'][i]:6.1f} {m['launch_duration'][i]:5.2f}")
    abuse = launch_rollout(LaunchController(), suites.load("launch_abuse"))
    m = abuse.metrics
    print("launch_abuse, launch controller: launch, start and peak interface (C), CL1 pressure plate and centre "
          "plate at its end (C), lowest mu")
    for k in range(len(abuse.scenarios)):
        print(f"  {k + 1:2d}  {m['start_temp'][k]:6.1f} {m['peak_temp'][k]:6.1f}  "
              f"{abuse.final_nodes[k, PLATE[0]]:6.1f} {abuse.final_nodes[k, CENTRE]:6.1f}  {m['min_mu'][k]:.3f}")
    for name, result in (("launch", launch), ("launch_abuse", abuse)):
        print(name, {k: round(v, 3) for k, v in summarize_launches(result).items()})
    print(f"control unit's estimate, friction {ESTIMATE_FRICTION_FACTOR:g} x nominal: grade, pedal, true and "
          "estimated peak CL1 interface (C)")
    for grade in (0.0, 12.0):
        true_c, estimated_c = estimate_peaks({"pedal": 0.6, "grade": grade_rad(grade)}, ESTIMATE_FRICTION_FACTOR)
        print(f"  {grade:4.0f} %  0.6  {true_c:6.1f} {estimated_c:6.1f}  ({true_c - estimated_c:.1f} C below)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trace", metavar="PNG", help="draw one launch to this file")
    parser.add_argument("--abuse", metavar="PNG", help="draw the abuse suite's temperatures to this file")
    args = parser.parse_args()
    if args.trace:
        trace_figure(args.trace)
        print("wrote", args.trace)
    if args.abuse:
        abuse_figure(args.abuse)
        print("wrote", args.abuse)
    if not (args.trace or args.abuse):
        numbers()


if __name__ == "__main__":
    main()
