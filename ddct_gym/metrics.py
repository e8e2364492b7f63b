"""Shift-quality metrics on arrays (docs/environment.md), as ``ddct_gym.rollout`` and so
evaluate.py and train.py's validation measure them.

All functions take per-step traces sampled at the control steps (``CONTROL_DT``, 10 ms) and
return SI values; leading axes are batch axes, the last axis is time. NaN marks steps after a
shift ended (batches of shifts of different lengths) and is ignored. The env computes the same
jerk step by step for its reward and its ``peak_jerk`` info. ``COMFORT_JERK`` (m/s^3, the
paper's recommended bound) and ``CONTROL_DT`` (s) are the env's (``ddct_gym.env``).
"""

from __future__ import annotations

import numpy as np

from ddct_gym.env import COMFORT_JERK, CONTROL_DT

__all__ = ["COMFORT_JERK", "CONTROL_DT", "comfort_share", "comfortable", "front_work", "jerk",
           "normalized_friction_work", "peak_jerk", "rms_jerk", "shift_speed_change", "torque_hole",
           "vibration_dose_value"]


def jerk(accel: np.ndarray, dt: float = CONTROL_DT) -> np.ndarray:
    """J_k = (a(t_k) - a(t_{k-1})) / dt; J_0 = 0 (the shift command)."""
    accel = np.asarray(accel, dtype=float)
    out = np.zeros_like(accel)
    out[..., 1:] = np.diff(accel, axis=-1) / dt
    return out


def peak_jerk(accel: np.ndarray, dt: float = CONTROL_DT) -> np.ndarray:
    """max |J| over the trace (m/s^3)."""
    return np.nanmax(np.abs(jerk(accel, dt)), axis=-1)


def rms_jerk(accel: np.ndarray, dt: float = CONTROL_DT) -> np.ndarray:
    """sqrt(mean J^2) over the steps after the shift command (m/s^3)."""
    j = jerk(accel, dt)[..., 1:]
    return np.sqrt(np.nanmean(j * j, axis=-1)) if j.shape[-1] else np.zeros(j.shape[:-1])


def vibration_dose_value(accel: np.ndarray, accel_pre: np.ndarray | float, dt: float = CONTROL_DT) -> np.ndarray:
    """VDV of the acceleration change a - a_pre: (integral (a - a_pre)^4 dt)^(1/4), m/s^1.75."""
    dev = np.asarray(accel, dtype=float) - np.asarray(accel_pre, dtype=float)[..., None]
    return (np.nansum(dev**4, axis=-1) * dt) ** 0.25


def torque_hole(t_out: np.ndarray, t_pre: np.ndarray | float, t_post: np.ndarray | float) -> np.ndarray:
    """Deepest drop of the output torque below the lower of its pre- and post-shift values
    (N m, >= 0): an upshift's natural step down to the new gear's torque is not a hole."""
    floor = np.minimum(np.asarray(t_pre, dtype=float), np.asarray(t_post, dtype=float))
    return np.maximum(floor - np.nanmin(np.asarray(t_out, dtype=float), axis=-1), 0.0)


def shift_speed_change(ratio_old: np.ndarray, ratio_new: np.ndarray, omega_w: np.ndarray) -> np.ndarray:
    """Engine speed change the shift demands (rad/s): (r_old - r_new) * omega_w at the command."""
    return np.abs(np.asarray(ratio_old) - np.asarray(ratio_new)) * np.asarray(omega_w)


def normalized_friction_work(work: np.ndarray, inertia_engine: float, inertia_input: float,
                             delta_omega: np.ndarray) -> np.ndarray:
    """W / (0.5 (I_e + I_in) delta_omega^2): friction work over the kinetic energy the
    engine side must shed or gain, so that shifts of different size compare."""
    return np.asarray(work) / (0.5 * (inertia_engine + inertia_input) * np.asarray(delta_omega) ** 2)


def comfortable(peak: np.ndarray, success: np.ndarray) -> np.ndarray:
    """Per shift: it completed with peak |J| <= ``COMFORT_JERK``.

    A shift that fails (stalls, over-revs or times out) is never within the bound, whatever its
    jerk: a clutch that never takes the torque over shifts without a jerk, but it does not shift.
    """
    peak, success = np.asarray(peak, dtype=float), np.asarray(success, dtype=bool)
    if peak.shape != success.shape:
        raise ValueError(f"peak and success differ in shape: {peak.shape} and {success.shape}")
    return success & (peak <= COMFORT_JERK)


def comfort_share(peak: np.ndarray, success: np.ndarray) -> float:
    """Share of all shifts that are ``comfortable``."""
    within = comfortable(peak, success)
    return float(np.mean(within)) if within.size else float("nan")


def front_work(jerk: float, front_jerk: np.ndarray, front_work_values: np.ndarray) -> float:
    """A jerk-versus-friction-work front's work at mean peak jerk ``jerk``: linear between its
    points (ordered by jerk), its nearest end beyond them."""
    order = np.argsort(front_jerk)
    return float(np.interp(jerk, np.asarray(front_jerk)[order], np.asarray(front_work_values)[order]))


def comfort_front_work(comfort: float, front_comfort: np.ndarray, front_work_values: np.ndarray) -> float:
    """A comfort-versus-friction-work front's work at comfort share ``comfort``: the least mean
    friction work of the settings that keep at least that share of shifts ``comfortable``, NaN
    when none does (a policy there is more comfortable than every setting). No interpolation:
    a share is a count of shifts, and only a setting that reaches it shows the work it costs."""
    front_comfort, front_work_values = np.asarray(front_comfort, float), np.asarray(front_work_values, float)
    if front_comfort.shape != front_work_values.shape:
        raise ValueError(f"comfort and work differ in shape: {front_comfort.shape} and {front_work_values.shape}")
    reach = front_comfort >= comfort
    return float(front_work_values[reach].min()) if reach.any() else float("nan")
