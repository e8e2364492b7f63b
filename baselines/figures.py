"""The paper's Fig. 7 and Fig. 8 for our model, and the time_scale front of the controller.

    python -m baselines.figures                 # writes into baselines/figures/
    python -m baselines.figures --out out/figs --compare   # also overlay the open-loop ramp

- ``fig7_upshift_1-2.png``: 1-2 upshift at 17.51 km/h, pedal 0.3 (paper Fig. 7): clutch
  forces, output torque, engine and disc speeds, jerk, throttle, vehicle speed.
- ``fig8_downshift_2-1.png``: 2-1 downshift at 7.069 km/h, pedal 0.3 (paper Fig. 8).
- ``front_time_scale.png``: mean peak jerk against mean friction work over the standard set
  for the time_scale sweep (the controller's own trade-off front), the open-loop ramp as a point.
- ``front_time_scale.csv``: the numbers of the front.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from baselines.open_loop import OpenLoopRamp
from baselines.paper_controller import PaperController
from ddct_gym.rendering import shift_figure
from ddct_gym.rollout import rollout
from ddct_gym.scenarios import scenario_dicts

PAPER = [dict(shift="1-2", pedal=0.3, speed_kmh=17.51), dict(shift="2-1", pedal=0.3, speed_kmh=7.069)]
SCALES = (0.5, 0.6, 0.8, 1.0, 1.25, 1.6, 2.0)
DEFAULT_OUT = Path(__file__).with_name("figures")


def paper_figures(out: Path, compare: bool = False) -> list[Path]:
    """Draw Fig. 7 and Fig. 8 (the paper controller; optionally the ramp overlaid)."""
    policies = {"paper controller": PaperController()}
    if compare:
        policies["open-loop ramp"] = OpenLoopRamp()
    runs = {label: rollout(pol, PAPER) for label, pol in policies.items()}
    paths = []
    names = ("fig7_upshift_1-2.png", "fig8_downshift_2-1.png")
    titles = ("1-2 upshift at 17.51 km/h, pedal 0.3 (cf. paper Fig. 7)",
              "2-1 downshift at 7.069 km/h, pedal 0.3 (cf. paper Fig. 8)")
    for k in range(2):
        traces = {label: run.trace(k) for label, run in runs.items()}
        r = runs["paper controller"].metrics
        title = (f"{titles[k]}\npaper controller: peak jerk {r['peak_jerk'][k]:.2f} m/s$^3$, friction work "
                 f"{r['friction_work'][k]:.0f} J ({r['friction_work_norm'][k]:.2f} x), "
                 f"shift {r['shift_duration'][k]:.2f} s")
        fig = shift_figure(traces, title)
        path = out / names[k]
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(path)
    return paths


def front(out: Path, scales: tuple[float, ...] = SCALES) -> list[Path]:
    """The time_scale sweep over the standard set: (mean peak jerk, mean friction work) per setting."""
    def row(policy: str, time_scale: float, controller: object) -> dict:
        r = rollout(controller, scenario_dicts()).metrics
        return dict(policy=policy, time_scale=time_scale, success_rate=float(r["success"].mean()),
                    peak_jerk_mean=float(r["peak_jerk"].mean()), peak_jerk_max=float(r["peak_jerk"].max()),
                    **{f"{k}_mean": float(r[k].mean())
                       for k in ("friction_work", "friction_work_norm", "shift_duration")})

    rows = [row("paper", ts, PaperController(time_scale=ts)) for ts in scales]
    ramp = row("open-loop ramp", float("nan"), OpenLoopRamp())
    csv_path = out / "front_time_scale.csv"
    with csv_path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(ramp))
        w.writeheader()
        w.writerows([*rows, ramp])
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    x = [r["friction_work_mean"] for r in rows]
    y = [r["peak_jerk_mean"] for r in rows]
    ax.plot(x, y, "o-", color="C0", label="paper controller, time_scale sweep")
    for r in rows:
        ax.annotate(f"{r['time_scale']:g}", (r["friction_work_mean"], r["peak_jerk_mean"]), textcoords="offset points",
                    xytext=(5, 4), fontsize=8)
    d = next(r for r in rows if r["time_scale"] == 1.0)
    ax.plot([d["friction_work_mean"]], [d["peak_jerk_mean"]], "s", color="C0", ms=9, mfc="none", label="default (1.0)")
    ax.plot([ramp["friction_work_mean"]], [ramp["peak_jerk_mean"]], "x", color="C3", ms=9, label="open-loop ramp")
    ax.set_xlabel("mean friction work over the standard set (J)")
    ax.set_ylabel("mean peak |jerk| (m/s$^3$)")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title("Jerk vs friction work: the controller's time_scale front (40 standard shifts)", fontsize=9)
    fig.tight_layout()
    png = out / "front_time_scale.png"
    fig.savefig(png, dpi=100)
    plt.close(fig)
    return [png, csv_path]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--compare", action="store_true", help="overlay the open-loop ramp on Figs. 7 and 8")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for p in paper_figures(args.out, args.compare) + front(args.out):
        print("wrote", p)


if __name__ == "__main__":
    main()
