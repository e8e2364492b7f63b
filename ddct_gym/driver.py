"""The driver of a drive cycle: the pedal and the brake that follow the speed trace.

The driver asks for an acceleration: the trace's own over the next ``preview_s`` (the
feedforward a driver reads off the road ahead) plus a PI on the speed error, the integral held
while the powertrain or the brake saturates (anti-windup). ``ddct_gym.cruise`` turns it into a
wheel force through the nominal car's road load and inertia (the driver knows the car it
usually drives, not this one's mass or engine), the pedal through the inverse engine map, and
brakes for what the closed throttle does not take. With the clutches open (below the clutch's
opening speed) a rolling car is braked to a stop at least at ``stop_decel_m_s2``: a launch
starts from rest. A stopped driver presses the pedal once the
trace ahead rises above ``launch_speed_kmh``. docs/physics.md, Drive cycles, names the values
as assumptions.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ddct_gym.params import real_number


@dataclass(frozen=True)
class DriverParams:
    """Gains and limits of the trace-following driver (SI units; see the module docstring)."""

    speed_gain_per_s: float = 1.5  # m/s^2 asked per m/s below the trace
    integral_gain_per_s2: float = 0.3  # m/s^2 asked per m behind the trace
    integral_limit_m: float = 3.0  # the integral's bound, m
    preview_s: float = 0.5  # s: the feedforward is the trace's slope over this look-ahead
    brake_decel_max_m_s2: float = 8.0  # the strongest braking the driver applies
    launch_speed_kmh: float = 0.5  # a stopped driver starts when the trace ahead exceeds this
    stop_decel_m_s2: float = 1.5  # with the clutches open, a rolling car brakes at least this hard to a stop

    def __post_init__(self) -> None:
        for f in fields(self):
            number = real_number(getattr(self, f.name), f"DriverParams.{f.name}")
            if not number > 0:
                raise ValueError(f"DriverParams.{f.name} must be > 0, got {number!r}")
            object.__setattr__(self, f.name, number)


def demanded_acceleration(p: DriverParams, v_ref: np.ndarray, v_ahead: np.ndarray, v: np.ndarray,
                          integral: np.ndarray) -> np.ndarray:
    """The acceleration (m/s^2) the driver asks for: trace feedforward ``(v_ahead - v_ref) /
    preview_s`` plus the PI on the error ``v_ref - v`` (m/s) and its ``integral`` (m)."""
    feedforward = (v_ahead - v_ref) * (1.0 / p.preview_s)
    return feedforward + p.speed_gain_per_s * (v_ref - v) + p.integral_gain_per_s2 * integral


def integrated_error(p: DriverParams, integral: np.ndarray, error: np.ndarray, dt: np.ndarray | float,
                     hold_up: np.ndarray, hold_down: np.ndarray) -> np.ndarray:
    """The integral of the speed error (m) after ``dt`` s: not growing where ``hold_up`` (full
    pedal) nor falling where ``hold_down`` (full brake), bounded by ``integral_limit_m``."""
    step = error * dt
    step = np.where((hold_up & (step > 0)) | (hold_down & (step < 0)), 0.0, step)
    return np.minimum(np.maximum(integral + step, -p.integral_limit_m), p.integral_limit_m)
