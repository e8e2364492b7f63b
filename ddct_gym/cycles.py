"""Drive cycles: the speed traces a car follows over a whole drive (WLTC, NEDC, FTP-75).

Each cycle is a 1 Hz speed trace shipped as a small CSV file in ``ddct_gym/cycle_data/``,
with its source and licence in the file's header (docs/drive_cycle.md, Cycle data).
``tools/copy_cycles.py`` wrote the files from the packages that hold the regulations' traces;
neither package is a dependency. Between samples the trace is linear in time.

    python -m ddct_gym.cycles   # each cycle's samples, duration, distance and top speed
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from importlib import resources

import numpy as np

from ddct_gym.params import real_number

CYCLES = ("wltc_3b", "wltc_3a", "nedc", "ftp75")
KMH = 3.6  # km/h per m/s


@dataclass(frozen=True, eq=False)
class DriveCycle:
    """A speed trace: ``time_s`` (strictly increasing, from 0) and ``speed_m_s`` at those times;
    ``title`` and ``source`` from the data file's header."""

    name: str
    title: str
    source: str
    time_s: np.ndarray
    speed_m_s: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1])

    @property
    def distance_m(self) -> float:
        """Distance of the trace (m): the integral of its linear interpolation."""
        return float(np.trapezoid(self.speed_m_s, self.time_s))

    @property
    def v_max_kmh(self) -> float:
        return float(self.speed_m_s.max() * KMH)

    def speed(self, t_s: np.ndarray | float) -> np.ndarray:
        """Trace speed (m/s) at times ``t_s`` (s), held at its ends outside the trace."""
        return np.interp(t_s, self.time_s, self.speed_m_s)

    def segment(self, start_s: float = 0.0, duration_s: float | None = None) -> DriveCycle:
        """The part of the trace from ``start_s`` for ``duration_s`` (to the end where None),
        its time starting at 0; the ends are interpolated where they fall between samples."""
        start = real_number(start_s, "start_s")
        end = self.duration_s if duration_s is None else start + real_number(duration_s, "duration_s")
        if not 0.0 <= start < end <= self.duration_s + 1e-9:
            raise ValueError(f"segment {start:g}..{end:g} s must lie within the cycle {self.name} "
                             f"(0..{self.duration_s:g} s) and last > 0 s")
        end = min(end, self.duration_s)
        inner = self.time_s[(self.time_s > start) & (self.time_s < end)]
        times = np.concatenate(([start], inner, [end]))
        name = self.name if (start, end) == (0.0, self.duration_s) else f"{self.name}[{start:g}:{end:g}]"
        return DriveCycle(name, self.title, self.source, times - start, self.speed(times))


@functools.cache
def load_cycle(name: str) -> DriveCycle:
    """The shipped cycle ``name`` (one of ``CYCLES``); any other name raises ``ValueError``."""
    if not isinstance(name, str) or name not in CYCLES:
        raise ValueError(f"unknown drive cycle {name!r}; known: {', '.join(CYCLES)}")
    text = resources.files("ddct_gym").joinpath("cycle_data", f"{name}.csv").read_text(encoding="utf-8")
    header = [line[2:] for line in text.splitlines() if line.startswith("# ")]
    rows = np.array([[float(x) for x in line.split(",")] for line in text.splitlines()
                     if line and not line.startswith("#") and not line.startswith("time_s")])
    source = next(h[len("source: "):] for h in header if h.startswith("source: "))
    time_s, kmh = rows.T
    time_s.flags.writeable = False
    speed = kmh / KMH
    speed.flags.writeable = False
    return DriveCycle(name, header[0], source, time_s, speed)


def cycle_argument(value: str | DriveCycle) -> DriveCycle:
    """A ``DriveCycle`` as it is, or by spec: a name of ``CYCLES``, or ``NAME[START:END]`` for the
    segment from START to END seconds (the name ``DriveCycle.segment`` gives it)."""
    if isinstance(value, DriveCycle):
        return value
    match = re.fullmatch(r"(\w+)\[([0-9.]+):([0-9.]+)\]", value) if isinstance(value, str) else None
    if match is None:
        return load_cycle(value)
    try:
        start, end = float(match.group(2)), float(match.group(3))
    except ValueError:
        raise ValueError(f"drive cycle segment {value!r}: START and END must be numbers of seconds") from None
    return load_cycle(match.group(1)).segment(start, end - start)


def main() -> None:
    print("| cycle | samples | duration (s) | distance (km) | v_max (km/h) |\n|---|---|---|---|---|")
    for name in CYCLES:
        c = load_cycle(name)
        print(f"| {name} | {c.time_s.size} | {c.duration_s:g} | {c.distance_m / 1000:.3f} | {c.v_max_kmh:.1f} |")


if __name__ == "__main__":
    main()
