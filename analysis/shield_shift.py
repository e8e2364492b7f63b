"""One shift where the safety shield acts: the open-loop ramp's crossover with and without it.

    python -m analysis.shield_shift [--suite standard] [--index 21] [--out analysis/figures/shield_shift.png]

Runs ``baselines.OpenLoopRamp`` (its clutch forces a fixed ramp, blind to the response) on one
scenario of the suite twice, shield off and on, and draws per 10 ms step: the clutch forces the
ramp commands and the forces the shield passes on; the tie-up excess ``min(C1, C2, C1 + C2 - |T|)``
of the applied forces (nominal capacities, the engine map's torque) against the bound
``tie_up_margin_nm + tie_up_margin_share |T|``; and the output torque. Prints the shift's
interventions by reason, its peak jerk and friction work, both ways.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

import ddct_gym.env as env_module
from baselines import OpenLoopRamp
from ddct_gym import shield, suites
from ddct_gym.env import DDCTShiftVectorEnv


def run(scenario: dict[str, Any], shielded: bool, max_steps: int = 400) -> dict[str, np.ndarray]:
    """Per-step traces of the ramp on ``scenario``: ``time`` (s), ``asked`` and ``passed`` (N, 2)
    forces (the commands before and after the shield), ``applied`` (N, 2), ``excess`` and
    ``bound`` (N m), ``T_out`` (N m), ``reason`` (shield bits), and the end's ``peak_jerk``,
    ``friction_work`` and ``success``."""
    env = DDCTShiftVectorEnv(num_envs=1, shield=shielded)
    cfg = env.core.shield or shield.Shield()
    model = env.core._shield_model
    asked: list[np.ndarray] = []
    passed: list[np.ndarray] = []
    project = env_module.shield_project

    def recording(*args: Any) -> Any:  # the env keeps only the projected commands: note the ramp's
        asked.append(args[3].copy())
        out = project(*args)
        passed.append(out[0].copy())
        return out

    options = {k: v for k, v in scenario.items() if k != "seed"}
    obs, info = env.reset(seed=[int(scenario.get("seed", 0))], options={"scenarios": [options]})
    policy = OpenLoopRamp()
    rows: dict[str, list[Any]] = {k: [] for k in ("time", "applied", "excess", "bound", "T_out", "reason")}
    env_module.shield_project = recording
    try:
        for _ in range(max_steps):
            action, _ = policy.predict(obs)
            omega_e = env.core._col["omega_e"].copy()
            obs, _, terminated, truncated, info = env.step(action)
            src = info["final_info"] if terminated[0] or truncated[0] else info
            torque = model.engine.torque(omega_e, np.asarray(src["throttle"], float))
            applied = np.array([[src["F1"][0], src["F2"][0]]])
            rows["time"].append(src["time"][0])
            rows["applied"].append(applied[0])
            rows["excess"].append(shield.tie_up_excess(applied * model.torque_per_newton, torque)[0])
            rows["bound"].append(shield.tie_up_margin(cfg, torque)[0])
            rows["T_out"].append(src["T_out"][0])
            rows["reason"].append(int(src["shield_reason"][0]) if shielded else 0)
            if terminated[0] or truncated[0]:
                break
    finally:
        env_module.shield_project = project
    out = {k: np.asarray(v) for k, v in rows.items()}
    out["asked"] = np.asarray([a[0] for a in asked]).reshape(-1, 2)
    out["passed"] = np.asarray([a[0] for a in passed]).reshape(-1, 2)
    out.update({k: float(src[k][0]) for k in ("peak_jerk", "friction_work", "success")})
    return out


def figure(scenario: dict[str, Any], plain: dict[str, np.ndarray], shielded: dict[str, np.ndarray], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 8.5), sharex=True)
    t = shielded["time"]
    acting = shielded["reason"] != 0
    for ax in axes:
        for k in np.flatnonzero(acting):
            ax.axvspan(t[k] - 0.01, t[k], color="tab:orange", alpha=0.15, lw=0)
    ax = axes[0]
    for c, colour in ((0, "tab:blue"), (1, "tab:green")):
        ax.plot(t, shielded["asked"][:, c] / 1e3, "--", color=colour, lw=1, label=f"CL{c + 1} commanded by the ramp")
        ax.plot(t, shielded["passed"][:, c] / 1e3, "-", color=colour, lw=1.8, label=f"CL{c + 1} after the shield")
    ax.set_ylabel("clutch force command (kN)")
    ax.legend(fontsize=8, ncol=2)
    ax = axes[1]
    ax.plot(plain["time"], plain["excess"], color="tab:red", lw=1.2, label="tie-up excess, shield off")
    ax.plot(t, shielded["excess"], color="tab:purple", lw=1.8, label="tie-up excess, shield on")
    ax.plot(t, shielded["bound"], "k:", lw=1.2, label="bound: 20 N m + 0.25 |T|")
    ax.set_ylabel("min(C1, C2, C1 + C2 - |T|) (N m)")
    ax.legend(fontsize=8)
    ax = axes[2]
    ax.plot(plain["time"], plain["T_out"], color="tab:red", lw=1.2,
            label=f"shield off: peak jerk {plain['peak_jerk']:.1f} m/s^3, {plain['friction_work']:.0f} J")
    ax.plot(t, shielded["T_out"], color="tab:purple", lw=1.8,
            label=f"shield on: peak jerk {shielded['peak_jerk']:.1f} m/s^3, {shielded['friction_work']:.0f} J")
    ax.set_ylabel("output torque (N m)")
    ax.set_xlabel("time since the shift command (s); shaded: steps the shield changed")
    ax.legend(fontsize=8)
    fig.suptitle(f"Open-loop ramp, {scenario['shift']} at pedal {scenario['pedal']:g}: the shield opens the "
                 "tie-up", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", default="standard")
    parser.add_argument("--index", type=int, default=21, help="the scenario's index in the suite")
    parser.add_argument("--out", type=Path, default=Path("analysis/figures/shield_shift.png"))
    args = parser.parse_args()
    scenarios = suites.load(args.suite)
    if not 0 <= args.index < len(scenarios):
        parser.error(f"--index must be in [0, {len(scenarios)}) for {args.suite}")
    scenario = scenarios[args.index]
    plain, shielded = run(scenario, False), run(scenario, True)
    counts = {name: int(np.count_nonzero(shielded["reason"] >> bit & 1)) for bit, name in enumerate(shield.REASONS)}
    print(f"{args.suite}[{args.index}] {scenario['shift']} pedal {scenario['pedal']:g}: shield changed "
          f"{np.count_nonzero(shielded['reason'])} of {len(shielded['reason'])} steps {counts}")
    for name, r in (("off", plain), ("on", shielded)):
        over = r["excess"] - r["bound"]
        print(f"  shield {name}: success {bool(r['success'])}, peak jerk {r['peak_jerk']:.2f} m/s^3, friction work "
              f"{r['friction_work']:.0f} J, worst tie-up excess over the bound {over.max():+.1f} N m")
    figure(scenario, plain, shielded, args.out)
    print("wrote", args.out)


if __name__ == "__main__":
    main()
