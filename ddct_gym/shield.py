"""A transmission safety shield: projects each step's clutch and throttle commands onto the
set that keeps four invariants, from what the control unit measures or estimates.

The env maps an action to commands (clutch forces, N, and throttle) as usual; with the shield
on, ``project`` then moves them to the nearest commands (in the scaled command space: each
force over ``clutch_force_max``, the throttle as it is) that keep:

- **no stall**, a discrete barrier on the engine speed ``omega_e``: the engine's net torque
  must not pull it below ``stall + stall_margin`` faster than that margin would close in
  ``barrier_time_s``. Nearest of opening the clutches that can drag it there or raising the
  throttle (both if neither alone is enough). A clutch drags when its disc turns below the floor
  or, at its measured deceleration, would within twice ``barrier_time_s`` (a car slowing to a
  stop on a grade with a clutch closed): the actuators need that lead to release it.
- **no over-rev**, the same barrier under ``overrev - overrev_margin``: lower the throttle or
  open a clutch whose disc spins above the limit.
- **no tie-up**: with ``C_k`` the nominal torque capacity of clutch ``k`` and ``T`` the engine
  torque estimate, the excess ``min(C_1, C_2, C_1 + C_2 - |T|)`` (the torque the two clutches
  can carry at once beyond what the handover needs) stays at or below
  ``tie_up_margin_nm + tie_up_margin_share * |T|``.
- **hot mode** (with the thermal model): while a slipping clutch's interface temperature
  estimate is at or above ``hot_mode_c``, finish the engagement fast: an oncoming clutch is
  clamped (``clutch_force_max``) and the off-going one opened, a hot off-going clutch is
  opened, and the engine torque is cut (throttle 0). Where a hot oncoming clutch's disc turns
  below ``hot_lock_min_rpm`` (a launch at a crawl: the lock would hold the engine where the
  car's load drags it into a stall faster than a clamped clutch releases), both clutches open
  instead and the throttle stays, as the Ford DPS6 opens its clutches when hot. Stall and
  over-rev take precedence. Each bound is checked first on the rows that can bind at all, and
  the engine map read on those rows alone: the projection costs little where it acts on few.

The bounds use the nominal model only: nominal friction capacities, the engine map, the
nominal engine-side inertia, the scenario's speed limits, and the uncertainty factors
``friction_uncertainty`` (true capacity over nominal at most) and ``engine_uncertainty``
(relative engine torque error at most) that cover the randomized cars. Actuator lag and rate
limits move each applied force monotonically from its value at the step's start ``P`` toward
the command ``Q``; every force within the step then lies below ``max(P, Q)``, so the bounds
are taken there and hold at every substep for any such actuator.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np

from ddct_gym.engine import EngineMap
from ddct_gym.params import RPM_TO_RAD_S

REASONS = ("tie_up", "stall", "over_rev", "over_temp")  # bit i of ``shield_reason``
TIE_UP, STALL, OVER_REV, OVER_TEMP = (1 << i for i in range(len(REASONS)))
_SLACK_NM = 1e-6  # N m: the rounding an inverted engine map may leave on a bound it meets exactly
_ROUNDING_NM = 1.0  # N m: what the cheap row filters add to the map's extremes against rounding


@dataclass(frozen=True)
class Shield:
    """Margins and model bounds of the safety shield (see the module docstring)."""

    tie_up_margin_nm: float = 20.0  # N m: the excess allowed at zero engine torque
    tie_up_margin_share: float = 0.25  # ... plus this share of |engine torque estimate|
    stall_margin_rpm: float = 30.0  # rpm above the stall speed the barrier keeps (starts go down to ~320 rpm)
    overrev_margin_rpm: float = 300.0  # rpm below the over-rev speed the barrier keeps
    barrier_time_s: float = 0.1  # s: the fastest approach to a speed bound, as margin / time
    friction_uncertainty: float = 1.65  # true clutch capacity over the nominal kinetic one, at most
    engine_uncertainty: float = 0.1  # relative error of the engine map's torque, at most
    hot_mode_c: float = 300.0  # C: interface temperature estimate that starts the hot mode
    hot_lock_min_rpm: float = 800.0  # rpm: the least oncoming disc speed at which the hot mode finishes the engagement
    tie_up_lead_s: float = 0.05  # s: how far ahead along the engine speed's change the tie-up bound looks
    tie_up_reserve_nm: float = 2.0  # N m: the projection keeps the excess this far below the bound

    def __post_init__(self) -> None:
        for f in fields(self):
            value = float(getattr(self, f.name))
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"Shield.{f.name} must be finite and >= 0, got {getattr(self, f.name)!r}")
            object.__setattr__(self, f.name, value)
        if (self.barrier_time_s <= 0 or self.friction_uncertainty < 1 or self.engine_uncertainty >= 1
                or self.tie_up_reserve_nm >= self.tie_up_margin_nm):
            raise ValueError("Shield: barrier_time_s must be > 0, friction_uncertainty >= 1, "
                             "engine_uncertainty < 1 and tie_up_reserve_nm < tie_up_margin_nm")


@dataclass
class NominalModel:
    """What the shield knows of the car: nominal capacities per newton (2,), N m/N, the engine
    map, the engine-side inertia (kg m^2) and the force range (N)."""

    torque_per_newton: np.ndarray
    engine: EngineMap
    inertia: float
    force_max: float


@dataclass
class Measured:
    """The control unit's view at the step's start, per sub-env: engine speed (N,), disc speeds
    (N, 2), rad/s; applied forces (N, 2), N; locked clutches (N, 2) bool; speed limits (N,),
    rad/s; oncoming clutch column (N,) 0 or 1; interface temperature estimates (N, 2), C, or None;
    the disc speeds' and the engine speed's change over the last step (N, 2) and (N,), rad/s^2
    (0 at a shift's first step)."""

    omega_e: np.ndarray
    omega_disc: np.ndarray
    force: np.ndarray
    locked: np.ndarray
    stall: np.ndarray
    overrev: np.ndarray
    oncoming: np.ndarray
    temp_c: np.ndarray | None
    omega_disc_rate: np.ndarray | None = None
    omega_e_rate: np.ndarray | None = None


def shield_argument(value: object) -> Shield | None:
    """The env's ``shield`` argument: False or None (off), True (``Shield()``), a ``Shield`` or
    a dict of its fields."""
    if value is None or value is False or (isinstance(value, np.bool_) and not value):
        return None
    if value is True or isinstance(value, np.bool_):
        return Shield()
    if isinstance(value, Shield):
        return value
    if isinstance(value, dict):
        known = {f.name for f in fields(Shield)}
        unknown = sorted(set(value) - known)
        if unknown:
            raise ValueError(f"shield: unknown key(s) {unknown}; known: {', '.join(sorted(known))}")
        return Shield(**value)
    raise ValueError(f"shield must be True, False, None, a Shield or a dict of its fields, got {value!r}")


def _pair_sum(x: np.ndarray) -> np.ndarray:
    """``x.sum(axis=1)`` of an (M, 2) array, bit for bit, without the slow short-axis reduction."""
    return x[:, 0] + x[:, 1]


def tie_up_excess(capacity: np.ndarray, torque: np.ndarray) -> np.ndarray:
    """``min(C_1, C_2, C_1 + C_2 - |T|)`` (N m) of capacities (..., 2) and torques (...): the
    torque both clutches carry at once beyond the handover's need. Nondecreasing in each capacity."""
    c1, c2 = capacity[..., 0], capacity[..., 1]
    return np.minimum(np.minimum(c1, c2), (c1 + c2) - np.abs(torque))


def tie_up_margin(cfg: Shield, torque: np.ndarray) -> np.ndarray:
    """The excess (N m) the tie-up invariant allows at engine torque estimate ``torque``."""
    return cfg.tie_up_margin_nm + cfg.tie_up_margin_share * np.abs(torque)


def _level(p: np.ndarray, q: np.ndarray, weight: np.ndarray, budget: np.ndarray) -> np.ndarray:
    """The highest level ``l`` in [0, max q] with ``sum_k weight_k max(p_k, min(q_k, l)) <= budget``
    per row (rows (M, 2)), by bisection; rows whose floor ``sum weight p`` exceeds the budget get 0."""
    lo, hi = np.zeros(len(q)), np.maximum(q[:, 0], q[:, 1])
    for _ in range(40):  # 2^-40 of the force range: far below a newton
        mid = 0.5 * (lo + hi)
        ok = _pair_sum(weight * np.maximum(p, np.minimum(q, mid[:, None]))) <= budget
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    return lo


def _cap(q: np.ndarray, rows: np.ndarray, mask: np.ndarray, p: np.ndarray, weight: np.ndarray,
         budget: np.ndarray) -> np.ndarray:
    """Commands (len(rows), 2): ``q[rows]`` with the clutches ``mask`` lowered to the common
    level at which their weighted upper forces fit ``budget``; the others unchanged."""
    sub_q, sub_p = q[rows], np.where(mask, p[rows], 0.0)
    w = np.where(mask, weight[rows], 0.0)
    level = _level(sub_p, np.where(mask, sub_q, 0.0), w, budget)
    return np.where(mask, np.minimum(sub_q, level[:, None]), sub_q)


def _engine_low(torque: np.ndarray, e: float) -> np.ndarray:
    return torque - e * np.abs(torque)


def _throttle_for(model: NominalModel, omega: np.ndarray, need: np.ndarray, e: float) -> np.ndarray:
    """The least throttle whose lowest plausible engine torque is at least ``need`` (N m)."""
    nominal = np.where(need > 0, need / (1.0 - e), need / (1.0 + e))
    return model.engine.throttle_for_torque(omega, nominal)


Step = tuple[np.ndarray, np.ndarray, np.ndarray]  # rows, their projected forces (M, 2), N, and throttles (M,)


def _drags(cfg: Shield, m: Measured, floor: np.ndarray) -> np.ndarray:
    """The clutches (N, 2) that can drag the engine to the stall floor (rad/s, (N,))."""
    # Friction pulls the engine only toward its disc's speed, and a locked clutch holds it at
    # the disc's: only a clutch whose disc turns below the floor can drag the engine there, or a
    # disc that slows toward the floor (a car stopping on a grade) within the time the barrier
    # and the actuators' release take.
    rate = 0.0 if m.omega_disc_rate is None else np.minimum(m.omega_disc_rate, 0.0)
    return m.omega_disc + 2.0 * cfg.barrier_time_s * rate < floor[:, None]


def _stall(cfg: Shield, model: NominalModel, m: Measured, q: np.ndarray, thr: np.ndarray,
           torque: np.ndarray | _Torque) -> Step | None:
    """The stall barrier on commands ``q``, ``thr`` (nominal engine torque ``torque``, N m)."""
    floor = m.stall + cfg.stall_margin_rpm * RPM_TO_RAD_S
    drags = _drags(cfg, m, floor)
    # Without a dragging clutch only the engine's own drag can pull it down: at most the map's
    # lowest torque, plausibly, which binds only this close to the floor.
    drag_nm = max(-float(model.engine.table.min()), 0.0) * (1.0 + cfg.engine_uncertainty) + _ROUNDING_NM
    near = m.omega_e < floor + cfg.barrier_time_s * drag_nm / model.inertia
    return _within(_stall_rows, np.flatnonzero(near | drags[:, 0] | drags[:, 1]), cfg, model, m, q, thr, torque)


def _stall_rows(cfg: Shield, model: NominalModel, m: Measured, q: np.ndarray, thr: np.ndarray,
                torque: np.ndarray) -> Step | None:
    """``_stall`` on the rows that may bind."""
    omega = m.omega_e
    floor = m.stall + cfg.stall_margin_rpm * RPM_TO_RAD_S
    least = -model.inertia * (omega - floor) / cfg.barrier_time_s  # N m: the lowest net torque allowed
    drags = _drags(cfg, m, floor)
    weight = cfg.friction_uncertainty * model.torque_per_newton * drags
    e = cfg.engine_uncertainty
    load = _pair_sum(weight * np.maximum(m.force, q))
    engine = _engine_low(torque, e)
    near = np.flatnonzero(engine - load < least)
    if near.size == 0:
        return None
    # A clutch locked to a disc above the floor holds the engine there while even its lowest
    # plausible capacity carries the engine torque and the other clutch's drag.
    held_by = m.locked[near] & ~drags[near] & (
        model.torque_per_newton * np.minimum(m.force[near], q[near]) / cfg.friction_uncertainty
        >= (load[near] + (1.0 + e) * np.abs(torque[near]))[:, None])
    rows = near[~(held_by[:, 0] | held_by[:, 1])]
    if rows.size == 0:
        return None
    scale = np.array([model.force_max, model.force_max])
    w, p, o, lst = weight[rows], m.force[rows], omega[rows], least[rows]
    floor_load = _pair_sum(w * p)
    # A: open the dragging clutches at this throttle
    q_open = _cap(q, rows, w > 0, m.force, weight, engine[rows] - lst)
    open_ok = floor_load <= engine[rows] - lst
    d_open = np.linalg.norm((q[rows] - q_open) / scale, axis=1)
    # B: raise the throttle at these forces
    thr_raise = np.maximum(thr[rows], _throttle_for(model, o, lst + load[rows], e))
    raise_ok = _engine_low(model.engine.torque(o, thr_raise), e) - load[rows] >= lst - _SLACK_NM
    d_raise = thr_raise - thr[rows]
    # C (neither alone): full throttle and the dragging clutches as open as that needs
    full = _engine_low(model.engine.torque(o, np.ones_like(o)), e)
    q_both = _cap(q, rows, w > 0, m.force, weight, full - lst)
    use_open = open_ok & (~raise_ok | (d_open <= d_raise))
    use_raise = raise_ok & ~use_open
    new_q = np.where(use_open[:, None], q_open, np.where(use_raise[:, None], q[rows], q_both))
    new_thr = np.where(use_open, thr[rows], np.where(use_raise, thr_raise, 1.0))
    return rows, new_q, new_thr


def _over_rev(cfg: Shield, model: NominalModel, m: Measured, q: np.ndarray, thr: np.ndarray,
              torque: np.ndarray | _Torque) -> Step | None:
    """The over-rev barrier on commands ``q``, ``thr`` (nominal engine torque ``torque``, N m)."""
    ceiling = m.overrev - cfg.overrev_margin_rpm * RPM_TO_RAD_S
    # Without a disc above the ceiling only the engine's own torque can push it up: at most the
    # map's highest, plausibly, which binds only this close to the ceiling.
    push_nm = max(float(model.engine.table.max()), 0.0) * (1.0 + cfg.engine_uncertainty) + _ROUNDING_NM
    near = m.omega_e > ceiling - cfg.barrier_time_s * push_nm / model.inertia
    above = m.omega_disc > ceiling[:, None]
    return _within(_over_rev_rows, np.flatnonzero(near | above[:, 0] | above[:, 1]), cfg, model, m, q, thr, torque)


def _over_rev_rows(cfg: Shield, model: NominalModel, m: Measured, q: np.ndarray, thr: np.ndarray,
                   torque: np.ndarray) -> Step | None:
    """``_over_rev`` on the rows that may bind."""
    omega = m.omega_e
    ceiling = m.overrev - cfg.overrev_margin_rpm * RPM_TO_RAD_S
    most = model.inertia * (ceiling - omega) / cfg.barrier_time_s  # N m: the highest net torque allowed
    # Only a clutch whose disc spins above the ceiling can push the engine past it.
    pushes = (m.omega_disc > ceiling[:, None]) & (m.omega_disc > omega[:, None])
    weight = cfg.friction_uncertainty * model.torque_per_newton * pushes
    e = cfg.engine_uncertainty
    push = _pair_sum(weight * np.maximum(m.force, q))
    engine_high = torque + e * np.abs(torque)
    rows = np.flatnonzero(engine_high + push > most)
    if rows.size == 0:
        return None
    scale = np.array([model.force_max, model.force_max])
    o, mst = omega[rows], most[rows]
    closed = model.engine.torque(o, np.zeros_like(o))
    closed_high = closed + e * np.abs(closed)
    # A: lower the throttle (the least cut that fits)
    need = mst - push[rows]
    thr_cut = np.minimum(thr[rows], model.engine.throttle_for_torque(o, np.where(need > 0, need / (1 + e),
                                                                                  need / (1 - e))))
    cut_ok = closed_high + push[rows] <= mst + _SLACK_NM
    d_cut = thr[rows] - thr_cut
    # B: open the pushing clutches at this throttle
    q_open = _cap(q, rows, weight[rows] > 0, m.force, weight, mst - engine_high[rows])
    open_ok = _pair_sum(weight[rows] * m.force[rows]) <= mst - engine_high[rows]
    d_open = np.linalg.norm((q[rows] - q_open) / scale, axis=1)
    use_cut = cut_ok & (~open_ok | (d_cut <= d_open))
    use_open = open_ok & ~use_cut
    q_both = _cap(q, rows, weight[rows] > 0, m.force, weight, mst - closed_high)
    new_q = np.where(use_cut[:, None], q[rows], np.where(use_open[:, None], q_open, q_both))
    new_thr = np.where(use_open, thr[rows], np.where(use_cut, thr_cut, 0.0))
    return rows, new_q, new_thr


def _hot_mode(cfg: Shield, model: NominalModel, m: Measured, q: np.ndarray, thr: np.ndarray,
              torque: np.ndarray | _Torque) -> Step | None:
    """The hot mode on commands ``q``, ``thr``."""
    if m.temp_c is None:
        return None
    hot = (m.temp_c >= cfg.hot_mode_c) & ~m.locked
    rows = np.flatnonzero(hot[:, 0] | hot[:, 1])
    if rows.size == 0:
        return None
    on = m.oncoming[rows]
    off = 1 - on
    r = np.arange(rows.size)
    # A lock below the least speed would hold the engine where the car's load can pull it into a
    # stall faster than the clutch releases: there the hot clutches open and the throttle stays.
    crawl = hot[rows, on] & (m.omega_disc[rows, on] < cfg.hot_lock_min_rpm * RPM_TO_RAD_S)
    hot_on = hot[rows, on] & ~crawl
    new_q = q[rows]
    new_q[r, on] = np.where(hot_on, model.force_max, np.where(crawl, 0.0, new_q[r, on]))
    new_q[r, off] = 0.0  # a hot oncoming clutch finishes alone; a hot off-going one opens
    return rows, new_q, np.where(crawl, thr[rows], 0.0)


def _speed_ahead(cfg: Shield, m: Measured) -> np.ndarray | None:
    """The engine speed (rad/s) ``tie_up_lead_s`` ahead at its measured change (None: unmeasured)."""
    if m.omega_e_rate is None or not cfg.tie_up_lead_s:
        return None
    return m.omega_e + cfg.tie_up_lead_s * m.omega_e_rate


def _tie_up(cfg: Shield, model: NominalModel, m: Measured, q: np.ndarray, thr: np.ndarray,
            torque: np.ndarray | _Torque) -> Step | None:
    """The tie-up bound at the upper forces ``max(P, Q)`` on commands ``q`` (nominal engine
    torque ``torque``, N m); the throttle only where forces tied up already come down."""
    upper = np.maximum(m.force, q) * model.torque_per_newton
    # The excess is at most the smaller capacity and the bound at least its zero-torque margin:
    # only rows whose smaller capacity exceeds that can bind (one clutch open on most steps).
    may = np.flatnonzero(np.minimum(upper[:, 0], upper[:, 1]) > cfg.tie_up_margin_nm - cfg.tie_up_reserve_nm)
    return _within(_tie_up_rows, may, cfg, model, m, q, thr, torque)


def _tie_up_rows(cfg: Shield, model: NominalModel, m: Measured, q: np.ndarray, thr: np.ndarray,
                 torque: np.ndarray) -> Step | None:
    """``_tie_up`` on the rows that may bind."""
    c = model.torque_per_newton
    ahead = _speed_ahead(cfg, m)
    if ahead is not None:  # the smaller torque magnitude over the lead: the tighter bound
        torque_ahead = model.engine.torque(ahead, thr)
        torque = np.where(torque * torque_ahead > 0, np.minimum(np.abs(torque), np.abs(torque_ahead)), 0.0)
    aim = tie_up_margin(cfg, torque) - cfg.tie_up_reserve_nm  # the reserve covers what the lead misses
    upper = np.maximum(m.force, q) * c
    rows = np.flatnonzero(tie_up_excess(upper, torque) > aim)
    if rows.size == 0:
        return None
    scale = model.force_max
    p, qr, mg, t = m.force[rows], q[rows], aim[rows], np.abs(torque[rows])
    cand, cost = [], []
    for k in (0, 1):  # lower clutch k to the margin alone
        qk = qr.copy()
        qk[:, k] = np.minimum(qk[:, k], mg / c[k])
        cand.append(qk)
        cost.append(_pair_sum(np.abs(qr - qk)) / scale)
    both = np.ones_like(qr, dtype=bool)
    weight = np.broadcast_to(c, q.shape)
    for floor in (m.force, np.zeros_like(q)):  # both down to the handover's need
        cand.append(_cap(q, rows, both, floor, weight, t + mg))
        cost.append(np.linalg.norm((qr - cand[-1]) / scale, axis=1))
    reachable = np.stack([p[:, 0] * c[0] <= mg, p[:, 1] * c[1] <= mg, _pair_sum(p * c) <= t + mg])
    costs = np.stack(cost)
    chosen = np.stack(cand[:3])[np.where(reachable, costs[:3], np.inf).argmin(axis=0), np.arange(rows.size)]
    # Tied up already at the step's start (the applied forces above what the bound allows): the
    # nearest command that alone keeps the bound, so that the forces head out as fast as the
    # actuators go (none rises), and the engine torque held up to what they still carry meanwhile.
    stuck = ~reachable.any(axis=0)
    alone = np.stack((cand[0], cand[1], cand[3]))[costs[[0, 1, 3]].argmin(axis=0), np.arange(rows.size)]
    new_q = np.where(stuck[:, None], np.minimum(alone, p), chosen)
    new_thr = thr[rows]
    if stuck.any():
        held = rows[stuck]
        need = _torque_to_hold(cfg, np.maximum(p[stuck], new_q[stuck]) * c)
        for omega in (m.omega_e, ahead) if ahead is not None else (m.omega_e,):
            new_thr[stuck] = np.maximum(new_thr[stuck], model.engine.throttle_for_torque(omega[held], need))
    return rows, new_q, new_thr


def _torque_to_hold(cfg: Shield, capacity: np.ndarray) -> np.ndarray:
    """The least engine torque (N m) at which capacities (M, 2) keep the bound less the reserve:
    the handover's need then takes the sum's share, or the margin grows over the smaller one."""
    m0 = cfg.tie_up_margin_nm - cfg.tie_up_reserve_nm
    by_sum = (_pair_sum(capacity) - m0) / (1.0 + cfg.tie_up_margin_share)
    if not cfg.tie_up_margin_share:
        return by_sum
    return np.minimum(by_sum, (np.minimum(capacity[:, 0], capacity[:, 1]) - m0) / cfg.tie_up_margin_share)


Part = Callable[[Shield, NominalModel, Measured, np.ndarray, np.ndarray, np.ndarray], "Step | None"]


def _within(part: Part, may: np.ndarray, cfg: Shield, model: NominalModel, m: Measured, q: np.ndarray,
            thr: np.ndarray, torque: np.ndarray | _Torque) -> Step | None:
    """``part`` on the rows ``may`` alone (no other row can bind), its rows counted among all."""
    if may.size == 0:
        return None
    if may.size == len(q):
        return part(cfg, model, m, q, thr, torque[may])
    step = part(cfg, model, _rows_of(m, may), q[may], thr[may], torque[may])
    return None if step is None else (may[step[0]], step[1], step[2])


def _rows_of(m: Measured, rows: np.ndarray) -> Measured:
    """The measurements of sub-envs ``rows`` alone."""
    return Measured(**{f.name: None if getattr(m, f.name) is None else getattr(m, f.name)[rows]
                       for f in fields(Measured)})


class _Torque:
    """The nominal engine torque (N m) at the commands' throttle ``thr`` (the live array), on
    the rows asked for alone (the parts ask for the rows that may bind); ``forget`` the rows
    whose throttle moved."""

    def __init__(self, model: NominalModel, omega_e: np.ndarray, thr: np.ndarray) -> None:
        self.model, self.omega_e, self.thr = model, omega_e, thr
        self.value, self.known = np.zeros(len(thr)), np.zeros(len(thr), dtype=bool)

    def __getitem__(self, rows: np.ndarray) -> np.ndarray:
        missing = rows[~self.known[rows]]
        if missing.size:
            self.value[missing] = self.model.engine.torque(self.omega_e[missing], self.thr[missing])
            self.known[missing] = True
        return self.value[rows]

    def forget(self, rows: np.ndarray) -> None:
        self.known[rows] = False


class _Commands:
    """The commands under projection, the nominal engine torque at their throttle (every part
    but the hot mode reads it) and the reason bits."""

    def __init__(self, model: NominalModel, omega_e: np.ndarray, force: np.ndarray, throttle: np.ndarray) -> None:
        self.q, self.thr = np.array(force, dtype=float), np.array(throttle, dtype=float)
        self.torque = _Torque(model, omega_e, self.thr)
        self.reason = np.zeros(len(self.thr), dtype=np.int64)

    def apply(self, bit: int, step: Step | None, among: np.ndarray | None = None) -> np.ndarray:
        """Write a part's ``step`` (its rows counted within ``among``, if given); returns the rows."""
        if step is None:
            return np.zeros(0, dtype=np.intp)
        rows, new_q, new_thr = step
        if among is not None:
            rows = among[rows]
        q, thr = self.q, self.thr
        moved = new_thr != thr[rows]
        changed = (new_q[:, 0] != q[rows, 0]) | (new_q[:, 1] != q[rows, 1]) | moved
        q[rows], thr[rows] = new_q, new_thr
        self.reason[rows[changed]] |= bit
        self.torque.forget(rows[moved])
        return rows


def project(cfg: Shield, model: NominalModel, m: Measured, force: np.ndarray, throttle: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Project commands ``force`` (N, 2), N, and ``throttle`` (N,) onto the invariants.

    Returns the projected forces and throttle (new arrays), the reason bits (N,) int64 (bit i
    set where invariant ``REASONS[i]`` changed the commands) and the change's size (N,): the
    Euclidean norm of (force change / ``clutch_force_max``, throttle change). The order is hot
    mode, then stall and over-rev (they override the hot mode), then tie-up (which opens
    clutches, and may hold the throttle up while lagging forces come down), then over-rev again
    (which the held throttle must not break)."""
    force, throttle = np.asarray(force), np.asarray(throttle)
    cmd = _Commands(model, m.omega_e, force, throttle)
    for bit, part in ((OVER_TEMP, _hot_mode), (STALL, _stall)):
        cmd.apply(bit, part(cfg, model, m, cmd.q, cmd.thr, cmd.torque))
    checked = cmd.apply(OVER_REV, _over_rev(cfg, model, m, cmd.q, cmd.thr, cmd.torque))
    tied = cmd.apply(TIE_UP, _tie_up(cfg, model, m, cmd.q, cmd.thr, cmd.torque))
    # Over-rev again: its bound holds already on every row neither it nor tie-up wrote.
    again = tied if checked.size == 0 else checked if tied.size == 0 else np.union1d(checked, tied)
    if again.size:
        cmd.apply(OVER_REV, _over_rev(cfg, model, _rows_of(m, again), cmd.q[again], cmd.thr[again],
                                      cmd.torque[again]), again)
    q, thr, reason = cmd.q, cmd.thr, cmd.reason
    delta = np.zeros(len(thr))
    acted = np.flatnonzero(reason)
    if acted.size:
        step = (q[acted] - force[acted]) / model.force_max
        delta[acted] = np.sqrt(_pair_sum(step ** 2) + (thr[acted] - throttle[acted]) ** 2)
    return q, thr, reason, delta


def reason_names(code: int) -> list[str]:
    """The invariant names of a ``shield_reason`` code."""
    return [name for i, name in enumerate(REASONS) if code >> i & 1]
