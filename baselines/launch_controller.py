"""A classical launch controller for DDCTLaunch-v0: an engine-speed target from the pedal, the
throttle tracking it, a clutch torque ramp, and a slip-tracking soft landing that locks CL1.

The scheme of automated-clutch launch control (the start-from-stop control of automated
mechanical transmissions, Eaton's EP 0328362; engine-speed and slip tracking of dry-clutch
engagement, Glielmo, Iannelli, Vacca and Vasca, IEEE/ASME Trans. Mechatronics 11(1), 2006,
and Garofalo, Glielmo, Iannelli and Vasca, "Smooth engagement for automotive dry clutch",
IEEE CDC 2001):

1. Slip. The CL1 torque ramps along ``T_c = T_launch s(t / t_ramp)`` (``s`` a quintic
   smoothstep) to the torque that accelerates the car at the pedal's ``a_launch(pedal)``
   against the grade the first measured acceleration shows (the car rolls back on it before
   CL1 carries it), capped below the engine's full load at the launch speed; ``t_ramp`` is
   stretched so that the acceleration's rise stays within ``jerk_budget``. The engine-speed
   target ``w_t = w_idle + (w_launch(pedal) - w_idle) s(t / t_ramp)`` rises with it to the
   pedal's launch speed, so that the slip stays small while the torque is.
   The throttle tracks the target: engine torque = clutch torque estimate + inertia torque of
   the target + PI on the engine speed, through the inverse engine map.
2. Landing. Once the slip falls below ``slip_land``, the target becomes the disc speed plus a
   slip reference, a quadratic from the slip and its rate now to zero at ``land_rate``: the
   clutch locks at a small slip rate, without a shock.
3. Hand-back. Locked, the CL1 force ramps to its clamp and the throttle back to the pedal
   over ``t_hb``; CL2 stays open throughout. The lock is an observed slip of zero, or, under
   sensor noise, a filtered slip below zero: a launch slips one way until it locks, so only
   noise about a locked clutch's zero slip takes the filter below it.

It sees only the observation and the nominal parameters (the clutch's torque per newton, the
car's mass, the engine map) and a running estimate of the clutch's friction from the engine
side's torque balance (``T_c = T_e - I dw_e/dt`` against the nominal torque of the applied
force), so that a faded or off-nominal facing still carries the ramp's torque.
``time_scale`` multiplies the ramp, the landing's slip threshold and the hand-back: faster
launches slip for less time (less friction work) and jerk more; ``evaluate.py --front`` sweeps
``LAUNCH_TIME_SCALES``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from baselines.observations import CONTROL_DT, as_batch, new_episodes
from ddct_gym.engine import EngineMap
from ddct_gym.env import action_from_commands
from ddct_gym.kernels import clip
from ddct_gym.observation import INDEX, decode
from ddct_gym.params import RPM_TO_RAD_S, DDCTParams

SLIP, LAND, HAND_BACK = 1, 2, 3  # phases (0: no launch yet)
# The time_scale settings of the launch front (evaluate.py --front): each completes every launch
# of the launch suites; slower ones heat the facings past what a 20 % grade can still be climbed on.
LAUNCH_TIME_SCALES = (0.5, 0.6, 0.7, 0.8, 0.9, 1.0)


@dataclass(frozen=True)
class LaunchGains:
    """Targets, timings and gains of ``LaunchController`` (SI units)."""

    rpm_idle: float = 800.0
    rpm_launch_low: float = 1000.0   # launch engine speed at pedal 0 ...
    rpm_launch_high: float = 1150.0  # ... and at pedal 1
    accel_low: float = 1.5           # m/s^2: launch acceleration at pedal 0 ...
    accel_high: float = 3.5          # ... and at pedal 1, on top of the grade
    full_load_share: float = 0.9     # the clutch torque stays below this share of full load
    t_ramp: float = 0.4              # s: shortest clutch torque ramp ...
    jerk_budget: float = 6.0         # m/s^3: ... stretched so that the ramp's acceleration rise stays within this
    slip_land: float = 12.0          # rad/s: landing starts below this slip
    land_rate: float = 2.0           # rad/s^2: the slip rate at which the clutch locks
    t_hb: float = 0.3                # s: shortest throttle hand-back and clamp ramp after the lock (jerk budget)
    clamp_margin: float = 1.5        # clamp = margin x the locked torque + offset
    clamp_offset: float = 20.0       # N m
    kp: float = 5.0                  # N m per rad/s
    ki: float = 20.0                 # N m per rad
    i_limit: float = 40.0            # N m
    mu_gain: float = 0.2             # filter gain of the clutch friction estimate (0: off)
    mu_min_torque: float = 10.0      # N m: estimate only while the clutch carries at least this ...
    mu_min_slip: float = 5.0         # rad/s: ... and slips at least this fast
    mu_range: tuple[float, float] = (0.3, 1.5)  # the estimate's bounds (ratio to nominal)
    slip_filter_gain: float = 0.2    # gain of the slip filter that detects the lock under noise


def _smooth(x: np.ndarray) -> np.ndarray:
    x = clip(x, 0.0, 1.0)
    return x * x * x * (10.0 - 15.0 * x + 6.0 * x * x)


@dataclass
class _State:
    t: np.ndarray
    phase: np.ndarray
    launch_torque: np.ndarray
    ramp_s: np.ndarray
    w_launch: np.ndarray
    integral: np.ndarray
    land_t0: np.ndarray
    land_slip0: np.ndarray
    land_rate0: np.ndarray
    land_s: np.ndarray
    lock_t0: np.ndarray
    lock_throttle: np.ndarray
    lock_torque: np.ndarray
    hb_s: np.ndarray
    last_time: np.ndarray
    torque_cmd: np.ndarray
    k_mu: np.ndarray
    last_omega_e: np.ndarray
    slip_mean: np.ndarray

    @classmethod
    def allocate(cls, n: int) -> _State:
        return cls(**{f.name: np.zeros(n) for f in fields(cls)})


class LaunchController:
    """The launch controller (see the module docstring) for batched DDCTLaunch-v0 observations
    in the absolute action mode; SB3's ``predict``."""

    def __init__(self, time_scale: float = 1.0, params: DDCTParams | None = None,
                 gains: LaunchGains | None = None) -> None:
        if not time_scale > 0:
            raise ValueError(f"time_scale must be > 0, got {time_scale!r}")
        self.time_scale = float(time_scale)
        self.params = p = params or DDCTParams()
        self.gains = gains or LaunchGains()
        self.engine = EngineMap(p)
        self.force_max = p.clutch_force_max
        self.torque_per_newton = p.n_surfaces * p.mu_kinetic * p.friction_radius_cl1
        self.ratio = p.ratio(1)
        self.inertia = p.inertia_engine + p.inertia_input
        self.state = _State.allocate(0)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Absolute-mode actions (N, 3) float32 for observations (N, 18 or 20); (3,) for one."""
        obs, single = as_batch(observation)
        n = obs.shape[0]
        if n != self.state.t.size:
            self.state = _State.allocate(n)
        s, raw = self.state, decode(obs)
        new = new_episodes(raw[:, INDEX["time"]], s.last_time, s.phase == 0, episode_start)
        s.last_time = raw[:, INDEX["time"]].copy()
        if new.any():
            self._start(np.flatnonzero(new), raw)
        if self.gains.mu_gain > 0:
            self._estimate(raw, ~new)
        s.last_omega_e = raw[:, INDEX["omega_e"]].copy()
        force, throttle = self._step(raw)
        s.t += CONTROL_DT
        action = action_from_commands(force, throttle, self.force_max)
        return (action[0] if single else action), state

    def _start(self, idx: np.ndarray, raw: np.ndarray) -> None:
        g, p, s = self.gains, self.params, self.state
        pedal = raw[idx, INDEX["pedal"]]
        w_launch = (g.rpm_launch_low + (g.rpm_launch_high - g.rpm_launch_low) * pedal) * RPM_TO_RAD_S
        # The car rolls back on the grade until CL1 carries it: the first acceleration is the grade's.
        grade_accel = np.maximum(-raw[idx, INDEX["accel"]], 0.0)
        rolling = p.rolling_resistance * p.gravity
        accel = g.accel_low + (g.accel_high - g.accel_low) * pedal
        torque = p.vehicle_mass * (accel + grade_accel + rolling) * p.wheel_radius / self.ratio
        full = self.engine.torque_range(w_launch)[1]
        for name, value in (("t", 0.0), ("phase", SLIP), ("integral", 0.0), ("torque_cmd", 0.0), ("k_mu", 1.0),
                            ("slip_mean", raw[idx, INDEX["slip1"]])):
            getattr(s, name)[idx] = value
        s.w_launch[idx] = w_launch
        s.launch_torque[idx] = torque = np.minimum(torque, g.full_load_share * full)
        # the acceleration rises from the roll-back's to the launch's over the ramp (quintic: peak slope 1.875 / T)
        rise = torque * self.ratio / (p.wheel_radius * p.vehicle_mass)
        s.ramp_s[idx] = self.time_scale * np.maximum(g.t_ramp, 1.875 * rise / g.jerk_budget)

    def _estimate(self, raw: np.ndarray, ok: np.ndarray) -> None:
        """The clutch friction ratio from the engine side's balance over the last step
        (``T_c = T_e - I dw_e/dt`` against the nominal torque of the applied force): fade and
        off-nominal facings, so that the ramp's torque is met."""
        g, s = self.gains, self.state
        nominal = raw[:, INDEX["F1"]] * self.torque_per_newton
        measured = raw[:, INDEX["T_e_est"]] - self.inertia * (raw[:, INDEX["omega_e"]] - s.last_omega_e) / CONTROL_DT
        use = ok & (s.phase == SLIP) & (nominal > g.mu_min_torque) & (raw[:, INDEX["slip1"]] > g.mu_min_slip)
        if use.any():
            ratio = clip(measured[use] / nominal[use], *g.mu_range)
            s.k_mu[use] += g.mu_gain * (ratio - s.k_mu[use])

    def _step(self, raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        g, s, k = self.gains, self.state, self.time_scale
        w_e, w_disc, pedal = raw[:, INDEX["omega_e"]], raw[:, INDEX["omega_cl1"]], raw[:, INDEX["pedal"]]
        slip = raw[:, INDEX["slip1"]]
        w_idle = g.rpm_idle * RPM_TO_RAD_S
        s.slip_mean += g.slip_filter_gain * (slip - s.slip_mean)
        locked = ((np.abs(slip) < 1e-9) | (s.slip_mean < 0.0)) & (s.t > 0)
        disc_rate = raw[:, INDEX["accel"]] / self.params.wheel_radius * self.ratio
        # phase changes
        landing = (s.phase == SLIP) & (slip < g.slip_land * k) & (s.t > 0.5 * s.ramp_s)
        if landing.any():
            # a quadratic slip reference from the slip and its rate now to zero at land_rate
            s0, r0 = slip[landing], np.maximum(disc_rate[landing], 2.0 * g.land_rate)
            s.land_t0[landing], s.land_slip0[landing], s.land_rate0[landing] = s.t[landing], s0, r0
            s.land_s[landing] = 2.0 * s0 / (r0 + g.land_rate)
            s.phase[landing] = LAND
        hand_back = (s.phase != HAND_BACK) & locked
        s.lock_t0[hand_back] = s.t[hand_back]
        s.lock_throttle[hand_back] = raw[hand_back, INDEX["throttle"]]
        s.lock_torque[hand_back] = s.torque_cmd[hand_back]
        if hand_back.any():
            # the acceleration moves with the engine torque from the launch's to the pedal's
            p = self.params
            change = np.abs(raw[hand_back, INDEX["T_e_est"]] - self.engine.torque(w_e[hand_back], pedal[hand_back]))
            rise = change * self.ratio / (p.wheel_radius * p.vehicle_mass)
            s.hb_s[hand_back] = k * np.maximum(g.t_hb, 1.875 * rise / g.jerk_budget)
        s.phase[hand_back] = HAND_BACK
        # engine-speed target and its rate
        # (the engine rises with the clutch torque: the slip during the ramp stays small)
        ramp = np.maximum(s.ramp_s, 1e-9)
        x = clip(s.t / ramp, 0.0, 1.0)
        w_target = w_idle + (s.w_launch - w_idle) * _smooth(x)
        rate = (s.w_launch - w_idle) * 30.0 * (x * (1.0 - x)) ** 2 / ramp
        tau = np.minimum(s.t - s.land_t0, s.land_s)
        curve = np.where(s.land_s > 0, (s.land_rate0 - g.land_rate) / np.maximum(s.land_s, 1e-9), 0.0)
        slip_ref = s.land_slip0 - s.land_rate0 * tau + 0.5 * curve * tau**2 - g.land_rate * (s.t - s.land_t0 - tau)
        in_land = s.phase == LAND
        w_target = np.where(in_land, w_disc + slip_ref, w_target)
        rate = np.where(in_land, disc_rate - s.land_rate0 + curve * tau, rate)
        # clutch torque: the ramp, held through the landing
        torque = s.launch_torque * _smooth(x)
        s.torque_cmd = np.where(s.phase == HAND_BACK, s.torque_cmd, torque)
        error = w_target - w_e
        s.integral = clip(s.integral + g.ki * error * CONTROL_DT, -g.i_limit, g.i_limit)
        engine_torque = s.torque_cmd + self.inertia * rate + g.kp * error + s.integral
        throttle = self.engine.throttle_for_torque(w_e, engine_torque)
        # hand-back: clamp ramp, throttle to the pedal
        hb = s.phase == HAND_BACK
        y = _smooth((s.t - s.lock_t0) / np.maximum(s.hb_s, 1e-9))
        clamp = g.clamp_margin * np.maximum(s.lock_torque, self.engine.torque_range(w_e)[1]) + g.clamp_offset
        lock_force = s.lock_torque + (clamp - s.lock_torque) * y
        throttle = np.where(hb, s.lock_throttle + (pedal - s.lock_throttle) * y, throttle)
        torque_cl1 = np.where(hb, lock_force, s.torque_cmd)
        force = np.zeros((raw.shape[0], 2))
        force[:, 0] = clip(torque_cl1 / (self.torque_per_newton * s.k_mu), 0.0, self.force_max)
        return force, clip(throttle, 0.0, 1.0)
