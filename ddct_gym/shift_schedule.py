"""The shift schedule of a drive: which gear the control unit wants at a speed and pedal.

An up/down shift map over vehicle speed and the driver's pedal: an upshift from gear g when
the speed rises above g's upshift line, a downshift when it falls below the downshift line of
g - 1 and g, each line ``km/h = offset + slope * pedal``. The gap between the two lines of a
gear pair is the hysteresis that keeps a car from hunting between gears at a steady speed;
``min_dwell_s`` holds each new gear for a moment after a shift or launch as well (a control
unit's shift-busy time), and the map reads the pedal through a first-order lag of
``pedal_filter_s`` (a control unit's filtered load signal: after an upshift the driver needs
more pedal in the longer gear, which the raw pedal would answer with a downshift). The
default lines are the paper's (Fig. 6), those at which DDCTShift-v0's scenarios shift
(``ddct_gym.scenarios.schedule_speed_kmh``).

The clutch opens, without a window, when the car brakes towards a stop: in first gear below
``open_speed_kmh`` with the pedal released, or in any gear before the engine would fall below
``open_rpm``. docs/physics.md, Drive cycles, names these values as assumptions.

    python -m ddct_gym.shift_schedule   # draws ddct_gym/figures/shift_schedule.png
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ddct_gym.params import real_number
from ddct_gym.scenarios import _DOWNSHIFT_LINES, _UPSHIFT_LINES

GEARS = 6
Lines = tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class ShiftSchedule:
    """The shift map (km/h = offset + slope * pedal, one line per gear pair, indexed by the
    lower gear) and the clutch-opening rule of a drive; see the module docstring."""

    upshift_kmh: Lines = _UPSHIFT_LINES
    downshift_kmh: Lines = _DOWNSHIFT_LINES
    min_dwell_s: float = 1.0
    open_speed_kmh: float = 5.0
    open_rpm: float = 500.0
    pedal_filter_s: float = 1.0

    def __post_init__(self) -> None:
        lines = {}
        for name in ("upshift_kmh", "downshift_kmh"):
            value = getattr(self, name)
            try:
                rows = tuple((real_number(a, name), real_number(b, name)) for a, b in value)
            except (TypeError, ValueError):
                rows = ()
            if len(rows) != GEARS - 1:
                raise ValueError(f"ShiftSchedule.{name} must hold {GEARS - 1} (offset, slope) pairs, got {value!r}")
            object.__setattr__(self, name, rows)
            lines[name] = np.array(rows)
        up, down = lines["upshift_kmh"], lines["downshift_kmh"]
        for pedal in (0.0, 1.0):
            u, d = up[:, 0] + pedal * up[:, 1], down[:, 0] + pedal * down[:, 1]
            if not ((d > 0).all() and (d < u).all()):
                raise ValueError(f"ShiftSchedule: at pedal {pedal:g} every downshift line must lie above 0 and "
                                 f"below its upshift line (the hysteresis), got up {u.tolist()} and down {d.tolist()}")
            if not ((np.diff(u) > 0).all() and (np.diff(d) > 0).all()):
                raise ValueError(f"ShiftSchedule: at pedal {pedal:g} the lines must rise with the gear")
        for name in ("min_dwell_s", "open_speed_kmh", "open_rpm", "pedal_filter_s"):
            number = real_number(getattr(self, name), f"ShiftSchedule.{name}")
            if number < 0:
                raise ValueError(f"ShiftSchedule.{name} must be >= 0, got {number!r}")
            object.__setattr__(self, name, number)

    def up_kmh(self, gear: np.ndarray, pedal: np.ndarray) -> np.ndarray:
        """Upshift speed (km/h) out of ``gear`` (1..5) at ``pedal``."""
        line = np.asarray(self.upshift_kmh)[np.asarray(gear) - 1]
        return line[..., 0] + line[..., 1] * pedal

    def down_kmh(self, gear: np.ndarray, pedal: np.ndarray) -> np.ndarray:
        """Downshift speed (km/h) out of ``gear`` (2..6) at ``pedal``."""
        line = np.asarray(self.downshift_kmh)[np.asarray(gear) - 2]
        return line[..., 0] + line[..., 1] * pedal


def lines_kmh(schedule: ShiftSchedule, gear: np.ndarray, pedal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The speeds (km/h) at which ``gear`` (1..6) shifts up and down at ``pedal``: +inf in sixth
    gear and -inf in first, where there is no such shift."""
    gear = np.asarray(gear, dtype=np.int64)
    up = np.where(gear < GEARS, schedule.up_kmh(np.minimum(gear, GEARS - 1), pedal), np.inf)
    down = np.where(gear > 1, schedule.down_kmh(np.maximum(gear, 2), pedal), -np.inf)
    return up, down


def scheduled_gear(schedule: ShiftSchedule, gear: np.ndarray, speed_kmh: np.ndarray, pedal: np.ndarray) -> np.ndarray:
    """The gear (1..6) the schedule wants next from ``gear`` (1..6) at ``speed_kmh`` and
    ``pedal``: one gear up or down where a line is crossed, else ``gear``."""
    up, down = lines_kmh(schedule, gear, pedal)
    return np.asarray(gear, dtype=np.int64) + (speed_kmh > up) - (speed_kmh < down)


def start_gear(schedule: ShiftSchedule, speed_kmh: np.ndarray, pedal: np.ndarray) -> np.ndarray:
    """The gear a car rolling at ``speed_kmh`` starts in: first gear shifted up as the schedule
    wants (for a drive that starts on the move)."""
    gear = np.ones(np.shape(speed_kmh), dtype=np.int64)
    for _ in range(GEARS - 1):
        gear = np.maximum(gear, scheduled_gear(schedule, gear, speed_kmh, pedal))
    return gear


def figure(path: Path, schedule: ShiftSchedule | None = None) -> None:
    """The map: each upshift line solid, its downshift line dashed, over pedal and speed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = schedule or ShiftSchedule()
    pedal = np.linspace(0.0, 1.0, 11)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for lower in range(1, GEARS):
        color = f"C{lower - 1}"
        ax.plot(s.up_kmh(np.full_like(pedal, lower, dtype=int), pedal), pedal, color=color,
                label=f"{lower}-{lower + 1} up / {lower + 1}-{lower} down")
        ax.plot(s.down_kmh(np.full_like(pedal, lower + 1, dtype=int), pedal), pedal, color=color, ls="--")
    ax.axvline(s.open_speed_kmh, color="k", lw=0.8, ls=":",
               label=f"clutch opens (1st, braking) {s.open_speed_kmh:g} km/h")
    ax.set(xlabel="vehicle speed (km/h)", ylabel="pedal", title="Shift schedule: upshift (solid), downshift (dashed)")
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description="Draw the default shift schedule.")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "figures" / "shift_schedule.png")
    args = parser.parse_args()
    figure(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
