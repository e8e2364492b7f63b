"""Learning curves from train.py's ``progress.csv``: one run, or several runs side by side.

    python -m agents.learning_curve runs/a runs/b ... --out curves.png [--x time] [--labels A,B]

``--x time`` draws against wall-clock minutes instead of environment steps: the axis on which
runs of different kinds (a step-level residual agent, a plan agent whose step is a whole shift)
compare on one machine.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from agents.folder import RunFolder

PANELS = (("rollout/ep_rew_mean", "episode return (raw)"), ("validation/success_rate", "validation success rate"),
          ("validation/comfort_share", "validation share of shifts within 10 m/s$^3$"),
          ("validation/peak_jerk_mean", "validation mean peak jerk (m/s$^3$)"),
          ("validation/friction_work_mean", "validation mean friction work (J)"),
          ("validation/below_front", "validation: friction work below the controller's front (share)"))
X_AXES = {"steps": ("time/total_timesteps", 1.0, "environment steps"),
          "time": ("time/time_elapsed", 1.0 / 60.0, "wall-clock time (min)")}


def series(progress: Path, key: str, x: str = "steps") -> tuple[np.ndarray, np.ndarray]:
    """(x, values) of one logged key, x in environment steps or minutes; empty where never logged."""
    x_key, x_scale, _ = X_AXES[x]
    rows = list(csv.DictReader(progress.open())) if progress.exists() else []
    pts = [(float(r[x_key]) * x_scale, float(r[key])) for r in rows
           if r.get(key) not in (None, "") and r.get(x_key) not in (None, "")]
    return (np.array([p[0] for p in pts]), np.array([p[1] for p in pts])) if pts else (np.zeros(0), np.zeros(0))


def plot(folders: list[Path], out: Path, labels: list[str] | None = None, x: str = "steps") -> bool:
    """Draw the six panels for every run folder with a progress.csv; False if none has one."""
    named = [(f, labels[k] if labels else f.name) for k, f in enumerate(folders) if RunFolder(f).progress.exists()]
    if not named:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(15, 7.5))
    for folder, label in named:
        for ax, (key, _) in zip(axes.ravel(), PANELS, strict=True):
            xs, ys = series(RunFolder(folder).progress, key, x)
            ax.plot(xs, ys, marker="o" if 0 < xs.size < 30 else None, ms=3, label=label)
    for ax, (_, title) in zip(axes.ravel(), PANELS, strict=True):
        ax.set_title(title, fontsize=9)
        ax.set_xlabel(X_AXES[x][2])
        ax.grid(alpha=0.3)
    if len(named) > 1:
        axes[0, 0].legend(fontsize=7)
    fig.suptitle("learning curve: " + (named[0][1] if len(named) == 1 else f"{len(named)} runs"))
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folders", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, default=Path("learning_curves.png"))
    parser.add_argument("--x", choices=sorted(X_AXES), default="steps")
    parser.add_argument("--labels", default="", help="comma-separated names for the runs (default: folder names)")
    args = parser.parse_args()
    labels = args.labels.split(",") if args.labels else None
    if labels is not None and len(labels) != len(args.folders):
        parser.error(f"--labels names {len(labels)} runs, but {len(args.folders)} were given")
    if not plot(args.folders, args.out, labels, x=args.x):
        raise SystemExit("none of the folders has a progress.csv")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
