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

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from baselines.observations import CONTROL_DT, as_batch, new_episodes
from baselines.shift_frame import in_shift_frame
from ddct_gym.engine import EngineMap
from ddct_gym.env import action_from_commands
from ddct_gym.kernels import clip
from ddct_gym.observation import INDEX, SIZE, decode
from ddct_gym.params import DDCTParams

TP, IPN, IPO, TPL, HB, DONE = 1, 2, 3, 4, 5, 6  # the phases (0: no plan yet)

# The time_scale settings that trace the controller's jerk-versus-friction-work front (every
# one completes every shift of the suites); evaluate.py --front sweeps them.
FRONT_TIME_SCALES = (0.3, 0.35, 0.4, 0.45, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.25, 1.6, 2.0)

_G = 81  # grid points of an inertia-phase plan over tau in [0, 1]
_TAU = np.linspace(0.0, 1.0, _G)
_DTAU = np.diff(_TAU).reshape(1, _G - 1)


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
    t_ipo_step: float = 0.08    # flow D inertia phase: candidate durations t_ipo x (1 + step k), k < count,
    t_ipo_count: int = 40       # ... the first whose old-clutch dip stays within the jerk budget
    # phase changes
    ipn_lock_share: float = 0.3  # IP(new) -> hand-back: the new clutch locked after this share of the phase
    ipo_lock_share: float = 0.5  # IP(old) -> TP(lock): the new clutch locked after this share of the phase
    # the deadline: late phases shortened so that the hand-back ends by it
    deadline_hb_room: float = 0.2  # s left for the hand-back when TP(lock) is planned against the deadline
    deadline_tpl_min: float = 0.15  # s: the shortest TP(lock) the deadline leaves
    deadline_hb_min: float = 0.1    # s: the shortest hand-back the deadline leaves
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
    mu_min_slip: float = 2.0    # rad/s: ... slipping at least this fast over the whole step, one way
    mu_ratio_min: float = 0.6   # each sample of the friction ratio is clipped into [min, max]
    mu_ratio_max: float = 1.6
    shape: str = "quintic"      # smoothstep of the torque ramps: "cubic" or "quintic"
    # Past an inertia phase's planned end, count a slip that has crossed synchronism without
    # locking as synchronized, so that the next phase closes the clutch. Off in the frozen
    # defaults: the drive cycles' windows turn it on (a crossing too fast for the landing's small
    # capacity otherwise holds the slip off synchronism until the time limit).
    sync_on_crossing: bool = False

    def replace(self, **kw: Any) -> PaperGains:
        unknown = set(kw) - {f.name for f in fields(self)}
        if unknown:
            raise ValueError(f"unknown gain(s) {sorted(unknown)}")
        return dataclasses.replace(self, **kw)


@dataclass
class ShiftState:
    """What ``PaperController`` keeps per sub-env: arrays whose first axis is the sub-env.

    Torques are clutch-side (N m), forces N, speeds rad/s, times s since the shift command."""

    phase: np.ndarray       # int: TP, IPN, IPO, TPL, HB, DONE (0: no plan yet)
    t0: np.ndarray          # s: when the current phase started
    dur: np.ndarray         # s: the current phase's planned duration
    last_time: np.ndarray   # s: the time the last predict saw (inf before the first)
    time_scale: np.ndarray  # the plan's time_scale (replan() may set each sub-env's own)
    t_release: np.ndarray   # s: the plan's t_release (likewise)
    # the shift, from the observation at its command
    c_old: np.ndarray       # int: the old clutch, 0: CL1, 1: CL2
    up: np.ndarray          # bool: an upshift
    r_old: np.ndarray       # overall ratio of the old gear
    r_new: np.ndarray       # ... of the new gear
    pedal: np.ndarray       # the driver's pedal (0..1)
    T0: np.ndarray          # N m: the torque the old clutch carries at the command
    T_road: np.ndarray      # N m: the road load at the wheel, estimated at the command
    J_v: np.ndarray         # kg m^2: the vehicle side's inertia at the wheel
    F_init: np.ndarray      # N: the old clutch's force at the command
    sgn_new: np.ndarray     # sign of the new clutch's torque
    # the plan
    Tn1: np.ndarray         # N m: new-clutch torque at the end of TP (flow U)
    Tn2: np.ndarray         # N m: new-clutch torque at the end of IP(new), or post-shift (flow D)
    To1: np.ndarray         # N m: old-clutch torque at the end of IP(old) (flow D)
    sig0: np.ndarray        # rad/s: engine speed minus new disc speed at the inertia phase's start
    dsig: np.ndarray        # rad/s: its planned change over the inertia phase
    b_grid: np.ndarray      # (n, _G): the inertia phase's planned rate shape over tau
    B_grid: np.ndarray      # (n, _G): its integral (0 to 1)
    c_grid: np.ndarray      # (n, _G), N m: the planned torque of the slipping clutch over tau
    T_lock: np.ndarray      # N m: engine torque at the lock (the hand-back starts from it)
    F_lock: np.ndarray      # N: the new clutch's force at the lock
    F_clamp: np.ndarray     # N: the new clutch's clamp force after the hand-back
    # feedback
    integ: np.ndarray       # N m: the PID integrator
    last_te: np.ndarray     # N m: the last engine torque command of a PID phase
    k_mu: np.ndarray        # (n, 2): estimated over nominal friction, per clutch
    prev_raw: np.ndarray    # (n, SIZE): the raw observation of the last predict
    prev_phase: np.ndarray  # int: the phases at the last predict

    @classmethod
    def allocate(cls, n: int, time_scale: float, t_release: float) -> ShiftState:
        """The state of ``n`` sub-envs before their first shift."""
        shapes = {"b_grid": (n, _G), "B_grid": (n, _G), "c_grid": (n, _G), "k_mu": (n, 2), "prev_raw": (n, SIZE)}
        kinds = {"phase": int, "c_old": int, "prev_phase": int, "up": bool}
        state = cls(**{f.name: np.zeros(shapes.get(f.name, n), dtype=kinds.get(f.name, float)) for f in fields(cls)})
        state.last_time[:] = np.inf
        state.time_scale[:] = time_scale
        state.t_release[:] = t_release
        state.k_mu[:] = 1.0
        return state

    def copy(self) -> ShiftState:
        return ShiftState(**{f.name: getattr(self, f.name).copy() for f in fields(self)})

    def rows(self, idx: np.ndarray) -> ShiftState:
        """The state of the sub-envs ``idx`` (indices), a copy."""
        return ShiftState(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})

    def put(self, idx: np.ndarray, part: ShiftState) -> None:
        """Write ``part``, the state of the sub-envs ``idx``, into their rows."""
        for f in fields(self):
            getattr(self, f.name)[idx] = getattr(part, f.name)


def _smooth(x: np.ndarray, shape: str) -> np.ndarray:
    x = clip(x, 0.0, 1.0)
    if shape == "cubic":
        return x * x * (3.0 - 2.0 * x)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def _peak(shape: str) -> float:
    """Peak slope of the smoothstep (ratio of peak to mean rate)."""
    return 1.5 if shape == "cubic" else 1.875


def _trapezoid_rows(y: np.ndarray) -> np.ndarray:
    """``np.trapezoid(y, _TAU, axis=1)`` of rows ``y`` (n, G): numpy's own formula, without its
    argument handling (an inertia-phase plan takes it three times)."""
    return (_DTAU * (y[:, 1:] + y[:, :-1]) / 2.0).sum(1)


def _grid_cells(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The _TAU cell (n,) of each ``tau`` (n,) and the share of the cell below it."""
    x = clip(tau, 0.0, 1.0) * (_G - 1)
    k = np.minimum(x.astype(int), _G - 2)
    return k, x - k


def _interp_rows(grid: np.ndarray, rows: np.ndarray, cells: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Linear interpolation of the rows ``rows`` of ``grid`` (on _TAU) in their ``_grid_cells``."""
    k, f = cells
    return grid[rows, k] * (1.0 - f) + grid[rows, k + 1] * f


class PaperController:
    """The paper's controller; SB3-style ``predict`` on batched observations (module doc).

    ``time_scale`` (> 0) multiplies every phase duration: < 1 more aggressive (more jerk, less
    friction work), > 1 gentler. ``params``: the nominal parameters of the model-based parts.
    ``gains``: a ``PaperGains``; keyword arguments override single gains. ``shift`` holds the
    per-sub-env state (``ShiftState``), allocated at the first ``predict``.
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
        self._window_mean = np.trapezoid(self._window, _TAU)
        # an inertia phase's rise without a rise time: the share ramp_in of the plan
        self._ip_rise = _smooth(_TAU[None, :] / clip(np.maximum(g.ramp_in, 0.0), 1e-6, 0.4), "cubic")
        self._sm_grid = _smooth(_TAU, g.shape)
        self._dip_plan: tuple[np.ndarray, float] | None = None  # flow D's dip shape and its window mean, made once
        self.shift = ShiftState.allocate(0, self.time_scale, g.t_release)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Forget the plans of the sub-envs in ``mask`` (all if None): they start over."""
        if self.shift.phase.size:
            m = slice(None) if mask is None else np.asarray(mask, dtype=bool)
            self.shift.phase[m] = 0

    # -------------------------------------------------------------- helpers
    def _mass(self, idx: np.ndarray, r: np.ndarray, locked: bool) -> np.ndarray:
        """Output torque per m/s^2 of vehicle acceleration, (J_v [+ I_eng r^2]) / R, N m s^2/m:
        a change dT of clutch torque in ratio r changes the acceleration by r dT / mass."""
        j = self.shift.J_v[idx] + (self.inertia * r * r if locked else 0.0)
        return j / self._R

    def _post_clutch(self, idx: np.ndarray, te: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Clutch torque in gear ratio ``r`` (locked) with engine torque ``te`` and the road load."""
        jv, troad, inert = self.shift.J_v[idx], self.shift.T_road[idx], self.inertia
        return (te + inert * r * troad / jv) / (1.0 + inert * r * r / jv)

    def _cap(self, torque: np.ndarray, clutch: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Force (N) for clutch torque capacity ``|torque|`` on clutch ``clutch`` (0/1) of sub-envs
        ``rows``: the nominal friction model times the running friction estimate."""
        per_newton = self.torque_per_newton[clutch] * self.shift.k_mu[rows, clutch]
        return np.minimum(np.abs(torque) / per_newton, self.force_max)

    def _ranges(self, w_new: np.ndarray, we: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(closed-throttle and full-load torque at the new disc speed ``w_new``, full-load torque
        at the engine speed ``we``), N m: the engine map looked up once for both speeds."""
        closed, full = self.engine.torque_range(np.concatenate((w_new, we)))
        n = w_new.shape[0]
        return closed[:n], full[:n], full[n:]

    def _speeds(self, x: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(engine speed, old disc speed, new disc speed) of observation rows ``x`` of ``idx``."""
        c_old = self.shift.c_old[idx]
        w_cl = x[:, [INDEX["omega_cl1"], INDEX["omega_cl2"]]]
        rows = np.arange(x.shape[0])
        return x[:, INDEX["omega_e"]], w_cl[rows, c_old], w_cl[rows, 1 - c_old]

    def _enter(self, idx: np.ndarray, x: np.ndarray, phase: int, dur: np.ndarray) -> None:
        s = self.shift
        s.phase[idx] = phase
        s.t0[idx] = x[:, INDEX["time"]]
        s.dur[idx] = dur

    # ------------------------------------------------------------------ plans
    def _start(self, idx: np.ndarray, raw: np.ndarray) -> None:
        """Plan the shift of sub-envs ``idx`` at the command (t = 0)."""
        p, s = self.params, self.shift
        x = raw[idx]
        r_old, r_new = x[:, INDEX["ratio_old"]], x[:, INDEX["ratio_new"]]
        gear = np.abs(r_old[:, None] - self._ratios[None, :]).argmin(axis=1) + 1
        s.c_old[idx] = np.where(gear % 2 == 1, 0, 1)
        s.r_old[idx], s.r_new[idx] = r_old, r_new
        s.up[idx] = r_new < r_old
        s.pedal[idx] = x[:, INDEX["pedal"]]
        j_o = (p.inertia_output + p.final_drive**2 * (p.inertia_odd_gear + p.inertia_even_gear)
               + p.inertia_cl1 * np.where(gear % 2 == 1, r_old, r_new) ** 2
               + p.inertia_cl2 * np.where(gear % 2 == 1, r_new, r_old) ** 2)
        s.J_v[idx] = p.vehicle_mass * self._R**2 + p.inertia_wheel + j_o
        a0 = x[:, INDEX["accel"]]
        T0 = x[:, INDEX["T_e_est"]] - self.inertia * r_old * a0 / self._R
        s.T0[idx] = T0
        s.T_road[idx] = r_old * T0 - s.J_v[idx] * a0 / self._R
        s.integ[idx] = 0.0
        s.last_te[idx] = 0.0  # as at allocation: nothing of the previous shift carries over
        s.k_mu[idx] = 1.0
        s.F_init[idx] = np.where(s.c_old[idx] == 0, x[:, INDEX["F1"]], x[:, INDEX["F2"]])
        flow_d = (~s.up[idx]) & (T0 > 0.0)
        iu, idd = idx[~flow_d], idx[flow_d]
        s.sgn_new[iu] = np.where(s.up[iu], 1.0, -1.0)
        s.sgn_new[idd] = -1.0
        if iu.size:
            self._plan_tp(iu, raw)
        if idd.size:
            self._plan_ipo(idd, raw)

    def _plan_tp(self, idx: np.ndarray, raw: np.ndarray) -> None:
        """Flow U torque phase: eq. 20 blend from T0 to T_n1."""
        g, s = self.gains, self.shift
        ts = s.time_scale[idx]
        x = raw[idx]
        we, _, w_new = self._speeds(x, idx)
        T0, r_o, r_n, up = s.T0[idx], s.r_old[idx], s.r_new[idx], s.up[idx]
        drag_new, full_new, full_now = self._ranges(w_new, we)
        t_max = np.minimum(full_now, full_new) - g.margin_hi
        eq20 = T0 * r_o / r_n
        # upshifts: the clutch torque the inertia phase needs to finish in its nominal time
        t_ip = ts * np.where(T0 > 0, g.t_ipn, g.t_ipn_off)
        sigma0 = np.abs(we - w_new)
        t_lo = (1.0 + g.ip_slack) * self.inertia * sigma0 / (t_ip * self._window_mean) + drag_new + g.margin_lo
        tn1 = np.where(up, clip(np.maximum(eq20, t_lo), 0.0, np.maximum(t_max, 0.0)), np.minimum(eq20, 0.0))
        s.Tn1[idx] = tn1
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
        g, s = self.gains, self.shift
        head = np.maximum(np.where(direction[:, None] > 0, bound[:, None] - c_grid, c_grid - bound[:, None]), 1.0)
        t_des = np.maximum(t_des, s.time_scale[idx] * g.t_ip_min)
        dur = np.full(idx.size, 0.5)
        # without a rise time (a float 0) the rise is the same for every duration (t_rise / dur = 0)
        fixed_rise = isinstance(t_rise, float) and t_rise == 0.0
        if fixed_rise:
            rise = self._ip_rise
        for _ in range(3):  # the window depends on the duration (a landing of at least t_land)
            share = clip(np.maximum(g.ramp_out, g.t_land / dur), 0.0, 0.6)[:, None]
            if not fixed_rise:
                share_in = clip(np.maximum(g.ramp_in, t_rise / dur), 1e-6, 0.4)[:, None]
                rise = _smooth(_TAU[None, :] / share_in, "cubic")
            window = rise * (1.0 - _smooth((_TAU[None, :] - (1.0 - share)) / share, "cubic"))
            wa = window * head
            integral = _trapezoid_rows(wa)
            t_min = (1.0 + g.ip_slack) * self.inertia * np.abs(dsig) / integral
            dur, last = np.minimum(np.maximum(t_des, t_min), g.t_ip_max), dur
            if np.array_equal(dur, last):  # a fixed point: the next rounds would repeat this one exactly
                break
        b = wa / integral[:, None]
        B = np.concatenate((np.zeros((b.shape[0], 1)),
                            np.cumsum(0.5 * (b[:, 1:] + b[:, :-1]) * _DTAU, axis=1)), axis=1)
        B /= B[:, -1:]
        s.b_grid[idx], s.B_grid[idx], s.c_grid[idx] = b, B, c_grid
        return dur

    def _plan_ipn(self, idx: np.ndarray, raw: np.ndarray) -> None:
        """Flow U inertia phase on the new clutch (old open), T_n1 -> T_n2."""
        g, s = self.gains, self.shift
        ts = s.time_scale[idx]
        x = raw[idx]
        we, _, w_new = self._speeds(x, idx)
        up, Tn1, r_n = s.up[idx], s.Tn1[idx], s.r_new[idx]
        drag_new, full_new, full_now = self._ranges(w_new, we)
        t_post = self._post_clutch(idx, self.engine.torque(w_new, s.pedal[idx]), r_n)
        Tn2 = t_post + np.where(s.T0[idx] > 0, g.hold, g.hold_off) * (Tn1 - t_post)
        Tn2 = np.where(up, np.maximum(Tn2, 1.0), np.minimum(Tn2, -1.0))
        s.Tn2[idx] = Tn2
        c_grid = Tn1[:, None] + (Tn2 - Tn1)[:, None] * self._sm_grid[None, :]
        sig0 = we - w_new
        direction = np.where(up, -1.0, 1.0)
        bound = np.where(direction > 0, np.minimum(full_now, full_new) - g.margin_hi, drag_new + g.margin_lo)
        t_des = np.where(up, 0.0, ts * g.t_ipn_down)  # upshifts: as fast as the plan allows (least work)
        s.sig0[idx], s.dsig[idx] = sig0, -sig0
        self._enter(idx, x, IPN, self._ip_plan(idx, c_grid, bound, direction, -sig0, t_des))

    def _plan_ipo(self, idx: np.ndarray, raw: np.ndarray) -> None:
        """Flow D inertia phase on the old clutch: the engine up to the new disc speed."""
        g, s = self.gains, self.shift
        ts = s.time_scale[idx]
        x = raw[idx]
        we, _, w_new = self._speeds(x, idx)
        T0, r_o = s.T0[idx], s.r_old[idx]
        _, full_new, full_now = self._ranges(w_new, we)
        t_hi = np.minimum(full_now, full_new) - g.margin_hi
        dsig = w_new - we  # > 0
        need = (1.0 + g.ip_slack) * self.inertia * dsig
        phi = g.dip_share
        if self._dip_plan is None:
            shape = _smooth(_TAU / phi, g.shape)
            self._dip_plan = shape, np.trapezoid(self._window * shape, _TAU)
        s_phi, ws_mean = self._dip_plan
        w_mean = self._window_mean
        k = np.arange(g.t_ipo_count)
        t_c = ts[:, None] * g.t_ipo * (1.0 + g.t_ipo_step * k)[None, :]  # candidate durations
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
        s.To1[idx] = T0 - dip
        s.sig0[idx], s.dsig[idx] = we - w_new, dsig
        self._enter(idx, x, IPO, self._ip_plan(idx, c_grid, t_hi, np.ones(idx.size), dsig, t_c[rows, first],
                                                   s.t_release[idx]))

    def _plan_tpl(self, idx: np.ndarray, raw: np.ndarray) -> None:
        """Flow D torque phase, new clutch locked: T_old T_o1 -> 0, output to its post-shift value."""
        g, s = self.gains, self.shift
        ts = s.time_scale[idx]
        x = raw[idx]
        _, _, w_new = self._speeds(x, idx)
        r_o, r_n = s.r_old[idx], s.r_new[idx]
        s.Tn2[idx] = t_post = self._post_clutch(idx, self.engine.torque(w_new, s.pedal[idx]), r_n)
        d_out = np.abs(r_n * t_post - r_o * s.To1[idx])
        t_j = _peak(g.shape) * d_out / (self._mass(idx, r_n, True) * g.jerk_budget)
        late = g.deadline - x[:, INDEX["time"]] - g.deadline_hb_room  # leave room for a short hand-back
        self._enter(idx, x, TPL, np.minimum(ts * np.maximum(g.t_tpl, t_j), np.maximum(late, g.deadline_tpl_min)))

    def _plan_hb(self, idx: np.ndarray, raw: np.ndarray) -> None:
        """Hand-back after the lock: throttle to the pedal, new clutch to its clamp."""
        g, s = self.gains, self.shift
        ts = s.time_scale[idx]
        x = raw[idx]
        we = x[:, INDEX["omega_e"]]
        r_n = s.r_new[idx]
        t_lock = s.last_te[idx]
        pedal = s.pedal[idx]
        t_ped = self.engine.torque(we, pedal)
        _, full = self.engine.torque_range(we)
        d_out = np.abs(r_n * (t_ped - t_lock))
        t_j = _peak(g.shape) * d_out / (self._mass(idx, r_n, True) * g.jerk_budget)
        s.T_lock[idx] = t_lock
        c_new = 1 - s.c_old[idx]
        s.F_lock[idx] = np.where(c_new == 0, x[:, INDEX["F1"]], x[:, INDEX["F2"]])
        clamp = g.clamp_margin * np.maximum(np.abs(t_lock), np.maximum(np.abs(t_ped), full * pedal)) + g.clamp_offset
        s.F_clamp[idx] = np.maximum(self._cap(clamp, c_new, idx), s.F_lock[idx])
        late = g.deadline - x[:, INDEX["time"]]
        self._enter(idx, x, HB, np.minimum(ts * np.maximum(g.t_hb, t_j), np.maximum(late, g.deadline_hb_min)))

    # --------------------------------------------------------------- predict
    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Absolute-mode actions (N, 3) float32 for observations (N, 18); (3,) for one (18,).
        Observations of ``action_mode="shift"`` (N, 21) get shift-mode actions: the same plan,
        run through ``baselines.shift_frame.InShiftFrame``.

        A sub-env starts a new shift plan when ``episode_start`` says so, or when its time
        since the shift command is 0 or went backwards (an autoreset), or on the first call.
        """
        framed = in_shift_frame(self, observation, state, episode_start, deterministic)
        if framed is not None:
            return framed
        obs, single = as_batch(observation)
        n = obs.shape[0]
        if n != self.shift.phase.shape[0]:
            self.shift = ShiftState.allocate(n, self.time_scale, self.gains.t_release)
        s = self.shift
        raw = decode(obs)
        t = raw[:, INDEX["time"]]
        new = new_episodes(t, s.last_time, s.phase == 0, episode_start)
        s.last_time = t.copy()
        if new.any():
            self._start(np.flatnonzero(new), raw)
        if self.gains.mu_gain > 0:
            self._estimate(raw, ~new)
        force, throttle = self._step(raw, t)
        s.prev_raw = raw
        s.prev_phase = s.phase.copy()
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
        n = self.shift.phase.shape[0]
        if obs.shape[0] != n or mask.shape != (n,) or not n:
            raise ValueError("replan needs the batch of the last predict and a mask of its size")
        if not (np.isfinite(time_scale[mask]).all() and (time_scale[mask] > 0).all()):
            raise ValueError("time_scale must be finite and > 0")
        if release is not None:
            release = np.broadcast_to(np.asarray(release, dtype=float), mask.shape)
            if not (np.isfinite(release[mask]).all() and (release[mask] >= 0).all()):
                raise ValueError("release must be finite and >= 0")
        first = np.zeros((n, 3), dtype=np.float32)
        idx = np.flatnonzero(mask)
        if not idx.size:
            return first
        # A controller step of the replanned rows alone: every row's arithmetic is its own.
        full, part = self.shift, self.shift.rows(idx)
        part.time_scale[:] = time_scale[idx]
        if release is not None:
            part.t_release[:] = release[idx]
        self.shift = part
        try:
            first[idx], _ = self.predict(obs[idx], episode_start=np.ones(idx.size, dtype=bool))
        finally:
            self.shift = full
        full.put(idx, part)
        return first

    # ------------------------------------------------------------- estimate
    def _estimate(self, raw: np.ndarray, ok: np.ndarray) -> None:
        """Update the friction estimate of the clutch that slipped alone over the last step.

        Engine-side balance over the step: ``T_c = T_e - I_e dw_e/dt - I_in dw_in/dt`` (the
        flywheel speed is disc speed plus slip), compared with the nominal torque of the
        applied force. Only in the inertia phases, where one clutch carries the torque.
        """
        g, p, s = self.gains, self.params, self.shift
        prev, ph = s.prev_raw, s.prev_phase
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
        c = np.where(ph == IPN, 1 - s.c_old, s.c_old)  # the clutch that carries the torque
        other = 1 - c
        t_c = t_c - nominal[rows, other] * s.k_mu[rows, other]
        nom, slip, slip0 = nominal[rows, c], slips[rows, c], slips0[rows, c]
        use = ok & (np.abs(nom) > g.mu_min_torque) & (np.abs(slip) > g.mu_min_slip) & \
            (np.abs(slip0) > g.mu_min_slip) & (np.sign(slip) == np.sign(slip0))
        if use.any():
            sample = clip(t_c[use] / nom[use], g.mu_ratio_min, g.mu_ratio_max)
            k = s.k_mu[rows[use], c[use]]
            s.k_mu[rows[use], c[use]] = k + g.mu_gain * (sample - k)

    # ------------------------------------------------------------------ step
    def _transitions(self, t: np.ndarray, raw: np.ndarray, locked_new: np.ndarray, s_new: np.ndarray) -> None:
        """Phase changes at this step: ends of planned phases, and locks of the new clutch."""
        g, s = self.gains, self.shift

        def tau() -> np.ndarray:  # again after each plan, which moves t0 and dur
            return (t - s.t0) / np.maximum(s.dur, 1e-6)

        tau_now = tau()
        m = (s.phase == TP) & (tau_now >= 1.0)
        if m.any():
            self._plan_ipn(np.flatnonzero(m), raw)
            tau_now = tau()
        synced = (locked_new | ((tau_now >= 1.0) & (np.sign(s.dsig) * s_new > 0.0)) if g.sync_on_crossing
                  else locked_new)
        m = (s.phase == IPO) & (tau_now > g.ipo_lock_share) & synced
        if m.any():
            self._plan_tpl(np.flatnonzero(m), raw)
            tau_now = tau()
        ipn_synced = (s.phase == IPN) & (tau_now > g.ipn_lock_share) & synced
        m = ipn_synced | ((s.phase == TPL) & (tau_now >= 1.0) & locked_new)
        if m.any():
            self._plan_hb(np.flatnonzero(m), raw)
            tau_now = tau()
        m = (s.phase == HB) & (tau_now >= 1.0) & ((t - s.t0) >= g.t_clamp)
        s.phase[m] = DONE

    def _step(self, raw: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Clutch forces (N, 2) and throttle of this step, phase by phase."""
        x = _Measured.of(raw, t, self.shift.c_old)
        self._transitions(t, raw, np.abs(x.s_new) < self.gains.lock_tol, x.s_new)
        s = self.shift
        x.tau = (t - s.t0) / np.maximum(s.dur, 1e-6)
        x.S = _smooth(x.tau, self.gains.shape)
        ref = _Reference.zeros(x.rows.size)
        ph = s.phase
        self._torque_phase(ph == TP, x, ref)
        self._inertia_phases((ph == IPN) | (ph == IPO), x, ref)
        self._lock_phase(ph == TPL, x, ref)
        te_cmd, pid = self._engine_torque(ph, x, ref)
        F_old, F_new = self._clutch_forces(ph, x, ref)
        te, direct = self._hand_back(ph, x, te_cmd, F_old, F_new)
        F = np.zeros((x.rows.size, 2))
        F[x.rows, s.c_old] = F_old
        F[x.rows, 1 - s.c_old] = F_new
        throttle = np.where(direct, s.pedal, self.engine.throttle_for_torque(x.we, te))
        s.last_te = np.where(pid, te_cmd, s.last_te)
        return F, throttle

    def _torque_phase(self, m: np.ndarray, x: _Measured, ref: _Reference) -> None:
        """TP (flow U): eq. 20 blend T_old T0 -> 0, T_new 0 -> T_n1; PID on the old clutch's slip."""
        if m.any():
            s = self.shift
            ref.T_old[m] = s.T0[m] * (1.0 - x.S[m])
            ref.T_new[m] = s.Tn1[m] * x.S[m]
            ref.ff_rate[m] = s.r_old[m] * x.accel[m] / self._R
            ref.err[m] = -x.s_old[m]

    def _inertia_phases(self, m: np.ndarray, x: _Measured, ref: _Reference) -> None:
        """IP(new) and IP(old): the slipping clutch along its planned torque, the engine speed along
        its planned reference, then the soft landing past the planned end."""
        if not m.any():
            return
        g, s = self.gains, self.shift
        idx = np.flatnonzero(m)  # the rows by index: cheaper than by mask, the same elements
        ta = x.tau[idx]
        inside = ta <= 1.0
        cells = _grid_cells(ta)
        c = np.where(inside, _interp_rows(s.c_grid, idx, cells), s.c_grid[idx, -1])
        dsig, dur = s.dsig[idx], s.dur[idx]
        ta_mid = ta + 0.5 * CONTROL_DT / dur  # the command holds over the coming step
        b = _interp_rows(s.b_grid, idx, _grid_cells(ta_mid))
        B = np.where(inside, _interp_rows(s.B_grid, idx, cells), 1.0)
        land = np.sign(dsig)
        past = np.maximum(x.t[idx] - s.t0[idx] - dur, 0.0)
        sig_ref = s.sig0[idx] + dsig * B + land * g.land_rate * past
        rate = np.where(ta_mid <= 1.0, dsig * b / dur, land * g.land_rate)
        ref.err[idx] = sig_ref - (x.we[idx] - x.w_new[idx])
        ref.ff_rate[idx] = rate + s.r_new[idx] * x.accel[idx] / self._R
        ipn = s.phase[idx] == IPN
        # flow D: pre-fill the new clutch near the end (its slip is negative: it pulls up)
        pre = g.prefill * _smooth((ta - (1.0 - g.prefill_share)) / g.prefill_share, "cubic")
        ref.T_new[idx] = np.where(ipn, c, -pre)
        ref.T_old[idx] = np.where(ipn, 0.0, c)
        ref.absorb[idx] = np.where(ipn, 2, 1)

    def _lock_phase(self, m: np.ndarray, x: _Measured, ref: _Reference) -> None:
        """TP(lock) (flow D): eq. 20 exchange with the new clutch locked, T_old T_o1 -> 0."""
        if m.any():
            s = self.shift
            To = s.To1[m] * (1.0 - x.S[m])
            req = s.r_old[m] * s.To1[m] + (s.r_new[m] * s.Tn2[m] - s.r_old[m] * s.To1[m]) * x.S[m]
            ref.T_old[m] = To
            ref.T_new[m] = (req - s.r_old[m] * To) / s.r_new[m]
            ref.ff_rate[m] = s.r_new[m] * x.accel[m] / self._R
            ref.err[m] = -x.s_new[m]

    def _engine_torque(self, ph: np.ndarray, x: _Measured, ref: _Reference) -> tuple[np.ndarray, np.ndarray]:
        """(engine torque command, PID phases): eq. 21 feedforward plus PID, clipped to what the
        engine can do; the saturation excess goes to the slipping clutch's planned torque."""
        g, s = self.gains, self.shift
        pid = (ph >= TP) & (ph <= TPL)
        s.integ = np.where(pid, clip(s.integ + g.ki * ref.err * CONTROL_DT, -g.i_limit, g.i_limit), 0.0)
        u = np.where(pid, g.kp * ref.err + s.integ, 0.0)
        te_need = ref.T_old + ref.T_new + self.inertia * ref.ff_rate + u
        t_min, t_max = self.engine.torque_range(x.we)
        te_cmd = clip(te_need, t_min, t_max)
        excess = te_cmd - te_need
        sgn_old = np.where(s.T0 >= 0, 1.0, -1.0)
        sgn_new = s.sgn_new
        ref.T_new = np.where(ref.absorb == 2, sgn_new * np.maximum(sgn_new * (ref.T_new + excess), 0.0), ref.T_new)
        ref.T_old = np.where(ref.absorb == 1, sgn_old * np.maximum(sgn_old * (ref.T_old + excess), 0.0), ref.T_old)
        return te_cmd, pid

    def _clutch_forces(self, ph: np.ndarray, x: _Measured, ref: _Reference) -> tuple[np.ndarray, np.ndarray]:
        """(old, new) clutch forces for the planned torques; locked clutches held with a margin,
        the flow-D old clutch released from its clamp over ``t_release``."""
        g, s = self.gains, self.shift
        rows, c_old = x.rows, s.c_old
        c_new = 1 - c_old
        F_old = self._cap(ref.T_old, c_old, rows)
        F_new = self._cap(ref.T_new, c_new, rows)
        m = ph == TP  # old clutch held locked with a margin that vanishes at the end of the phase
        F_old[m] = self._cap(g.hold_margin * np.abs(ref.T_old[m]) + g.hold_offset * (1.0 - x.S[m]), c_old[m], rows[m])
        m = ph == IPO  # release the old clutch from its clamp to the plan, not in one step
        m &= s.t_release > 0
        if m.any():
            fade = 1.0 - _smooth((x.t[m] - s.t0[m]) / s.t_release[m], "cubic")
            F_old[m] = F_old[m] + np.maximum(s.F_init[m] - F_old[m], 0.0) * fade
        m = ph == TPL  # new clutch held locked
        hold_new = g.hold_margin * np.abs(ref.T_new[m] + self.inertia * ref.ff_rate[m]) + g.hold_offset
        F_new[m] = self._cap(hold_new, c_new[m], rows[m])
        return F_old, F_new

    def _hand_back(self, ph: np.ndarray, x: _Measured, te_cmd: np.ndarray, F_old: np.ndarray,
                   F_new: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """HB and DONE: the engine torque back to the pedal's, the new clutch to its clamp, the old
        one open (``F_old``, ``F_new`` set in place). Returns (engine torque, where the throttle is
        the pedal)."""
        g, s = self.gains, self.shift
        te = te_cmd
        direct = np.zeros(x.rows.size, dtype=bool)
        m = ph == HB
        if m.any():
            t_ped = self.engine.torque(x.we[m], s.pedal[m])
            te = te.copy()
            te[m] = s.T_lock[m] + (t_ped - s.T_lock[m]) * x.S[m]
            direct[m] = x.tau[m] >= 1.0
            k = _smooth((x.t[m] - s.t0[m]) / g.t_clamp, "cubic")
            F_new[m] = s.F_lock[m] + (s.F_clamp[m] - s.F_lock[m]) * k
            F_old[m] = 0.0
        m = ph == DONE
        direct |= m
        F_new[m] = s.F_clamp[m]
        F_old[m] = 0.0
        return te, direct


def controller_front(scenarios: Sequence[dict[str, Any]], env_kwargs: dict[str, Any] | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The paper controller's front on ``scenarios``, run as ``ddct_gym.rollout.rollout`` runs
    them: mean peak jerk (m/s^3) and mean friction work (J) at each setting of
    ``FRONT_TIME_SCALES``, the curve learned agents are judged against (``evaluate.py --front``,
    train.py's validation, ``analysis.front_curve``; ``ddct_gym.metrics.front_work`` interpolates it)."""
    runs = [r.metrics for r in controller_sweep(scenarios, env_kwargs).values()]
    return np.array([m["peak_jerk"].mean() for m in runs]), np.array([m["friction_work"].mean() for m in runs])


def controller_sweep(scenarios: Sequence[dict[str, Any]], env_kwargs: dict[str, Any] | None = None
                     ) -> dict[float, Any]:
    """The paper controller's rollouts (``ddct_gym.rollout.RolloutResult``) on ``scenarios`` at
    each setting of ``FRONT_TIME_SCALES``, by time_scale."""
    from ddct_gym.rollout import rollout

    # The controller acts in the env's absolute mode, whatever mode an agent trains in.
    env_kwargs = {**(env_kwargs or {}), "action_mode": "absolute"}
    return {x: rollout(PaperController(time_scale=x), scenarios, env_kwargs) for x in FRONT_TIME_SCALES}


@dataclass
class _Measured:
    """What a step reads from the observation (rad/s, m/s^2, s), and its phase clock."""

    rows: np.ndarray
    t: np.ndarray
    we: np.ndarray
    w_new: np.ndarray
    s_old: np.ndarray
    s_new: np.ndarray
    accel: np.ndarray
    tau: np.ndarray | None = None  # share of the current phase's planned duration elapsed
    S: np.ndarray | None = None    # its smoothstep

    @classmethod
    def of(cls, raw: np.ndarray, t: np.ndarray, c_old: np.ndarray) -> _Measured:
        rows = np.arange(raw.shape[0])
        w_cl = raw[:, [INDEX["omega_cl1"], INDEX["omega_cl2"]]]
        slips = raw[:, [INDEX["slip1"], INDEX["slip2"]]]
        c_new = 1 - c_old
        return cls(rows, t, raw[:, INDEX["omega_e"]], w_cl[rows, c_new], slips[rows, c_old], slips[rows, c_new],
                   raw[:, INDEX["accel"]])


@dataclass
class _Reference:
    """A step's references: planned clutch torques (signed, N m), the PID error on engine speed
    (rad/s), the planned engine acceleration (rad/s^2), and which planned torque takes the
    engine's saturation excess (1 old, 2 new, 0 none)."""

    T_old: np.ndarray
    T_new: np.ndarray
    err: np.ndarray
    ff_rate: np.ndarray
    absorb: np.ndarray

    @classmethod
    def zeros(cls, n: int) -> _Reference:
        return cls(np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n, dtype=int))
