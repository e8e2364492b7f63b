"""Learning curves against the target: each checkpoint of a run against the controller's front.

    python -m analysis.front_curve runs/a runs/b ... [--suite robust] [--labels A,B] \
        --out analysis/figures/front_curve.png

For every run folder (``config.json`` and ``checkpoints/`` as train.py writes them; a run
stopped early needs its ``config.json`` written by hand), evaluates each checkpoint on the
suite and measures it as ``evaluate.py --front`` does: the friction work saved against the
paper controller's ``time_scale`` front at the checkpoint's own mean peak jerk, and the share
of shifts within the comfort bound (``ddct_gym.metrics.COMFORT_JERK``). Each checkpoint acts in
the action mode its run trained in (``agents.loading.acting_env_kwargs``). Draws both against
the wall-clock training time of the checkpoint (from ``progress.csv``), with the target of
``ddct_gym.suites`` (``TARGET_BELOW_FRONT`` below the front, ``TARGET_COMFORT`` of the shifts
within the bound), and prints the table.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from agents.folder import RunFolder
from agents.sb3_loading import acting_env_kwargs, load_model
from baselines import controller_front
from ddct_gym import suites
from ddct_gym.metrics import COMFORT_JERK, front_work
from ddct_gym.rollout import rollout
from ddct_gym.suites import TARGET_BELOW_FRONT, TARGET_COMFORT


def checkpoints(run: Path) -> list[tuple[int, Path, Path]]:
    """(steps, policy weights, normalization statistics) of a run's checkpoints, by steps."""
    folder = RunFolder(run)
    algo = folder.read_config().get("algo", "")
    return [(steps, (files := folder.checkpoint(algo, steps)).policy, files.normalization)
            for steps in folder.checkpoint_steps(algo)]


def minutes_at(run: Path, steps: int) -> float:
    """Wall-clock minutes of training when the run had taken ``steps`` steps (the nearest log row)."""
    rows = [r for r in csv.DictReader(RunFolder(run).progress.open()) if r.get("time/time_elapsed")]
    logged = np.array([float(r["time/total_timesteps"]) for r in rows])
    return float(rows[int(np.abs(logged - steps).argmin())]["time/time_elapsed"]) / 60.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--suite", default="robust")
    parser.add_argument("--out", type=Path, default=Path("front_curve.png"))
    parser.add_argument("--labels", default="", help="comma-separated names for the runs (default: folder names)")
    args = parser.parse_args()
    labels = args.labels.split(",") if args.labels else [run.name for run in args.runs]
    if len(labels) != len(args.runs):
        parser.error(f"--labels names {len(labels)} runs, but {len(args.runs)} were given")
    scenarios = suites.load(args.suite)
    front_jerk, front_mean = controller_front(scenarios)
    curves: dict[str, list[tuple[float, float, float]]] = {}
    print(f"{'run':>28} {'steps':>10} {'min':>6} {'jerk':>6} {'work J':>7} {'below':>7} {'comfort':>8}")
    for run, label in zip(args.runs, labels, strict=True):
        config = RunFolder(run).read_config()
        for steps, model, norm in checkpoints(run):
            policy, wrap, config = load_model(model, norm, config, run)
            m = rollout(policy, scenarios, acting_env_kwargs(config), wrap=wrap).metrics
            jerk, work = m["peak_jerk"].mean(), m["friction_work"].mean()
            below = 1.0 - work / front_work(jerk, front_jerk, front_mean)
            comfort = float(np.mean(m["comfort"]))
            minutes = minutes_at(run, steps)
            curves.setdefault(label, []).append((minutes, below, comfort))
            print(f"{label:>28} {steps:>10} {minutes:>6.1f} {jerk:>6.2f} {work:>7.0f} {below:>7.1%} {comfort:>8.1%}")
    plot(curves, args.suite, args.out)
    print(f"wrote {args.out}")


def plot(curves: dict[str, list[tuple[float, float, float]]], suite: str, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_below, ax_comfort) = plt.subplots(1, 2, figsize=(11, 4.2))
    for name, points in curves.items():
        t, below, comfort = (np.array(v) for v in zip(*points, strict=True))
        ax_below.plot(t, 100 * below, marker="o", ms=4, label=name)
        ax_comfort.plot(t, 100 * comfort, marker="o", ms=4, label=name)
    ax_below.axhline(100 * TARGET_BELOW_FRONT, color="k", ls="--", lw=1, label="target")
    ax_comfort.axhline(100 * TARGET_COMFORT, color="k", ls="--", lw=1, label="target")
    ax_below.set_ylabel("friction work below the controller's front (%)")
    ax_comfort.set_ylabel(f"shifts with peak |jerk| <= {COMFORT_JERK:g} m/s$^3$ (%)")
    for ax in (ax_below, ax_comfort):
        ax.set_xlabel("wall-clock training time (min)")
        ax.grid(alpha=0.3)
    ax_below.legend(fontsize=7)
    fig.suptitle(f"suite {suite}: checkpoints against the target")
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    main()
