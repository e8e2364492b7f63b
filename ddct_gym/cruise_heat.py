"""The clutch heat of cruising cars: cooling with no slip and no work, in closed form.

Between a drive's windows no clutch slips, so the thermal network of ``ddct_gym.thermal`` only
cools towards the ambient: in deviation form ``y = T - T_amb`` one backward Euler step of ``dt``
is ``y' = y @ F_dt`` (``StepMatrices.from_temps``), and ``n`` fine and ``m`` coarse steps are
``y @ F_fine^n @ F_coarse^m`` (the factors commute: both are functions of the same system
matrix). A calm car (no node above the fade onset ``HOT_C`` or above its cycle's peak interface
temperature, nor the ambient above either) only counts its steps: backward Euler on a
conductance network keeps every node within the range of its start and the ambient (a discrete
maximum principle), so the time above ``HOT_C`` and the peak do not change, and the steps are
taken at once when something reads the temperatures (a window opens, the cycle ends, a record
is logged). A hot car steps one step at a time and books both.

The heat lost is ``C . (T_before - T_after)`` over the steps taken (no work enters), so a drive's
``friction_work = heat_stored + heat_lost`` holds to rounding over the cruise too. Products are
summed node by node, in the same order for every row (``rows_times``), and their Python-float
mirror (``times``) gives the same bits: a car's temperatures do not depend on which cars cruise
beside it, nor on whether ``ddct_gym.cruise_alone`` cruises it.
"""

from __future__ import annotations

import numpy as np

from ddct_gym.thermal import INTERFACE_COLUMNS, StepMatrices, ThermalParams

HOT_C = 250.0  # C: an interface above this is in hot mode (the default facing's fade onset)
NODES = 6


def rows_times(y: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``y @ m`` for rows ``y`` (k, 6) and one matrix (6, 6) or one per row (k, 6, 6), summed over
    the nodes in order, so that each row's result is that of the row alone."""
    per_row = m.ndim == 3
    out = y[:, :1] * (m[:, 0] if per_row else m[0])
    for j in range(1, NODES):
        out += y[:, j:j + 1] * (m[:, j] if per_row else m[j])
    return out


def times(y: list[float], m: list[list[float]]) -> list[float]:
    """``rows_times`` of one row in Python floats: the same operations in the same order."""
    out = [y[0] * c for c in m[0]]
    for j in range(1, NODES):
        yj = y[j]
        out = [o + yj * c for o, c in zip(out, m[j], strict=True)]
    return out


def rows_dot(d: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``d @ w`` for rows ``d`` (k, 6) and weights (6,), summed over the nodes in order."""
    out = d[:, 0] * w[0]
    for j in range(1, NODES):
        out += d[:, j] * w[j]
    return out


def dot(d: list[float], w: list[float]) -> float:
    """``rows_dot`` of one row in Python floats."""
    out = d[0] * w[0]
    for j in range(1, NODES):
        out += d[j] * w[j]
    return out


class CruiseCooling:
    """Cooling over the cruise for N cars whose temperatures (truth and estimate) the caller
    holds: ``pending`` (N, 2) counts each calm car's fine and coarse steps not yet taken."""

    def __init__(self, params: ThermalParams, num_envs: int, fine_dt: float, coarse_dt: float) -> None:
        self.ambient_c = float(params.ambient_c)
        self.capacities = params.heat_capacities()
        self.fine_dt, self.coarse_dt = float(fine_dt), float(coarse_dt)
        self._params = params
        self._steps: dict[float, np.ndarray] = {}
        self._powers = [[np.eye(NODES)], [np.eye(NODES)]]  # F_fine^n and F_coarse^n, grown on demand
        self.pending = np.zeros((num_envs, 2), dtype=np.int64)

    def step_matrix(self, dt: float) -> np.ndarray:
        """``F_dt`` (6, 6): one backward Euler step of ``dt`` s in deviation form."""
        if dt not in self._steps:
            self._steps[dt] = StepMatrices.of(self._params, dt).from_temps
        return self._steps[dt]

    def _power(self, which: int, n: int) -> np.ndarray:
        powers = self._powers[which]
        step = self.step_matrix(self.coarse_dt if which else self.fine_dt)
        while len(powers) <= n:  # by repeated products, so that F^n does not depend on the order asked
            powers.append(powers[-1] @ step)
        return powers[n]

    def pending_matrix(self, fine: int, coarse: int) -> np.ndarray:
        """``F_fine^fine @ F_coarse^coarse`` (6, 6)."""
        return self._power(0, fine) @ self._power(1, coarse)

    def is_calm(self, nodes: np.ndarray, peak_c: np.ndarray) -> np.ndarray:
        """Rows (k, 6) of true temperatures whose cooling can neither pass ``HOT_C`` nor raise
        the peak interface temperature ``peak_c`` (k,), C: their steps may wait."""
        return np.maximum(nodes.max(axis=1), self.ambient_c) <= np.minimum(peak_c, HOT_C)

    def taken(self, rows: np.ndarray, nodes: np.ndarray, estimate: np.ndarray) -> tuple[np.ndarray, ...]:
        """(truth, estimate, heat lost in J) of ``rows`` after their pending steps, from their
        temperatures ``nodes`` and ``estimate`` (k, 6); the counts are left to the caller."""
        m = np.stack([self.pending_matrix(f, c) for f, c in self.pending[rows].tolist()])
        truth = rows_times(nodes - self.ambient_c, m) + self.ambient_c
        return truth, rows_times(estimate - self.ambient_c, m) + self.ambient_c, rows_dot(nodes - truth,
                                                                                          self.capacities)

    def step(self, nodes: np.ndarray, estimate: np.ndarray, dt: float) -> tuple[np.ndarray, ...]:
        """(truth, estimate, heat lost in J, hottest interface in C) after one step of ``dt``."""
        m = self.step_matrix(dt)
        truth = rows_times(nodes - self.ambient_c, m) + self.ambient_c
        return (truth, rows_times(estimate - self.ambient_c, m) + self.ambient_c,
                rows_dot(nodes - truth, self.capacities), truth[:, INTERFACE_COLUMNS].max(axis=1))
