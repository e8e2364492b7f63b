"""Batched hybrid driveline of a dry dual-clutch transmission (the model of docs/physics.md).

A ``Driveline`` advances N vehicles at once; every parameter may differ per vehicle.
No Gymnasium here: the environment is a thin shell around this module. ``reset`` puts
vehicles into the quasi-steady start of a shift and raises ``StartError`` for a start the
locked clutch cannot hold. ``Driveline`` joins the equations (``ddct_gym.model``), the
integrator, whose docstring has the method in full (``ddct_gym.integrator``), and the event
search (``ddct_gym.events``); docs/physics.md, Where to change what, says which holds what.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ddct_gym.engine import EngineMap
from ddct_gym.events import EventResolution
from ddct_gym.integrator import Integrator
from ddct_gym.model import (
    N_STATE,
    ROLLING_FULL_SPEED,
    SIGNAL_INDEX,
    SIGNALS,
    W_E,
    W_IN,
    ActuatorConfig,
    DrivelineModel,
    StartError,
    rolling_direction,
)
from ddct_gym.params import RPM_TO_RAD_S, DDCTParams, check_gear

# The model's public names, importable from here as before the model had a module of its own
__all__ = ["ROLLING_FULL_SPEED", "SIGNALS", "SIGNAL_INDEX", "ActuatorConfig", "Driveline", "StartError",
           "rolling_direction"]


def _rows(value: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` broadcast to ``shape``, or ``value`` itself where it has that shape already (a
    reset's per-vehicle arrays mostly do: ``np.broadcast_to`` costs more than the rest of a
    check); the callers copy what they keep."""
    return value if value.shape == shape else np.broadcast_to(value, shape)


class Driveline(Integrator, EventResolution, DrivelineModel):
    """N DDCT drivelines stepped together; ``ddct_gym.integrator`` describes the method.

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
        self.record = record
        self.events: list[tuple[float, int, str]] = []
        self.last_substeps: np.ndarray | None = None
        self._init_model(n)
        self._init_integrator(n)
        self._clutch_dynamics()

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
        locked = _rows(np.asarray(locked_clutch), (n,)).astype(int)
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
        z, dirs, force, engine_torque = self._quasi_steady_start(idx, k, locked, speed, pedal)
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
        if idx.size and (idx.min() < 0 or idx.max() >= self.num_vehicles
                         or (idx.size > 1 and np.unique(idx).size != idx.size)):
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
        gears = _rows(np.asarray(gear), (n,))
        if gears.dtype.kind in "iu" and n and gears.min() >= 1 and gears.max() <= 6:
            out = gears.astype(int)
        else:
            out = np.array([check_gear(g) for g in gears.tolist()], dtype=int)
        if (out % 2 != parity).any():
            raise ValueError(f"{name} must be {'odd' if parity else 'even'}, got {gear!r}")
        return out

    @staticmethod
    def _finite(value: float | np.ndarray, n: int, name: str) -> np.ndarray:
        arr = _rows(np.asarray(value, dtype=float), (n,)).copy()
        if not np.isfinite(arr).all():
            raise ValueError(f"{name} must be finite, got {value!r}")
        return arr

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
        tau = _rows(np.asarray(time_constant, dtype=float), idx.shape)
        rate = _rows(np.asarray(np.inf if rate_limit is None else rate_limit, dtype=float), idx.shape)
        if (self._clutch_tau[idx] == tau).all() and (self._clutch_rate[idx] == rate).all():
            # The settings held (checked when set; NaN never equals): every window of a drive
            # starts so. The gains stay, only the cars' products may move.
            if self._by_car and not (self.reference or self._actuated) and (self._own != self._non_nominal).any():
                self._choose_products()
            return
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
