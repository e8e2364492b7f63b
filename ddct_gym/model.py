"""The driveline model of docs/physics.md: state, equations, parameters to matrices, loads,
lock and unlock. The integrator (``ddct_gym.integrator``) and the event search
(``ddct_gym.events``) only solve what is written here.

State. The vector ``w`` (15 columns) holds the state ``z`` (8): omega_e, omega_w, theta_in,
omega_in, omega_out, theta_out (rad/s, rad) and the integrals q1, q2 of the two slips over
the current segment (rad); then the inputs (7): the kinetic torques of CL1 and CL2, signed by
their frozen slip directions, their static capacities, a constant 1, the engine torque and
the road torque. There are three clutch modes: none locked, CL1 locked, CL2 locked. In each
the dynamics are linear in ``w`` (``_continuous``: dz/dt = A z + B u, the event functions and
the truth signals as rows over ``w``, per (parameters, gear pair)).

Loads. At the start of each control step the engine torque is taken as ``a + b omega_e`` of
the map cell that holds the engine speed (exact inside the cell: the map is linear in speed
at fixed throttle; above the fuel-cut speed the closed-throttle line), times the vehicle's
``engine_torque_factor``, and the road torque as rolling resistance and grade plus the
tangent of the aerodynamic drag at the current wheel speed (``_linearize_loads``).

Lock and unlock (``_transition``). A slip reaching zero with no clutch locked locks that
clutch if its static capacity holds the constraint torque of the locked mode (omega_in is
then set to r_k omega_out), and otherwise reverses; a slip reaching zero while the other
clutch is locked reverses; a capacity function reaching zero unlocks the locked clutch, its
slip starting in the direction of the constraint torque.

Truth signals are rows linear in ``w`` per mode; the engine and road torque in them come
from the control step's linearization (exact in the engine map cell the step started in).

``tests/reference.py`` codes these equations afresh for a stiff solver: a change here is a
change there too, or ``tests/test_driveline_reference.py`` fails.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ddct_gym.kernels import clip, einsum
from ddct_gym.params import DDCTParams, real_number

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
_LOG_COLUMNS = [TH_IN, W_E, W_IN, W_OUT, TH_OUT, W_W]  # the substep log of ``record``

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
    return clip(omega_w * (1.0 / ROLLING_FULL_SPEED), -1.0, 1.0)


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


class StartError(ValueError):
    """``Driveline.reset`` was asked for a start the model cannot hold: the locked clutch must
    carry ``torque`` (N m) but holds at most ``capacity`` (N m, its static capacity at
    ``clutch_force_max``). ``position`` is the vehicle's place in the reset's ``index``."""

    def __init__(self, message: str, vehicle: int, position: int, clutch: int, torque: float,
                 capacity: float) -> None:
        super().__init__(message)
        self.vehicle, self.position, self.clutch = vehicle, position, clutch
        self.torque, self.capacity = torque, capacity


class DrivelineModel:
    """The equations on the per-vehicle arrays of a ``Driveline`` (a base class of it)."""

    def _init_model(self, n: int) -> None:
        """The per-vehicle arrays of the model (``n`` vehicles), before their first reset."""
        self._engine_factor = np.ones(n)  # true engine torque over the map's, per vehicle
        self._w = np.zeros((n, N_W))
        self._w[:, U_ONE] = 1.0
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
        self._loaded: list[DDCTParams | None] = [None] * n  # the parameters ``_load_car`` loaded, per vehicle
        self._kinetic_per_newton = np.zeros((n, 2))
        self._static_per_newton = np.zeros((n, 2))
        # ... at the parameters' own coefficients; scale_friction moves the ones above
        self._nominal_kinetic_per_newton = np.zeros((n, 2))
        self._nominal_static_per_newton = np.zeros((n, 2))
        self._force_max = np.zeros((n, 1))
        self._road_rolling, self._road_grade, self._drag = np.zeros(n), np.zeros(n), np.zeros(n)
        self._offset, self._slope, self._kinetic = (np.zeros((n, 2)) for _ in range(3))  # the loads a + b omega; T_cl
        self._signals = np.zeros((n, 1, len(SIGNALS)))
        self._valid = np.zeros(n, dtype=bool)
        self._all = np.arange(n)
        self._has_lag = np.zeros((n, 1), dtype=bool)
        self._lag_gain = np.ones((n, 1))
        self._rate_step = np.zeros((n, 1))

    @staticmethod
    def _matrix_keys(plist: list[DDCTParams], odd: np.ndarray, even: np.ndarray) -> np.ndarray:
        return np.array([_matrix_key(p, o, e) for p, o, e in zip(plist, odd.tolist(), even.tolist(), strict=False)])

    def _load_params(self, idx: np.ndarray, plist: list[DDCTParams], odd: np.ndarray, even: np.ndarray,
                     keys: np.ndarray) -> None:
        """Per-vehicle parameters of vehicles ``idx``, then their step matrices (``_table_rows``);
        ``keys`` are their ``_matrix_keys``."""
        fresh = []
        for k, (i, p) in enumerate(zip(idx.tolist(), plist, strict=False)):
            self.params_list[i] = p
            if self._loaded[i] is not p:
                fresh.append(k)
        self.odd_gear[idx], self.even_gear[idx] = odd, even
        self.ratios[idx] = keys[:, 2:4]
        if fresh:
            # A vehicle's numbers below depend on its parameters alone (every operation is
            # elementwise): a vehicle that keeps its car between resets keeps them.
            self._load_car(idx[fresh], [plist[k] for k in fresh])
        self._kinetic_per_newton[idx] = self._nominal_kinetic_per_newton[idx]
        self._static_per_newton[idx] = self._nominal_static_per_newton[idx]
        self._table_rows(idx, keys, odd, even)

    def _load_car(self, idx: np.ndarray, plist: list[DDCTParams]) -> None:
        """The numbers of vehicles ``idx`` that follow from their parameters ``plist`` alone:
        friction per newton, force limit, engine torque factor and road load."""
        scal = np.array([(p.n_surfaces * p.mu_kinetic, p.n_surfaces * p.mu_static, p.friction_radius_cl1,
                          p.friction_radius_cl2, p.clutch_force_max, p.wheel_radius, p.vehicle_mass, p.gravity,
                          p.rolling_resistance, p.road_grade, p.air_density * p.drag_coefficient * p.frontal_area)
                         for p in plist])
        n_mu_k, n_mu_s, rf1, rf2, fmax, radius, mass, grav, roll, grade, rho_cda = scal.T
        self._engine_factor[idx] = [p.engine_torque_factor for p in plist]
        self._nominal_kinetic_per_newton[idx] = np.stack((n_mu_k * rf1, n_mu_k * rf2), axis=1)
        self._nominal_static_per_newton[idx] = np.stack((n_mu_s * rf1, n_mu_s * rf2), axis=1)
        self._force_max[idx, 0] = fmax
        self._road_rolling[idx] = radius * roll * mass * grav * np.cos(grade)
        self._road_grade[idx] = radius * mass * grav * np.sin(grade)
        self._drag[idx] = 0.5 * rho_cda * radius**3
        for i, p in zip(idx.tolist(), plist, strict=True):
            self._loaded[i] = p

    def _road_torque(self, idx: np.ndarray, omega_w: np.ndarray) -> np.ndarray:
        return (self._road_rolling[idx] * rolling_direction(omega_w) + self._road_grade[idx]
                + self._drag[idx] * omega_w * np.abs(omega_w))

    def _quasi_steady_start(self, idx: np.ndarray, k: np.ndarray, locked: np.ndarray, speed: np.ndarray,
                            pedal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """State z, slip directions, forces and engine torque of vehicles ``idx`` at a shift's
        quasi-steady start (``Driveline.reset``); ``StartError`` where the clutch cannot hold."""
        n = idx.size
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
        per_newton = self._kinetic_per_newton[idx, locked - 1]
        clamp = clip(1.3 * np.abs(t_clutch) / per_newton, 0.03 * force_max, force_max)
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
        return z, dirs, force, engine_torque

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
            target = clip(target, self.force - self._rate_step, self.force + self._rate_step)
        return target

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
            g = einsum("nij,nj->ni", self._tab["cg"][self._key[cv], clutch[candidate] + 1, 2:4], self._w[cv])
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
