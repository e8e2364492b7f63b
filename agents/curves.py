"""Learning curves from train.py's ``progress.csv``: one run, or several runs side by side.

    python -m agents.curves runs/a runs/b ... --out agents/learning_curves.png
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

PANELS = (("rollout/ep_rew_mean", "episode return (raw)"), ("validation/success_rate", "validation success rate"),
          ("validation/peak_jerk_mean", "validation mean peak jerk (m/s$^3$)"),
          ("validation/friction_work_mean", "validation mean friction work (J)"))


def series(progress: Path, key: str) -> tuple[np.ndarray, np.ndarray]:
    """(environment steps, values) of one logged key; empty where the run never logged it."""
    rows = list(csv.DictReader(progress.open())) if progress.exists() else []
    pts = [(float(r["time/total_timesteps"]), float(r[key])) for r in rows
           if r.get(key) not in (None, "") and r.get("time/total_timesteps") not in (None, "")]
    return (np.array([p[0] for p in pts]), np.array([p[1] for p in pts])) if pts else (np.zeros(0), np.zeros(0))


def plot(folders: list[Path], out: Path, labels: list[str] | None = None) -> bool:
    """Draw the four panels for every run folder with a progress.csv; False if none has one."""
    folders = [f for f in folders if (f / "progress.csv").exists()]
    if not folders:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    for k, folder in enumerate(folders):
        label = labels[k] if labels else folder.name
        for ax, (key, _) in zip(axes.ravel(), PANELS, strict=True):
            x, y = series(folder / "progress.csv", key)
            ax.plot(x, y, marker="o" if 0 < x.size < 30 else None, ms=3, label=label)
    for ax, (_, title) in zip(axes.ravel(), PANELS, strict=True):
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
    if len(folders) > 1:
        axes[0, 0].legend(fontsize=7)
    fig.suptitle("learning curve: " + (folders[0].name if len(folders) == 1 else f"{len(folders)} runs"))
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folders", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, default=Path("learning_curves.png"))
    args = parser.parse_args()
    if not plot(args.folders, args.out):
        raise SystemExit("none of the folders has a progress.csv")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
