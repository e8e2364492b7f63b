"""Every checkpoint of a DDCTLaunch-v0 run on its validation launches, and the one to ship.

    python -m analysis.launch_checkpoints RUN [--out DIR]

Writes each checkpoint of the train.py run folder ``RUN`` as an agent folder under ``--out``
(default ``out/launch_checkpoints/<run name>``), runs it on ``agents.launch_validation``'s
launches (40 of the default distribution, the 20 at its ends and 120 on randomized cars from drawn
start temperatures, all from validation seeds, none of a test suite) and prints per checkpoint:
success and the share within 10 m/s^3 on each part, the mean peak jerk and friction work, and how
far that work lies below the launch controller's front at the checkpoint's mean peak jerk. The
chosen checkpoint completes every validation launch and keeps ``WITHIN_EACH_PART`` of every part
within the bound, farthest below the front; where none does, the one that completes every
launch with the most within the bound (ties: the least friction work).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from agents.folder import CONFIG_FILE, POLICY_FILE, RunFolder
from agents.launch_validation import PARTS, LaunchValidation
from agents.loading import load_agent
from agents.sb3_loading import acting_env_kwargs, export_checkpoint
from ddct_gym.launch_rollout import launch_rollout
from ddct_gym.metrics import COMFORT_JERK, front_work

WITHIN_EACH_PART = 0.95  # the launch agent's comfort floor, held on each part of the validation


def score(agent: Path, scenarios: list[dict]) -> dict[str, float]:
    """Success and within-bound shares of each part of the validation (``PARTS``), mean peak
    jerk (m/s^3) and mean friction work (J) of one agent folder."""
    policy, _, config = load_agent(agent)
    m = launch_rollout(policy, scenarios, acting_env_kwargs(config)).metrics
    ok, peak = np.asarray(m["success"], dtype=bool), np.asarray(m["peak_jerk"], dtype=float)
    within = ok & (peak <= COMFORT_JERK)
    out: dict[str, float] = {"all_success": bool(ok.all()), "all_within": float(within.mean()),
                             "peak_jerk_mean": float(peak.mean()),
                             "friction_work_mean": float(np.mean(m["friction_work"]))}
    start = 0
    for name, count in PARTS:
        part = slice(start, start + count)
        out[f"{name}_success"], out[f"{name}_within"] = float(ok[part].mean()), float(within[part].mean())
        start += count
    return out


def choose(rows: list[tuple[int, dict[str, float]]]) -> tuple[int, dict[str, float]] | None:
    """The checkpoint to ship of ``(steps, score)`` rows (see the module docstring), or None
    where none completes every validation launch."""
    complete = [(steps, r) for steps, r in rows if r["all_success"]]
    comfortable = [(steps, r) for steps, r in complete
                   if all(r[f"{name}_within"] >= WITHIN_EACH_PART for name, _ in PARTS)]
    if comfortable:
        return max(comfortable, key=lambda x: x[1]["below_front"])
    if complete:
        return max(complete, key=lambda x: (x[1]["all_within"], -x[1]["friction_work_mean"]))
    return None


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m analysis.launch_checkpoints", description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    out = args.out or Path("out") / "launch_checkpoints" / args.run.name
    algo = json.loads((args.run / CONFIG_FILE).read_text())["algo"]
    validation = LaunchValidation({})
    scenarios, front = validation.scenarios, validation.front()
    rows = []
    heads = " | ".join(f"{name}: success | {name}: within 10 m/s^3" for name, _ in PARTS)
    print(f"| steps | {heads} | peak jerk mean | friction work (J) | below the front |")
    print("|---|" + "---|" * (2 * len(PARTS) + 3))
    for steps in RunFolder(args.run).checkpoint_steps(algo):
        agent = out / str(steps)
        if not (agent / POLICY_FILE).is_file():
            export_checkpoint(args.run, steps, agent)
        r = score(agent, scenarios)
        r["below_front"] = 1.0 - r["friction_work_mean"] / front_work(r["peak_jerk_mean"], *front)
        rows.append((steps, r))
        parts = " | ".join(f"{r[f'{name}_success']:.1%} | {r[f'{name}_within']:.1%}" for name, _ in PARTS)
        print(f"| {steps} | {parts} | {r['peak_jerk_mean']:.2f} | {r['friction_work_mean']:.0f} "
              f"| {r['below_front']:.1%} |", flush=True)
    chosen = choose(rows)
    if chosen is None:
        print("no checkpoint completes every validation launch")
    else:
        steps, r = chosen
        print(f"chosen: {steps} steps ({r['all_within']:.1%} of the {len(scenarios)} within 10 m/s^3, "
              f"{r['below_front']:.1%} below the front)")

if __name__ == "__main__":
    main()
