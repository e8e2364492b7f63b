"""Engine torque map (paper eq. 3, Fig. 3): a 2-D table over speed and throttle.

Torque is bilinear in (engine speed, throttle) between table nodes and held beyond the
table's speed range. Above ``engine_fuel_cut_rpm`` the fuel is cut: the torque is that of
the closed throttle, whatever the throttle command (a separate step, not a table node).
The inverse map gives the throttle for a wanted torque at a given speed (used by the
paper's eq. 21 feedforward); it comes from the same table.

All functions are vectorized over arrays of speeds (rad/s) and throttles (0..1).
"""

from __future__ import annotations

import numpy as np

from ddct_gym.kernels import clip
from ddct_gym.params import RPM_TO_RAD_S, DDCTParams

_FAR = 1.0e9  # rad/s; sentinel nodes make the torque flat outside the table


def map_key(params: DDCTParams) -> tuple:
    """What the engine map of ``params`` is made of: two maps are the same when their keys are."""
    return (params.engine_speed_nodes_rpm, params.engine_throttle_nodes, params.engine_torque_table,
            params.engine_fuel_cut_rpm)


class EngineMap:
    """Vectorized evaluation of the engine table of a ``DDCTParams``."""

    def __init__(self, params: DDCTParams) -> None:
        speeds = np.asarray(params.engine_speed_nodes_rpm, dtype=float) * RPM_TO_RAD_S
        table = np.asarray(params.engine_torque_table, dtype=float)
        # Sentinel rows outside the table hold the end values (zero slope beyond the ends).
        self.speed_nodes = np.concatenate(([-_FAR], speeds, [_FAR]))
        self.table = np.vstack((table[:1], table, table[-1:]))
        self.throttle_nodes = np.asarray(params.engine_throttle_nodes, dtype=float)
        self.fuel_cut_speed = params.engine_fuel_cut_rpm * RPM_TO_RAD_S
        self.stall_speed = params.engine_stall_rpm * RPM_TO_RAD_S
        self.overrev_speed = params.engine_overrev_rpm * RPM_TO_RAD_S
        self._n_throttle = self.throttle_nodes.size
        self._flat = self.table.ravel()
        self._dflat_throttle = np.diff(self.table, axis=1, append=self.table[:, -1:]).ravel()
        self._inv_dspeed = 1.0 / np.diff(self.speed_nodes)
        self._inv_dthrottle = 1.0 / np.diff(self.throttle_nodes)
        self._inner_speeds = self.speed_nodes[1:-1]
        self._inner_throttles = self.throttle_nodes[1:-1]
        self._key = map_key(params)

    def is_map_of(self, params: DDCTParams) -> bool:
        """True when ``params`` holds this map (without building its ``EngineMap``)."""
        return self._key == map_key(params)

    def linearize(self, omega_e: np.ndarray, throttle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Torque ``a + b * omega`` of the map cell that holds ``omega_e``, at ``throttle``.

        Exact inside the cell (the map is linear in speed at fixed throttle); the fuel cut
        applies when ``omega_e`` is above the cut speed. Returns (a in N m, b in N m s/rad).
        """
        throttle = np.where(omega_e > self.fuel_cut_speed, 0.0, throttle)
        # the methods, not np.searchsorted's Python wrapper: this runs every control step
        cell = self._inner_speeds.searchsorted(omega_e, side="right")
        col = self._inner_throttles.searchsorted(throttle, side="right")
        frac = (throttle - self.throttle_nodes[col]) * self._inv_dthrottle[col]
        lo = cell * self._n_throttle + col
        hi = lo + self._n_throttle
        torque_lo = self._flat[lo] + frac * self._dflat_throttle[lo]
        torque_hi = self._flat[hi] + frac * self._dflat_throttle[hi]
        slope = (torque_hi - torque_lo) * self._inv_dspeed[cell]
        return torque_lo - slope * self.speed_nodes[cell], slope

    def torque(self, omega_e: np.ndarray, throttle: np.ndarray) -> np.ndarray:
        """Engine torque (N m) at speed ``omega_e`` (rad/s) and ``throttle`` (0..1)."""
        omega_e = np.asarray(omega_e, dtype=float)
        offset, slope = self.linearize(omega_e, np.asarray(throttle, dtype=float))
        return offset + slope * omega_e

    def torque_at_throttle_nodes(self, omega_e: np.ndarray) -> np.ndarray:
        """Torque at every throttle node for each speed, shape (..., n_throttle), no fuel cut."""
        omega_e = np.asarray(omega_e, dtype=float)
        cell = self._inner_speeds.searchsorted(omega_e, side="right")
        weight = ((omega_e - self.speed_nodes[cell]) * self._inv_dspeed[cell])[..., None]
        return self.table[cell] + weight * (self.table[cell + 1] - self.table[cell])

    def torque_range(self, omega_e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(closed-throttle, full-load) torque at each speed (N m), no fuel cut."""
        nodes = self.torque_at_throttle_nodes(omega_e)
        return nodes[..., 0], nodes[..., -1]

    def throttle_for_torque(self, omega_e: np.ndarray, torque: np.ndarray) -> np.ndarray:
        """Throttle (0..1) that gives ``torque`` at ``omega_e``, saturated at the map's range."""
        nodes = self.torque_at_throttle_nodes(omega_e)
        torque = np.asarray(torque, dtype=float)
        col = (nodes[..., 1:-1] <= torque[..., None]).sum(axis=-1)
        # each speed's two nodes around the torque, by flat index into its row of nodes
        at = col + np.arange(0, nodes.size, self._n_throttle).reshape(col.shape)
        t_lo, t_hi = nodes.take(at), nodes.take(at + 1)
        span = t_hi - t_lo
        frac = clip((torque - t_lo) / np.where(span > 0, span, 1.0), 0.0, 1.0)
        return self.throttle_nodes[col] + frac * (self.throttle_nodes[col + 1] - self.throttle_nodes[col])
