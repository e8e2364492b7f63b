"""Open-loop validation cases and helpers shared by the driveline tests.

Every case starts from the integrator's own reset state (the old gear's clutch locked with
its reset clamp force F0) and drives piecewise-constant clutch forces and throttle over
10 ms control steps; the input profiles are built from F0 so that they do not depend on
the integrator's exact clamp rule.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ddct_gym.env import CONTROL_DT

STATE_KEYS = ("theta_in", "omega_e", "omega_in", "omega_out", "theta_out", "omega_w")


def ramp(n: int, a: float, b: float) -> np.ndarray:
    """n control steps going linearly from a (exclusive) to b (inclusive)."""
    return np.linspace(a, b, n + 1)[1:]


@dataclass(frozen=True)
class Case:
    name: str
    odd_gear: int
    even_gear: int
    locked_clutch: int
    speed_kmh: float
    pedal: float
    build: Callable[[float], tuple[np.ndarray, np.ndarray]]
    expect: tuple[str, ...]   # the reference's lock/unlock event sequence
    doc: str


def _crossover_12(F0):
    # torque phase 0..0.15 s: CL1 ramps out while CL2 ramps in; inertia phase: CL2 at 2000 N
    # pulls the engine down to the CL2 disc speed (lock near 0.56 s); CL2 clamped at 0.7 s.
    F1 = np.concatenate([ramp(15, F0, 0.0), np.zeros(85)])
    F2 = np.concatenate([ramp(15, 0.0, 750.0), ramp(5, 750.0, 2000.0), np.full(50, 2000.0),
                         np.full(30, 3000.0)])
    return np.c_[F1, F2], np.full(100, 0.3)


def _unlock_mid_step(F0):
    # at 0.05 s the clamp drops to 0.9 F0 (still holding) and the throttle rises to 0.4: the
    # constraint torque grows past the static capacity inside the step that starts at 0.05 s;
    # the engine flares, then throttle 0.1 from 0.25 s brings it back and CL1 locks again.
    th = np.concatenate([np.full(5, 0.3), np.full(20, 0.4), np.full(35, 0.1)])
    F1 = np.concatenate([np.full(5, F0), np.full(55, 0.9 * F0)])
    return np.c_[F1, np.zeros(60)], th


def _downshift_21(F0):
    # 2-1 at 7.069 km/h: CL2 opens partly (350 N) and the throttle goes up to 0.8, the engine
    # flares up to the CL1 disc speed; CL1 comes on from 0.15 s and locks, CL2 ramps out,
    # throttle back to 0.3, CL1 clamped at 0.5 s.
    F2 = np.concatenate([ramp(3, F0, 350.0), np.full(17, 350.0), ramp(10, 350.0, 0.0), np.zeros(50)])
    F1 = np.concatenate([np.zeros(15), ramp(10, 0.0, 1000.0), np.full(25, 1000.0), np.full(30, 2500.0)])
    th = np.concatenate([ramp(3, 0.3, 0.8), np.full(17, 0.8), ramp(10, 0.8, 0.3), np.full(50, 0.3)])
    return np.c_[F1, F2], th


def _tie_up(F0):
    # CL1 clamped at 1600 N, CL2 ramped to 3000 N within 0.1 s: both carry torque (the tie-up
    # brakes the car); CL1 breaks loose at a boundary and keeps slipping with torque against CL2
    # until CL1 ramps out (0.4-0.5 s) and CL2 locks.
    F1 = np.concatenate([ramp(3, F0, 1600.0), np.full(37, 1600.0), ramp(10, 1600.0, 0.0), np.zeros(20)])
    F2 = np.concatenate([np.zeros(3), ramp(7, 0.0, 3000.0), np.full(60, 3000.0)])
    return np.c_[F1, F2], np.full(70, 0.3)


CASES = {
    "crossover_12": Case("crossover_12", 1, 2, 1, 17.51, 0.3, _crossover_12, ("unlock1", "lock2"),
                         "1-2 torque-phase crossover at 17.51 km/h, pedal 0.3, ending in a CL2 lock"),
    "unlock_mid_step": Case("unlock_mid_step", 1, 2, 1, 17.51, 0.3, _unlock_mid_step, ("unlock1", "lock1"),
                            "clamp drop + throttle rise: CL1 unlocks inside a control step, relocks later"),
    "downshift_21": Case("downshift_21", 1, 2, 2, 7.069, 0.3, _downshift_21, ("unlock2", "lock1"),
                         "2-1 downshift at 7.069 km/h with engine flare to the CL1 disc speed"),
    "tie_up": Case("tie_up", 1, 2, 1, 17.51, 0.3, _tie_up, ("unlock1", "lock2"),
                   "tie-up: both clutches clamped hard and carrying torque at once"),
}


def locked_force(init_force: np.ndarray, locked_clutch: int) -> float:
    return float(np.asarray(init_force)[0, locked_clutch - 1])


class EventLog:
    """Collects ``Driveline.events`` whether the list is cumulative or holds the last step only.

    Built right after a reset with ``EventLog(dl.events)``: what the list holds then (events of
    earlier episodes, if the integrator keeps them) is taken as already seen.
    """

    def __init__(self, baseline=()):
        self.events: list = []
        self._prev: list = list(baseline)

    def update(self, current):
        current = list(current)
        n = len(self._prev)
        if len(current) >= n and n and current[:n] == self._prev:
            new = current[n:]
        elif n and current == self._prev:
            new = []
        else:
            new = current
        self.events.extend(new)
        self._prev = current


def run_integrator(case: Case, params, substeps: int = 10, record: bool = True):
    """Reset a one-vehicle Driveline to the case's start and drive its inputs.

    Returns (truth0, list of truth dicts after each step, events [(t, kind)], forces, throttle,
    list of last_substeps arrays or None).
    """
    from ddct_gym.driveline import Driveline

    dl = Driveline(num_vehicles=1, params=params, control_dt=CONTROL_DT, substeps=substeps, record=record)
    init = dl.reset(odd_gear=case.odd_gear, even_gear=case.even_gear, locked_clutch=case.locked_clutch,
                    speed=case.speed_kmh / 3.6, throttle=case.pedal)
    F0 = locked_force(init["force"], case.locked_clutch)
    forces, throttle = case.build(F0)
    truth0 = {k: np.array(v, dtype=float, copy=True) for k, v in dl.truth().items()}
    log = EventLog(dl.events if record else ())
    truths, subs = [], []
    for k in range(throttle.size):
        dl.step(forces[k][None, :], throttle[k:k + 1])
        truths.append({key: np.array(v, dtype=float, copy=True) for key, v in dl.truth().items()})
        if record:
            log.update(dl.events)
            subs.append(np.array(dl.last_substeps, dtype=float, copy=True))
    events = [(float(t), str(kind)) for (t, i, kind) in log.events if int(i) == 0]
    return dict(truth0=truth0, truths=truths, events=events, forces=forces, throttle=throttle,
                substeps=subs if record else None, init=init)


def series(truths, key, index=0):
    return np.array([np.asarray(t[key], dtype=float).reshape(-1)[index] for t in truths])
