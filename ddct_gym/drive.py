"""A whole drive cycle per sub-env: the cruise under the driver, shift and launch windows between.

``DriveCore`` runs N cars over one cycle (or a segment of one), each on its own clock. A car
cruises (``ddct_gym.cruise``) until the shift schedule (``ddct_gym.shift_schedule``) wants
another gear or, standing, the trace ahead moves off: then a window opens in the
``WindowCore`` (``ddct_gym.drive_windows``) and the agent acts every 10 ms until the shift or
launch ends, when the cruise takes over again. So every sub-env is always inside a window when
the agent is asked, and the cruise between windows costs no agent step.

Carried through the whole cycle: the clutch heat (the thermal truth and the control unit's
estimate, cooled over each cruise), the driver's error integral, and the cycle's accounts: the
friction work of every window, the heat stored since the cycle's start and lost to the ambient
(``friction_work = heat_stored + heat_lost`` to rounding), the trace error, the time with an
interface above the fade onset, and each window's outcome. ``CycleRecord`` keeps a 1 Hz log of
one car's speed, gear and clutch temperatures and its windows, for figures.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ddct_gym.cruise import CRUISE_DT, CRUISE_DT_MAX, RigidCars, cruise_step, pedal_for
from ddct_gym.cruise_alone import COARSE_SLACK_M_S2, ENDED, NEAR_STOP_M_S, LoneCruise
from ddct_gym.cruise_heat import HOT_C, CruiseCooling
from ddct_gym.cycles import KMH, DriveCycle, cycle_argument
from ddct_gym.drive_windows import DriveShift, WindowCore
from ddct_gym.driver import DriverParams
from ddct_gym.engine import EngineMap
from ddct_gym.env import (
    _I,
    COMFORT_JERK,
    CONTROL_DT,
    ResetNeededError,
    RewardWeights,
    _dataclass_argument,
    _fields_of,
    params_argument,
)
from ddct_gym.kernels import clip
from ddct_gym.launch import launch_randomization
from ddct_gym.launch_scenarios import LaunchDistribution, LaunchScenario
from ddct_gym.params import RPM_TO_RAD_S, DDCTParams, real_number
from ddct_gym.scenarios import checked_options
from ddct_gym.shield import Shield
from ddct_gym.shift_schedule import ShiftSchedule, lines_kmh, start_gear
from ddct_gym.thermal import INTERFACE_COLUMNS, ThermalParams, check_temperature, start_temperatures

DRIVE_KEYS = ("params", "grade", "clutch_temperature")  # a drive reset's options
SHIFT_WINDOW, LAUNCH_WINDOW = 1, 2
LAUNCH_PEDAL_RANGE = (0.1, 1.0)  # DDCTLaunch-v0's: a launch presses the pedal
LAUNCH_RPM = 1100.0  # the engine speed the driver's launch pedal is read at (the launch controller's range)
CONTEXT_SIZE = 4  # window kind, cycle progress, trace speed now and PREVIEW_S ahead
PREVIEW_S = 3.0
SPEED_SCALE = 40.0  # m/s, the observation's speed scale
# Cruises of fewer cars than this run in Python floats (ddct_gym.cruise_alone), bit for bit alike.
ALONE_MAX = 8


def driver_argument(value: Any) -> DriverParams:
    return _dataclass_argument(value, DriverParams, "driver", lambda d: _fields_of(DriverParams, d, "driver"))


def schedule_argument(value: Any) -> ShiftSchedule:
    return _dataclass_argument(value, ShiftSchedule, "schedule", lambda d: _fields_of(ShiftSchedule, d, "schedule"))


def drive_thermal_argument(value: Any) -> ThermalParams:
    """The thermal network of a drive: True or None (``ThermalParams()``), a ``ThermalParams`` or a
    dict of its fields; a drive without clutch heat is refused."""
    if value is True or value is None:
        return ThermalParams()
    if value is False:
        raise ValueError("thermal=False: a drive carries the clutch heat from window to window, it needs the "
                         "thermal network")
    return _dataclass_argument(value, ThermalParams, "thermal", lambda d: _fields_of(ThermalParams, d, "thermal"))


@dataclass
class CycleRecord:
    """One car's drive at 1 Hz: time (s), speed (m/s), gear (0: clutches open), each clutch's
    interface temperature (C), and its windows as dicts (``start_s``, ``end_s``, ``kind``
    "launch" or the shift's name, ``success``, ``peak_jerk``, ``friction_work``)."""

    time_s: np.ndarray
    v: np.ndarray
    gear: np.ndarray
    temp_c: np.ndarray
    windows: list[dict[str, Any]] = field(default_factory=list)

    @classmethod
    def empty(cls, duration_s: float) -> CycleRecord:
        n = math.floor(duration_s) + 1
        return cls(np.arange(n, dtype=float), np.full(n, np.nan), np.full(n, -1, dtype=np.int64),
                   np.full((n, 2), np.nan))


class DriveCore:
    """Batched drive-cycle episodes (see the module docstring); the env classes are shells."""

    def __init__(self, num_envs: int, cycle: str | DriveCycle = "wltc_3b", start_s: float = 0.0,
                 duration_s: float | None = None, params: DDCTParams | Mapping[str, Any] | None = None,
                 randomize: Any = False, driver: DriverParams | Mapping[str, Any] | None = None,
                 schedule: ShiftSchedule | Mapping[str, Any] | None = None,
                 thermal: bool | ThermalParams | Mapping[str, Any] | None = True,
                 reward_weights: RewardWeights | Mapping[str, Any] | None = None, peak_temperature: float = 0.0,
                 clutch_temperature: float | tuple[float, float] | None = None, cruise_dt: float = CRUISE_DT,
                 cruise_dt_max: float = CRUISE_DT_MAX,
                 substeps: int = 10, obs_noise: float = 0.0, record: bool = False,
                 shield: bool | Shield | Mapping[str, Any] | None = False) -> None:
        self.num_envs = n = int(num_envs)
        base = cycle_argument(cycle)
        self.cycle = base.segment(start_s, duration_s) if (start_s, duration_s) != (0.0, None) else base
        self.params = params_argument(params)
        self.driver = driver_argument(driver)
        self.schedule = schedule_argument(schedule)
        thermal_params = drive_thermal_argument(thermal)
        self.peak_temperature = real_number(peak_temperature, "peak_temperature")
        if self.peak_temperature < 0:
            raise ValueError(f"peak_temperature must be >= 0 (per C), got {peak_temperature!r}")
        self.cruise_dt = real_number(cruise_dt, "cruise_dt")
        self.cruise_dt_max = real_number(cruise_dt_max, "cruise_dt_max")
        if not 0.0 < self.cruise_dt <= self.cruise_dt_max <= 1.0:
            raise ValueError(f"cruise_dt and cruise_dt_max must satisfy 0 < cruise_dt <= cruise_dt_max <= 1 s, got "
                             f"{cruise_dt!r} and {cruise_dt_max!r}")
        self.start_clutch_c = _clutch_pair(clutch_temperature, thermal_params.start_c, "clutch_temperature")
        self.cars_drawn = LaunchDistribution(LAUNCH_PEDAL_RANGE, (0.0, 0.0), launch_randomization(randomize))
        self.windows = WindowCore(n, params=self.params, reward_weights=reward_weights, thermal=thermal_params,
                                  substeps=substeps, obs_noise=obs_noise, shield=shield)
        self.reward_weights = self.windows.reward_weights
        self.engine = EngineMap(self.params)
        self.cars = RigidCars.empty(n)
        self.nominal = RigidCars.of([self.params])
        self.car_params: list[DDCTParams] = [self.params] * n
        self.cooling = CruiseCooling(thermal_params, n, self.cruise_dt, self.cruise_dt_max)
        self.capacities = self.cooling.capacities
        self.calm = np.zeros(n, dtype=bool)  # the cruise's cooling may wait (CruiseCooling.is_calm)
        self.record = bool(record)
        self.records: list[CycleRecord | None] = [None] * n
        self.last_records: list[CycleRecord | None] = [None] * n  # each sub-env's record of its last cycle
        self.rngs: list[np.random.Generator | None] = [None] * n
        f = lambda: np.zeros(n)  # noqa: E731
        i = lambda: np.zeros(n, dtype=np.int64)  # noqa: E731
        self.t, self.v, self.integral, self.pedal, self.dwell_until, self.window_t0 = f(), f(), f(), f(), f(), f()
        self.load = f()  # the pedal as the schedule reads it (filtered)
        self.gear, self.kind, self.target = i(), i(), i()
        self.nodes, self.estimate, self.start_nodes = np.zeros((n, 6)), np.zeros((n, 6)), np.zeros((n, 6))
        self.work_j, self.lost_j = f(), f()
        self.shifts, self.launches, self.shift_ok, self.launch_ok, self.comfort_ok = i(), i(), i(), i(), i()
        self.peak_jerk, self.peak_temp, self.hot_s, self.sq_err = f(), f(), f(), f()
        # the window/cruise split (benchmarks/drive_cycle.py): car-steps taken and wall time, s
        self.cruise_steps = self.window_steps = 0
        self.cruise_seconds = self.window_seconds = 0.0
        self.ended = np.zeros(n, dtype=bool)  # the cycle has ended: the sub-env needs a reset
        self._started = np.zeros(n, dtype=bool)
        self._alone = LoneCruise(self)

    # ------------------------------------------------------------------ reset
    def reset(self, idx: np.ndarray, rngs: Sequence[np.random.Generator],
              options: Sequence[Mapping[str, Any] | None]) -> None:
        """Draw the cars of sub-envs ``idx`` and drive each to its cycle's first window."""
        params, nodes = [], []
        for rng, opts in zip(rngs, options, strict=True):
            opts = checked_options(opts, DRIVE_KEYS)
            draw = {k: opts[k] for k in ("params", "grade") if k in opts}
            params.append(self.cars_drawn.draw(rng, self.params, {**draw, "pedal": 0.5}).params)
            pair = _clutch_pair(opts.get("clutch_temperature"), None, "reset option 'clutch_temperature'")
            nodes.append(start_temperatures(self.windows.thermal.params, np.array([pair or self.start_clutch_c]))[0])
        for k, i in enumerate(idx.tolist()):
            self.car_params[i] = params[k]
            self.rngs[i] = rngs[k]
        self.cars.load(idx, params)
        self.nodes[idx] = self.estimate[idx] = self.start_nodes[idx] = np.array(nodes)
        self.cooling.pending[idx] = 0
        v0 = self.cycle.speed(np.zeros(idx.size))
        self.t[idx], self.v[idx], self.integral[idx], self.dwell_until[idx] = 0.0, v0, 0.0, -np.inf
        a0 = np.zeros(idx.size)
        gear = start_gear(self.schedule, v0 * KMH, a0)
        self.gear[idx] = np.where(v0 > 0, gear, 0)
        self.pedal[idx] = self.load[idx] = 0.0
        for name in ("work_j", "lost_j", "shifts", "launches", "shift_ok", "launch_ok", "comfort_ok", "peak_jerk",
                     "hot_s", "sq_err"):
            getattr(self, name)[idx] = 0
        self.peak_temp[idx] = self.nodes[idx][:, INTERFACE_COLUMNS].max(axis=1)
        self.ended[idx] = False
        if self.record:
            for i in idx.tolist():
                self.last_records[i] = self.records[i]
                self.records[i] = CycleRecord.empty(self.cycle.duration_s)
            self._log(idx)
        ended = self._cruise(idx)
        if ended.size:
            self._started[idx] = False
            raise ValueError(f"the drive {self.cycle.name} holds no shift or launch for car(s) {ended.tolist()}: an "
                             "episode needs at least one window (choose a longer segment)")
        self._started[idx] = True

    # ------------------------------------------------------------------- step
    def step(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance every sub-env's window by one control step; where a window ends, cruise on to
        the next. Returns (observation, reward, terminated: the cycle has ended)."""
        if not self._started.all() or self.ended.any():
            missing = np.flatnonzero(~self._started | self.ended).tolist()
            raise ResetNeededError(f"sub-env(s) {missing} have no window to step (never reset, a failed reset, or "
                                   "the cycle has ended): reset them first")
        w = self.windows
        started = time.perf_counter()
        _, reward, done, failed = w.step(action)
        self.window_seconds += time.perf_counter() - started
        self.window_steps += self.num_envs
        t = self.window_t0 + w.driveline.time
        v = w.driveline.signal("v")
        self.sq_err += (v - self.cycle.speed(t)) ** 2 * CONTROL_DT
        interface = w.thermal.interface_c
        hottest = interface.max(axis=1)
        self.hot_s += CONTROL_DT * (hottest > HOT_C)
        reward = reward - self._peak_rise(hottest)
        if self.record:
            self._log_window(t, v, interface)
        terminated = np.zeros(self.num_envs, dtype=bool)
        if done.any():
            idx = np.flatnonzero(done)
            self._close(idx, failed[idx])
            ended = self._cruise(idx)
            terminated[ended] = True
            self.ended[ended] = True
        return self.observation(), reward, terminated

    def _peak_rise(self, hottest_c: np.ndarray) -> np.ndarray:
        """The cycle's peak-temperature term: ``peak_temperature`` times the rise of the capped
        excess of the cycle's peak interface temperature over the reward's threshold."""
        before = self.peak_temp.copy()
        np.maximum(self.peak_temp, hottest_c, out=self.peak_temp)
        if not self.peak_temperature:
            return np.zeros(self.num_envs)
        w = self.reward_weights
        return self.peak_temperature * (w.temperature_excess(self.peak_temp) - w.temperature_excess(before))

    # ---------------------------------------------------------------- windows
    def _close(self, idx: np.ndarray, failed: np.ndarray) -> None:
        """Book the windows of ``idx`` that ended and hand their cars back to the cruise."""
        w, dl = self.windows, self.windows.driveline
        success = ~failed
        launch = self.kind[idx] == LAUNCH_WINDOW
        peak = w._info[idx, _I["peak_jerk"]]
        work = dl.friction_work[idx].sum(axis=1)
        self.launches[idx] += launch
        self.shifts[idx] += ~launch
        self.launch_ok[idx] += launch & success
        self.shift_ok[idx] += ~launch & success
        self.comfort_ok[idx] += success & (peak <= COMFORT_JERK)
        np.maximum.at(self.peak_jerk, idx, peak)
        self.work_j[idx] += work
        self.lost_j[idx] += w.thermal.heat_lost[idx]
        self.nodes[idx] = w.thermal.temps[idx]
        self.estimate[idx] = w.estimate.temps[idx]
        t_end = self.window_t0[idx] + dl.time[idx]
        if self.record:
            names = w._shift_names
            for k, i in enumerate(idx.tolist()):
                self.records[i].windows.append({
                    "start_s": float(self.window_t0[i]), "end_s": float(t_end[k]), "kind": str(names[i]),
                    "success": bool(success[k]), "peak_jerk": float(peak[k]), "friction_work": float(work[k])})
        self.t[idx] = t_end
        v = self.v[idx] = np.maximum(dl.signal("v")[idx], 0.0)
        self.gear[idx] = self._gear_after(idx, launch, success, v)
        self.dwell_until[idx] = t_end + self.schedule.min_dwell_s
        self.kind[idx] = 0

    def _gear_after(self, idx: np.ndarray, launch: np.ndarray, success: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The gear a car cruises on in after its window: the shift's new gear (a failed shift is
        completed by the control unit's fallback where the new gear's engine speed allows, else
        the old gear is kept, else the clutches open), first gear after a launch (open clutches
        after a failed one)."""
        rpm = self.cars.ratio[idx] * (v / self.cars.radius[idx])[:, None] / RPM_TO_RAD_S
        overrev = np.array([self.car_params[i].engine_overrev_rpm for i in idx.tolist()])
        fits = (rpm >= self.schedule.open_rpm) & (rpm < overrev[:, None])
        rows = np.arange(idx.size)
        new, old = self.target[idx], self.gear[idx]
        shift_gear = np.where(fits[rows, new], new, np.where(fits[rows, old], old, 0))
        return np.where(launch, np.where(success & fits[:, 1], 1, 0), shift_gear)

    def _open(self, idx: np.ndarray, target: np.ndarray) -> None:
        """Open a window in each sub-env of ``idx``: a shift to gear ``target`` or (target 0) a launch."""
        scen = []
        for k, i in enumerate(idx.tolist()):
            p = self.car_params[i]
            nodes = tuple(self.nodes[i].tolist())
            if target[k] == 0:
                scen.append(LaunchScenario(pedal=float(self._launch_pedal(np.array([i]))[0]), grade=p.road_grade,
                                           params=p, thermal_nodes=nodes))
            else:
                scen.append(DriveShift(shift=f"{self.gear[i]}-{target[k]}", speed_kmh=float(self.v[i] * KMH),
                                       pedal=float(clip(self.pedal[i], 0.0, 1.0)), grade=p.road_grade, params=p,
                                       thermal_nodes=nodes))
        self.windows.start(idx, scen, self.estimate[idx], [self.rngs[i] for i in idx.tolist()])
        self.kind[idx] = np.where(target == 0, LAUNCH_WINDOW, SHIFT_WINDOW)
        self.target[idx] = target
        self.window_t0[idx] = self.t[idx]

    def _launch_pedal(self, rows: np.ndarray) -> np.ndarray:
        """The pedal a stopped driver presses: what the trace ahead asks of first gear at
        ``LAUNCH_RPM``, within ``LAUNCH_PEDAL_RANGE``."""
        d = self.driver
        t = self.t[rows]
        a_dem = (self.cycle.speed(t + d.preview_s) - self.cycle.speed(t)) / d.preview_s
        gear = np.ones(rows.size, dtype=np.int64)
        v = LAUNCH_RPM * RPM_TO_RAD_S * self.cars.radius[rows] / self.cars.ratio[rows, 1]
        pedal, _, _ = pedal_for(self.cars, self.nominal, self.engine, rows, gear, v, a_dem,
                             np.full(rows.size, LAUNCH_RPM * RPM_TO_RAD_S))
        return clip(pedal, *LAUNCH_PEDAL_RANGE)

    # ----------------------------------------------------------------- cruise
    def _cruise(self, idx: np.ndarray) -> np.ndarray:
        """Cruise the cars of ``idx`` to their next window, which it opens, or to the cycle's
        end; returns the sub-envs whose cycle ended.

        The step is ``cruise_dt`` near anything that opens a window or the clutch (within a
        coarse step's travel of a schedule line, slow, standing, or holding a gear's dwell) and
        ``cruise_dt_max`` elsewhere. A few cars cruise one by one in Python floats
        (``ddct_gym.cruise_alone``, the same steps bit for bit)."""
        started = time.perf_counter()
        self.calm[idx] = self.cooling.is_calm(self.nodes[idx], self.peak_temp[idx])
        if idx.size < ALONE_MAX and not self.record:
            ended, opening, targets = [], [], []
            for i in idx.tolist():
                target = self._alone.run(self, i)
                self._alone.take_heat(self, i)
                if target == ENDED:
                    ended.append(i)
                else:
                    opening.append(i)
                    targets.append(target)
            if opening:  # one batched start: a window starts the same in any batch
                self._open(np.array(opening), np.array(targets))
            self.cruise_seconds += time.perf_counter() - started
            return np.array(ended, dtype=np.int64)
        end = self.cycle.duration_s
        d, s = self.driver, self.schedule
        fine, coarse = self.cruise_dt, self.cruise_dt_max
        active, ended = idx, []
        lag = 1.0 / max(s.pedal_filter_s, 1e-9)
        while active.size:
            k = active.size
            t = self.t[active]
            refs = self.cycle.speed(np.concatenate((t, t + d.preview_s)))
            v_ref, v_ahead = refs[:k], refs[k:]
            gear, v = self.gear[active], self.v[active]
            kmh = v * KMH
            up, down = lines_kmh(s, np.maximum(gear, 1), self.load[active])
            # what opens a window here: the schedule's next gear, or a standing car whose trace moves off
            at_end = t >= end - 1e-9
            dwelling = t < self.dwell_until[active]
            target = gear + (kmh > up) - (kmh < down)
            shift = (gear > 0) & (target != gear) & ~dwelling & ~at_end
            launch = ((gear == 0) & (v <= 0.0) & ~at_end & (v_ahead * KMH > d.launch_speed_kmh)
                      & (v_ahead > v_ref))
            opening = shift | launch
            if opening.any():
                self._take_heat(active[opening])
                self._open(active[opening], np.where(shift[opening], target[opening], 0))
            if at_end.any():
                self._take_heat(active[at_end])
                ended.append(active[at_end])
            go = ~(at_end | opening)
            if not go.all():
                active, t, v_ref, v_ahead, gear, v, kmh, up, down, dwelling = (
                    x[go] for x in (active, t, v_ref, v_ahead, gear, v, kmh, up, down, dwelling))
                if not active.size:
                    break
            reach = (np.abs(v_ahead - v_ref) * (1.0 / d.preview_s) + COARSE_SLACK_M_S2) * coarse * KMH
            near = (gear == 0) | (v < NEAR_STOP_M_S) | dwelling | (up - kmh < reach) | (kmh - down < reach)
            dt = np.minimum(np.where(near, fine, coarse), end - t)
            step = cruise_step(self.cars, self.nominal, self.engine, d, active, gear, v, self.integral[active], v_ref,
                               v_ahead, dt)
            self.sq_err[active] += (v - v_ref) ** 2 * dt
            self._cool(active, dt)
            self.cruise_steps += active.size
            self.t[active] = t + dt
            self.v[active], self.integral[active], self.pedal[active] = step.v, step.integral, step.pedal
            self.load[active] += (step.pedal - self.load[active]) * np.minimum(dt * lag, 1.0)
            # the clutch opens (no window) as the car brakes towards a stop
            rpm = self.cars.ratio[active, gear] * step.v / self.cars.radius[active] * (1.0 / RPM_TO_RAD_S)
            opens = (gear > 0) & ((rpm < s.open_rpm) | ((gear == 1) & (step.v * KMH < s.open_speed_kmh)
                                                       & (step.pedal <= 0)))
            if opens.any():
                self.gear[active[opens]] = 0
            if self.record:
                self._log(active)
        self.cruise_seconds += time.perf_counter() - started
        return np.concatenate(ended) if ended else np.zeros(0, dtype=np.int64)

    def _cool(self, rows: np.ndarray, dt: np.ndarray) -> None:
        """The cruise's clutch heat over a step of ``dt`` (per car): a calm car counts the step,
        a hot one (or a step of another length) steps, with the hot time and the peak."""
        c = self.cooling
        fine = dt == c.fine_dt
        coarse = ~fine & (dt == c.coarse_dt)
        waits = self.calm[rows] & (fine | coarse)
        c.pending[rows, 0] += fine & waits
        c.pending[rows, 1] += coarse & waits
        if waits.all():
            return
        for step_dt in np.unique(dt[~waits]).tolist():
            r = rows[~waits & (dt == step_dt)]
            self._take_heat(r)
            self.nodes[r], self.estimate[r], lost, hottest = c.step(self.nodes[r], self.estimate[r], step_dt)
            self.lost_j[r] += lost
            self.hot_s[r] += step_dt * (hottest > HOT_C)
            self.peak_temp[r] = np.maximum(self.peak_temp[r], hottest)
            self.calm[r] = c.is_calm(self.nodes[r], self.peak_temp[r])

    def _take_heat(self, rows: np.ndarray) -> None:
        """Take the pending cooling steps of ``rows``."""
        rows = rows[self.cooling.pending[rows].any(axis=1)]
        if rows.size:
            truth, estimate, lost = self.cooling.taken(rows, self.nodes[rows], self.estimate[rows])
            self.nodes[rows], self.estimate[rows] = truth, estimate
            self.lost_j[rows] += lost
            self.cooling.pending[rows] = 0

    # ------------------------------------------------------------------ record
    def _log(self, rows: np.ndarray) -> None:
        """The 1 Hz record of cruising cars ``rows`` at their time now."""
        truth = self.cooling.taken(rows, self.nodes[rows], self.estimate[rows])[0]  # a view: nothing taken
        for k, i in enumerate(rows.tolist()):
            self._log_one(i, self.t[i], self.v[i], self.gear[i], truth[k, INTERFACE_COLUMNS])

    def _log_window(self, t: np.ndarray, v: np.ndarray, interface: np.ndarray) -> None:
        crossed = np.flatnonzero(np.floor(t + 1e-9) > np.floor(t - CONTROL_DT + 1e-9))
        for i in crossed.tolist():
            self._log_one(i, t[i], v[i], -self.target[i] if self.kind[i] == SHIFT_WINDOW else 0, interface[i])

    def _log_one(self, i: int, t: float, v: float, gear: int, temps: np.ndarray) -> None:
        rec = self.records[i]
        k = math.floor(t + 1e-9)
        if k < rec.v.size:
            rec.v[k], rec.gear[k], rec.temp_c[k] = v, gear, temps

    # ---------------------------------------------------------------- outputs
    def observation(self) -> np.ndarray:
        """The windows' shift-frame observations (23 entries, the temperature estimates last) and
        the cycle context: window kind (+1 shift, -1 launch), cycle progress (0..1), trace speed
        now and ``PREVIEW_S`` ahead (/ 40 m/s)."""
        t = self.window_t0 + self.windows.driveline.time
        context = np.column_stack((np.where(self.kind == LAUNCH_WINDOW, -1.0, 1.0),
                                   np.minimum(t / self.cycle.duration_s, 1.0),
                                   self.cycle.speed(t) / SPEED_SCALE, self.cycle.speed(t + PREVIEW_S) / SPEED_SCALE))
        return np.concatenate((self.windows.observation(), context.astype(np.float32)), axis=1)

    def cycle_info(self) -> dict[str, np.ndarray]:
        """The cycle's accounts so far, per sub-env (arrays; SI units, temperatures in C)."""
        elapsed = np.maximum(np.where(self.kind > 0, self.window_t0 + self.windows.driveline.time, self.t), 1e-9)
        stored = (self._nodes_now() - self.start_nodes) @ self.capacities
        work = self.work_j + np.where(self.kind > 0, self.windows.driveline.friction_work.sum(axis=1), 0.0)
        lost = self.lost_j + np.where(self.kind > 0, self.windows.thermal.heat_lost, 0.0)
        return {"cycle_time": elapsed, "window": np.where(self.kind == LAUNCH_WINDOW, "launch", "shift"),
                "shifts": self.shifts.copy(), "launches": self.launches.copy(), "shifts_ok": self.shift_ok.copy(),
                "launches_ok": self.launch_ok.copy(), "comfort_ok": self.comfort_ok.copy(),
                "peak_jerk_max": self.peak_jerk.copy(), "cycle_friction_work": work, "cycle_heat_stored": stored,
                "cycle_heat_lost": lost, "peak_clutch_temp": self.peak_temp.copy(), "hot_mode_s": self.hot_s.copy(),
                "trace_rmse_kmh": np.sqrt(self.sq_err / elapsed) * KMH, "cycle_ended": self.ended.copy()}

    def _nodes_now(self) -> np.ndarray:
        return np.where((self.kind > 0)[:, None], self.windows.thermal.temps, self.nodes)


def _clutch_pair(value: Any, default: float | None, name: str) -> tuple[float, float] | None:
    """A clutch start temperature: one number for both clutches or a (CL1, CL2) pair, C."""
    if value is None:
        return None if default is None else (default, default)
    if isinstance(value, (int, float, np.number)) and not isinstance(value, bool):
        c = check_temperature(value, name)
        return c, c
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:
        raise ValueError(f"{name} must be a temperature in C or a (CL1, CL2) pair, got {value!r}")
    return check_temperature(value[0], name), check_temperature(value[1], name)
