"""Open-loop 1-2 upshift at 17.51 km/h (the paper's case): a figure and a few numbers.

A plain clutch-to-clutch crossover with no engine intervention: CL1 ramps open over
0.3 s while CL2 ramps to a clamp, throttle held at the pedal (0.3). Writes
``open_loop_12.png`` (speeds, clutch torques, acceleration, jerk) and ``open_loop_12.npz``.

    python -m ddct_gym.demo --out out/demo
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ddct_gym.driveline import Driveline
from ddct_gym.rendering import RAD_S_TO_RPM


def simulate(duration: float = 1.2) -> dict[str, np.ndarray]:
    dl = Driveline(1, record=True)
    init = dl.reset(odd_gear=1, even_gear=2, locked_clutch=1, speed=17.51 / 3.6, throttle=0.3)
    clamp, throttle = init["force"][0, 0], init["throttle"]
    rows = [dl.truth()]
    for k in range(round(duration / dl.control_dt)):
        t = k * dl.control_dt
        force = np.array([[clamp * max(0.0, 1.0 - t / 0.3), 2500.0 * min(1.0, t / 0.3)]])
        dl.step(force, throttle)
        rows.append(dl.truth())
    trace = {key: np.array([r[key][0] for r in rows]) for key in rows[0]}
    trace["jerk"] = np.concatenate(([0.0], np.diff(trace["accel"]) / dl.control_dt))
    trace["events"] = np.array([f"{t:.4f} s {kind}" for t, _, kind in dl.events])
    return trace


def plot(trace: dict[str, np.ndarray], path: Path) -> None:
    t = trace["time"]
    fig, ax = plt.subplots(4, 1, figsize=(7, 9), sharex=True)
    ax[0].plot(t, trace["omega_e"] * RAD_S_TO_RPM, label="engine")
    ax[0].plot(t, trace["omega_cl1"] * RAD_S_TO_RPM, "--", label="CL1 disc")
    ax[0].plot(t, trace["omega_cl2"] * RAD_S_TO_RPM, ":", label="CL2 disc")
    ax[0].set_ylabel("speed (rpm)")
    ax[1].plot(t, trace["T_cl1"], label="T_cl1")
    ax[1].plot(t, trace["T_cl2"], label="T_cl2")
    ax[1].set_ylabel("clutch torque (N m)")
    ax[2].plot(t, trace["accel"])
    ax[2].set_ylabel("acceleration (m/s$^2$)")
    ax[3].plot(t, trace["jerk"])
    ax[3].axhline(10, color="grey", ls=":")
    ax[3].axhline(-10, color="grey", ls=":")
    ax[3].set_ylabel("jerk (m/s$^3$)")
    ax[3].set_xlabel("time since shift command (s)")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8) if a.get_legend_handles_labels()[0] else None
    fig.suptitle("Open-loop 1-2 upshift at 17.51 km/h, pedal 0.3 (no engine intervention)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("out/demo"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    trace = simulate()
    plot(trace, args.out / "open_loop_12.png")
    np.savez(args.out / "open_loop_12.npz", **trace)
    print("clutch events:", "; ".join(trace["events"]))
    print(f"peak |jerk| {np.abs(trace['jerk']).max():.1f} m/s^3, friction work {trace['friction_work'][-1]:.0f} J")
    print(f"wrote {args.out / 'open_loop_12.png'} and {args.out / 'open_loop_12.npz'}")


if __name__ == "__main__":
    main()
