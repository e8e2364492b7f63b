"""Batched hybrid driveline of a dry dual-clutch transmission (the model of docs/physics.md).

A ``Driveline`` advances N vehicles at once; every parameter may differ per vehicle.
No Gymnasium here: the environment is a thin shell around this module. ``reset`` puts
vehicles into the quasi-steady start of a shift and raises ``StartError`` for a start the
locked clutch cannot hold.

State. The vector ``w`` (15 columns) holds the state ``z`` (8): omega_e, omega_w, theta_in,
omega_in, omega_out, theta_out (rad/s, rad) and the integrals q1, q2 of the two slips over
the current segment (rad); then the inputs (7): the kinetic torques of CL1 and CL2, signed by
their frozen slip directions, their static capacities, a constant 1, the engine torque and
the road torque. There are three clutch modes: none locked, CL1 locked, CL2 locked.

Step matrices. Per (parameters, gear pair) and mode the dynamics are linear in ``w`` and
are discretized exactly over one physics substep h: the matrix exponential
(``linalg.expm``) of the system augmented by its inputs and by two unit ramps. It gives a
15 x 12 matrix from ``w`` at the substep's start to ``y``: ``z`` at its end and four event
functions, an event when one turns negative (the slips of CL1 and CL2 times their slip
directions; the locked clutch's static capacity minus and plus its constraint torque; an
inactive function reads a large constant), and the 12-column response to a ramp of the
engine torque. The matrices are computed at reset, in one batch for the keys not yet in the
table that the vehicles share (each vehicle holds its key's row number). The stiff input
shaft (eigenvalues near -1170 1/s) and the shuffle mode therefore carry no stability limit
and no discretization error.

Loads. At the start of each control step the engine torque is taken as ``a + b omega_e`` of
the map cell that holds the engine speed (exact inside the cell: the map is linear in speed
at fixed throttle; above the fuel-cut speed the closed-throttle line), times the vehicle's
``engine_torque_factor``, and the road torque as rolling resistance and grade plus the
tangent of the aerodynamic drag at the current wheel speed. Within a substep both loads hold
their values at the substep's start (the inputs T_e and T_road of ``w``); the engine torque's
rise over the substep, ``b`` times the change of omega_e, is added through the ramp response
(a first-order hold, second order in the weak engine-speed coupling).

Grouped substeps. The vehicles of a control step are ordered by (table row, mode, slip
directions); a group shares one 13 x 15 matrix (the step matrix with the slip signs folded
in and a 13th output, the rise of omega_e), so its substep is one matrix-matrix product
(BLAS) with the group's vectors ``w`` as columns. Groups shorter than 12 vehicles, when there
are more than six of them (per-vehicle parameters), form one stacked product of their own
matrices instead. OpenBLAS rounds a column differently by where it falls: its small-matrix
kernel (up to 13 x 15 x columns = 2^19, 2688 columns) takes the columns in blocks of four and
the last one to three of a product another way, and larger products a third way. Every
product therefore has a multiple of four columns, at most 2048 (a group is padded with its
neighbours' or spare zero columns up to a multiple of four, a long one is cut into pieces, a
stacked product carries three zero columns), and a column's values do not depend on the other
columns: each vehicle's result is the same in any batch, alone or not. Around the product a substep is two
element-wise calls for the loads and two for the hold; ``benchmarks/bench_driveline.py``
counts the calls of an event-free control step. The substeps of a control step do not fold
into one product per group: the slopes of the loads (b of the engine map cell, the tangent of
the drag) differ per vehicle and feed back in every substep (loop gain b h / I_e near 3e-3),
so the map over ten substeps is each vehicle's own, of degree 20 in the two slopes, and
forming it costs more than the ten grouped products.

Events, batched across substeps. Without actuator dynamics the inputs are constant within a
control step, so all its substeps run first without any check, every substep's event
functions kept; one reduction then finds the vehicles whose functions turned negative. Each
is taken back to the start of its first such substep, the events of all of them, whatever
substep they fall in, are resolved in one batched call, and those vehicles continue from
their next substep in a pass of their own (each vehicle running only its own remaining
substeps). A control step costs one resolution per pass (1 + the most events any vehicle
meets in it). Locked clutches are checked against the new forces at the start of every
control step (a product of the capacity rows with the start states); a clutch that no
longer holds unlocks there and its vehicle runs the step in a pass of its own.

Event resolution. Each segment between events follows the linearized dynamics
dz/dt = A z + f exactly. Its flow exp(aug t) [z0, 1], aug = [[A, f], [0, 0]], balanced by
the per-vehicle scaling computed at reset, is the Taylor series applied to the start
vector: the vectors (B h)^k x0, k = 0..31, are built by doubling (five batched products,
with B squared between them), and the state at any time t is then one weighted sum. Rows
whose balanced norm exceeds 4.5 use the matrix exponential instead. The first segment of a
substep ends at the product's own result. The zero of each function that crossed is first
guessed from the cubic Hermite interpolant of its values and rates at the segment's two
ends (three Newton steps on the cubic; up to 24 such roots are computed in Python floats,
which round each operation as numpy does, because at that size a numpy call costs more than
a root's arithmetic); the earliest guess is refined by Newton steps on the exact flow (the
slope from the dynamics), with bisection whenever a step leaves the bracket, until
|g| <= 1e-8 (rad/s or N m) or the bracket is 1e-13 s wide (at most 30 steps). A function
already negative at the segment's start fires at once. At the event the mode changes: a slip reaching zero with no
clutch locked locks that clutch if its static capacity holds the constraint torque of the
locked mode (omega_in is then set to r_k omega_out), and otherwise reverses; a slip
reaching zero while the other clutch is locked reverses; a capacity function reaching zero
unlocks the locked clutch, its slip starting in the direction of the constraint torque. The
function that fired starts the next segment at zero and is masked there. The rest of the
substep is integrated in the new mode, up to 8 events per substep; past that the substep
is finished in the mode reached, unchecked.

Friction work ``W_k = integral |T_clk s_k| dt``: within a segment the slip keeps its sign,
so each segment adds |T_clk| |q_k| and q restarts at zero after an event.

Actuator dynamics (``ActuatorConfig``; per-vehicle clutch lag and rate limit through
``set_clutch_actuators``) change the forces or the engine torque every substep (an engine
lag replaces the map's torque by the lag's state, held over the substep). While any vehicle
has them, every vehicle runs the actuated substeps: one per-vehicle 13 x 12 product per
substep with the loads folded into the matrix and the locked clutches checked at each
substep's start. The clutch dynamics do not depend on the state, so the clutch inputs of all
ten substeps are computed first and events are batched across substeps as above (a clutch that
unlocks at a substep's start is taken back there and runs that substep in its new mode); an
engine lag follows the engine speed, and its events are resolved in the substep they occur
in. The friction work of a stretch without events uses the clutch torque of its last
substep. ``Driveline(reference=True)`` (or ``use_per_vehicle_products(True)``) runs the same
per-vehicle products without actuators, events batched across substeps as above: the
reference arithmetic the grouped products are tested against, and the faster one for a
vehicle with parameters of its own. ``use_per_vehicle_products("non-nominal")`` (the env's
choice) gives the per-vehicle products to each vehicle whose car differs from the nominal one
in a step-matrix parameter and the grouped ones to the others, in one control step: the path
follows from the vehicle's own car, so its result does not depend on its batch.

Truth signals are rows linear in ``w`` per mode; the engine and road torque in them come
from the control step's linearization (exact in the engine map cell the step started in).
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ddct_gym.engine import EngineMap
from ddct_gym.linalg import balance, expm
from ddct_gym.params import RPM_TO_RAD_S, DDCTParams, check_gear, real_number


def array_kernels() -> tuple[Any, Any]:
    """(einsum, clip) for the event path: the C functions behind ``np.einsum`` and ``np.clip``
    where this numpy has them where numpy 1.x and 2.x keep them, else the public wrappers.

    The event path calls them hundreds of times per step on a few rows each, where the Python
    wrappers cost more than the arithmetic; the wrappers call these same functions, so the
    results are the same bit for bit (``tests/test_grouped_products.py`` runs both). The public
    fallback makes a step about 4 % slower under random actions at N = 64, where events are
    frequent, and never different.
    """
    for private in ("numpy._core", "numpy.core"):  # numpy >= 2, numpy 1.x
        try:
            multiarray = importlib.import_module(f"{private}.multiarray")
            umath = importlib.import_module(f"{private}.umath")
            return multiarray.c_einsum, umath.clip
        except (ImportError, AttributeError):
            continue
    return np.einsum, np.clip


_einsum, _clip = array_kernels()

# State z (8) and the full vector w = [z, inputs] (15) that the matrices act on. The
# engine and road torques come last: within a control step they are linear in omega_e and
# omega_w, so the step folds them into its matrix and multiplies only the first 13 columns.
W_E, W_W, TH_IN, W_IN, W_OUT, TH_OUT, Q1, Q2 = range(8)
N_STATE = 8
U_TCL1, U_TCL2, U_CAP1, U_CAP2, U_ONE, U_TE, U_TROAD = range(8, 15)
N_W = 15
N_V = 13
N_INPUT = N_W - N_STATE
B_TE, B_TROAD = U_TE - N_STATE, U_TROAD - N_STATE
# Outputs y of one substep: z at its end, then four event functions g (an event when < 0):
# slip of CL1 and CL2 times their slip directions, and static capacity minus / plus the
# constraint torque of the locked clutch. Inactive functions read a large constant.
G_SLIP1, G_SLIP2, G_CAP_MINUS, G_CAP_PLUS = range(8, 12)
N_Y = 12
_INACTIVE = 1.0e30
_MODES = (0, 1, 2)
_MAX_EVENTS_PER_SUBSTEP = 8
_LOG_COLUMNS = [TH_IN, W_E, W_IN, W_OUT, TH_OUT, W_W]  # the substep log of ``record``
_MAX_NEWTON = 30
# Rows of a slot of the grouped substeps (vehicles are columns): the outputs of a substep
# (event functions, the rise of omega_e, z), then the inputs of the next (z, the clutch
# inputs, the loads T_e and T_road); rows 5-19 are w in its own order.
_S_EV, _S_RISE, _S_Z, _S_U, _S_LOAD = slice(0, 4), 4, slice(5, 13), slice(13, 18), slice(18, 20)
_S_OUT, _S_IN, _S_OMEGA, _SLOT = slice(0, 13), slice(5, 20), slice(5, 7), 20
_MIN_RUN = 12         # groups shorter than this share one stacked product ...
_MAX_SHORT_RUNS = 6   # ... when there are more of them than this
_COLUMN_BLOCK = 4     # a product's columns are a multiple of this (OpenBLAS's block) ...
_MAX_COLUMNS = 2048   # ... and at most this (13 x 15 x 2048 < 2^19, its small-matrix bound)
_SPARE = _COLUMN_BLOCK - 1  # zero columns after a plan's vehicles, to pad the last group
_SERIES_TERMS = 31   # Taylor terms of a segment's flow; with ||B h|| <= 4.5 the tail is < 1e-16
_SERIES_BLOCK = 16
_SERIES_NORM = 4.5
_SCALAR_ROOTS = 24  # up to this many Hermite roots are found in Python floats
_SERIES_POWERS = np.arange(_SERIES_TERMS + 1)
_SERIES_INV_FACTORIAL = 1.0 / np.cumprod(np.maximum(_SERIES_POWERS, 1)).astype(float)
_EVENT_TOL = 1e-8  # rad/s for slips, N m for capacities
_TIME_TOL = 1e-13  # s

SIGNALS: tuple[str, ...] = (
    "omega_e", "omega_in", "omega_cl1", "omega_cl2", "omega_out", "omega_w", "v", "accel",
    "T_e", "T_in", "T_cl1", "T_cl2", "T_out",
)
SIGNAL_INDEX = {name: i for i, name in enumerate(SIGNALS)}


@dataclass(frozen=True)
class ActuatorConfig:
    """Optional actuator dynamics, off by default (the paper assumes ideal actuators).

    ``clutch_time_constant`` (s) and ``clutch_rate_limit`` (N/s) act on both clutch forces
    (electromechanical actuator: first-order lag, then rate limit); ``engine_time_constant``
    (s) is a first-order lag on engine torque. Zero or None disables a part. The lagged
    quantities are updated once per physics substep and held within it. Time constants must
    be finite and >= 0, the rate limit finite and > 0 (or None), else ``ValueError`` naming
    the field; NumPy scalars are accepted.
    """

    clutch_time_constant: float = 0.0
    clutch_rate_limit: float | None = None
    engine_time_constant: float = 0.0

    def __post_init__(self) -> None:
        for name in ("clutch_time_constant", "engine_time_constant"):
            value = real_number(getattr(self, name), f"ActuatorConfig.{name}")
            if value < 0:
                raise ValueError(f"ActuatorConfig.{name}: time constants must be >= 0, got {value!r}")
            object.__setattr__(self, name, value)
        if self.clutch_rate_limit is not None:
            rate = real_number(self.clutch_rate_limit, "ActuatorConfig.clutch_rate_limit")
            if not rate > 0:
                raise ValueError(f"ActuatorConfig.clutch_rate_limit must be > 0 (or None), got {rate!r}")
            object.__setattr__(self, "clutch_rate_limit", rate)

    @property
    def active(self) -> bool:
        return self.clutch_time_constant > 0 or self.clutch_rate_limit is not None or self.engine_time_constant > 0


# Rolling resistance turns with the wheel: full above this wheel speed, linear in it below
# (rad/s; 0.1 m/s at the tyre), so that a car at rest is not kicked by its sign (a launch).
ROLLING_FULL_SPEED = 0.3


def rolling_direction(omega_w: np.ndarray) -> np.ndarray:
    """The share and sign of the rolling resistance at wheel speeds ``omega_w`` (rad/s): +-1
    beyond ``ROLLING_FULL_SPEED``, exactly as the sign, and linear through 0 at rest."""
    return np.clip(omega_w * (1.0 / ROLLING_FULL_SPEED), -1.0, 1.0)


def _matrix_key(p: DDCTParams, odd_gear: int, even_gear: int) -> tuple:
    return (p.vehicle_mass, p.wheel_radius, p.ratio(odd_gear), p.ratio(even_gear), p.final_drive,
            p.inertia_engine, p.inertia_input, p.stiffness_input, p.damping_input, p.inertia_cl1,
            p.inertia_cl2, p.inertia_odd_gear, p.inertia_even_gear, p.inertia_output,
            p.stiffness_output, p.damping_output, p.inertia_wheel)


def _reflected_inertias(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(J_o, J_w) of each row of ``keys``: the output side's inertia with both discs and gears
    reflected to the output shaft, and the wheel's with the vehicle's mass (kg m^2)."""
    (mass, radius, r1, r2, i_f, _, _, _, _, i_cl1, i_cl2, i_odd, i_even, i_out, _, _, i_w) = keys.T
    return i_out + i_f**2 * (i_odd + i_even) + r1**2 * i_cl1 + r2**2 * i_cl2, i_w + mass * radius**2


def _continuous(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Continuous-time matrices for each row of ``keys`` (see ``_matrix_key``) and mode.

    Returns A (n, 3, 8, 8) and B (n, 3, 8, 7) of dz/dt = A z + B u, the event functions
    Cg (n, 3, 4, 15) and the signals S (n, 3, K, 15), both linear in w.
    """
    (_, radius, r1, r2, _, i_e, i_in, k1, c1, _, _, _, _, _, k2, c2, _) = keys.T
    n = keys.shape[0]
    j_o, j_w = _reflected_inertias(keys)
    ratios = np.stack((r1, r2), axis=1)

    def row() -> np.ndarray:
        return np.zeros((n, N_W))

    t_in = row()
    t_in[:, TH_IN], t_in[:, W_E], t_in[:, W_IN] = k1, c1, -c1
    t_out = row()
    t_out[:, TH_OUT], t_out[:, W_OUT], t_out[:, W_W] = k2, c2, -c2
    slips = [row(), row()]
    for k in range(2):
        slips[k][:, W_IN], slips[k][:, W_OUT] = 1.0, -ratios[:, k]
    one = row()
    one[:, U_ONE] = 1.0

    a_all = np.zeros((n, 3, N_STATE, N_STATE))
    b_all = np.zeros((n, 3, N_STATE, N_INPUT))
    cg_all = np.zeros((n, 3, 4, N_W))
    s_all = np.zeros((n, 3, len(SIGNALS), N_W))
    for mode in _MODES:
        rates = np.zeros((n, N_STATE, N_W))  # rows of dz/dt over w
        rates[:, TH_IN, W_E], rates[:, TH_IN, W_IN] = 1.0, -1.0
        rates[:, TH_OUT, W_OUT], rates[:, TH_OUT, W_W] = 1.0, -1.0
        rates[:, W_E] = -t_in / i_e[:, None]
        rates[:, W_E, U_TE] += 1.0 / i_e
        rates[:, W_W] = t_out / j_w[:, None]
        rates[:, W_W, U_TROAD] = -1.0 / j_w
        rates[:, Q1], rates[:, Q2] = slips
        clutch_torque = [row(), row()]
        cg = np.zeros((n, 4, N_W))
        if mode == 0:
            clutch_torque[0][:, U_TCL1] = 1.0
            clutch_torque[1][:, U_TCL2] = 1.0
            rates[:, W_IN] = (t_in - clutch_torque[0] - clutch_torque[1]) / i_in[:, None]
            rates[:, W_OUT] = (r1[:, None] * clutch_torque[0] + r2[:, None] * clutch_torque[1] - t_out) / j_o[:, None]
            cg[:, 0], cg[:, 1] = slips
            cg[:, 2] = cg[:, 3] = _INACTIVE * one
        else:
            k, j = mode - 1, 2 - mode
            r_k, r_j = ratios[:, k][:, None], ratios[:, j][:, None]
            other = row()
            other[:, U_TCL1 + j] = 1.0
            j_k = j_o + r_k[:, 0] ** 2 * i_in
            rates[:, W_OUT] = (r_k * t_in + (r_j - r_k) * other - t_out) / j_k[:, None]
            rates[:, W_IN] = r_k * rates[:, W_OUT]
            constraint = t_in - other - i_in[:, None] * r_k * rates[:, W_OUT]
            clutch_torque[k], clutch_torque[j] = constraint, other
            cap = row()
            cap[:, U_CAP1 + k] = 1.0
            cg[:, k] = _INACTIVE * one
            cg[:, j] = slips[j]
            cg[:, 2], cg[:, 3] = cap - constraint, cap + constraint
        a_all[:, mode] = rates[:, :, :N_STATE]
        b_all[:, mode] = rates[:, :, N_STATE:]
        cg_all[:, mode] = cg
        # Signal rows in SIGNALS' order; the speeds and T_e pick one entry of w each.
        s = s_all[:, mode]
        s[:, 0, W_E] = s[:, 1, W_IN] = s[:, 4, W_OUT] = s[:, 5, W_W] = s[:, 8, U_TE] = 1.0
        s[:, 2, W_OUT], s[:, 3, W_OUT], s[:, 6, W_W] = r1, r2, radius
        s[:, 7] = radius[:, None] * rates[:, W_W]
        s[:, 9], s[:, 10], s[:, 11], s[:, 12] = t_in, clutch_torque[0], clutch_torque[1], t_out
    return a_all, b_all, cg_all, s_all


def _discretize(a: np.ndarray, b: np.ndarray, cg: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Step matrices for y = w @ M + d @ G1 over one substep h (first-order hold in d).

    ``d`` holds the changes of engine torque and road torque over the substep. Works on
    stacks (..., 8, 8); returns M (..., 15, 12) and G1 (..., 2, 12).
    """
    shape = a.shape[:-2]
    size = N_STATE + N_INPUT + 4
    aug = np.zeros((*shape, size, size))
    aug[..., :N_STATE, :N_STATE] = a
    aug[..., :N_STATE, N_STATE:N_W] = b
    ramp = N_W
    aug[..., :N_STATE, ramp:ramp + 2] = b[..., :, B_TE:B_TROAD + 1]  # T_e, T_road ramps
    aug[..., ramp, ramp + 2] = aug[..., ramp + 1, ramp + 3] = 1.0
    e = expm(aug * h)
    top = e[..., :N_STATE, :N_W]  # [Phi, Gamma0]
    hold = e[..., :N_STATE, ramp + 2:ramp + 4] / h
    cg_z = np.swapaxes(cg[..., :N_STATE], -1, -2)
    m = np.zeros((*shape, N_W, N_Y))
    m[..., :N_STATE] = np.swapaxes(top, -1, -2)
    m[..., N_STATE:] = m[..., :N_STATE] @ cg_z
    m[..., N_STATE:, N_STATE:] += np.swapaxes(cg[..., N_STATE:], -1, -2)
    g1 = np.zeros((*shape, 2, N_Y))
    g1[..., :N_STATE] = np.swapaxes(hold, -1, -2)
    g1[..., N_STATE:] = g1[..., :N_STATE] @ cg_z
    return m, g1


def _held_product(v3: np.ndarray, m_eff: np.ndarray, y3: np.ndarray, g1_slope: np.ndarray, rise: np.ndarray,
                  hold: np.ndarray) -> None:
    """One per-vehicle substep into ``y3``: the product of w (``v3``, (n, 1, 13)) with its step
    matrix, plus the first-order hold of the engine torque, its rise b * (omega_e(end) - omega_e)
    times the hold response (``rise`` and ``hold`` are work arrays)."""
    np.matmul(v3, m_eff, out=y3)
    y = y3[:, 0, :]
    np.subtract(y[:, W_E], v3[:, 0, W_E], out=rise[:, 0])
    np.multiply(rise, g1_slope, out=hold)
    np.add(y, hold, out=y)


def _lowest_event(y: np.ndarray) -> Any:
    """A function giving each row's lowest event function of the outputs ``y`` (n, 12) as they
    are when it is called (into one buffer). Three element-wise minima of the four strided
    columns cost a fraction of one reduction along the rows."""
    events = [y[:, G_SLIP1 + i] for i in range(4)]
    low, other = np.empty(y.shape[0]), np.empty(y.shape[0])

    def lowest() -> np.ndarray:
        np.minimum(events[0], events[1], out=low)
        np.minimum(events[2], events[3], out=other)
        return np.minimum(low, other, out=low)

    return lowest


def _event_values(cgz: np.ndarray, cg0: np.ndarray, z: np.ndarray, fresh: np.ndarray | None) -> np.ndarray:
    """Event functions g (n, 4) at states z; the one that just fired (``fresh`` >= 0; None:
    none did) is masked, since it starts at zero."""
    g = _einsum("nij,nj->ni", cgz, z) + cg0
    if fresh is not None:
        rows = (fresh >= 0).nonzero()[0]
        g[rows, fresh[rows]] = np.inf
    return g


def _hermite_newton(s: Any, drop: Any, g0: Any, g1: Any, d0: Any, d1: Any) -> tuple[Any, Any]:
    """Value and slope (per unit s) at s of the cubic Hermite interpolant; arrays or floats."""
    # The Hermite basis as written, h00 = 2 s^3 - 3 s^2 + 1 and so on; the shared terms are
    # computed once (doubling is exact, so 2 * s3 rounds as 2 * s2 * s does).
    s2 = s * s
    s3 = s2 * s
    three_s2 = 3 * s2
    two_s3 = 2 * s3
    h00, h10, h01, h11 = two_s3 - three_s2 + 1, s3 - 2 * s2 + s, three_s2 - two_s3, s3 - s2
    p = h00 * g0 + h10 * d0 + h01 * g1 + h11 * d1
    dp = (2 * three_s2 - 6 * s) * drop + (three_s2 - 4 * s + 1) * d0 + (three_s2 - 2 * s) * d1
    return p, dp


def _clip_unit(x: float) -> float:
    """``np.clip(x, 0.0, 1.0)`` of one float, NaN kept."""
    if x != x:
        return x
    return (x if x < 1.0 else 1.0) if x > 0.0 else 0.0


def _hermite_root(g0: np.ndarray, g1: np.ndarray, d0: np.ndarray, d1: np.ndarray) -> np.ndarray:
    """Roots in [0, 1] of the cubics with values g0, g1 and slopes d0, d1 (per unit s) at the
    ends, where g0 > 0 > g1: Newton from the secant root, kept in [0, 1] (1-D arrays)."""
    if g0.size <= _SCALAR_ROOTS:
        # Python floats round every operation as numpy does; a few roots cost less this way
        # than the dozens of array calls of the path below.
        roots = []
        for a, b, c, d in zip(g0.tolist(), g1.tolist(), d0.tolist(), d1.tolist(), strict=True):
            drop = a - b  # > 0
            s = _clip_unit(a / drop)
            for _ in range(3):
                p, dp = _hermite_newton(s, drop, a, b, c, d)
                s = _clip_unit(s - p / dp if dp != 0.0 else s)
            roots.append(0.5 if s != s else s)
        return np.array(roots)
    with np.errstate(divide="ignore", invalid="ignore"):
        drop = g0 - g1
        s = _clip(g0 / drop, 0.0, 1.0)
        for _ in range(3):
            p, dp = _hermite_newton(s, drop, g0, g1, d0, d1)
            s = _clip(np.where(dp != 0.0, s - p / dp, s), 0.0, 1.0)
    s[np.isnan(s)] = 0.5
    return s


class _Flow:
    """Exact flows z(t), 0 <= t <= h, of linear segments dz/dt = A z + f from states z0.

    The flow is exp(aug t) [z0, 1] with aug = [[A, f], [0, 0]]. Balanced (D^-1 aug D, the
    scaling of ``linalg.balance``), ||aug h|| stays below 2 on this driveline, so the Taylor
    series of the flow applied to its start vector converges fast: the vectors (B h)^k x0
    (x0 = D^-1 [z0, 1]) are built once, by matrix-vector products, and every z(t) is then one
    weighted sum, instead of a matrix exponential per time asked for. Rows whose norm is
    too large for the series' terms fall back to ``expm``.
    """

    def __init__(self, aug: np.ndarray, scaling: np.ndarray, z0: np.ndarray, h: float) -> None:
        n = z0.shape[0]
        self.aug, self.scaling, self.z0, self.h = aug, scaling, z0, h
        b = aug * (h * scaling[:, None, :] / scaling[:, :, None])
        self.exact = (np.maximum.reduce(np.add.reduce(np.abs(b), axis=-2), axis=-1) > _SERIES_NORM).nonzero()[0]
        # Columns (B h)^k x0, k < 32, by doubling: [B^m x0 ... B^(2m-1) x0] = B^m [x0 ... B^(m-1) x0].
        u = np.empty((n, N_STATE + 1, 2 * _SERIES_BLOCK))
        u[:, :N_STATE, 0] = z0 / scaling[:, :N_STATE]
        u[:, N_STATE, 0] = 1.0 / scaling[:, N_STATE]
        power, m = b, 1
        while m < _SERIES_BLOCK * 2:
            np.matmul(power, u[:, :, :m], out=u[:, :, m:2 * m])
            m *= 2
            if m < _SERIES_BLOCK * 2:
                power = power @ power
        self.u = np.swapaxes(u[:, :, :_SERIES_TERMS + 1], 1, 2)

    def rows(self, rows: np.ndarray) -> _Flow:
        sub = object.__new__(_Flow)
        sub.aug, sub.scaling, sub.z0, sub.h, sub.u = (self.aug[rows], self.scaling[rows], self.z0[rows], self.h,
                                                      self.u[rows])
        sub.exact = np.flatnonzero(np.isin(rows, self.exact)) if self.exact.size else self.exact
        return sub

    def at(self, t: np.ndarray, rows: np.ndarray | slice = slice(None)) -> np.ndarray:
        """States at times t (s) of the segments ``rows``."""
        weights = np.power((t / self.h)[:, None], _SERIES_POWERS) * _SERIES_INV_FACTORIAL
        z = _einsum("nk,nki->ni", weights, self.u[rows])[:, :N_STATE] * self.scaling[rows, :N_STATE]
        if self.exact.size:
            chosen = np.arange(self.u.shape[0])[rows]
            hit = np.flatnonzero(np.isin(chosen, self.exact))
            if hit.size:
                c = chosen[hit]
                e = expm(self.aug[c] * t[hit, None, None], self.scaling[c])
                z[hit] = _einsum("nij,nj->ni", e[:, :N_STATE, :N_STATE], self.z0[c]) + e[:, :N_STATE, N_STATE]
        return z


def _locate(flow: _Flow, a: np.ndarray, f: np.ndarray, cgz: np.ndarray, cg0: np.ndarray,
            z0: np.ndarray, z1: np.ndarray, g_start: np.ndarray, g_end: np.ndarray, span: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First zero of the event functions in (0, span]: (time, state there, function index).

    Each crossing function's zero is estimated from the cubic through its values and rates
    at both ends (states z0, z1); the earliest one is refined by Newton steps on the exact
    flow (derivative from the dynamics), kept inside the bracket by bisection. A function
    already below zero at the start fires at once.
    """
    n = z0.shape[0]
    rows = np.arange(n)
    rate0 = _einsum("nij,nj->ni", cgz, _einsum("nij,nj->ni", a, z0) + f) * span[:, None]
    rate1 = _einsum("nij,nj->ni", cgz, _einsum("nij,nj->ni", a, z1) + f) * span[:, None]
    cross = ((g_end < 0.0) & (g_start >= 0.0) & np.isfinite(g_start)).nonzero()
    guess = np.full(g_start.shape, np.inf)
    guess[cross] = span[cross[0]] * _hermite_root(g_start[cross], g_end[cross], rate0[cross], rate1[cross])
    guess[g_start < 0.0] = 0.0
    fired = guess.argmin(axis=1)
    t = _clip(guess[rows, fired], 0.0, span)
    immediate = g_start[rows, fired] < 0.0
    z = z0.copy()
    # The open searches' brackets and rows, compacted as searches converge.
    o = (~immediate).nonzero()[0]
    t_o, lo_o, hi_o = t[o], np.zeros(o.size), span[o]
    c_o, c0_o, a_o, f_o = cgz[o, fired[o]], cg0[o, fired[o]], a[o], f[o]
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(_MAX_NEWTON):
            if o.size == 0:
                break
            z_t = flow.at(t_o, o)
            z[o] = z_t
            g = _einsum("ni,ni->n", c_o, z_t) + c0_o
            slope = _einsum("ni,ni->n", c_o, _einsum("nij,nj->ni", a_o, z_t) + f_o)
            above = g > 0.0
            lo_o = np.where(above, t_o, lo_o)
            hi_o = np.where(above, hi_o, t_o)
            converged = (np.abs(g) <= _EVENT_TOL) | (hi_o - lo_o <= _TIME_TOL)
            step = t_o - g / slope
            inside = (step > lo_o) & (step < hi_o)
            t_next = np.where(converged, t_o, np.where(inside, step, 0.5 * (lo_o + hi_o)))
            t[o] = t_next
            if converged.any():
                keep = ~converged
                o, t_o, lo_o, hi_o = o[keep], t_next[keep], lo_o[keep], hi_o[keep]
                c_o, c0_o, a_o, f_o = c_o[keep], c0_o[keep], a_o[keep], f_o[keep]
            else:
                t_o = t_next
    # t and z are those of the last evaluation, where the function is zero to tolerance.
    t[immediate] = 0.0
    return t, z, fired


class _Plan:
    """The vehicles of one pass as columns, ordered by (table row, mode, slip directions).

    ``runs``: (first column, end column, signature) of each group that gets its own product
    (a group's end column is padded to a multiple of ``_COLUMN_BLOCK`` columns);
    ``stacked``: first column of the block of short groups that share one stacked product
    (``n`` when there is none). ``g1`` (13, n + _SPARE) is each column's hold response in the
    slot's output rows, slip signs folded in; the spare columns from n on stay zero.
    """

    __slots__ = (
        "any_locked",
        "buffers",
        "dirs",
        "g1",
        "identity",
        "ids",
        "keys",
        "locked",
        "modes",
        "n",
        "order",
        "runs",
        "stacked",
        "stacked_mats",
        "views",
    )

    def __init__(self, ids: np.ndarray, identity: bool) -> None:
        self.ids, self.n, self.identity = ids, ids.size, identity
        self.buffers: dict[str, np.ndarray] = {}
        self.views: dict[tuple, list] = {}
        self.stacked_mats: dict[str, np.ndarray] = {}

    def buffer(self, name: str, rows: int) -> np.ndarray:
        """A (rows, n + _SPARE) work array of this plan, zero when first made."""
        buf = self.buffers.get(name)
        if buf is None:
            buf = self.buffers[name] = np.zeros((rows, self.n + _SPARE))
        return buf


class StartError(ValueError):
    """``Driveline.reset`` was asked for a start the model cannot hold: the locked clutch must
    carry ``torque`` (N m) but holds at most ``capacity`` (N m, its static capacity at
    ``clutch_force_max``). ``position`` is the vehicle's place in the reset's ``index``."""

    def __init__(self, message: str, vehicle: int, position: int, clutch: int, torque: float,
                 capacity: float) -> None:
        super().__init__(message)
        self.vehicle, self.position, self.clutch = vehicle, position, clutch
        self.torque, self.capacity = torque, capacity


class Driveline:
    """N DDCT drivelines stepped together; see the module docstring for the method.

    Arguments:
        num_vehicles: batch size N.
        params: nominal parameters; ``reset`` may give each vehicle its own.
        control_dt: control interval (s) over which ``step`` holds its inputs.
        substeps: physics substeps per control interval (``control_dt / substeps`` <= 1 ms).
        actuators: optional actuator dynamics (off by default); ``set_clutch_actuators``
            gives vehicles their own clutch lag and rate limit.
        record: keep an event log (``events``: (time since the vehicle's reset, vehicle,
            kind), cumulative over resets) and the substep states of the last step
            (``last_substeps``), for tests and plots.
        reference: run every substep as one per-vehicle product with the loads folded into
            the matrix (the arithmetic the grouped products are tested against; slower where
            vehicles share parameters, faster where each has its own).
    """

    def __init__(self, num_vehicles: int, params: DDCTParams | None = None, control_dt: float = 0.01,
                 substeps: int = 10, actuators: ActuatorConfig | None = None, record: bool = False,
                 reference: bool = False) -> None:
        if int(num_vehicles) < 1:
            raise ValueError(f"num_vehicles must be >= 1, got {num_vehicles!r}")
        if not control_dt > 0 or int(substeps) < 1:
            raise ValueError("control_dt must be > 0 and substeps >= 1")
        if control_dt / substeps > 1e-3 + 1e-12:
            raise ValueError(f"physics substep {control_dt / substeps:g} s exceeds 1 ms: raise substeps")
        self.num_vehicles = n = int(num_vehicles)
        self.params = params if params is not None else DDCTParams()
        self.engine = EngineMap(self.params)
        self.control_dt = float(control_dt)
        self.substeps = int(substeps)
        self.h = self.control_dt / self.substeps
        self.reference = bool(reference)
        self.actuators = actuators if actuators is not None and actuators.active else None
        cfg = self.actuators
        self._engine_lag = cfg.engine_time_constant if cfg is not None else 0.0
        self._clutch_tau = np.full(n, cfg.clutch_time_constant if cfg is not None else 0.0)
        rate = None if cfg is None else cfg.clutch_rate_limit
        self._clutch_rate = np.full(n, np.inf if rate is None else rate)
        self._engine_factor = np.ones(n)  # true engine torque over the map's, per vehicle
        self.record = record
        self.events: list[tuple[float, int, str]] = []
        self.last_substeps: np.ndarray | None = None

        self._w = np.zeros((n, N_W))
        self._w[:, U_ONE] = 1.0
        self._y = np.zeros((n, 1, N_Y))
        self.lock = np.zeros(n, dtype=np.int8)
        self.slip_dir = np.ones((n, 2))
        self.friction_work = np.zeros((n, 2))
        self.time = np.zeros(n)
        self.steps = np.zeros(n, dtype=np.int64)  # control steps since reset; time = steps * control_dt
        self.force = np.zeros((n, 2))
        self.force_command = np.zeros((n, 2))
        self.throttle = np.zeros(n)
        self.engine_torque_state = np.zeros(n)  # lagged engine torque (only with an engine lag)
        self.odd_gear = np.ones(n, dtype=np.int8)
        self.even_gear = np.full(n, 2, dtype=np.int8)
        self.ratios = np.ones((n, 2))
        self.params_list: list[DDCTParams] = [self.params] * n
        self._kinetic_per_newton = np.zeros((n, 2))
        self._static_per_newton = np.zeros((n, 2))
        # ... at the parameters' own coefficients; scale_friction moves the ones above
        self._nominal_kinetic_per_newton = np.zeros((n, 2))
        self._nominal_static_per_newton = np.zeros((n, 2))
        self._force_max = np.zeros((n, 1))
        self._road_rolling = np.zeros(n)
        self._road_grade = np.zeros(n)
        self._drag = np.zeros(n)
        self._offset = np.zeros((n, 2))
        self._slope = np.zeros((n, 2))
        self._kinetic = np.zeros((n, 2))
        self._signals = np.zeros((n, 1, len(SIGNALS)))
        self._valid = np.zeros(n, dtype=bool)
        self._all = np.arange(n)
        # Matrix table, one row per distinct (parameters, gear pair): continuous matrices,
        # event and signal rows, the grouped step matrix (13 x 15: event functions, rise of
        # omega_e, z) and hold response (13) of each mode, the event path's scaling.
        self._key = np.zeros(n, dtype=np.int64)  # each vehicle's table row
        self._keys: dict[tuple, int] = {}
        self._tab: dict[str, np.ndarray] = {}
        self._sig_mats: dict[int, tuple[np.ndarray, np.ndarray | None, np.ndarray]] = {}
        self._plan: _Plan | None = None  # all vehicles, grouped; None when a mode or key changed
        self._slots_flat = np.zeros((self.substeps + 1) * _SLOT * (n + _SPARE))
        self._per_vehicle = False  # per-vehicle step matrices allocated (reference or actuated)
        # Which vehicles run their own products: every one (reference), none, or those whose car
        # differs from the nominal one in a step-matrix parameter (``use_per_vehicle_products``).
        self._by_car = False
        self._non_nominal = np.zeros(n, dtype=bool)
        self._own = np.full(n, self.reference)
        self._own_ids = self._grouped_ids = self._all
        self._any_own = self._all_own = self.reference
        nominal = self.params
        self._nominal_key = np.array(_matrix_key(nominal, 1, 2))
        self._nominal_ratio = np.array([0.0, *(nominal.ratio(g) for g in range(1, 7))])
        self._has_lag = np.zeros((n, 1), dtype=bool)
        self._lag_gain = np.ones((n, 1))
        self._rate_step = np.zeros((n, 1))
        self._clutch_dynamics()

    # ------------------------------------------------------------ matrix table
    def _table_add(self, keys: list[tuple], in_use: np.ndarray, also_keep: np.ndarray | None = None) -> None:
        """Compute the table rows of ``keys`` (one batch); drop rows that no vehicle in ``in_use``
        holds and ``also_keep`` does not name when the table would outgrow twice the batch."""
        count = len(self._keys)
        if count + len(keys) > max(1024, 2 * self.num_vehicles):
            keep = np.unique(np.concatenate((self._key[in_use], also_keep if also_keep is not None else [])
                                            ).astype(np.int64))
            remap = np.zeros(max(count, 1), dtype=np.int64)
            remap[keep] = np.arange(keep.size)
            self._key[in_use] = remap[self._key[in_use]]
            kept = set(keep.tolist())
            self._keys = {t: int(remap[i]) for t, i in self._keys.items() if i in kept}
            self._tab = {name: arr[keep] for name, arr in self._tab.items()}
            self._sig_mats.clear()
            self._plan = None
            count = keep.size
        a, b, cg, s = _continuous(np.array(keys))
        m, g1 = _discretize(a, b, cg, self.h)
        # Balancing of the event path's augmented matrices, for typical torque inputs.
        typical = np.zeros(N_INPUT)
        typical[[U_TCL1 - N_STATE, U_TCL2 - N_STATE, B_TE, B_TROAD]] = 100.0
        aug = np.zeros((*a.shape[:2], N_STATE + 1, N_STATE + 1))
        aug[..., :N_STATE, :N_STATE], aug[..., :N_STATE, N_STATE] = a, b @ typical
        scaling = balance(aug * self.h)
        step = np.zeros((*a.shape[:2], _S_OUT.stop, N_W))
        step[..., _S_EV, :] = np.swapaxes(m[..., G_SLIP1:], -1, -2)
        step[..., _S_RISE, :] = m[..., W_E]
        step[..., _S_RISE, W_E] -= 1.0
        step[..., _S_Z, :] = np.swapaxes(m[..., :N_STATE], -1, -2)
        hold = np.zeros((*a.shape[:2], _S_OUT.stop))
        hold[..., _S_EV] = g1[..., 0, G_SLIP1:]
        hold[..., _S_Z] = g1[..., 0, :N_STATE]
        rows = dict(a=a, b=b, cg=cg, s=s, step=step, hold=hold, scaling=scaling)
        for name, arr in rows.items():
            old = self._tab.get(name)
            if old is None:
                old = np.zeros((0, *arr.shape[1:]))
            if old.shape[0] < count + len(keys):
                grown = np.zeros((max(2 * old.shape[0], count + len(keys), 8), *arr.shape[1:]))
                grown[:count] = old[:count]
                old = grown
            old[count:count + len(keys)] = arr
            self._tab[name] = old
        for i, t in enumerate(keys):
            self._keys[t] = count + i

    def _signature_mats(self, sig: int) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """Step matrix (slip signs folded in), capacity rows (None while no clutch is locked) and
        signal rows of group signature ``sig`` = (table row * 3 + mode) * 4 + sign code."""
        mats = self._sig_mats.get(sig)
        if mats is None:
            key, mode, code = sig // 12, (sig // 4) % 3, sig % 4
            step = self._tab["step"][key, mode].copy()
            if code & 2:
                step[0] *= -1.0
            if code & 1:
                step[1] *= -1.0
            check = self._tab["cg"][key, mode, 2:4].copy() if mode else None
            mats = self._sig_mats[sig] = (step, check, self._tab["s"][key, mode].copy())
        return mats

    def _build_plan(self, ids: np.ndarray | None) -> _Plan:
        """Order vehicles ``ids`` (None: all) into groups for the grouped products."""
        vid = self._all if ids is None else ids
        n = vid.size
        keys, modes = self._key[vid], self.lock[vid].astype(np.int64)
        dirs = self._event_dirs(vid)
        sig = (keys * 3 + modes) * 4 + (dirs[:, 0] < 0.0) * 2 + (dirs[:, 1] < 0.0)
        if n == 1:
            order, starts, lengths = np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64), np.ones(1, np.int64)
        else:
            # small signatures sort by radix
            order = np.argsort(sig.astype(np.int16) if len(self._keys) < 2730 else sig, kind="stable")
            s = sig[order]
            bounds = np.concatenate(([True], s[1:] != s[:-1], [True])).nonzero()[0]
            starts = bounds[:-1]
            lengths = bounds[1:] - starts
        short = lengths < _MIN_RUN
        stacked = n
        if np.count_nonzero(short) > _MAX_SHORT_RUNS:
            grouped = np.repeat(~short, lengths)
            order = np.concatenate((order[grouped], order[~grouped]))
            lengths = lengths[~short]
            starts = np.cumsum(lengths) - lengths
            stacked = int(lengths.sum())
        plan = _Plan(vid[order], ids is None and bool((order == self._all).all()))
        plan.order = order
        sig_sorted = sig[order]
        plan.runs = []
        for lo, length in zip(starts.tolist(), lengths.tolist(), strict=True):
            sig_run = int(sig_sorted[lo])
            while length > _MAX_COLUMNS:
                plan.runs.append((lo, lo + _MAX_COLUMNS, sig_run))
                lo, length = lo + _MAX_COLUMNS, length - _MAX_COLUMNS
            # Padded with the next columns (overwritten by their own products after this one)
            # or spare zero columns.
            plan.runs.append((lo, lo + -(-length // _COLUMN_BLOCK) * _COLUMN_BLOCK, sig_run))
        plan.stacked = stacked
        plan.keys, plan.modes, plan.dirs = keys[order], modes[order], dirs[order]
        plan.locked = [(lo, hi, sig) for lo, hi, sig in plan.runs if (sig // 4) % 3]
        plan.any_locked = bool(plan.locked) or bool((plan.modes[stacked:] != 0).any())
        hold = self._tab["hold"][plan.keys, plan.modes]
        hold[:, :2] *= plan.dirs
        plan.g1 = np.zeros((_S_OUT.stop, n + _SPARE))
        plan.g1[:, :n] = hold.T
        return plan

    def _stacked(self, plan: _Plan, name: str) -> np.ndarray:
        """The stacked block's own matrices: ``step`` (slip signs folded in), ``check`` or
        ``signals``, one (rows, 15) matrix per vehicle."""
        mats = plan.stacked_mats.get(name)
        if mats is None:
            keys, modes = plan.keys[plan.stacked:], plan.modes[plan.stacked:]
            if name == "step":
                mats = self._tab["step"][keys, modes]
                mats[:, :2] *= plan.dirs[plan.stacked:, :, None]
            elif name == "check":
                mats = self._tab["cg"][keys, modes, 2:4]
            else:
                mats = self._tab["s"][keys, modes]
            plan.stacked_mats[name] = mats
        return mats

    def _products(self, plan: _Plan, name: str, x: np.ndarray, out: np.ndarray, runs: list | None = None) -> None:
        """out[:, :n] = each column's matrix ``name`` (step, check or signals) times x[:, column],
        for the groups ``runs`` (default: all) and the stacked block."""
        which = ("step", "check", "signals").index(name)
        for lo, hi, sig in plan.runs if runs is None else runs:
            mat = self._signature_mats(sig)[which]
            if mat is not None:
                np.matmul(mat, x[:, lo:hi], out=out[:, lo:hi])
        if plan.stacked < plan.n:
            lo = plan.stacked
            mats = self._stacked(plan, name)
            padded = np.zeros((plan.n - lo, N_W, _COLUMN_BLOCK))
            padded[:, :, 0] = x[:, lo:plan.n].T
            out[:, lo:plan.n] = np.matmul(mats, padded)[:, :, 0].T

    # ------------------------------------------------------------------ reset
    def reset(self, odd_gear: int | np.ndarray, even_gear: int | np.ndarray, locked_clutch: int | np.ndarray,
              speed: float | np.ndarray, throttle: float | np.ndarray,
              params: DDCTParams | Sequence[DDCTParams] | None = None,
              index: np.ndarray | Sequence[int] | None = None,
              friction_scale: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """Put vehicles ``index`` (all by default) into the quasi-steady start of a shift.

        The clutch ``locked_clutch`` (1 or 2) carries gear ``odd_gear`` or ``even_gear``
        locked, the other clutch is open, the throttle is held, all shafts turn at the
        kinematic speeds for vehicle ``speed`` (m/s) and accelerate together; the twists
        carry exactly the torques that acceleration needs. Road grade and every other
        parameter come from ``params`` (one for all, or one per vehicle). Returns the
        initial commands: ``force`` (n, 2) with the clamp of 1.3 x the locked clutch's
        torque at mu_kinetic (3 % to 100 % of clutch_force_max) and ``throttle`` (n,).

        A start the locked clutch cannot hold (its static capacity at ``clutch_force_max``
        below the torque it carries) raises ``StartError`` (a ``ValueError``); the vehicles
        of ``index`` then need a new reset before ``step``. ``friction_scale`` (kinetic,
        static), each (n, 2), scales the coefficients from the start on (``scale_friction``).
        """
        idx = self._index(index)
        n = idx.size
        if n == 0:
            return {"force": np.zeros((0, 2)), "throttle": np.zeros(0)}
        plist = self._param_list(params, n)
        odd = self._gears(odd_gear, n, "odd_gear", 1)
        even = self._gears(even_gear, n, "even_gear", 0)
        locked = np.broadcast_to(np.asarray(locked_clutch), (n,)).astype(int)
        if not ((locked == 1) | (locked == 2)).all():
            raise ValueError(f"locked_clutch must be 1 or 2, got {locked_clutch!r}")
        speed = self._finite(speed, n, "speed")
        pedal = self._finite(throttle, n, "throttle")
        if (speed <= 0).any():
            raise ValueError(f"speed must be > 0 m/s, got {speed}")
        if ((pedal < 0) | (pedal > 1)).any():
            raise ValueError(f"throttle must be in [0, 1], got {pedal}")

        self._valid[idx] = False
        k = self._matrix_keys(plist, odd, even)
        self._load_params(idx, plist, odd, even, k)
        if self._by_car and not self._actuated and (self._own[idx] != self._non_nominal[idx]).any():
            self._choose_products()
        if friction_scale is not None:
            self.scale_friction(idx, *friction_scale)
        r = self.ratios[idx]
        r_k = np.where(locked == 1, r[:, 0], r[:, 1])
        (_, radius, _, _, _, i_e, i_in, stiffness_input, _, _, _, _, _, _, stiffness_output, _, _) = k.T
        omega_w = speed / radius
        omega_e = r_k * omega_w
        # Rigid driveline: (I_e + I_in) r_k^2 + J_o + J_w reflected to the wheel.
        j_o, j_w = _reflected_inertias(k)
        engine_torque = self.engine.torque(omega_e, pedal) * self._engine_factor[idx]
        road = self._road_torque(idx, omega_w)
        alpha_w = (r_k * engine_torque - road) / ((i_e + i_in) * r_k**2 + j_o + j_w)
        t_in = engine_torque - i_e * r_k * alpha_w
        t_clutch = t_in - i_in * r_k * alpha_w
        t_out = r_k * t_clutch - j_o * alpha_w

        z = np.zeros((n, N_STATE))
        z[:, W_E] = z[:, W_IN] = omega_e
        z[:, W_OUT] = z[:, W_W] = omega_w
        z[:, TH_IN] = t_in / stiffness_input
        z[:, TH_OUT] = t_out / stiffness_output
        other_slip = np.where(locked == 1, z[:, W_IN] - r[:, 1] * omega_w, z[:, W_IN] - r[:, 0] * omega_w)
        dirs = np.ones((n, 2))
        dirs[np.arange(n), 2 - locked] = np.where(other_slip < 0, -1.0, 1.0)
        force_max = self._force_max[idx, 0]
        per_newton = self._kinetic_per_newton[idx, locked - 1] if n else np.zeros(0)
        clamp = np.clip(1.3 * np.abs(t_clutch) / per_newton, 0.03 * force_max, force_max)
        capacity = clamp * self._static_per_newton[idx, locked - 1]
        short = np.flatnonzero(np.abs(t_clutch) > capacity)
        if short.size:
            k = int(short[0])
            raise StartError(f"vehicle {idx[k]}: the locked clutch CL{locked[k]} must carry {abs(t_clutch[k]):.1f} N m "
                             f"at the start, but its static capacity at clutch_force_max ({force_max[k]:g} N) is "
                             f"{capacity[k]:.1f} N m", int(idx[k]), k, int(locked[k]), float(abs(t_clutch[k])),
                             float(capacity[k]))
        force = np.zeros((n, 2))
        force[np.arange(n), locked - 1] = clamp
        self._begin(idx, z, locked, dirs, force, pedal, engine_torque)
        return {"force": force, "throttle": pedal.copy()}

    def reset_standstill(self, odd_gear: int | np.ndarray, even_gear: int | np.ndarray, engine_rpm: float | np.ndarray,
                         params: DDCTParams | Sequence[DDCTParams] | None = None,
                         index: np.ndarray | Sequence[int] | None = None,
                         friction_scale: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """Put vehicles ``index`` (all by default) at rest with the engine idling: both clutches
        open, gears ``odd_gear`` and ``even_gear`` preselected, the wheels and the gearbox still,
        the engine and input shaft at ``engine_rpm`` with the throttle that holds it there (the
        engine map's zero torque), both shafts untwisted (a brake held the car until now). On a
        grade the car starts to roll back as soon as it runs; nothing holds it but a clutch.
        Returns the initial commands: zero forces and that idle ``throttle`` (n,)."""
        idx = self._index(index)
        n = idx.size
        plist = self._param_list(params, n)
        odd = self._gears(odd_gear, n, "odd_gear", 1)
        even = self._gears(even_gear, n, "even_gear", 0)
        omega_e = self._finite(engine_rpm, n, "engine_rpm") * RPM_TO_RAD_S
        if (omega_e <= self.engine.stall_speed).any():
            raise ValueError(f"engine_rpm must be above the stall speed, got {engine_rpm!r}")
        self._valid[idx] = False
        self._load_params(idx, plist, odd, even, self._matrix_keys(plist, odd, even))
        if friction_scale is not None:
            self.scale_friction(idx, *friction_scale)
        throttle = self.engine.throttle_for_torque(omega_e, np.zeros(n))
        z = np.zeros((n, N_STATE))
        z[:, W_E] = z[:, W_IN] = omega_e
        force = np.zeros((n, 2))
        self._begin(idx, z, np.zeros(n, dtype=int), np.ones((n, 2)), force, throttle,
                    self.engine.torque(omega_e, throttle) * self._engine_factor[idx])
        return {"force": force, "throttle": throttle}

    def _index(self, index: np.ndarray | Sequence[int] | None) -> np.ndarray:
        idx = np.arange(self.num_vehicles) if index is None else np.asarray(index, dtype=int).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= self.num_vehicles or np.unique(idx).size != idx.size):
            raise ValueError(f"index must hold distinct vehicle numbers in 0..{self.num_vehicles - 1}")
        return idx

    def _begin(self, idx: np.ndarray, z: np.ndarray, locked: np.ndarray, dirs: np.ndarray, force: np.ndarray,
               throttle: np.ndarray, engine_torque: np.ndarray) -> None:
        """Start vehicles ``idx`` (their parameters loaded) at state ``z``, lock ``locked``, slip
        directions ``dirs``, forces and throttle, the clock and the friction work at zero."""
        self._w[idx, :N_STATE] = z
        self.lock[idx] = locked
        self.slip_dir[idx] = dirs
        self.friction_work[idx] = 0.0
        self.time[idx] = 0.0
        self.steps[idx] = 0
        self.force[idx] = self.force_command[idx] = force
        self.throttle[idx] = throttle
        self.engine_torque_state[idx] = engine_torque
        self._linearize_loads(idx)
        self._set_inputs(idx)
        self._load_mode(idx)
        self._valid[idx] = True
        self._update_signals(idx)

    def _param_list(self, params: DDCTParams | Sequence[DDCTParams] | None, n: int) -> list[DDCTParams]:
        if params is None:
            plist = [self.params] * n
        elif isinstance(params, DDCTParams):
            plist = [params] * n
        else:
            plist = list(params)
            if len(plist) != n or not all(isinstance(p, DDCTParams) for p in plist):
                raise ValueError(f"params must be one DDCTParams or a sequence of {n} DDCTParams")
        for p in plist:
            if p is not self.params and not self.engine.is_map_of(p):
                raise ValueError("every vehicle of one Driveline must use the same engine map")
        return plist

    @staticmethod
    def _gears(gear: int | np.ndarray, n: int, name: str, parity: int) -> np.ndarray:
        gears = np.broadcast_to(np.asarray(gear), (n,))
        if gears.dtype.kind in "iu" and n and gears.min() >= 1 and gears.max() <= 6:
            out = gears.astype(int)
        else:
            out = np.array([check_gear(g) for g in gears.tolist()], dtype=int)
        if (out % 2 != parity).any():
            raise ValueError(f"{name} must be {'odd' if parity else 'even'}, got {gear!r}")
        return out

    @staticmethod
    def _finite(value: float | np.ndarray, n: int, name: str) -> np.ndarray:
        arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
        if not np.isfinite(arr).all():
            raise ValueError(f"{name} must be finite, got {value!r}")
        return arr

    @staticmethod
    def _matrix_keys(plist: list[DDCTParams], odd: np.ndarray, even: np.ndarray) -> np.ndarray:
        return np.array([_matrix_key(p, o, e) for p, o, e in zip(plist, odd.tolist(), even.tolist(), strict=False)])

    def _load_params(self, idx: np.ndarray, plist: list[DDCTParams], odd: np.ndarray, even: np.ndarray,
                     keys: np.ndarray) -> None:
        """Per-vehicle parameters of vehicles ``idx``; ``keys`` are their ``_matrix_keys``."""
        for i, p in zip(idx.tolist(), plist, strict=False):
            self.params_list[i] = p
        self.odd_gear[idx], self.even_gear[idx] = odd, even
        self.ratios[idx] = keys[:, 2:4]
        scal = np.array([(p.n_surfaces * p.mu_kinetic, p.n_surfaces * p.mu_static, p.friction_radius_cl1,
                          p.friction_radius_cl2, p.clutch_force_max, p.wheel_radius, p.vehicle_mass, p.gravity,
                          p.rolling_resistance, p.road_grade, p.air_density * p.drag_coefficient * p.frontal_area)
                         for p in plist])
        n_mu_k, n_mu_s, rf1, rf2, fmax, radius, mass, grav, roll, grade, rho_cda = scal.T
        self._engine_factor[idx] = [p.engine_torque_factor for p in plist]
        self._nominal_kinetic_per_newton[idx] = np.stack((n_mu_k * rf1, n_mu_k * rf2), axis=1)
        self._nominal_static_per_newton[idx] = np.stack((n_mu_s * rf1, n_mu_s * rf2), axis=1)
        self._kinetic_per_newton[idx] = self._nominal_kinetic_per_newton[idx]
        self._static_per_newton[idx] = self._nominal_static_per_newton[idx]
        self._force_max[idx, 0] = fmax
        self._road_rolling[idx] = radius * roll * mass * grav * np.cos(grade)
        self._road_grade[idx] = radius * mass * grav * np.sin(grade)
        self._drag[idx] = 0.5 * rho_cda * radius**3
        # Step matrices: one table row per distinct (parameters, gear pair), new rows in one batch.
        tkeys = [tuple(row) for row in keys.tolist()]
        missing = sorted({t for t in tkeys if t not in self._keys})
        if missing:
            others = np.ones(self.num_vehicles, dtype=bool)
            others[idx] = False
            # The batch's rows that are already in the table stay through a compaction too.
            present = np.array([self._keys[t] for t in tkeys if t in self._keys], dtype=np.int64)
            self._table_add(missing, np.flatnonzero(others & self._valid), present)
        self._key[idx] = [self._keys[t] for t in tkeys]
        other = keys != self._nominal_key
        other[:, 2], other[:, 3] = keys[:, 2] != self._nominal_ratio[odd], keys[:, 3] != self._nominal_ratio[even]
        self._non_nominal[idx] = other.any(axis=1)

    def _road_torque(self, idx: np.ndarray, omega_w: np.ndarray) -> np.ndarray:
        return (self._road_rolling[idx] * rolling_direction(omega_w) + self._road_grade[idx]
                + self._drag[idx] * omega_w * np.abs(omega_w))

    def use_per_vehicle_products(self, on: bool | str) -> None:
        """Run every vehicle's substeps as its own product (True: the reference arithmetic), as
        grouped products (False), or, with ``"non-nominal"``, each vehicle whose car differs from
        the nominal one in a step-matrix parameter (mass, inertias, stiffnesses, ratios) as its
        own product and the others grouped. Grouping gains only where vehicles share a matrix:
        a drawn car is a group of one, where the per-vehicle product is the faster path. Both
        are exact and agree to rounding. The choice for a vehicle follows from its own car
        alone, and each path computes a vehicle the same in any batch, so a vehicle's result
        never depends on the other vehicles."""
        if not (isinstance(on, (bool, np.bool_)) or on == "non-nominal"):
            raise ValueError(f"per-vehicle products must be True, False or 'non-nominal', got {on!r}")
        self.reference = on is True or on is np.True_
        self._by_car = on == "non-nominal"
        self._choose_products()

    @property
    def per_vehicle_products(self) -> np.ndarray:
        """(N,) bool: which vehicles run their own products (a copy)."""
        return self._own.copy()

    def _choose_products(self) -> None:
        """Which vehicles run their own products, from the mode and the cars (at each reset)."""
        own = self._own
        if self.reference or self._actuated:
            own[:] = True
        elif self._by_car:
            np.copyto(own, self._non_nominal)
        else:
            own[:] = False
        self._any_own, self._all_own = bool(own.any()), bool(own.all())
        self._own_ids, self._grouped_ids = np.flatnonzero(own), np.flatnonzero(~own)
        self._plan = None
        if self._any_own:
            self._use_per_vehicle()

    def _use_per_vehicle(self) -> None:
        """Allocate (and fill for the vehicles already reset) the per-vehicle step matrices of
        the reference and actuated substeps."""
        if self._per_vehicle:
            return
        n = self.num_vehicles
        self._per_vehicle = True
        self._m_eff = np.zeros((n, N_V, N_Y))
        # Step matrix of a vehicle waiting for its event resolution: state unchanged, events off.
        self._hold_matrix = np.zeros((N_V, N_Y))
        self._hold_matrix[:N_STATE, :N_STATE] = np.eye(N_STATE)
        self._hold_matrix[U_ONE, G_SLIP1:] = _INACTIVE
        # rows omega_e, omega_w and one of the step matrix before folding
        self._m_engine_row, self._m_wheel_row, self._m_one_row = (np.zeros((n, N_Y)) for _ in range(3))
        self._fold_tmp = np.zeros((n, N_Y))
        self._m_te = np.zeros((n, N_Y))
        self._m_troad = np.zeros((n, N_Y))
        self._g1_cur = np.zeros((n, N_Y))
        self._g1_slope = np.zeros((n, N_Y))
        self._check_cur = np.zeros((n, N_W, 2))
        self._s_cur = np.zeros((n, N_W, len(SIGNALS)))
        ready = np.flatnonzero(self._valid)
        if ready.size:
            self._load_mode(ready)

    def _load_mode(self, idx: np.ndarray) -> None:
        """The current mode of vehicles ``idx`` changed: regroup, and copy their per-vehicle
        matrices (slip directions folded in) where those are in use."""
        self._plan = None
        if not self._per_vehicle:
            return
        keys, mode = self._key[idx], self.lock[idx]
        dirs = self._event_dirs(idx)
        step = self._tab["step"][keys, mode]
        m = np.zeros((idx.size, N_W, N_Y))
        m[:, :, :N_STATE] = np.swapaxes(step[:, _S_Z], -1, -2)
        m[:, :, G_SLIP1:] = np.swapaxes(step[:, _S_EV], -1, -2)
        m[:, :, G_SLIP1:G_SLIP2 + 1] *= dirs[:, None, :]
        self._m_eff[idx] = m[:, :N_V]
        self._m_engine_row[idx], self._m_wheel_row[idx], self._m_one_row[idx] = m[:, W_E], m[:, W_W], m[:, U_ONE]
        self._m_te[idx] = m[:, U_TE]
        self._m_troad[idx] = m[:, U_TROAD]
        hold = self._tab["hold"][keys, mode]
        g1 = np.concatenate((hold[:, _S_Z], hold[:, _S_EV]), axis=1)
        g1[:, G_SLIP1:G_SLIP2 + 1] *= dirs
        self._g1_cur[idx] = g1
        self._check_cur[idx] = np.swapaxes(self._tab["cg"][keys, mode, 2:4], -1, -2)
        self._s_cur[idx] = np.swapaxes(self._tab["s"][keys, mode], -1, -2)
        self._fold(idx)

    def _fold(self, idx: np.ndarray | slice) -> None:
        """Fold T_e = a + b omega_e and T_road = alpha + beta omega_w into the step matrix."""
        if not isinstance(idx, slice):
            offset, slope, m_te, m_troad = self._offset[idx], self._slope[idx], self._m_te[idx], self._m_troad[idx]
            self._m_eff[idx, W_E] = self._m_engine_row[idx] + slope[:, 0:1] * m_te
            self._m_eff[idx, W_W] = self._m_wheel_row[idx] + slope[:, 1:2] * m_troad
            self._m_eff[idx, U_ONE] = self._m_one_row[idx] + offset[:, 0:1] * m_te + offset[:, 1:2] * m_troad
            self._g1_slope[idx] = slope[:, 0:1] * self._g1_cur[idx]
            return
        # Whole batch: the same arithmetic without temporaries (this runs every step).
        tmp, m = self._fold_tmp, self._m_eff
        engine_slope, wheel_slope = self._slope[:, 0:1], self._slope[:, 1:2]
        np.multiply(engine_slope, self._m_te, out=tmp)
        np.add(self._m_engine_row, tmp, out=m[:, W_E])
        np.multiply(engine_slope, self._g1_cur, out=self._g1_slope)
        np.multiply(wheel_slope, self._m_troad, out=tmp)
        np.add(self._m_wheel_row, tmp, out=m[:, W_W])
        np.multiply(self._offset[:, 0:1], self._m_te, out=tmp)
        np.add(self._m_one_row, tmp, out=m[:, U_ONE])
        np.multiply(self._offset[:, 1:2], self._m_troad, out=tmp)
        np.add(m[:, U_ONE], tmp, out=m[:, U_ONE])

    def _event_dirs(self, idx: np.ndarray) -> np.ndarray:
        """Slip directions that sign the slip event functions; +1 for a locked clutch,
        whose slip function is inactive."""
        dirs = self.slip_dir[idx]  # a copy (fancy index)
        lock = self.lock[idx]
        locked = lock.nonzero()[0]
        dirs[locked, lock[locked] - 1] = 1.0
        return dirs

    def scale_friction(self, index: np.ndarray | slice, kinetic: np.ndarray, static: np.ndarray) -> None:
        """Each clutch's kinetic and static coefficients of vehicles ``index`` are their
        parameters' times ``kinetic`` and ``static`` (len(index), 2) from the next step on
        (``ddct_gym.friction``: fade with temperature, a slip-speed table). A reset returns
        the coefficients to the parameters' own."""
        self._kinetic_per_newton[index] = self._nominal_kinetic_per_newton[index] * kinetic
        self._static_per_newton[index] = self._nominal_static_per_newton[index] * static

    def _set_inputs(self, idx: np.ndarray | slice) -> None:
        """Clutch torque and capacity inputs of w from the applied forces."""
        force = self.force[idx]
        self._kinetic[idx] = force * self._kinetic_per_newton[idx]
        self._w[idx, U_TCL1:U_TCL2 + 1] = self._kinetic[idx] * self.slip_dir[idx]
        self._w[idx, U_CAP1:U_CAP2 + 1] = force * self._static_per_newton[idx]

    # ------------------------------------------------------------------- step
    def step(self, force: np.ndarray, throttle: np.ndarray) -> None:
        """Advance every vehicle by one control interval.

        ``force`` (N, 2): normal forces (N) of CL1 and CL2; ``throttle`` (N,): 0..1. Both are
        held over the interval (after the optional actuator dynamics) and saturated at
        their physical ranges (0..clutch_force_max, 0..1); NaN or inf raise ``ValueError``.
        """
        if not self._valid.all():
            raise RuntimeError("reset every vehicle before step()")
        force = np.asarray(force, dtype=float)
        throttle = np.asarray(throttle, dtype=float)
        n = self.num_vehicles
        if force.shape != (n, 2) or throttle.shape != (n,):
            raise ValueError(f"force must have shape ({n}, 2) and throttle ({n},); got {force.shape}, {throttle.shape}")
        if not (np.isfinite(force).all() and np.isfinite(throttle).all()):
            raise ValueError("force and throttle must be finite (got NaN or inf)")
        np.minimum(np.maximum(force, 0.0), self._force_max, out=self.force_command)
        np.minimum(np.maximum(throttle, 0.0), 1.0, out=self.throttle)
        self._advance()

    def set_clutch_actuators(self, index: np.ndarray | Sequence[int], time_constant: float | np.ndarray,
                             rate_limit: float | np.ndarray | None) -> None:
        """Clutch actuator dynamics of vehicles ``index`` from their next step on, as the clutch
        part of ``ActuatorConfig`` but per vehicle: first-order lag ``time_constant`` (s, 0:
        none) and rate limit ``rate_limit`` (N/s, None or inf: none). While any vehicle has
        actuator dynamics, every vehicle runs the actuated substeps (events resolved in the
        substep they occur in); a vehicle without dynamics there follows its commands at once."""
        idx = np.asarray(index, dtype=int).reshape(-1)
        tau = np.broadcast_to(np.asarray(time_constant, dtype=float), idx.shape)
        rate = np.broadcast_to(np.asarray(np.inf if rate_limit is None else rate_limit, dtype=float), idx.shape)
        if not (np.isfinite(tau).all() and (tau >= 0).all()):
            raise ValueError(f"clutch time_constant must be finite and >= 0 s, got {time_constant!r}")
        if np.isnan(rate).any() or (rate <= 0).any():
            raise ValueError(f"clutch rate_limit must be > 0 N/s (or None / inf), got {rate_limit!r}")
        self._clutch_tau[idx], self._clutch_rate[idx] = tau, rate
        self._clutch_dynamics(idx)

    def _clutch_dynamics(self, idx: np.ndarray | slice = slice(None)) -> None:
        """Gains of the clutch lag and rate limit of vehicles ``idx`` (the others keep theirs),
        and whether any dynamics run."""
        tau = self._clutch_tau[idx]
        has_lag = self._has_lag[idx] = (tau > 0)[:, None]
        with np.errstate(divide="ignore"):
            self._lag_gain[idx] = np.where(has_lag, -np.expm1(-self.h / tau[:, None]), 1.0)
        self._any_lag, self._all_lag = bool(self._has_lag.any()), bool(self._has_lag.all())
        self._rate_step[idx] = (self._clutch_rate[idx] * self.h)[:, None]
        self._any_rate = bool(np.isfinite(self._clutch_rate).any())
        self._actuated = self._engine_lag > 0 or self._any_lag or self._any_rate
        self._choose_products()

    def step_in_range(self, force: np.ndarray, throttle: np.ndarray) -> None:
        """``step`` for callers that guarantee finite inputs of the right shapes, forces in
        [0, clutch_force_max] and throttle in [0, 1] (the environment): no checks."""
        self.force_command[:] = force
        self.throttle[:] = throttle
        self._advance()

    def _advance(self) -> None:
        n = self.num_vehicles
        w = self._w
        if not self._actuated:
            self.force[:] = self.force_command
            self._set_inputs(slice(None))
        self._linearize_loads(slice(None))
        w[:, Q1:Q2 + 1] = 0.0
        log = np.empty((n, self.substeps + 1, len(_LOG_COLUMNS))) if self.record else None
        if log is not None:
            log[:, 0] = w[:, _LOG_COLUMNS]
        if self._actuated:
            self._fold(slice(None))
            self._substeps_actuated(log)
        elif self._all_own:
            self._fold(slice(None))
            self._unlock_at_step_start()
            self._substeps_deferred(log)
        elif self._any_own:
            own = self._own_ids
            self._fold(own)
            self._unlock_at_step_start(ids=own)
            self._substeps_deferred(log, own)
            self._substeps_grouped(log)
        else:
            self._substeps_grouped(log)
        # |T s| integrated: the slip keeps its sign within a segment, so |T| |q| is exact;
        # the absolute value only keeps rounding (a locked clutch's q ~ 1e-16) from subtracting.
        self.friction_work += np.abs(w[:, U_TCL1:U_TCL2 + 1] * w[:, Q1:Q2 + 1])
        self.steps += 1
        np.multiply(self.steps, self.control_dt, out=self.time)
        self.last_substeps = log
        if self._all_own:
            self._update_signals(slice(None))
        elif self._any_own:
            self._update_signals(self._own_ids)

    # ------------------------------------------------------- grouped substeps
    def _slots(self, substeps: int, n: int) -> np.ndarray:
        """Work array (substeps + 1, rows, n + _SPARE): slot j holds the inputs of substep j (rows
        5-19: z, clutch inputs, loads) and the outputs of substep j - 1 (rows 0-12: event
        functions, rise of omega_e, z)."""
        width = n + _SPARE
        return self._slots_flat[:(substeps + 1) * _SLOT * width].reshape(substeps + 1, _SLOT, width)

    def _views(self, plan: _Plan, substeps: int) -> list:
        """Per slot: the products of the substep that ends there (matrix, inputs, outputs), its
        stacked block's inputs and outputs, its rise and output rows, omega_e and omega_w, loads."""
        views = plan.views.get(substeps)
        if views is None:
            slots, n, st = self._slots(substeps, plan.n), plan.n, plan.stacked
            views = []
            for j in range(substeps + 1):
                s, prev = slots[j], slots[j - 1]
                products = [] if j == 0 else [(self._signature_mats(sig)[0], prev[_S_IN, lo:hi], s[_S_OUT, lo:hi])
                                              for lo, hi, sig in plan.runs]
                views.append((products, prev[_S_IN, st:n], s[_S_OUT, st:n], s[_S_RISE], s[_S_OUT], s[_S_OMEGA],
                              s[_S_LOAD]))
            if len(plan.views) > 2:
                plan.views.clear()
            plan.views[substeps] = views
        return views

    def _substeps_grouped(self, log: np.ndarray | None) -> None:
        """The substeps of one control step as grouped products, events resolved in batches
        across substeps (see the module docstring)."""
        plan = self._grouped_plan()
        slots, ids, start = self._pass(plan, None, log)
        while ids.size:
            sub = self._build_plan(ids)
            slots, ids, start = self._pass(sub, start[sub.order], log)
        if slots is not None and self._plan is plan:
            x = slots[self.substeps, _S_IN]
        else:
            w = self._w
            plan = self._grouped_plan()
            if plan.n == self.num_vehicles:
                np.multiply(self._slope, w[:, W_E:W_W + 1], out=w[:, U_TE:U_TROAD + 1])
                w[:, U_TE:U_TROAD + 1] += self._offset
            else:
                ids = plan.ids
                w[ids, U_TE:U_TROAD + 1] = self._slope[ids] * w[ids, W_E:W_W + 1] + self._offset[ids]
            x = plan.buffer("w", N_W)
            x[:, :plan.n] = (w if plan.identity else w[plan.ids]).T
        self._grouped_signals(plan, x)

    def _grouped_plan(self) -> _Plan:
        """The plan of the vehicles on grouped products (all of them unless some run their own)."""
        plan = self._plan
        if plan is None:
            plan = self._plan = self._build_plan(self._grouped_ids if self._any_own else None)
        return plan

    def _grouped_signals(self, plan: _Plan, x: np.ndarray) -> None:
        """Signals of the vehicles of ``plan`` from their vectors w, the columns of ``x``."""
        out = plan.buffer("signals", len(SIGNALS))
        self._products(plan, "signals", x, out)
        if plan.identity:
            self._signals[:, 0, :] = out[:, :plan.n].T
        else:
            self._signals[plan.ids, 0, :] = out[:, :plan.n].T

    def _pass(self, plan: _Plan, start: np.ndarray | None, log: np.ndarray | None
              ) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        """Run the vehicles of ``plan`` from substep ``start`` (per column; None: all from 0,
        after the start-of-step capacity check) to the step's end and resolve the events met.

        Returns the work array (None if a vehicle met an event or unlocked) and the vehicles
        that go on in a pass of their own with their next substeps.
        """
        n, ids = plan.n, plan.ids
        whole = start is None
        count = self.substeps if whole else self.substeps - start
        total = self.substeps if whole else int(count.max())
        slots = self._slots(total, n)
        w = self._w
        first = slots[0]
        inputs = slice(_S_Z.start, _S_U.stop)  # rows of z and the clutch inputs: w[:, :13]
        first[inputs, :n] = (w[:, :N_V] if plan.identity else w[ids, :N_V]).T
        first[_S_IN, n:] = 0.0
        slots[1:, _S_U] = first[_S_U]
        slope, offset = plan.buffer("slope", 2), plan.buffer("offset", 2)
        slope[:, :n] = (self._slope if plan.identity else self._slope[ids]).T
        offset[:, :n] = (self._offset if plan.identity else self._offset[ids]).T
        g1s = np.multiply(plan.g1, slope[0], out=plan.buffer("g1s", _S_OUT.stop))
        hold = plan.buffer("hold", _S_OUT.stop)
        views = self._views(plan, total)
        omega, loads = views[0][5], views[0][6]
        np.multiply(slope, omega, out=loads)
        np.add(loads, offset, out=loads)
        unlock = self._grouped_unlock_check(plan, first) if whole else None
        stacked = plan.stacked < n
        if stacked:
            mats = self._stacked(plan, "step")
            padded = np.zeros((n - plan.stacked, N_W, _COLUMN_BLOCK))
            padded_in, padded_out = padded[:, :, 0], np.empty((n - plan.stacked, _S_OUT.stop, _COLUMN_BLOCK))
        for products, x_stacked, y_stacked, rise, out, omega, loads in views[1:]:
            for mat, x, y in products:
                np.matmul(mat, x, out=y)
            if stacked:
                np.copyto(padded_in, x_stacked.T)
                np.matmul(mats, padded, out=padded_out)
                np.copyto(y_stacked, padded_out[:, :, 0].T)
            np.multiply(rise, g1s, out=hold)
            np.add(out, hold, out=out)
            np.multiply(slope, omega, out=loads)
            np.add(loads, offset, out=loads)
        low = np.minimum.reduce(slots[1:, _S_EV, :n], axis=1)  # (substeps, n)
        if not whole:
            low[np.arange(total)[:, None] >= count[None, :]] = np.inf
        if unlock is not None:
            low[:, unlock[0]] = np.inf
        met = bool(low.min() < 0.0)
        # Each vehicle's w at the end of its last substep (replaced below for those that met
        # an event or unlocked).
        if not whole:
            w[ids] = slots[count, _S_IN, np.arange(n)]
        elif plan.identity:
            w[:] = slots[total, _S_IN, :n].T
        else:
            w[ids] = slots[total, _S_IN, :n].T
        hit = at = local = np.zeros(0, dtype=np.int64)
        if met:
            crossed = low < 0.0
            hit = crossed.any(axis=0).nonzero()[0]
            local = crossed[:, hit].argmax(axis=0)
            at = local if whole else start[hit] + local
            w[ids[hit], :N_STATE] = slots[local, _S_Z, hit]
            self._y[ids[hit], 0, :N_STATE] = slots[local + 1, _S_Z, hit]
        if log is not None:
            ran = np.full(n, total) if whole else count.copy()
            ran[hit] = local
            self._log_pass(log, slots, ids, np.zeros(n, dtype=np.int64) if whole else start, ran)
        go_ids, go_start = [], []
        if unlock is not None:
            cols, fired = unlock
            veh = ids[cols]
            w[veh, :N_V] = first[inputs, cols].T
            self._transition(veh, fired, w[veh, :N_STATE].copy(), np.zeros(veh.size))
            go_ids.append(veh)
            go_start.append(np.zeros(veh.size, dtype=np.int64))
        if hit.size:
            veh = ids[hit]
            self._resolve_events(veh, at * self.h)
            w[veh, :N_STATE] = self._y[veh, 0, :N_STATE]
            if log is not None:
                log[veh, at + 1] = w[veh][:, _LOG_COLUMNS]
            more = at + 1 < self.substeps
            go_ids.append(veh[more])
            go_start.append(at[more] + 1)
        if not go_ids:
            return slots, np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        return None, np.concatenate(go_ids), np.concatenate(go_start)

    def _grouped_unlock_check(self, plan: _Plan, first: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Columns whose locked clutch no longer holds at the step's start, and the capacity
        function that fired; None if every clutch holds."""
        if not plan.any_locked:
            return None
        check = plan.buffer("check", 2)
        self._products(plan, "check", first[_S_IN], check, plan.locked)
        low = check[:, :plan.n].min(axis=0)
        if not low.min() < 0.0:
            return None
        cols = np.flatnonzero((low < 0.0) & (plan.modes != 0))  # only locked columns are computed
        if not cols.size:
            return None
        g = check[:, :plan.n]
        # Event function 2 is capacity minus the constraint torque: its breach unlocks in the
        # positive direction, function 3's in the negative one.
        return cols, np.where(g[0, cols] < 0.0, G_CAP_MINUS - G_SLIP1, G_CAP_PLUS - G_SLIP1)

    def _log_pass(self, log: np.ndarray, slots: np.ndarray, ids: np.ndarray, start: np.ndarray,
                  ran: np.ndarray) -> None:
        """Substep log of a pass: each column's state after each of its first ``ran`` substeps."""
        rows = [_S_Z.start + c for c in _LOG_COLUMNS]
        for j in range(int(ran.max(initial=0))):
            live = (j < ran).nonzero()[0]
            log[ids[live], start[live] + j + 1] = slots[j + 1][rows][:, live].T

    def _substeps_deferred(self, log: np.ndarray | None, first: np.ndarray | None = None) -> None:
        """The substeps of one control step of vehicles ``first`` (None: all), events resolved
        in batches across substeps.

        Inputs are constant within the step, so a vehicle whose substep crosses an event can
        wait: it is frozen where that substep began while the others run on, then the events
        of all frozen vehicles, whatever their substep, are resolved in one batched call, and
        those vehicles continue from their next substep in a pass of their own. The number of
        event resolutions per step is then one per pass (1 + the most events any vehicle
        meets in a step), not one per substep, and each vehicle's arithmetic is unchanged.
        """
        ids, start = (None, None) if first is None else (first, np.zeros(first.size, dtype=np.int64))
        while True:
            frozen, at = self._substep_pass(ids, start, log)
            if frozen.size == 0:
                return
            self._resolve_events(frozen, at * self.h)
            self._w[frozen, :N_STATE] = self._y[frozen, 0, :N_STATE]
            if log is not None:
                log[frozen, at + 1] = self._w[frozen][:, _LOG_COLUMNS]
            more = at + 1 < self.substeps
            ids, start = frozen[more], at[more] + 1
            if ids.size == 0:
                return

    def _substep_pass(self, ids: np.ndarray | None, start: np.ndarray | None, log: np.ndarray | None
                      ) -> tuple[np.ndarray, np.ndarray]:
        """Run vehicles ``ids`` (None: all, from substep 0, in place) from substep ``start``
        to the step's end or their first event. Returns the vehicles stopped by an event and
        the substep each stopped in; their state is left at that substep's start and
        ``self._y`` holds the substep's event-free result (where the event search starts)."""
        whole = ids is None
        if whole:
            w, m_eff, y3, g1_slope = self._w, self._m_eff, self._y, self._g1_slope
            first, count = np.zeros(self.num_vehicles, dtype=int), self.substeps
        else:
            w, m_eff, g1_slope = self._w[ids], self._m_eff[ids], self._g1_slope[ids]
            y3 = np.empty((ids.size, 1, N_Y))
            first, count = start, self.substeps - int(start.min())
        v3, y = w[:, None, :N_V], y3[:, 0, :]
        y_state, w_state = y[:, :N_STATE], w[:, :N_STATE]
        rise = np.empty((w.shape[0], 1))
        hold = np.empty((w.shape[0], N_Y))
        lowest = _lowest_event(y)
        stopped: list[np.ndarray] = []
        stopped_at: list[np.ndarray] = []
        stopped_end: list[np.ndarray] = []
        saved: list[np.ndarray] = []
        for j in range(count):
            if not whole:
                ended = np.flatnonzero(first + j == self.substeps)
                if ended.size:
                    m_eff[ended] = self._hold_matrix
            _held_product(v3, m_eff, y3, g1_slope, rise, hold)
            if lowest().min() < 0.0:
                hit = np.flatnonzero(lowest() < 0.0)
                stopped.append(hit)
                stopped_at.append(first[hit] + j)
                stopped_end.append(y[hit].copy())
                if whole:
                    saved.append(m_eff[hit].copy())
                # Frozen: its state maps to itself and its event functions stay inactive.
                m_eff[hit] = self._hold_matrix
                y_state[hit] = w_state[hit]
            w_state[...] = y_state
            if log is not None:
                if whole:
                    log[:, j + 1] = w[:, _LOG_COLUMNS]
                else:
                    live = np.flatnonzero(first + j < self.substeps)
                    log[ids[live], first[live] + j + 1] = w[live][:, _LOG_COLUMNS]
        if whole:
            for hit, rows in zip(stopped, saved, strict=True):
                m_eff[hit] = rows
        else:
            self._w[ids] = w
        if not stopped:
            return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
        local, at = np.concatenate(stopped), np.concatenate(stopped_at)
        vehicles = local if whole else ids[local]
        self._y[vehicles, 0] = np.concatenate(stopped_end)
        return vehicles, at

    def _substeps_actuated(self, log: np.ndarray | None) -> None:
        """The substeps of one control step with actuator dynamics. The clutch dynamics do not
        depend on the state, so every substep's clutch inputs are computed first and events are
        deferred across substeps as without actuators (one resolution per pass); an engine lag
        follows the engine speed, and its events are resolved in the substep they occur in."""
        if self._engine_lag > 0:
            self._substeps_engine_lag(log)
            return
        inputs = self._clutch_inputs()
        ids, start = None, None
        while True:
            frozen, at, unlock = self._actuated_pass(ids, start, inputs, log)
            if frozen.size == 0:
                break
            fired = at[unlock] // self.substeps
            at[unlock] %= self.substeps
            self._set_substep_inputs(frozen, at, inputs)
            if unlock.size:
                # A clutch that no longer holds at its substep's start unlocks there and runs
                # that substep in the new mode.
                veh = frozen[unlock]
                self._transition(veh, fired, self._w[veh, :N_STATE].copy(), at[unlock] * self.h)
                at[unlock] -= 1
            met = np.setdiff1d(np.arange(frozen.size), unlock, assume_unique=True)
            if met.size:
                veh = frozen[met]
                self._resolve_events(veh, at[met] * self.h)
                self._w[veh, :N_STATE] = self._y[veh, 0, :N_STATE]
                if log is not None:
                    log[veh, at[met] + 1] = self._w[veh][:, _LOG_COLUMNS]
            more = at + 1 < self.substeps
            ids, start = frozen[more], at[more] + 1
            if ids.size == 0:
                break
        self._set_substep_inputs(self._all, np.full(self.num_vehicles, self.substeps - 1), inputs)

    def _clutch_inputs(self) -> tuple[np.ndarray, np.ndarray]:
        """Kinetic torques and static capacities (substeps, N, 2) of every substep of this
        control step from the clutch dynamics; leaves ``force`` at the last substep's."""
        kinetic = np.empty((self.substeps, self.num_vehicles, 2))
        capacity = np.empty_like(kinetic)
        for i in range(self.substeps):
            self.force[:] = self._clutch_step()
            np.multiply(self.force, self._kinetic_per_newton, out=kinetic[i])
            np.multiply(self.force, self._static_per_newton, out=capacity[i])
        return kinetic, capacity

    def _set_substep_inputs(self, veh: np.ndarray, at: np.ndarray, inputs: tuple[np.ndarray, np.ndarray]) -> None:
        """The clutch inputs of substep ``at`` (per vehicle) into w for vehicles ``veh``."""
        kinetic, capacity = inputs[0][at, veh], inputs[1][at, veh]
        self._kinetic[veh] = kinetic
        self._w[veh, U_TCL1:U_TCL2 + 1] = kinetic * self.slip_dir[veh]
        self._w[veh, U_CAP1:U_CAP2 + 1] = capacity

    def _actuated_pass(self, ids: np.ndarray | None, start: np.ndarray | None,
                       inputs: tuple[np.ndarray, np.ndarray], log: np.ndarray | None
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``_substep_pass`` with the clutch inputs of each substep and the capacity check at
        each substep's start. Returns the stopped vehicles, the substep each stopped in, and
        the positions among them of those whose clutch unlocked (their ``at`` is the capacity
        function that fired times ``substeps`` plus the substep)."""
        whole = ids is None
        kinetic, capacity = inputs
        if whole:
            veh, n, first = self._all, self.num_vehicles, np.zeros(self.num_vehicles, dtype=np.int64)
            w, m_eff, g1_slope, check, dirs = self._w, self._m_eff, self._g1_slope, self._check_cur, self.slip_dir
        else:
            veh, n, first = ids, ids.size, start
            w, m_eff, g1_slope, check, dirs = (self._w[ids], self._m_eff[ids], self._g1_slope[ids],
                                               self._check_cur[ids], self.slip_dir[ids])
        y3 = np.empty((n, 1, N_Y))
        v3, y = w[:, None, :N_V], y3[:, 0, :]
        y_state, w_state = y[:, :N_STATE], w[:, :N_STATE]
        w_torque, w_capacity = w[:, U_TCL1:U_TCL2 + 1], w[:, U_CAP1:U_CAP2 + 1]
        lowest = _lowest_event(y)
        rise, hold = np.empty((n, 1)), np.empty((n, N_Y))
        running = np.ones(n, dtype=bool)
        stopped: list[np.ndarray] = []
        stopped_at: list[np.ndarray] = []
        stopped_end: list[np.ndarray | None] = []
        saved: list[np.ndarray] = []
        for j in range(self.substeps - int(first.min())):
            sub = first + j
            if whole:
                np.multiply(kinetic[j], dirs, out=w_torque)
                w_capacity[...] = capacity[j]
                live = running
            else:
                np.minimum(sub, self.substeps - 1, out=sub)
                live = running & (first + j < self.substeps)
                m_eff[~live] = self._hold_matrix
                np.multiply(kinetic[sub, veh], dirs, out=w_torque)
                w_capacity[...] = capacity[sub, veh]
            g = np.matmul(w[:, None, :], check)[:, 0]
            if g.min() < 0.0:
                cols = np.flatnonzero((g.min(axis=1) < 0.0) & live)
                if cols.size:
                    fired = np.where(g[cols, 0] < 0.0, G_CAP_MINUS - G_SLIP1, G_CAP_PLUS - G_SLIP1)
                    stopped.append(cols)
                    stopped_at.append(fired * self.substeps + sub[cols])
                    stopped_end.append(None)
                    if whole:
                        saved.append(m_eff[cols].copy())
                    running[cols] = False
                    m_eff[cols] = self._hold_matrix
            _held_product(v3, m_eff, y3, g1_slope, rise, hold)
            if lowest().min() < 0.0:
                hit = np.flatnonzero(lowest() < 0.0)
                stopped.append(hit)
                stopped_at.append(sub[hit])
                stopped_end.append(y[hit].copy())
                if whole:
                    saved.append(m_eff[hit].copy())
                running[hit] = False
                m_eff[hit] = self._hold_matrix
                y_state[hit] = w_state[hit]
            w_state[...] = y_state
            if log is not None:
                on = np.flatnonzero(live & running) if not whole or stopped else slice(None)
                log[veh[on], sub[on] + 1] = w[on][:, _LOG_COLUMNS]
        if whole:
            for cols, rows in zip(stopped, saved, strict=True):
                m_eff[cols] = rows
        else:
            self._w[veh, :N_STATE] = w_state
        if not stopped:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        met = [(c, e) for c, e in zip(stopped, stopped_end, strict=True) if e is not None]
        if met:
            self._y[veh[np.concatenate([c for c, _ in met])], 0] = np.concatenate([e for _, e in met])
        unlocked = np.concatenate([np.full(c.size, e is None) for c, e in zip(stopped, stopped_end, strict=True)])
        return veh[np.concatenate(stopped)], np.concatenate(stopped_at), np.flatnonzero(unlocked)

    def _substeps_engine_lag(self, log: np.ndarray | None) -> None:
        """The substeps of one control step with an engine lag: the inputs change every
        substep with the engine speed, so events are resolved in the substep they occur in."""
        w = self._w
        v3, y3 = w[:, None, :N_V], self._y
        y = y3[:, 0, :]
        y_state, w_state = y[:, :N_STATE], w[:, :N_STATE]
        lowest = _lowest_event(y)
        rise = np.empty((self.num_vehicles, 1))
        hold = np.empty((self.num_vehicles, N_Y))
        for i in range(self.substeps):
            self._actuate()
            self._fold(slice(None))
            self._unlock_at_step_start(i * self.h)
            _held_product(v3, self._m_eff, y3, self._g1_slope, rise, hold)
            if lowest().min() < 0.0:
                ids = np.flatnonzero(lowest() < 0.0)
                self._resolve_events(ids, np.full(ids.size, i * self.h))
            w_state[...] = y_state
            if log is not None:
                log[:, i + 1] = w[:, _LOG_COLUMNS]

    def _linearize_loads(self, idx: np.ndarray | slice) -> None:
        """Engine torque a + b omega_e of its map cell, road torque linearized in omega_w."""
        omega_w = self._w[idx, W_W]
        if self._engine_lag > 0:
            self._offset[idx, 0], self._slope[idx, 0] = self.engine_torque_state[idx], 0.0
        else:
            offset, slope = self.engine.linearize(self._w[idx, W_E], self.throttle[idx])
            factor = self._engine_factor[idx]
            self._offset[idx, 0], self._slope[idx, 0] = offset * factor, slope * factor
        drag = self._drag[idx]
        drag_slope = 2.0 * drag * np.abs(omega_w)
        self._slope[idx, 1] = drag_slope
        self._offset[idx, 1] = (self._road_rolling[idx] * rolling_direction(omega_w) + self._road_grade[idx]
                                - 0.5 * drag_slope * omega_w)

    def _actuate(self) -> None:
        """One substep of the optional actuator dynamics (held within the substep)."""
        h = self.h
        self.force[:] = self._clutch_step()
        self._set_inputs(slice(None))
        if self._engine_lag > 0:
            demand = self.engine.torque(self._w[:, W_E], self.throttle) * self._engine_factor
            self.engine_torque_state += (demand - self.engine_torque_state) * -np.expm1(-h / self._engine_lag)
            self._offset[:, 0] = self.engine_torque_state

    def _clutch_step(self) -> np.ndarray:
        """The clutch forces after one substep of the clutch dynamics (lag, then rate limit)."""
        target = self.force_command
        if self._any_lag:
            lagged = self.force + (target - self.force) * self._lag_gain
            target = lagged if self._all_lag else np.where(self._has_lag, lagged, target)
        if self._any_rate:
            target = np.clip(target, self.force - self._rate_step, self.force + self._rate_step)
        return target

    def _unlock_at_step_start(self, t0: float = 0.0, ids: np.ndarray | None = None) -> None:
        """Unlock clutches (of vehicles ``ids``; None: all) whose capacity no longer holds the
        constraint torque at t0."""
        if ids is None:
            g = np.matmul(self._w[:, None, :], self._check_cur)[:, 0]  # inactive unless locked
        else:
            g = np.matmul(self._w[ids, None, :], self._check_cur[ids])[:, 0]
        if g.min(initial=0.0) < 0.0:
            rows = np.flatnonzero(g.min(axis=1) < 0.0)
            ids = rows if ids is None else ids[rows]
            g = g[rows]
            # Event function 2 is capacity minus the constraint torque: its breach unlocks
            # in the positive direction, function 3's in the negative one.
            fired = np.where(g[:, 0] < 0.0, G_CAP_MINUS - G_SLIP1, G_CAP_PLUS - G_SLIP1)
            self._transition(ids, fired, self._w[ids, :N_STATE].copy(), np.full(ids.size, t0))

    # ----------------------------------------------------------------- events
    def _segment(self, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Linearized dynamics dz/dt = A z + f of vehicles ``ids`` in their current mode.

        Engine torque a + b omega_e and road torque alpha + beta omega_w are folded into A.
        Returns A (n, 8, 8), f (n, 8), event rows over z (n, 4, 8) and their constants (n, 4).
        """
        mode, keys = self.lock[ids], self._key[ids]
        a = self._tab["a"][keys, mode]
        b = self._tab["b"][keys, mode]
        slope = self._slope[ids]
        a[:, :, W_E] += b[:, :, B_TE] * slope[:, 0:1]
        a[:, :, W_W] += b[:, :, B_TROAD] * slope[:, 1:2]
        u = self._w[ids, N_STATE:].copy()
        u[:, B_TE:B_TROAD + 1] = self._offset[ids]
        cg = self._tab["cg"][keys, mode]
        cg[:, 0:2] *= self._event_dirs(ids)[:, :, None]
        return (a, _einsum("nij,nj->ni", b, u), cg[:, :, :N_STATE],
                _einsum("nij,nj->ni", cg[:, :, N_STATE:], self._w[ids, N_STATE:]))

    def _resolve_events(self, ids: np.ndarray, t_substep: np.ndarray) -> None:
        """Integrate the substeps starting at ``t_substep`` (s, per vehicle) of vehicles
        ``ids`` through their clutch events.

        Each segment between events is integrated exactly (linearized loads); the event
        time is found by a safeguarded Newton search. Writes the end-of-substep state into
        ``self._y``; updates mode, slip directions, friction work and current matrices.
        """
        z = self._w[ids, :N_STATE].copy()
        done = np.zeros(ids.size)
        fresh = np.full(ids.size, -1)  # event function that starts at zero after an event
        active = np.arange(ids.size)
        for segment in range(_MAX_EVENTS_PER_SUBSTEP):
            vid = ids[active]
            a, f, cgz, cg0 = self._segment(vid)
            aug = np.zeros((vid.size, N_STATE + 1, N_STATE + 1))
            aug[:, :N_STATE, :N_STATE], aug[:, :N_STATE, N_STATE] = a, f
            scaling = self._tab["scaling"][self._key[vid], self.lock[vid]]
            span = self.h - done[active]
            # The first segment's end is the substep's own result (it found the crossing);
            # after an event the rest of the substep is integrated exactly in the new mode.
            z_active = z[active]
            fresh_active = None if segment == 0 else fresh[active]  # no event has fired yet
            flow = None if segment == 0 else _Flow(aug, scaling, z_active, self.h)
            z_end = self._y[vid, 0, :N_STATE].copy() if flow is None else flow.at(span)
            g_start = _event_values(cgz, cg0, z_active, fresh_active)
            g_end = _event_values(cgz, cg0, z_end, fresh_active)
            crossing = (g_end.min(axis=1) < 0.0) | (g_start.min(axis=1) < 0.0)
            z[active[~crossing]] = z_end[~crossing]
            if not crossing.any():
                break
            c = crossing.nonzero()[0]
            if c.size < crossing.size:  # (every row crosses in the first segment: no gathers)
                aug, scaling, z_active, a, f, cgz, cg0, z_end, g_start, g_end, span, active, vid = (
                    aug[c], scaling[c], z_active[c], a[c], f[c], cgz[c], cg0[c], z_end[c], g_start[c], g_end[c],
                    span[c], active[c], vid[c])
                flow = None if flow is None else flow.rows(c)
            located = _Flow(aug, scaling, z_active, self.h) if flow is None else flow
            t_event, z_event, fired = _locate(located, a, f, cgz, cg0, z_active, z_end, g_start, g_end, span)
            # Friction work of the segment, then the slip integrals restart at zero.
            self.friction_work[vid] += np.abs(self._w[vid, U_TCL1:U_TCL2 + 1] * z_event[:, Q1:Q2 + 1])
            z_event[:, Q1:Q2 + 1] = 0.0
            done[active] += t_event
            fresh[active] = self._transition(vid, fired, z_event, t_substep[active] + done[active])
            z[active] = z_event
        else:  # pathological chatter: finish the substep in the mode reached, unchecked
            vid = ids[active]
            a, f, _, _ = self._segment(vid)
            aug = np.zeros((vid.size, N_STATE + 1, N_STATE + 1))
            aug[:, :N_STATE, :N_STATE], aug[:, :N_STATE, N_STATE] = a, f
            scaling = self._tab["scaling"][self._key[vid], self.lock[vid]]
            z[active] = _Flow(aug, scaling, z[active], self.h).at(self.h - done[active])
        self._y[ids, 0, :N_STATE] = z

    def _transition(self, veh: np.ndarray, fired: np.ndarray, z: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Apply the mode change of event function ``fired`` at state ``z`` (edited in place).

        Returns, per vehicle, the event function that starts at zero in the new mode (the
        slip of a clutch that just unlocked or reversed), or -1.
        """
        mode = self.lock[veh].astype(int)
        self._w[veh, :N_STATE] = z
        unlock = fired >= 2
        clutch = np.where(unlock, mode - 1, fired)  # 0: CL1, 1: CL2
        candidate = ~unlock & (mode == 0)
        holds = np.zeros(veh.size, dtype=bool)
        if candidate.any():
            cv = veh[candidate]
            g = _einsum("nij,nj->ni", self._tab["cg"][self._key[cv], clutch[candidate] + 1, 2:4], self._w[cv])
            holds[candidate] = g.min(axis=1) >= 0.0
        reverse = ~unlock & ~holds
        rows = np.arange(veh.size)
        dirs = self.slip_dir[veh]
        # The clutch's slip direction: set by an unlock, flipped by a reversal, kept by a lock.
        old = dirs[rows, clutch]
        dirs[rows, clutch] = np.where(unlock, np.where(fired == 2, 1.0, -1.0), np.where(reverse, -old, old))
        self.slip_dir[veh] = dirs
        lock = np.where(unlock, 0, np.where(holds, clutch + 1, mode))
        self.lock[veh] = lock
        if holds.any():
            z[holds, W_IN] = self.ratios[veh[holds], clutch[holds]] * z[holds, W_OUT]
            self._w[veh[holds], W_IN] = z[holds, W_IN]
        self._w[veh, U_TCL1:U_TCL2 + 1] = self._kinetic[veh] * dirs
        if self.record:
            kinds = np.where(unlock, "unlock", np.where(holds, "lock", "reverse"))
            labels = [f"{k}{c + 1}" for k, c in zip(kinds.tolist(), clutch.tolist(), strict=False)]
            self.events.extend(zip((self.time[veh] + t).tolist(), veh.tolist(), labels, strict=False))
        self._load_mode(veh)
        return np.where(holds, -1, clutch)

    # ---------------------------------------------------------------- outputs
    def _update_signals(self, idx: np.ndarray | slice) -> None:
        """Truth signals; engine and road torque from the step's linearization (exact in
        the engine map cell the step started in)."""
        w = self._w
        if self._any_own and not self._all_own and not isinstance(idx, slice):
            own = self._own[idx]
            if own.any():
                ids = idx[own]
                w[ids, U_TE:U_TROAD + 1] = self._offset[ids] + self._slope[ids] * w[ids, W_E:W_W + 1]
                self._signals[ids] = np.matmul(w[ids, None, :], self._s_cur[ids])
            idx = idx[~own]
            if not idx.size:
                return
        if not self._all_own:
            ids = self._all[idx]
            w[ids, U_TE:U_TROAD + 1] = self._offset[ids] + self._slope[ids] * w[ids, W_E:W_W + 1]
            plan = self._build_plan(ids)
            x = plan.buffer("w", N_W)
            x[:, :plan.n] = w[plan.ids].T
            self._grouped_signals(plan, x)
        elif isinstance(idx, slice):
            np.multiply(self._slope, w[:, W_E:W_W + 1], out=w[:, U_TE:U_TROAD + 1])
            w[:, U_TE:U_TROAD + 1] += self._offset
            np.matmul(w[:, None, :], self._s_cur, out=self._signals)
        else:
            w[idx, U_TE:U_TROAD + 1] = self._offset[idx] + self._slope[idx] * w[idx, W_E:W_W + 1]
            self._signals[idx] = np.matmul(w[idx, None, :], self._s_cur[idx])

    @property
    def signals(self) -> np.ndarray:
        """(N, K) truth signals in the order of ``SIGNALS``, SI units (a view)."""
        return self._signals[:, 0, :]

    def signal(self, name: str) -> np.ndarray:
        return self._signals[:, 0, SIGNAL_INDEX[name]]

    def truth(self) -> dict[str, np.ndarray]:
        """Copies of every truth quantity at the current time, keyed by name (SI units)."""
        out = {name: self._signals[:, 0, i].copy() for i, name in enumerate(SIGNALS)}
        w = self._w
        out.update(T_road=w[:, U_TROAD].copy(), slip1=w[:, W_IN] - self.ratios[:, 0] * w[:, W_OUT],
                   slip2=w[:, W_IN] - self.ratios[:, 1] * w[:, W_OUT], theta_in=w[:, TH_IN].copy(),
                   theta_out=w[:, TH_OUT].copy())
        out.update(F1=self.force[:, 0].copy(), F2=self.force[:, 1].copy(), throttle=self.throttle.copy(),
                   lock=self.lock.astype(int), friction_work1=self.friction_work[:, 0].copy(),
                   friction_work2=self.friction_work[:, 1].copy(),
                   friction_work=self.friction_work.sum(axis=1), time=self.time.copy())
        return out

    @property
    def state(self) -> np.ndarray:
        """(N, 6) physical state: theta_in, omega_e, omega_in, omega_out, theta_out, omega_w."""
        return self._w[:, _LOG_COLUMNS].copy()
