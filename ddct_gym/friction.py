"""Friction that moves with temperature and slip speed: pure batched numpy.

Both clutch coefficients of a vehicle are its ``DDCTParams`` values times a factor per
clutch: ``fade_factor`` of the interface temperature (kinetic and static alike) and, for the
kinetic one, ``slip_factor`` of the slip speed (Modelica's ``mu_pos`` table). The factors are
taken at the start of each 10 ms control step and held over it, as the integrator holds its
inputs (docs/physics.md, Friction); the friction work is the integral of the torque the
integrator applied, so that the energy account closes with any factor.
"""

from __future__ import annotations

import numpy as np

from ddct_gym.kernels import clip
from ddct_gym.params import FADE_REFERENCE_C, DDCTParams

FADE_SLOPE_SPAN = 2.0  # the fade goes on past 350 C at its slope, to twice its depth at the most


def fade_factor(interface_c: np.ndarray, onset_c: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """The factor (N, 2) on each clutch's coefficients at interface temperatures
    ``interface_c`` (N, 2), C: 1 up to ``onset_c`` (N, 1), C, then falling linearly to
    ``1 - depth`` (N, 1) at 350 C, and on to ``1 - 2 depth`` at the most."""
    x = np.subtract(interface_c, onset_c)
    x /= FADE_REFERENCE_C - onset_c
    clip(x, 0.0, FADE_SLOPE_SPAN, out=x)
    x *= depth
    return np.subtract(1.0, x, out=x)


def fade_curve(p: DDCTParams, temps_c: np.ndarray) -> np.ndarray:
    """``fade_factor`` of one parameter set over temperatures ``temps_c`` (any shape), for tables and figures."""
    t = np.asarray(temps_c, dtype=float).reshape(-1, 1)
    return fade_factor(t, np.full((1, 1), p.fade_onset_c), np.full((1, 1), p.fade_depth)).reshape(np.shape(temps_c))


def slip_factor(slip_rad_s: np.ndarray, nodes_rad_s: tuple[float, ...], factors: tuple[float, ...]) -> np.ndarray:
    """The kinetic coefficient's factor at slip speeds ``slip_rad_s`` (any shape, rad/s): the
    table linear between its nodes over |slip| and held beyond the last; 1 without a table."""
    if not nodes_rad_s:
        return np.ones_like(np.asarray(slip_rad_s, dtype=float))
    return np.interp(np.abs(slip_rad_s), nodes_rad_s, factors)


class ClutchFriction:
    """The friction models of N vehicles: each one's fade (onset, depth) and kinetic
    coefficient from its episode's parameters, and the env's slip-speed table (one for all)."""

    def __init__(self, num_vehicles: int, nominal: DDCTParams) -> None:
        n = int(num_vehicles)
        self.nominal = nominal
        self.onset_c = np.full((n, 1), nominal.fade_onset_c)
        self.depth = np.full((n, 1), nominal.fade_depth)
        self.mu_kinetic = np.full((n, 1), nominal.mu_kinetic)
        self.slip_table = (nominal.slip_speed_nodes_rad_s, nominal.slip_friction_factors)

    def reset(self, idx: np.ndarray, params: list[DDCTParams]) -> None:
        """Vehicles ``idx`` take their episodes' ``params``; a slip table other than the env's
        raises ``ValueError`` (the table is the env's, not an episode's)."""
        for p in params:
            if (p.slip_speed_nodes_rad_s, p.slip_friction_factors) != self.slip_table:
                raise ValueError("a reset's params may not change slip_speed_nodes_rad_s or slip_friction_factors: "
                                 "the slip-speed table is the env's (its params argument)")
        self.onset_c[idx, 0] = [p.fade_onset_c for p in params]
        self.depth[idx, 0] = [p.fade_depth for p in params]
        self.mu_kinetic[idx, 0] = [p.mu_kinetic for p in params]

    def factors(self, idx: np.ndarray | slice, interface_c: np.ndarray | None, slip_rad_s: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """The (kinetic, static) factors (len(idx), 2) of vehicles ``idx`` at their interface
        temperatures (None: no thermal network, no fade) and slip speeds (len(idx), 2)."""
        fade = (np.ones((np.shape(slip_rad_s)[0], 2)) if interface_c is None
                else fade_factor(interface_c, self.onset_c[idx], self.depth[idx]))
        nodes, table = self.slip_table
        return (fade * slip_factor(slip_rad_s, nodes, table) if nodes else fade), fade
