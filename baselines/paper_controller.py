"""The paper's gearshift controller (Section 4, Figs. 4-5) for batched observations.

Model feedforward (eq. 20 for the exchange of the clutch torques, eq. 21 for the engine
torque, the inverse engine map for the throttle, ``F = T / (n mu r_f)`` for the clutch
forces) plus PID feedback on the engine speed, written for the native vector env: one
``predict`` call serves all N sub-environments, each with its own phase, plan and integrator
state. It sees only observations and uses only the NOMINAL parameters.

``T0`` is the torque the old clutch carries at the shift command (engine torque estimate
minus the engine side's inertia torque). The road load at the wheel is estimated once from
the initial state (``T_road = r_old T0 - J_v a0 / R``) and gives the post-shift clutch torque
the pedal will produce; it is refreshed from nothing else (no truth is used).

Flow U, torque phase first: power-on upshift (``T0 > 0``), power-off upshift, power-off
downshift (``T0 < 0``).

1. TP: eq. 20 blend ``T_old = T0 (1 - S)``, ``T_new = T_n1 S`` (``S`` a smoothstep over the
   phase), the old clutch held locked with a margin, the engine torque by eq. 21 so that the
   old clutch carries exactly ``T_old`` (PID on the old clutch's slip catches a flare).
   ``T_n1 = T0 r_old / r_new`` keeps the output torque; where the engine cannot feed that
   (high pedal) ``T_n1`` is capped at its reach and the phase is stretched so that the
   output-torque dip stays within the jerk budget. Upshifts raise ``T_n1`` to what the
   inertia phase needs to end within ``t_ipn`` (power-off upshifts: ``t_ipn_off``).
2. IP(new): old clutch open; the new clutch torque ramps ``T_n1 -> T_n2`` (``T_n2`` between
   the post-shift clutch torque and ``T_n1``, gain ``hold``); the engine speed is driven to
   the new disc speed along a reference planned from the engine's torque headroom (closed
   throttle for an upshift, which also minimises the friction work), by eq. 21 feedforward
   plus PID on engine speed through the throttle. Where the engine saturates, the excess
   goes to the clutch torque (the slip loop on the clutch). Soft landing: the planned slip
   rate goes to zero at synchronism, then the slip crosses zero at ``land_rate``, and the
   clutch locks without a shock.

Flow D, inertia phase first: power-on downshift.

1. IP(old): the old clutch slips at ``T_old`` (lowered by a bounded dip where the engine
   lacks torque headroom), the engine is raised to the new disc speed by eq. 21 + PID, the
   new clutch is pre-filled to a small capacity near the end, and locks at the soft landing.
2. TP(lock): new clutch locked (held with a margin), eq. 20 exchange: ``T_old -> 0`` while the
   engine torque goes to the pedal's, the output torque moving smoothly to its post-shift value.

Both flows end with HB: the new clutch's force ramps to its clamp (it is locked, so the ramp
does nothing to the torque), the throttle goes back to the pedal along a smoothstep in engine
torque, then DONE (hold: clamp, old clutch open, throttle = pedal).

Clutch torque estimate: during an inertia phase, the engine-side balance over the last step
(``T_c = T_e - I_e dw_e/dt - I_in dw_in/dt``) against the nominal torque of the applied force gives a
running friction ratio per clutch (``k_mu``, reset to 1 each shift) that the torque-to-force
conversion uses, so that a clutch whose friction is off nominal still lands softly.

``time_scale`` multiplies every phase duration (and divides the jerk budget, so that the
durations derived from it scale too); durations set by what the engine can physically do
(its torque headroom) are not shortened, and a deadline shortens the late phases of slow plans
so that they end inside the 2.0 s episode. Gains: ``PaperGains``, defaults frozen
(``baselines/README.md``).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from baselines.observations import CONTROL_DT, as_batch, new_episodes
from ddct_gym.engine import EngineMap
from ddct_gym.env import action_from_commands
from ddct_gym.observation import INDEX, decode
from ddct_gym.params import DDCTParams

TP, IPN, IPO, TPL, HB, DONE = 1, 2, 3, 4, 5, 6
PHASE_NAMES = {0: "-", TP: "TP", IPN: "IP(new)", IPO: "IP(old)", TPL: "TP(lock)", HB: "hand-back", DONE: "done"}

# The time_scale settings that trace the controller's jerk-versus-friction-work front (every
# one completes every shift of the suites); evaluate.py --front sweeps them.
FRONT_TIME_SCALES = (0.3, 0.35, 0.4, 0.45, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.25, 1.6, 2.0)

_G = 81  # grid points of an inertia-phase plan over tau in [0, 1]
_TAU = np.linspace(0.0, 1.0, _G)


@dataclass(frozen=True)
class PaperGains:
    """Gains and timings of ``PaperController`` (frozen defaults; see baselines/README.md)."""

    # nominal phase durations (s), multiplied by time_scale
    t_tp: float = 0.15          # torque phase of flow U (minimum; stretched by the jerk budget)
    t_ipn: float = 0.7          # power-on upshift inertia phase: sets the floor of T_n1
    t_ipn_off: float = 0.9      # ... power-off upshift
    t_ipn_down: float = 0.3     # power-off downshift inertia phase (engine blip)
    t_ipo: float = 0.35         # flow D inertia phase (minimum)
    t_tpl: float = 0.3          # flow D torque phase (minimum; stretched by the jerk budget)
    t_hb: float = 0.15           # throttle hand-back after the lock (minimum; jerk budget)
    t_clamp: float = 0.1        # clamp ramp of the new clutch after the lock
    deadline: float = 1.7       # s: latest planned end of the hand-back (the episode ends at 2.0 s)
    jerk_budget: float = 2.25    # m/s^3: phases with big output-torque changes are stretched to it
    # torque plan
    hold: float = 0.36          # T_n2 = T_post + hold (T_n1 - T_post): share of the drop left to HB
    hold_off: float = 1.0       # ... for power-off upshifts
    margin_hi: float = 3.0      # N m kept below full load in plans
    margin_lo: float = 2.0      # N m kept above closed-throttle drag in plans
    ip_slack: float = 0.05      # inertia phase at least (1 + slack) x its shortest feasible time
    t_ip_min: float = 0.25      # s, shortest inertia phase (a soft landing needs time), x time_scale
    t_ip_max: float = 1.2       # s, cap of an inertia phase
    ramp_in: float = 0.05       # window of the speed plan: rise over the first share of the phase
    ramp_out: float = 0.2       # ... and fall over the last share (soft landing)
    t_land: float = 0.18        # s: the fall (soft landing) lasts at least this long
    t_release: float = 0.0      # s: flow D, old clutch from its clamp to the plan over this (0: at once)
    land_rate: float = 2.0      # rad/s^2: slip rate past synchronism (the clutch locks at it)
    dip_share: float = 0.5      # flow D: the old-clutch dip reaches its depth over this share of IP
    prefill: float = 4.0        # N m: new-clutch capacity at the end of the flow-D inertia phase
    prefill_share: float = 0.3  # ... reached over this last share of the phase
    # clutch holding
    hold_margin: float = 1.3    # locked clutch: capacity = margin x torque + offset
    hold_offset: float = 8.0    # N m
    clamp_margin: float = 1.6   # after the lock: clamp = margin x max(|T_lock|, pedal torque) + offset
    clamp_offset: float = 20.0  # N m
    # PID on engine speed (N m per rad/s, N m per rad, N m per rad/s^2)
    kp: float = 6.0
    ki: float = 12.5
    kd: float = 0.0
    i_limit: float = 40.0       # N m, integrator clamp
    lock_tol: float = 0.02      # rad/s: |slip| below this is taken as locked
    mu_gain: float = 0.25       # filter gain of the clutch friction estimate (0: off)
    mu_min_torque: float = 8.0  # N m: estimate only from a slipping clutch carrying at least this
    shape: str = "quintic"      # smoothstep of the torque ramps: "cubic" or "quintic"

    def replace(self, **kw: Any) -> PaperGains:
        vals = {f.name: getattr(self, f.name) for f in fields(self)}
        unknown = set(kw) - set(vals)
        if unknown:
            raise ValueError(f"unknown gain(s) {sorted(unknown)}")
        vals.update(kw)
        return PaperGains(**vals)


def _smooth(x: np.ndarray, shape: str) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    if shape == "cubic":
        return x * x * (3.0 - 2.0 * x)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def _peak(shape: str) -> float:
    """Peak slope of the smoothstep (ratio of peak to mean rate)."""
    return 1.5 if shape == "cubic" else 1.875


def _interp_rows(tau: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Row-wise linear interpolation of ``grid`` (n, G) on _TAU at ``tau`` (n,)."""
    x = np.clip(tau, 0.0, 1.0) * (_G - 1)
    k = np.minimum(x.astype(int), _G - 2)
    f = x - k
    rows = np.arange(grid.shape[0])
    return grid[rows, k] * (1.0 - f) + grid[rows, k + 1] * f


class PaperController:
    """The paper's controller; SB3-style ``predict`` on batched observations (module doc).

    ``time_scale`` (> 0) multiplies every phase duration: < 1 more aggressive (more jerk, less
    friction work), > 1 gentler. ``params``: the nominal parameters of the model-based parts.
    ``gains``: a ``PaperGains``; keyword arguments override single gains.
    """

    def __init__(self, time_scale: float = 1.0, params: DDCTParams | None = None,
                 gains: PaperGains | None = None, **gain_overrides: Any) -> None:
        if not (np.isfinite(time_scale) and time_scale > 0):
            raise ValueError(f"time_scale must be > 0, got {time_scale!r}")
        self.time_scale = float(time_scale)
        self.params = p = params if params is not None else DDCTParams()
        g = gains or PaperGains()
        self.gains = g = g.replace(**gain_overrides) if gain_overrides else g
        if g.shape not in ("cubic", "quintic"):
            raise ValueError("gains.shape must be 'cubic' or 'quintic'")
        self.engine = EngineMap(p)
        self.inertia = p.inertia_engine + p.inertia_input
        self.torque_per_newton = p.n_surfaces * p.mu_kinetic * np.array([p.friction_radius_cl1, p.friction_radius_cl2])
        self.force_max = p.clutch_force_max
        self._ratios = np.array([p.ratio(k) for k in range(1, 7)])
        self._R = p.wheel_radius
        rise = _smooth(_TAU / max(g.ramp_in, 1e-6), "cubic")
        fall = 1.0 - _smooth((_TAU - (1.0 - g.ramp_out)) / max(g.ramp_out, 1e-6), "cubic")
        self._window = rise * fall
        self._sm_grid = _smooth(_TAU, g.shape)
        self._n = 0

    # ------------------------------------------------------------------ state
    def _alloc(self, n: int) -> None:
        self._n = n
        names = ("t0", "dur", "r_old", "r_new", "pedal", "T0", "T_road", "J_v", "Tn1", "Tn2", "To1",
                 "sig0", "dsig", "sgn_new", "T_lock", "F_lock", "F_clamp", "integ", "last_te", "F_init")
        for k in names:
            setattr(self, k, np.zeros(n))
        self.phase = np.zeros(n, dtype=int)
        self.c_old = np.zeros(n, dtype=int)  # 0: CL1, 1: CL2
        self.up = np.zeros(n, dtype=bool)
        self.last_time = np.full(n, np.inf)
        self.ts = np.full(n, self.time_scale)  # per sub-env: replan() may set its own
        self.release = np.full(n, self.gains.t_release)  # likewise
        self.k_mu = np.ones((n, 2))        # estimated friction / nominal friction, per clutch
        self.prev_raw = np.zeros((n, len(INDEX)))
        self.prev_phase = np.zeros(n, dtype=int)
        self.b_grid = np.zeros((n, _G))
        self.B_grid = np.zeros((n, _G))
        self.c_grid = np.zeros((n, _G))  # planned torque of the slipping clutch over tau
        self._state_names = [k for k, v in vars(self).items() if isinstance(v, np.ndarray) and v.shape[:1] == (n,)
                             and not k.startswith("_")]

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Forget the plans of the sub-envs in ``mask`` (all if None): they start over."""
        if self._n:
            m = slice(None) if mask is None else np.asarray(mask, dtype=bool)
            self.phase[m] = 0

    # -------------------------------------------------------------- helpers
    def _mass(self, idx: np.ndarray, r: np.ndarray, locked: bool) -> np.ndarray:
        """Output torque per m/s^2 of vehicle acceleration, (J_v [+ I_eng r^2]) / R, N m s^2/m:
        a change dT of clutch torque in ratio r changes the acceleration by r dT / mass."""
        j = self.J_v[idx] + (self.inertia * r * r if locked else 0.0)
        return j / self._R

    def _post_clutch(self, idx: np.ndarray, te: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Clutch torque in gear ratio ``r`` (locked) with engine torque ``te`` and the road load."""
        jv, troad, inert = self.J_v[idx], self.T_road[idx], self.inertia
        return (te + inert * r * troad / jv) / (1.0 + inert * r * r / jv)

    def _cap(self, torque: np.ndarray, clutch: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Force (N) for clutch torque capacity ``|torque|`` on clutch ``clutch`` (0/1) of sub-envs
        ``rows``: the nominal friction model times the running friction estimate."""
        per_newton = self.torque_per_newton[clutch] * self.k_mu[rows, clutch]
        return np.minimum(np.abs(torque) / per_newton, self.force_max)

    def _speeds(self, x: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(engine speed, old disc speed, new disc speed) of observation rows ``x`` of ``idx``."""
        c_old = self.c_old[idx]
        w_cl = x[:, [INDEX["omega_cl1"], INDEX["omega_cl2"]]]
        rows = np.arange(x.shape[0])
        return x[:, INDEX["omega_e"]], w_cl[rows, c_old], w_cl[rows, 1 - c_old]

    def _enter(self, idx: np.ndarray, x: np.ndarray, phase: int, dur: np.ndarray) -> None:
        self.phase[idx] = phase
        self.t0[idx] = x[:, INDEX["time"]]
        self.dur[idx] = dur

    # ------------------------------------------------------------------ plans
    def _start(self, idx: np.ndarray, raw: np.ndarray) -> None:
        """Plan the shift of sub-envs ``idx`` at the command (t = 0)."""
        p = self.params
        x = raw[idx]
        r_old, r_new = x[:, INDEX["ratio_old"]], x[:, INDEX["ratio_new"]]
        gear = np.abs(r_old[:, None] - self._ratios[None, :]).argmin(axis=1) + 1
        self.c_old[idx] = np.where(gear % 2 == 1, 0, 1)
        self.r_old[idx], self.r_new[idx] = r_old, r_new
        self.up[idx] = r_new < r_old
        self.pedal[idx] = x[:, INDEX["pedal"]]
        j_o = (p.inertia_output + p.final_drive**2 * (p.inertia_odd_gear + p.inertia_even_gear)
               + p.inertia_cl1 * np.where(gear % 2 == 1, r_old, r_new) ** 2
               + p.inertia_cl2 * np.where(gear % 2 == 1, r_new, r_old) ** 2)
        self.J_v[idx] = p.vehicle_mass * self._R**2 + p.inertia_wheel + j_o
        a0 = x[:, INDEX["accel"]]
        T0 = x[:, INDEX["T_e_est"]] - self.inertia * r_old * a0 / self._R
        self.T0[idx] = T0
        self.T_road[idx] = r_old * T0 - self.J_v[idx] * a0 / self._R
        self.integ[idx] = 0.0
        self.last_te[idx] = 0.0  # as at allocation: nothing of the previous shift carries over
        self.k_mu[idx] = 1.0
        self.F_init[idx] = np.where(self.c_old[idx] == 0, x[:, INDEX["F1"]], x[:, INDEX["F2"]])
        flow_d = (~self.up[idx]) & (T0 > 0.0)
        iu, idd = idx[~flow_d], idx[flow_d]
        self.sgn_new[iu] = np.where(self.up[iu], 1.0, -1.0)
        self.sgn_new[idd] = -1.0
        if iu.size:
            self._plan_tp(iu, raw)
        if idd.size:
            self._plan_ipo(idd, raw)

    def _plan_tp(self, idx: np.ndarray, raw: np.ndarray) -> None:
        """Flow U torque phase: eq. 20 blend from T0 to T_n1."""
        g = self.gains
        ts = self.ts[idx]
        x = raw[idx]
        we, _, w_new = self._speeds(x, idx)
        T0, r_o, r_n, up = self.T0[idx], self.r_old[idx], self.r_new[idx], self.up[idx]
        drag_new, full_new = self.engine.torque_range(w_new)
        _, full_now = self.engine.torque_range(we)
        t_max = np.minimum(full_now, full_new) - g.margin_hi
        eq20 = T0 * r_o / r_n
        # upshifts: the clutch torque the inertia phase needs to finish in its nominal time
        t_ip = ts * np.where(T0 > 0, g.t_ipn, g.t_ipn_off)
        w_mean = np.trapezoid(self._window, _TAU)
        sigma0 = np.abs(we - w_new)
        t_lo = (1.0 + g.ip_slack) * self.inertia * sigma0 / (t_ip * w_mean) + drag_new + g.margin_lo
        tn1 = np.where(up, np.clip(np.maximum(eq20, t_lo), 0.0, np.maximum(t_max, 0.0)), np.minimum(eq20, 0.0))
        self.Tn1[idx] = tn1
        d_out = np.abs(r_o * T0 - r_n * tn1)
        t_j = _peak(g.shape) * d_out / (self._mass(idx, r_n, False) * g.jerk_budget)
        self._enter(idx, x, TP, ts * np.maximum(g.t_tp, t_j))

    def _ip_plan(self, idx: np.ndarray, c_grid: np.ndarray, bound: np.ndarray, direction: np.ndarray,
                 dsig: np.ndarray, t_des: np.ndarray, t_rise: float | np.ndarray = 0.0) -> np.ndarray:
        """Speed plan of an inertia phase (rate shape b over tau, its integral B); returns its duration.

        ``direction`` +1: the engine goes up (torque headroom ``bound - T_c``), -1: down
        (``T_c - bound``). The speed change goes where the headroom is, inside a window that
        starts and ends softly; the duration is the shortest the headroom allows (plus slack),
        or ``t_des`` if longer.
        """
        g = self.gains
        head = np.maximum(np.where(direction[:, None] > 0, bound[:, None] - c_grid, c_grid - bound[:, None]), 1.0)
        t_des = np.maximum(t_des, self.ts[idx] * g.t_ip_min)
        dur = np.full(idx.size, 0.5)
        for _ in range(3):  # the window depends on the duration (a landing of at least t_land)
            share = np.clip(np.maximum(g.ramp_out, g.t_land / dur), 0.0, 0.6)[:, None]
            share_in = np.clip(np.maximum(g.ramp_in, t_rise / dur), 1e-6, 0.4)[:, None]
            rise = _smooth(_TAU[None, :] / share_in, "cubic")
            window = rise * (1.0 - _smooth((_TAU[None, :] - (1.0 - share)) / share, "cubic"))
            wa = window * head
            integral = np.trapezoid(wa, _TAU, axis=1)
            t_min = (1.0 + g.ip_slack) * self.inertia * np.abs(dsig) / integral
            dur = np.minimum(np.maximum(t_des, t_min), g.t_ip_max)
        b = wa / integral[:, None]
        B = np.concatenate((np.zeros((b.shape[0], 1)),
                            np.cumsum(0.5 * (b[:, 1:] + b[:, :-1]) * np.diff(_TAU)[None, :], axis=1)), axis=1)
        B /= B[:, -1:]
        self.b_grid[idx], self.B_grid[idx], self.c_grid[idx] = b, B, c_grid
        return dur

    def _plan_ipn(self, idx: np.ndarray, raw: np.ndarray) -> None:
        """Flow U inertia phase on the new clutch (old open), T_n1 -> T_n2."""
        g = self.gains
        ts = self.ts[idx]
        x = raw[idx]
        we, _, w_new = self._speeds(x, idx)
        up, Tn1, r_n = self.up[idx], self.Tn1[idx], self.r_new[idx]
        drag_new, full_new = self.engine.torque_range(w_new)
        _, full_now = self.engine.torque_range(we)
        t_post = self._post_clutch(idx, self.engine.torque(w_new, self.pedal[idx]), r_n)
        Tn2 = t_post + np.where(self.T0[idx] > 0, g.hold, g.hold_off) * (Tn1 - t_post)
        Tn2 = np.where(up, np.maximum(Tn2, 1.0), np.minimum(Tn2, -1.0))
        self.Tn2[idx] = Tn2
        c_grid = Tn1[:, None] + (Tn2 - Tn1)[:, None] * self._sm_grid[None, :]
        sig0 = we - w_new
        direction = np.where(up, -1.0, 1.0)
        bound = np.where(direction > 0, np.minimum(full_now, full_new) - g.margin_hi, drag_new + g.margin_lo)
        t_des = np.where(up, 0.0, ts * g.t_ipn_down)  # upshifts: as fast as the plan allows (least work)
        self.sig0[idx], self.dsig[idx] = sig0, -sig0
        self._enter(idx, x, IPN, self._ip_plan(idx, c_grid, bound, direction, -sig0, t_des))

    def _plan_ipo(self, idx: np.ndarray, raw: np.ndarray) -> None:
        """Flow D inertia phase on the old clutch: the engine up to the new disc speed."""
        g = self.gains
        ts = self.ts[idx]
        x = raw[idx]
        we, _, w_new = self._speeds(x, idx)
        T0, r_o = self.T0[idx], self.r_old[idx]
        _, full_now = self.engine.torque_range(we)
        _, full_new = self.engine.torque_range(w_new)
        t_hi = np.minimum(full_now, full_new) - g.margin_hi
        dsig = w_new - we  # > 0
        need = (1.0 + g.ip_slack) * self.inertia * dsig
        phi = g.dip_share
        s_phi = _smooth(_TAU / phi, g.shape)
        w_mean = np.trapezoid(self._window, _TAU)
        ws_mean = np.trapezoid(self._window * s_phi, _TAU)
        k = np.arange(40)
        t_c = ts[:, None] * g.t_ipo * (1.0 + 0.08 * k)[None, :]  # candidate durations
        head0 = (t_hi - T0)[:, None]
        dip_need = np.maximum(0.0, (need[:, None] / t_c - w_mean * head0) / ws_mean)
        j_eff = (g.jerk_budget / ts)[:, None]
        dip_max = np.minimum(np.maximum(T0 - 2.0, 0.0)[:, None],
                             j_eff * self._mass(idx, r_o, False)[:, None] * phi * t_c / (_peak(g.shape) * r_o[:, None]))
        ok = dip_need <= dip_max
        first = np.where(ok.any(axis=1), ok.argmax(axis=1), k[-1])
        rows = np.arange(idx.size)
        dip = np.minimum(dip_need[rows, first], dip_max[rows, first])
        c_grid = T0[:, None] - dip[:, None] * s_phi[None, :]
        self.To1[idx] = T0 - dip
        self.sig0[idx], self.dsig[idx] = we - w_new, dsig
        self._enter(idx, x, IPO, self._ip_plan(idx, c_grid, t_hi, np.ones(idx.size), dsig, t_c[rows, first],
                                                   self.release[idx]))

    def _plan_tpl(self, idx: np.ndarray, raw: np.ndarray) -> None:
        """Flow D torque phase, new clutch locked: T_old T_o1 -> 0, output to its post-shift value."""
        g = self.gains
        ts = self.ts[idx]
        x = raw[idx]
        _, _, w_new = self._speeds(x, idx)
        r_o, r_n = self.r_old[idx], self.r_new[idx]
        self.Tn2[idx] = t_post = self._post_clutch(idx, self.engine.torque(w_new, self.pedal[idx]), r_n)
        d_out = np.abs(r_n * t_post - r_o * self.To1[idx])
        t_j = _peak(g.shape) * d_out / (self._mass(idx, r_n, True) * g.jerk_budget)
        late = g.deadline - x[:, INDEX["time"]] - 0.2  # leave room for a short hand-back
        self._enter(idx, x, TPL, np.minimum(ts * np.maximum(g.t_tpl, t_j), np.maximum(late, 0.15)))

    def _plan_hb(self, idx: np.ndarray, raw: np.ndarray) -> None:
        """Hand-back after the lock: throttle to the pedal, new clutch to its clamp."""
        g = self.gains
        ts = self.ts[idx]
        x = raw[idx]
        we = x[:, INDEX["omega_e"]]
        r_n = self.r_new[idx]
        t_lock = self.last_te[idx]
        pedal = self.pedal[idx]
        t_ped = self.engine.torque(we, pedal)
        _, full = self.engine.torque_range(we)
        d_out = np.abs(r_n * (t_ped - t_lock))
        t_j = _peak(g.shape) * d_out / (self._mass(idx, r_n, True) * g.jerk_budget)
        self.T_lock[idx] = t_lock
        c_new = 1 - self.c_old[idx]
        self.F_lock[idx] = np.where(c_new == 0, x[:, INDEX["F1"]], x[:, INDEX["F2"]])
        clamp = g.clamp_margin * np.maximum(np.abs(t_lock), np.maximum(np.abs(t_ped), full * pedal)) + g.clamp_offset
        self.F_clamp[idx] = np.maximum(self._cap(clamp, c_new, idx), self.F_lock[idx])
        late = g.deadline - x[:, INDEX["time"]]
        self._enter(idx, x, HB, np.minimum(ts * np.maximum(g.t_hb, t_j), np.maximum(late, 0.1)))

    # --------------------------------------------------------------- predict
    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Absolute-mode actions (N, 3) float32 for observations (N, 18); (3,) for one (18,).

        A sub-env starts a new shift plan when ``episode_start`` says so, or when its time
        since the shift command is 0 or went backwards (an autoreset), or on the first call.
        """
        obs, single = as_batch(observation)
        n = obs.shape[0]
        if n != self._n:
            self._alloc(n)
        raw = decode(obs)
        t = raw[:, INDEX["time"]]
        new = new_episodes(t, self.last_time, self.phase == 0, episode_start)
        self.last_time = t.copy()
        if new.any():
            self._start(np.flatnonzero(new), raw)
        if self.gains.mu_gain > 0:
            self._estimate(raw, ~new)
        force, throttle = self._step(raw, t)
        self.prev_raw = raw
        self.prev_phase = self.phase.copy()
        action = action_from_commands(force, throttle, self.force_max)
        return (action[0] if single else action), state

    def replan(self, observation: np.ndarray, mask: np.ndarray, time_scale: np.ndarray,
               release: np.ndarray | None = None) -> np.ndarray:
        """Start the shifts of the sub-envs in ``mask`` over, each with its own ``time_scale``
        (and, if given, its own ``t_release``, s).

        ``observation`` is the batch the last ``predict`` saw (their first of the episode).
        Returns their first actions (rows outside ``mask`` are zeros); every other sub-env's
        plan and integrator state is left exactly as it was.
        """
        obs, _ = as_batch(observation)
        mask = np.asarray(mask, dtype=bool)
        time_scale = np.broadcast_to(np.asarray(time_scale, dtype=float), mask.shape)
        if obs.shape[0] != self._n or mask.shape != (self._n,):
            raise ValueError("replan needs the batch of the last predict and a mask of its size")
        if not (np.isfinite(time_scale[mask]).all() and (time_scale[mask] > 0).all()):
            raise ValueError("time_scale must be finite and > 0")
        if release is not None:
            release = np.broadcast_to(np.asarray(release, dtype=float), mask.shape)
            if not (np.isfinite(release[mask]).all() and (release[mask] >= 0).all()):
                raise ValueError("release must be finite and >= 0")
        saved = {k: getattr(self, k).copy() for k in self._state_names}
        self.ts[mask] = time_scale[mask]
        if release is not None:
            self.release[mask] = release[mask]
        action, _ = self.predict(obs, episode_start=mask)
        for k, v in saved.items():
            getattr(self, k)[~mask] = v[~mask]
        return np.where(mask[:, None], action, 0.0).astype(np.float32)

    # ------------------------------------------------------------- estimate
    def _estimate(self, raw: np.ndarray, ok: np.ndarray) -> None:
        """Update the friction estimate of the clutch that slipped alone over the last step.

        Engine-side balance over the step: ``T_c = T_e - I_e dw_e/dt - I_in dw_in/dt`` (the
        flywheel speed is disc speed plus slip), compared with the nominal torque of the
        applied force. Only in the inertia phases, where one clutch carries the torque.
        """
        g, p = self.gains, self.params
        prev, ph = self.prev_raw, self.prev_phase
        ok = ok & ((ph == IPN) | (ph == IPO))
        if not ok.any():
            return
        n = raw.shape[0]
        rows = np.arange(n)
        we, we0 = raw[:, INDEX["omega_e"]], prev[:, INDEX["omega_e"]]
        cl = [INDEX["omega_cl1"], INDEX["omega_cl2"]]
        sl = [INDEX["slip1"], INDEX["slip2"]]
        w_in = raw[:, cl[0]] + raw[:, sl[0]]
        w_in0 = prev[:, cl[0]] + prev[:, sl[0]]
        te = self.engine.torque(0.5 * (we + we0), raw[:, INDEX["throttle"]])
        t_c = te - (p.inertia_engine * (we - we0) + p.inertia_input * (w_in - w_in0)) / CONTROL_DT
        slips, slips0 = raw[:, sl], prev[:, sl]
        nominal = raw[:, [INDEX["T_cl1_est"], INDEX["T_cl2_est"]]] * np.sign(slips)
        c = np.where(ph == IPN, 1 - self.c_old, self.c_old)  # the clutch that carries the torque
        other = 1 - c
        t_c = t_c - nominal[rows, other] * self.k_mu[rows, other]
        nom = nominal[rows, c]
        use = ok & (np.abs(nom) > g.mu_min_torque) & (np.abs(slips[rows, c]) > 2.0) & \
            (np.abs(slips0[rows, c]) > 2.0) & (np.sign(slips[rows, c]) == np.sign(slips0[rows, c]))
        if use.any():
            sample = np.clip(t_c[use] / nom[use], 0.6, 1.6)
            k = self.k_mu[rows[use], c[use]]
            self.k_mu[rows[use], c[use]] = k + g.mu_gain * (sample - k)

    # ------------------------------------------------------------------ step
    def _transitions(self, raw: np.ndarray, t: np.ndarray, locked_new: np.ndarray) -> None:
        g = self.gains

        def tau() -> np.ndarray:
            return (t - self.t0) / np.maximum(self.dur, 1e-6)

        m = (self.phase == TP) & (tau() >= 1.0)
        if m.any():
            self._plan_ipn(np.flatnonzero(m), raw)
        m = (self.phase == IPO) & (tau() > 0.5) & locked_new
        if m.any():
            self._plan_tpl(np.flatnonzero(m), raw)
        m = (((self.phase == IPN) & (tau() > 0.3)) | ((self.phase == TPL) & (tau() >= 1.0))) & locked_new
        if m.any():
            self._plan_hb(np.flatnonzero(m), raw)
        m = (self.phase == HB) & (tau() >= 1.0) & ((t - self.t0) >= g.t_clamp)
        self.phase[m] = DONE

    def _step(self, raw: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        g = self.gains
        n = raw.shape[0]
        rows = np.arange(n)
        w_cl = raw[:, [INDEX["omega_cl1"], INDEX["omega_cl2"]]]
        slips = raw[:, [INDEX["slip1"], INDEX["slip2"]]]
        c_old = self.c_old
        c_new = 1 - c_old
        we = raw[:, INDEX["omega_e"]]
        w_new = w_cl[rows, c_new]
        s_old, s_new = slips[rows, c_old], slips[rows, c_new]
        locked_new = np.abs(s_new) < g.lock_tol
        accel = raw[:, INDEX["accel"]]
        R = self._R
        self._transitions(raw, t, locked_new)

        ph = self.phase
        tau = (t - self.t0) / np.maximum(self.dur, 1e-6)
        S = _smooth(tau, g.shape)
        T_old = np.zeros(n)           # planned clutch torques (signed, N m)
        T_new = np.zeros(n)
        err = np.zeros(n)             # PID error on engine speed (rad/s)
        ff_rate = np.zeros(n)         # planned engine acceleration (rad/s^2)
        absorb = np.zeros(n, dtype=int)  # planned torque taking the engine's saturation excess: 1 old, 2 new

        m = ph == TP
        if m.any():
            T_old[m] = self.T0[m] * (1.0 - S[m])
            T_new[m] = self.Tn1[m] * S[m]
            ff_rate[m] = self.r_old[m] * accel[m] / R
            err[m] = -s_old[m]

        m = (ph == IPN) | (ph == IPO)
        if m.any():
            idx = np.flatnonzero(m)
            ta = tau[m]
            inside = ta <= 1.0
            c = np.where(inside, _interp_rows(ta, self.c_grid[idx]), self.c_grid[idx, -1])
            ta_mid = ta + 0.5 * CONTROL_DT / self.dur[m]  # the command holds over the coming step
            b = _interp_rows(ta_mid, self.b_grid[idx])
            B = np.where(inside, _interp_rows(ta, self.B_grid[idx]), 1.0)
            dsig, dur = self.dsig[m], self.dur[m]
            land = np.sign(dsig)
            past = np.maximum(t[m] - self.t0[m] - dur, 0.0)
            sig_ref = self.sig0[m] + dsig * B + land * g.land_rate * past
            rate = np.where(ta_mid <= 1.0, dsig * b / dur, land * g.land_rate)
            err[m] = sig_ref - (we[m] - w_new[m])
            ff_rate[m] = rate + self.r_new[m] * accel[m] / R
            ipn = ph[m] == IPN
            # flow D: pre-fill the new clutch near the end (its slip is negative: it pulls up)
            pre = g.prefill * _smooth((ta - (1.0 - g.prefill_share)) / g.prefill_share, "cubic")
            T_new[m] = np.where(ipn, c, -pre)
            T_old[m] = np.where(ipn, 0.0, c)
            absorb[m] = np.where(ipn, 2, 1)

        m = ph == TPL
        if m.any():
            To = self.To1[m] * (1.0 - S[m])
            req = self.r_old[m] * self.To1[m] + (self.r_new[m] * self.Tn2[m] - self.r_old[m] * self.To1[m]) * S[m]
            T_old[m] = To
            T_new[m] = (req - self.r_old[m] * To) / self.r_new[m]
            ff_rate[m] = self.r_new[m] * accel[m] / R
            err[m] = -s_new[m]

        # engine torque: eq. 21 feedforward + PID; saturation excess to the slipping clutch
        pid = (ph >= TP) & (ph <= TPL)
        self.integ = np.where(pid, np.clip(self.integ + g.ki * err * CONTROL_DT, -g.i_limit, g.i_limit), 0.0)
        u = np.where(pid, g.kp * err + self.integ, 0.0)
        te_need = T_old + T_new + self.inertia * ff_rate + u
        t_min, t_max = self.engine.torque_range(we)
        te_cmd = np.clip(te_need, t_min, t_max)
        excess = te_cmd - te_need
        sgn_old = np.where(self.T0 >= 0, 1.0, -1.0)
        T_new = np.where(absorb == 2, self.sgn_new * np.maximum(self.sgn_new * (T_new + excess), 0.0), T_new)
        T_old = np.where(absorb == 1, sgn_old * np.maximum(sgn_old * (T_old + excess), 0.0), T_old)

        F_old = self._cap(T_old, c_old, rows)
        F_new = self._cap(T_new, c_new, rows)
        m = ph == TP  # old clutch held locked with a margin that vanishes at the end of the phase
        F_old[m] = self._cap(g.hold_margin * np.abs(T_old[m]) + g.hold_offset * (1.0 - S[m]), c_old[m], rows[m])
        m = ph == IPO  # release the old clutch from its clamp to the plan, not in one step
        m &= self.release > 0
        if m.any():
            fade = 1.0 - _smooth((t[m] - self.t0[m]) / self.release[m], "cubic")
            F_old[m] = F_old[m] + np.maximum(self.F_init[m] - F_old[m], 0.0) * fade
        m = ph == TPL  # new clutch held locked
        hold_new = g.hold_margin * np.abs(T_new[m] + self.inertia * ff_rate[m]) + g.hold_offset
        F_new[m] = self._cap(hold_new, c_new[m], rows[m])
        te = te_cmd
        direct = np.zeros(n, dtype=bool)
        m = ph == HB
        if m.any():
            t_ped = self.engine.torque(we[m], self.pedal[m])
            te = te.copy()
            te[m] = self.T_lock[m] + (t_ped - self.T_lock[m]) * S[m]
            direct[m] = tau[m] >= 1.0
            k = _smooth((t[m] - self.t0[m]) / g.t_clamp, "cubic")
            F_new[m] = self.F_lock[m] + (self.F_clamp[m] - self.F_lock[m]) * k
            F_old[m] = 0.0
        m = ph == DONE
        direct |= m
        F_new[m] = self.F_clamp[m]
        F_old[m] = 0.0
        F = np.zeros((n, 2))
        F[rows, c_old] = F_old
        F[rows, c_new] = F_new
        throttle = np.where(direct, self.pedal, self.engine.throttle_for_torque(we, te))
        self.last_te = np.where(pid, te_cmd, self.last_te)
        return F, throttle

    def phase_names(self) -> list[str]:
        """Current phase of every sub-env, by name (for traces and debugging)."""
        return [PHASE_NAMES.get(int(k), "?") for k in self.phase]
