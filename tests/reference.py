"""Independent stiff reference model of the DDCT driveline (the model of docs/physics.md).

Coded afresh from the model equations, not from ``ddct_gym.driveline``: only the parameter dataclass
and the engine map are shared with the package. The model is a hybrid system with three
modes (no clutch locked, CL1 locked, CL2 locked). In every mode the slip direction of each
slipping clutch is frozen; it changes only at a located zero crossing of that slip. The
continuous part is integrated by ``scipy.integrate.solve_ivp(method="Radau", rtol=1e-9)``
with terminal events:

* slip k crosses zero (no clutch locked): lock clutch k if its static capacity
  ``n * mu_static * F_k * r_fk`` holds the constraint torque of the locked mode, otherwise
  reverse its slip direction ('lockk' or 'reversek');
* slip j of the slipping clutch crosses zero while clutch k is locked: reverse ('reversej');
* |constraint torque| of the locked clutch reaches its static capacity: unlock ('unlockk'),
  the slip starting in the direction of the constraint torque. The same test is made at each
  control-step boundary, where the forces change.

Inputs (clutch forces F1, F2 in N and throttle 0..1) are piecewise constant over control
steps. Extra ODE states integrate the friction work of each clutch (|T_clk * s_k|), the
engine work (T_e * omega_e), the damper losses (C1 (w_e - w_in)^2 + C2 (w_out - w_w)^2) and
the road-load work (T_road * omega_w), so the reference can check its own energy balance.

State order: theta_in, omega_e, omega_in, omega_out, theta_out, omega_w, then the
quadratures W1, W2, W_engine, W_damper, W_road.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from ddct_gym.engine import EngineMap
from ddct_gym.params import DDCTParams

STATE_NAMES = ("theta_in", "omega_e", "omega_in", "omega_out", "theta_out", "omega_w")
N_MECH = 6
N_STATES = 11
I_W1, I_W2, I_WE, I_WD, I_WR = 6, 7, 8, 9, 10

# The slip event fires at d_k * s_k = -SLIP_EPS (just past zero) so that a slip starting at
# exactly zero right after an unlock (growing like t^3) cannot trip it by round-off.
SLIP_EPS = 1e-9  # rad/s; with slip rates of 1..1000 rad/s^2 this shifts a lock by < 1e-9 s


class Model:
    """Parameters of one vehicle with the chosen odd and even gears, and the equations."""

    def __init__(self, params: DDCTParams, odd_gear: int, even_gear: int):
        p = params
        if odd_gear % 2 != 1 or even_gear % 2 != 0:
            raise ValueError("odd_gear must be odd and even_gear even")
        self.p = p
        self.engine = EngineMap(p)
        i_f = p.final_drive
        self.r1 = p.gear_ratios[odd_gear - 1] * i_f
        self.r2 = p.gear_ratios[even_gear - 1] * i_f
        self.K1, self.C1 = p.stiffness_input, p.damping_input
        self.K2, self.C2 = p.stiffness_output, p.damping_output
        self.Ie, self.Iin = p.inertia_engine, p.inertia_input
        self.Jo = (p.inertia_output + i_f**2 * (p.inertia_odd_gear + p.inertia_even_gear)
                   + self.r1**2 * p.inertia_cl1 + self.r2**2 * p.inertia_cl2)
        self.R = p.wheel_radius
        self.Mw = p.inertia_wheel + p.vehicle_mass * p.wheel_radius**2
        self.ck = (p.n_surfaces * p.mu_kinetic * p.friction_radius_cl1,
                   p.n_surfaces * p.mu_kinetic * p.friction_radius_cl2)
        self.cs = (p.n_surfaces * p.mu_static * p.friction_radius_cl1,
                   p.n_surfaces * p.mu_static * p.friction_radius_cl2)
        m, g, th = p.vehicle_mass, p.gravity, p.road_grade
        self.road_roll = p.rolling_resistance * m * g * math.cos(th)
        self.road_grade = m * g * math.sin(th)
        self.road_drag = 0.5 * p.air_density * p.drag_coefficient * p.frontal_area

    # ---- algebra -----------------------------------------------------------------------
    def road_torque(self, omega_w):
        v = self.R * omega_w
        return self.R * (self.road_roll * np.sign(v) + self.road_grade + self.road_drag * v * np.abs(v))

    def kinetic_energy(self, y):
        y = np.asarray(y)
        return 0.5 * (self.Ie * y[..., 1] ** 2 + self.Iin * y[..., 2] ** 2 + self.Jo * y[..., 3] ** 2
                      + self.Mw * y[..., 5] ** 2)

    def spring_energy(self, y):
        y = np.asarray(y)
        return 0.5 * (self.K1 * y[..., 0] ** 2 + self.K2 * y[..., 4] ** 2)

    def forces(self, y, mode, d1, d2, F1, F2, throttle):
        """All torques and the mechanical accelerations in the given mode (scalars)."""
        th_in, we, win, wout, th_out, ww = y[:N_MECH]
        T_in = self.K1 * th_in + self.C1 * (we - win)
        T_out = self.K2 * th_out + self.C2 * (wout - ww)
        T_e = float(self.engine.torque(we, throttle))
        T_road = float(self.road_torque(ww))
        r1, r2, Iin = self.r1, self.r2, self.Iin
        if mode == 0:
            T1 = self.ck[0] * F1 * d1
            T2 = self.ck[1] * F2 * d2
            dwin = (T_in - T1 - T2) / Iin
            dwout = (r1 * T1 + r2 * T2 - T_out) / self.Jo
        elif mode == 1:
            T2 = self.ck[1] * F2 * d2
            dwout = (r1 * T_in + (r2 - r1) * T2 - T_out) / (self.Jo + r1 * r1 * Iin)
            dwin = r1 * dwout
            T1 = T_in - T2 - Iin * r1 * dwout
        elif mode == 2:
            T1 = self.ck[0] * F1 * d1
            dwout = (r2 * T_in + (r1 - r2) * T1 - T_out) / (self.Jo + r2 * r2 * Iin)
            dwin = r2 * dwout
            T2 = T_in - T1 - Iin * r2 * dwout
        else:
            raise ValueError(f"bad mode {mode}")
        dwe = (T_e - T_in) / self.Ie
        dww = (T_out - T_road) / self.Mw
        return dict(T_in=T_in, T_out=T_out, T_e=T_e, T_road=T_road, T_cl1=T1, T_cl2=T2,
                    dwe=dwe, dwin=dwin, dwout=dwout, dww=dww)

    def rhs(self, t, y, mode, d1, d2, F1, F2, throttle):
        f = self.forces(y, mode, d1, d2, F1, F2, throttle)
        _th_in, we, win, wout, _th_out, ww = y[:N_MECH]
        s1 = win - self.r1 * wout
        s2 = win - self.r2 * wout
        dy = np.empty(N_STATES)
        dy[0] = we - win
        dy[1] = f["dwe"]
        dy[2] = f["dwin"]
        dy[3] = f["dwout"]
        dy[4] = wout - ww
        dy[5] = f["dww"]
        dy[I_W1] = 0.0 if mode == 1 else abs(f["T_cl1"] * s1)
        dy[I_W2] = 0.0 if mode == 2 else abs(f["T_cl2"] * s2)
        dy[I_WE] = f["T_e"] * we
        dy[I_WD] = self.C1 * (we - win) ** 2 + self.C2 * (wout - ww) ** 2
        dy[I_WR] = f["T_road"] * ww
        return dy

    def project_lock(self, y, k):
        """Momentum-conserving projection onto omega_in = r_k omega_out (removes the SLIP_EPS)."""
        y = np.array(y, dtype=float)
        rk = self.r1 if k == 1 else self.r2
        wout = (rk * self.Iin * y[2] + self.Jo * y[3]) / (self.Jo + rk * rk * self.Iin)
        y[3] = wout
        y[2] = rk * wout
        return y


def quasi_steady_state(params: DDCTParams, odd_gear: int, even_gear: int, locked_clutch: int,
                       speed: float, throttle: float):
    """Rigid quasi-steady initial state (the env's start of a shift), the other clutch open.

    Returns (y0 of 6 states, clamp force of the locked clutch). Only used to exercise the
    reference on its own; the validation tests start from the integrator's reset state.
    """
    m = Model(params, odd_gear, even_gear)
    rk = m.r1 if locked_clutch == 1 else m.r2
    ww = speed / m.R
    wout = ww
    we = rk * wout
    T_e = float(m.engine.torque(we, throttle))
    T_road = float(m.road_torque(ww))
    J = rk * rk * (m.Ie + m.Iin) + m.Jo + m.Mw
    alpha = (rk * T_e - T_road) / J
    T_in = T_e - m.Ie * rk * alpha
    T_out = m.Mw * alpha + T_road
    T_cl = T_in - m.Iin * rk * alpha
    p = params
    cap = m.ck[locked_clutch - 1]
    F = min(max(1.3 * abs(T_cl) / cap, 0.03 * p.clutch_force_max), p.clutch_force_max)
    y0 = np.array([T_in / m.K1, we, we, wout, T_out / m.K2, ww])
    return y0, F


@dataclass
class RefResult:
    model: Model
    t: np.ndarray            # dense-ish: every accepted solver step, segment ends included
    y: np.ndarray            # (K, 11) states at t
    T_cl1: np.ndarray
    T_cl2: np.ndarray
    lock: np.ndarray         # mode at t (0, 1, 2)
    t_ctrl: np.ndarray       # control-step boundaries, (S+1,)
    y_ctrl: np.ndarray       # (S+1, 11) states at the boundaries (end of each step)
    lock_ctrl: np.ndarray
    events: list = field(default_factory=list)   # (time, kind)
    nfev: int = 0

    @property
    def friction_work1(self):
        return self.y_ctrl[:, I_W1]

    @property
    def friction_work2(self):
        return self.y_ctrl[:, I_W2]

    @property
    def friction_work(self):
        return self.y_ctrl[:, I_W1] + self.y_ctrl[:, I_W2]

    @property
    def v_ctrl(self):
        return self.model.R * self.y_ctrl[:, 5]

    def energy_residual(self):
        """Engine work - (d kinetic + d spring + friction + damper + road) at the end."""
        m, y0, y1 = self.model, self.y_ctrl[0], self.y_ctrl[-1]
        dE = (m.kinetic_energy(y1) - m.kinetic_energy(y0) + m.spring_energy(y1) - m.spring_energy(y0))
        losses = y1[I_W1] + y1[I_W2] + y1[I_WD] + y1[I_WR] - (y0[I_W1] + y0[I_W2] + y0[I_WD] + y0[I_WR])
        return (y1[I_WE] - y0[I_WE]) - dE - losses, y1[I_WE] - y0[I_WE]

    def kinds(self):
        return [k for _, k in self.events]

    def times(self, kind):
        return np.array([t for t, k in self.events if k == kind])


def simulate(params: DDCTParams, odd_gear: int, even_gear: int, y0, lock0: int, forces, throttle,
             control_dt: float = 0.01, rtol: float = 1e-9, max_step: float = 1e-3,
             slip_dir0=None) -> RefResult:
    """Run the hybrid reference over len(throttle) control steps.

    y0: the 6 mechanical states at t = 0; lock0: initial mode (0, 1 or 2); forces (S, 2) in N;
    throttle (S,). A locked clutch at t = 0 is projected onto its constraint. The slip
    directions of slipping clutches start as sign(slip) (slip_dir0 overrides them, needed
    only when a slip is exactly zero at t = 0).
    """
    m = Model(params, odd_gear, even_gear)
    forces = np.asarray(forces, dtype=float).reshape(-1, 2)
    throttle = np.asarray(throttle, dtype=float).reshape(-1)
    if forces.shape[0] != throttle.shape[0]:
        raise ValueError("forces and throttle must have one row per control step")
    y = np.zeros(N_STATES)
    y[:N_MECH] = np.asarray(y0, dtype=float)
    mode = int(lock0)
    if mode:
        y = m.project_lock(y, mode)
    s1, s2 = y[2] - m.r1 * y[3], y[2] - m.r2 * y[3]
    d = [1.0 if s1 >= 0 else -1.0, 1.0 if s2 >= 0 else -1.0]
    if slip_dir0 is not None:
        d = [float(slip_dir0[0]), float(slip_dir0[1])]

    # atol: angles ~1e-3 rad, speeds ~1e2 rad/s, works ~1e3 J
    atol = np.array([1e-12, 1e-9, 1e-9, 1e-10, 1e-12, 1e-10, 1e-7, 1e-7, 1e-6, 1e-6, 1e-6])
    ts, ys, T1s, T2s, modes = [], [], [], [], []
    t_ctrl = [0.0]
    y_ctrl = [y.copy()]
    lock_ctrl = [mode]
    events: list = []
    nfev = 0
    t = 0.0

    def record(tt, yy, md, F1, F2, thr):
        for ti, yi in zip(np.atleast_1d(tt), np.atleast_2d(yy), strict=False):
            f = m.forces(yi, md, d[0], d[1], F1, F2, thr)
            ts.append(ti)
            ys.append(yi.copy())
            T1s.append(f["T_cl1"])
            T2s.append(f["T_cl2"])
            modes.append(md)

    def constraint_torque(yy, k, F1, F2, thr):
        return m.forces(yy, k, d[0], d[1], F1, F2, thr)["T_cl1" if k == 1 else "T_cl2"]

    for step in range(throttle.size):
        F1, F2 = forces[step]
        thr = throttle[step]
        t_end = (step + 1) * control_dt
        # boundary check: a new force may no longer hold the lock
        if mode:
            Tc = constraint_torque(y, mode, F1, F2, thr)
            if abs(Tc) > m.cs[mode - 1] * (F1 if mode == 1 else F2):
                d[mode - 1] = 1.0 if Tc > 0 else -1.0
                events.append((t, f"unlock{mode}"))
                mode = 0
        record(t, y, mode, F1, F2, thr)
        guard = 0
        while t < t_end - 1e-15:
            guard += 1
            if guard > 200:
                raise RuntimeError(f"reference: too many events in step {step} at t={t}")
            md = mode
            dd = (d[0], d[1])
            evs, kinds = [], []
            for k in (1, 2):
                if md == k:
                    cap = m.cs[k - 1] * (F1 if k == 1 else F2)

                    def ev_unlock(tt, yy, *_args, k=k, cap=cap, dd=dd, F1=F1, F2=F2, thr=thr):
                        f = m.forces(yy, k, dd[0], dd[1], F1, F2, thr)
                        return cap - abs(f["T_cl1" if k == 1 else "T_cl2"])

                    evs.append(ev_unlock)
                    kinds.append(("unlock", k))
                else:
                    rk = m.r1 if k == 1 else m.r2
                    dk = dd[k - 1]

                    def ev_slip(tt, yy, *_args, rk=rk, dk=dk):
                        return dk * (yy[2] - rk * yy[3]) + SLIP_EPS

                    evs.append(ev_slip)
                    kinds.append(("slip", k))
            for e in evs:
                e.terminal = True
                e.direction = -1
            sol = solve_ivp(m.rhs, (t, t_end), y, method="Radau", rtol=rtol, atol=atol,
                            args=(md, dd[0], dd[1], F1, F2, thr), events=evs, max_step=max_step)
            nfev += sol.nfev
            if sol.status < 0:
                raise RuntimeError(f"reference solver failed: {sol.message}")
            if sol.status == 0:
                record(sol.t[1:], sol.y.T[1:], md, F1, F2, thr)
                t, y = t_end, sol.y[:, -1].copy()
                break
            # a terminal event: find which
            fired = [i for i, te in enumerate(sol.t_events) if te.size]
            i = min(fired, key=lambda i: sol.t_events[i][0])
            te, ye = sol.t_events[i][0], sol.y_events[i][0].copy()
            record(sol.t[1:-1], sol.y.T[1:-1], md, F1, F2, thr)
            record(te, ye, md, F1, F2, thr)
            kind, k = kinds[i]
            if kind == "unlock":
                Tc = constraint_torque(ye, k, F1, F2, thr)
                d[k - 1] = 1.0 if Tc > 0 else -1.0
                mode = 0
                events.append((te, f"unlock{k}"))
            elif md == 0:
                # slip k crossed zero with no clutch locked: lock if the static capacity holds
                yl = m.project_lock(ye, k)
                Tc = constraint_torque(yl, k, F1, F2, thr)
                if abs(Tc) <= m.cs[k - 1] * (F1 if k == 1 else F2):
                    mode = k
                    ye = yl
                    events.append((te, f"lock{k}"))
                else:
                    d[k - 1] = -d[k - 1]
                    events.append((te, f"reverse{k}"))
            else:
                # the slipping clutch's slip crossed zero while the other is locked
                d[k - 1] = -d[k - 1]
                events.append((te, f"reverse{k}"))
            t, y = te, ye
            record(t, y, mode, F1, F2, thr)
        t = t_end
        t_ctrl.append(t)
        y_ctrl.append(y.copy())
        lock_ctrl.append(mode)

    return RefResult(model=m, t=np.array(ts), y=np.array(ys), T_cl1=np.array(T1s), T_cl2=np.array(T2s),
                     lock=np.array(modes), t_ctrl=np.array(t_ctrl), y_ctrl=np.array(y_ctrl),
                     lock_ctrl=np.array(lock_ctrl), events=events, nfev=nfev)
