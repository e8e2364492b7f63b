"""The evaluation of whole drive cycles for ``evaluate.py --cycle``: one table and a figure per cycle.

``evaluate.py --cycle wltc_3b,ftp75 --policy paper --cars 5`` drives every policy (a shift
policy with a launch policy, ``ddct_gym.drive_policy.WindowPolicies``) over each cycle on the
native DDCTDrive-v0 vector env, ``cars`` randomized cars at once (sub-env i seeded ``seed + i``,
the same cars for every policy), and writes into ``--out``: ``cycle.csv`` (one row per policy
and cycle, ``CYCLE_COLUMNS``), ``report.md`` and ``cycle_<name>.png`` (the trace and car 0's
speed under each policy, its gear and clutch temperatures, and every window's peak jerk).

The columns: ``shifts`` and ``launches`` summed over the cars; ``success_rate`` the windows
completed over all windows; ``comfort_share`` the windows completed within 10 m/s^3 over all
windows; ``peak_jerk_max`` and ``peak_clutch_temp`` (C) the highest of any car;
``friction_work_kj``, ``hot_mode_s`` (time with either interface above 250 C) and
``trace_rmse_kmh`` the mean over the cars of each car's cycle figure.
"""

from __future__ import annotations

import csv
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ddct_gym.drive import CycleRecord
from ddct_gym.drive_env import DDCTDriveVectorEnv
from ddct_gym.env import COMFORT_JERK

CYCLE_COLUMNS = ("policy", "cycle", "cars", "shifts", "launches", "success_rate", "comfort_share", "peak_jerk_max",
                 "friction_work_kj", "peak_clutch_temp", "hot_mode_s", "trace_rmse_kmh")
CAR_KEYS = ("shifts", "launches", "shifts_ok", "launches_ok", "comfort_ok", "peak_jerk_max", "cycle_friction_work",
            "cycle_heat_stored", "cycle_heat_lost", "peak_clutch_temp", "hot_mode_s", "trace_rmse_kmh")


def drive_cycle(policy: Any, cycle: str, cars: int, seed: int = 0, randomize: Any = True
                ) -> tuple[list[dict[str, float]], list[CycleRecord]]:
    """Each car's cycle figures (``CAR_KEYS``) and record, ``cars`` cars driven by ``policy``."""
    env = DDCTDriveVectorEnv(cars, cycle=cycle, randomize=randomize, record=True)
    obs, _ = env.reset(seed=seed)
    results: list[dict[str, float] | None] = [None] * cars
    records: list[CycleRecord | None] = [None] * cars
    while any(r is None for r in results):
        obs, _, terminated, _, info = env.step(policy.predict(obs)[0])
        for i in np.flatnonzero(terminated).tolist():
            if results[i] is None:
                results[i] = {k: float(info["final_info"][k][i]) for k in CAR_KEYS}
                records[i] = env.core.last_records[i]
    return results, records


def summary_row(label: str, cycle: str, cars: list[dict[str, float]]) -> dict[str, Any]:
    """The ``cycle.csv`` row of one policy on one cycle (see the module docstring)."""
    total = {k: sum(c[k] for c in cars) for k in CAR_KEYS}
    windows = total["shifts"] + total["launches"]
    return {"policy": label, "cycle": cycle, "cars": len(cars), "shifts": int(total["shifts"]),
            "launches": int(total["launches"]),
            "success_rate": (total["shifts_ok"] + total["launches_ok"]) / windows,
            "comfort_share": total["comfort_ok"] / windows, "peak_jerk_max": max(c["peak_jerk_max"] for c in cars),
            "friction_work_kj": total["cycle_friction_work"] / len(cars) / 1e3,
            "peak_clutch_temp": max(c["peak_clutch_temp"] for c in cars),
            "hot_mode_s": total["hot_mode_s"] / len(cars), "trace_rmse_kmh": total["trace_rmse_kmh"] / len(cars)}


def balance_residual(cars: list[dict[str, float]]) -> float:
    """The largest |friction work - heat stored - heat lost| of any car over its cycle, relative
    to the sum of the three magnitudes."""
    return max(abs(c["cycle_friction_work"] - c["cycle_heat_stored"] - c["cycle_heat_lost"])
               / (abs(c["cycle_friction_work"]) + abs(c["cycle_heat_stored"]) + abs(c["cycle_heat_lost"]))
               for c in cars)


def notable_windows(label: str, cycle: str, records: list[CycleRecord], worst: int = 5) -> str:
    """One line: every failed window and the ``worst`` highest peak jerks, as (car, start time, kind)."""
    def tell(car: int, w: dict[str, Any]) -> str:
        return f"car {car} {w['kind']} at {w['start_s']:.1f} s ({w['peak_jerk']:.1f} m/s^3)"

    windows = [(car, w) for car, rec in enumerate(records) for w in rec.windows]
    failed = [tell(car, w) for car, w in windows if not w["success"]]
    highest = [tell(car, w) for car, w in sorted(windows, key=lambda cw: -cw[1]["peak_jerk"])[:worst]]
    return (f"- {label} on {cycle}: failed windows: {', '.join(failed) or 'none'}; highest peak jerks: "
            f"{', '.join(highest)}.")


def cycle_figure(path: Path, cycle: str, records: dict[str, CycleRecord], trace_t: np.ndarray,
                 trace_v: np.ndarray) -> None:
    """The figure of one cycle: speeds, gears, clutch temperatures and window peak jerks of car 0
    under each policy (``records``: label -> record)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(11, 9), sharex=True, gridspec_kw={"height_ratios": [3, 1.3, 1.6, 1.6]})
    speed, gear, temp, jerk = axes
    speed.plot(trace_t, trace_v * 3.6, color="k", lw=1.0, label="trace")
    for k, (label, rec) in enumerate(records.items()):
        color = f"C{k}"
        speed.plot(rec.time_s, rec.v * 3.6, color=color, lw=0.8, alpha=0.85, label=label)
        gear.step(rec.time_s, np.abs(rec.gear), where="post", color=color, lw=0.8)
        for c, ls in ((0, "-"), (1, "--")):
            temp.plot(rec.time_s, rec.temp_c[:, c], color=color, ls=ls, lw=0.8,
                      label=f"{label} CL{c + 1}" if k == 0 or c == 0 else None)
        starts = np.array([w["start_s"] for w in rec.windows])
        peaks = np.array([w["peak_jerk"] for w in rec.windows])
        ok = np.array([w["success"] for w in rec.windows], dtype=bool)
        launch = np.array([w["kind"] == "launch" for w in rec.windows], dtype=bool)
        jerk.scatter(starts[ok & ~launch], peaks[ok & ~launch], s=9, color=color, label=f"{label} shifts")
        jerk.scatter(starts[ok & launch], peaks[ok & launch], s=24, marker="^", color=color,
                     label=f"{label} launches")
        jerk.scatter(starts[~ok], peaks[~ok], s=40, marker="x", color="red", label="failed" if k == 0 else None)
        if k == 0:
            at = np.interp(starts, rec.time_s, np.nan_to_num(rec.v)) * 3.6
            marks = speed.scatter(starts, at, c=peaks, cmap="viridis", vmin=0.0, vmax=COMFORT_JERK, s=10, zorder=3)
            bar = fig.colorbar(marks, cax=speed.inset_axes((0.995, 0.05, 0.008, 0.9)))
            bar.set_label(f"peak jerk ({label}), m/s^3", fontsize=7)
    jerk.axhline(COMFORT_JERK, color="k", lw=0.7, ls=":")
    temp.axhline(250.0, color="r", lw=0.7, ls=":")
    speed.set(ylabel="speed (km/h)", title=f"{cycle}: car 0 of each policy; windows marked by their peak jerk")
    gear.set(ylabel="gear")
    temp.set(ylabel="interface (C)")
    jerk.set(ylabel="peak jerk (m/s^3)", xlabel="cycle time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
    speed.legend(fontsize=7, loc="upper left")
    temp.legend(fontsize=6, loc="upper right", ncol=2)
    jerk.legend(fontsize=6, loc="upper right", ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def evaluate_cycles(out: Path, policies: dict[str, Callable[[], Any]], cycles: list[str], cars: int, command: str,
                    seed: int = 0) -> str:
    """Drive every policy (label: a factory of a fresh policy) over every cycle; write
    ``cycle.csv``, ``report.md`` and a figure per cycle into ``out``. Returns the report's text."""
    from ddct_gym.cycles import cycle_argument

    rows, residuals, figures, notable = [], {}, [], []
    for cycle in cycles:
        records = {}
        for label, factory in policies.items():
            per_car, recs = drive_cycle(factory(), cycle, cars, seed)
            rows.append(summary_row(label, cycle, per_car))
            residuals[(label, cycle)] = balance_residual(per_car)
            records[label] = recs[0]
            notable.append(notable_windows(label, cycle, recs))
        c = cycle_argument(cycle)
        name = "cycle_" + re.sub(r"[^\w.-]+", "_", cycle).strip("_") + ".png"
        cycle_figure(out / name, cycle, records, c.time_s, c.speed_m_s)
        figures.append(name)
    with (out / "cycle.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CYCLE_COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    lines = ["## Drive cycles", "", f"`{command}`", "",
             f"{cars} randomized cars per cycle (seeds {seed}..{seed + cars - 1}, the same cars for every policy). "
             "success_rate and comfort_share count shift and launch windows together; comfort is a completed "
             f"window with a peak jerk within {COMFORT_JERK:g} m/s^3. friction_work_kj, hot_mode_s and "
             "trace_rmse_kmh are means per car, the peaks the highest of any car. balance: the largest "
             "|friction work - heat stored - heat lost| of a car over the cycle, relative.", "",
             "| " + " | ".join((*CYCLE_COLUMNS, "balance")) + " |", "|" + "---|" * (len(CYCLE_COLUMNS) + 1)]
    for row in rows:
        cells = [f"{row[k]:.3g}" if isinstance(row[k], float) else str(row[k]) for k in CYCLE_COLUMNS]
        lines.append("| " + " | ".join((*cells, f"{residuals[(row['policy'], row['cycle'])]:.1e}")) + " |")
    lines += ["", *notable, "", *(f"![{name}]({name})" for name in figures), ""]
    text = "\n".join(lines)
    (out / "report.md").write_text(text)
    return text
