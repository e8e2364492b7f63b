"""The cruise of one car in Python floats: ``DriveCore``'s cruise loop, for a car that cruises alone.

The windows of randomized cars end at different steps, so most cruises run one car at a time.
There a step of the vectorized cruise (``ddct_gym.cruise.cruise_step`` inside
``DriveCore._cruise``) is some two hundred numpy calls on one-element arrays, each costing about a
microsecond whatever its size. ``LoneCruise.run`` takes the same steps with Python floats: the
same operations in the same order (IEEE arithmetic gives the same bits either way, and the
lookups are the same interpolations), so a car's drive is bit for bit the same whichever path
cruises it; tests/test_drive_env.py checks it over whole cycles of randomized cars.
"""

from __future__ import annotations

import bisect
import math
from typing import Any

from ddct_gym.cruise_heat import HOT_C, dot, times
from ddct_gym.cycles import KMH
from ddct_gym.model import ROLLING_FULL_SPEED
from ddct_gym.params import RPM_TO_RAD_S
from ddct_gym.shift_schedule import GEARS

DriveCore = Any  # ddct_gym.drive.DriveCore, which imports this module

COARSE_SLACK_M_S2 = 1.0  # see ddct_gym.drive
NEAR_STOP_M_S = 3.0
ENDED = -1  # ``run``'s answer when the cycle ended (else the gear of the window to open, 0: a launch)


class LoneCruise:
    """The constants of a drive's cruise as Python floats and lists, and its loop for one car."""

    def __init__(self, core: DriveCore) -> None:
        c, d, s, e = core.cycle, core.driver, core.schedule, core.engine
        self.trace_t, self.trace_v = c.time_s.tolist(), c.speed_m_s.tolist()
        xp, fp = self.trace_t, self.trace_v
        # each segment's slope, as np.interp computes it at every lookup
        self._trace_slope = [(fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]) for j in range(len(xp) - 1)]
        self._trace_ends = xp[0], xp[-1], fp[0], fp[-1]
        self.end = c.duration_s
        self.preview, self.inv_preview = d.preview_s, 1.0 / d.preview_s
        self.driver = d
        self.up = [tuple(line) for line in s.upshift_kmh]
        self.down = [tuple(line) for line in s.downshift_kmh]
        self.dwell_s, self.open_rpm, self.open_kmh = s.min_dwell_s, s.open_rpm, s.open_speed_kmh
        self.lag = 1.0 / max(s.pedal_filter_s, 1e-9)
        self.fine, self.coarse = core.cruise_dt, core.cruise_dt_max
        self.inner_speeds = e._inner_speeds.tolist()
        self.speed_nodes, self.inv_dspeed = e.speed_nodes.tolist(), e._inv_dspeed.tolist()
        self.table = e.table.tolist()
        self.throttle_nodes = e.throttle_nodes.tolist()
        self.fuel_cut = float(e.fuel_cut_speed)
        n = core.nominal
        self.nominal_mass = n.mass_eq[0].tolist()
        self.nominal_road = (float(n.radius[0]), float(n.rolling_n[0]), float(n.grade_n[0]),
                             float(n.drag_n_s2_m2[0]))
        self.cooling = core.cooling
        self.ambient = core.cooling.ambient_c
        self.capacities = core.cooling.capacities.tolist()
        self._pending: dict[tuple[int, int], list[list[float]]] = {}  # pending_matrix by (fine, coarse) steps

    # ---------------------------------------------------------------- lookups
    def speed(self, t: float) -> float:
        """``DriveCycle.speed``: np.interp's formula, held at the ends."""
        first_t, last_t, first_v, last_v = self._trace_ends
        if t <= first_t:
            return first_v
        if t >= last_t:
            return last_v
        xp = self.trace_t
        j = bisect.bisect_right(xp, t) - 1
        return self._trace_slope[j] * (t - xp[j]) + self.trace_v[j]

    def throttle_nodes_torque(self, omega_e: float) -> list[float]:
        """``EngineMap.torque_at_throttle_nodes`` of one speed."""
        cell = bisect.bisect_right(self.inner_speeds, omega_e)
        weight = (omega_e - self.speed_nodes[cell]) * self.inv_dspeed[cell]
        lo, hi = self.table[cell], self.table[cell + 1]
        return [a + weight * (b - a) for a, b in zip(lo, hi, strict=True)]

    def pedal_and_torque(self, omega_e: float, torque: float) -> tuple[float, float]:
        """``ddct_gym.cruise.pedal_and_torque`` of one car."""
        nodes = self.throttle_nodes_torque(omega_e)
        closed, full = nodes[0], nodes[-1]
        if len(nodes) == 2:
            pedal = min(max((torque - closed) / (full - closed), 0.0), 1.0)
        else:  # EngineMap.throttle_for_torque
            col = sum(1 for node in nodes[1:-1] if node <= torque)
            t_lo, t_hi = nodes[col], nodes[col + 1]
            span = t_hi - t_lo
            frac = min(max((torque - t_lo) / (span if span > 0 else 1.0), 0.0), 1.0)
            th = self.throttle_nodes
            pedal = th[col] + frac * (th[col + 1] - th[col])
        return pedal, closed if omega_e > self.fuel_cut else min(max(torque, closed), full)

    # ------------------------------------------------------------------- loop
    def run(self, core: DriveCore, i: int) -> int:
        """Cruise car ``i`` of ``core`` to its next window or the cycle's end, writing its state
        back; returns the gear of the window to open (0: a launch) or ``ENDED``."""
        d, end, fine, coarse = self.driver, self.end, self.fine, self.coarse
        cars = core.cars
        radius, factor = float(cars.radius[i]), float(cars.engine_factor[i])
        ratios, masses = cars.ratio[i].tolist(), cars.mass_eq[i].tolist()
        rolling, grade, drag = float(cars.rolling_n[i]), float(cars.grade_n[i]), float(cars.drag_n_s2_m2[i])
        n_radius, n_rolling, n_grade, n_drag = self.nominal_road
        t, v, integral = float(core.t[i]), float(core.v[i]), float(core.integral[i])
        pedal, load, gear = float(core.pedal[i]), float(core.load[i]), int(core.gear[i])
        dwell_until, sq_err = float(core.dwell_until[i]), float(core.sq_err[i])
        calm, pending = bool(core.calm[i]), core.cooling.pending[i].tolist()
        heat = None  # a hot car's [truth, estimate, lost, hot_s, peak], stepped one step at a time
        steps, answer = 0, ENDED
        inv_rpm, rfs = 1.0 / RPM_TO_RAD_S, 1.0 / ROLLING_FULL_SPEED
        # the loop's constants as locals (the arithmetic below is the vectorized cruise's, in its order)
        speed, preview, inv_preview = self.speed, self.preview, self.inv_preview
        pedal_and_torque = self.pedal_and_torque
        launch_kmh, stop_decel, brake_decel = d.launch_speed_kmh, d.stop_decel_m_s2, d.brake_decel_max_m_s2
        speed_gain, integral_gain, integral_limit = d.speed_gain_per_s, d.integral_gain_per_s2, d.integral_limit_m
        up_lines, down_lines, nominal_mass = self.up, self.down, self.nominal_mass
        open_rpm, open_kmh, lag = self.open_rpm, self.open_kmh, self.lag
        while True:
            v_ref, v_ahead = speed(t), speed(t + preview)
            kmh = v * KMH
            g = max(gear, 1)
            if g < GEARS:
                off, slope = up_lines[min(g, GEARS - 1) - 1]
                up = off + slope * load
            else:
                up = math.inf
            if g > 1:
                off, slope = down_lines[max(g, 2) - 2]
                down = off + slope * load
            else:
                down = -math.inf
            at_end = t >= end - 1e-9
            dwelling = t < dwell_until
            target = gear + (kmh > up) - (kmh < down)
            if gear > 0 and target != gear and not dwelling and not at_end:
                answer = target
                break
            if (gear == 0 and v <= 0.0 and not at_end and v_ahead * KMH > launch_kmh
                    and v_ahead > v_ref):
                answer = 0
                break
            if at_end:
                break
            reach = (abs(v_ahead - v_ref) * inv_preview + COARSE_SLACK_M_S2) * coarse * KMH
            near = gear == 0 or v < NEAR_STOP_M_S or dwelling or up - kmh < reach or kmh - down < reach
            dt = min(fine if near else coarse, end - t)
            # ddct_gym.cruise.cruise_step
            ratio = ratios[gear]
            omega_e = ratio * v / radius
            a_dem = ((v_ahead - v_ref) * inv_preview + speed_gain * (v_ref - v)
                     + integral_gain * integral)
            if gear == 0:
                a_dem = min(a_dem, -stop_decel)
            direction = min(max(v * rfs / n_radius, -1.0), 1.0)
            f_dem = nominal_mass[gear] * a_dem + (n_rolling * direction + n_grade + n_drag * v * abs(v))
            new_pedal, torque = pedal_and_torque(omega_e, f_dem * radius / ratios[max(gear, 1)])
            new_pedal *= gear > 0
            f_drive = torque * factor * ratio / radius
            mass = masses[gear]
            brake_max = brake_decel * mass
            brake = min(max(f_drive - f_dem, 0.0), brake_max) * (new_pedal <= 0.0)
            direction = min(max(v * rfs / radius, -1.0), 1.0)
            accel = (f_drive - brake - (rolling * direction + grade + drag * v * abs(v))) / mass
            v_new = max(v + accel * dt, 0.0)
            error = (v_ref - v) * dt  # ddct_gym.driver.integrated_error
            if (new_pedal >= 1.0 and error > 0) or (brake >= brake_max and error < 0):
                error = 0.0
            integral = min(max(integral + error, -integral_limit), integral_limit)
            # DriveCore._cruise's bookkeeping
            e = v - v_ref
            sq_err += e * e * dt
            if calm and dt in (fine, coarse):
                pending[dt != fine] += 1
            else:
                heat = self._step_heat(core, i, heat, pending, dt)
                pending = [0, 0]
                calm = self._calm(heat[0], heat[4])
                if calm:
                    self._store_heat(core, i, heat)
                    heat = None
            steps += 1
            t = t + dt
            v, pedal = v_new, new_pedal
            load += (pedal - load) * min(dt * lag, 1.0)
            rpm = ratio * v / radius * inv_rpm
            if gear > 0 and (rpm < open_rpm or (gear == 1 and v * KMH < open_kmh and pedal <= 0)):
                gear = 0
        if heat is not None:
            self._store_heat(core, i, heat)
        core.t[i], core.v[i], core.integral[i], core.pedal[i], core.load[i] = t, v, integral, pedal, load
        core.gear[i], core.sq_err[i], core.calm[i] = gear, sq_err, calm
        core.cooling.pending[i] = pending
        core.cruise_steps += steps
        return answer

    # ------------------------------------------------------------------- heat
    def _calm(self, truth: list[float], peak: float) -> bool:
        """``CruiseCooling.is_calm`` of one car."""
        return max(max(truth), self.ambient) <= min(peak, HOT_C)

    def _step_heat(self, core: DriveCore, i: int, heat: list | None, pending: list[int], dt: float) -> list:
        """One step of ``dt`` of a car that steps its heat: its pending steps first (as
        ``CruiseCooling.taken``), then ``CruiseCooling.step``, the hot time and the peak."""
        if heat is None:
            heat = [core.nodes[i].tolist(), core.estimate[i].tolist(), float(core.lost_j[i]), float(core.hot_s[i]),
                    float(core.peak_temp[i])]
        if pending != [0, 0]:
            self._advance(heat, self.cooling.pending_matrix(*pending).tolist())
        self._advance(heat, self.cooling.step_matrix(dt).tolist())
        hottest = max(heat[0][0], heat[0][2])
        heat[3] += dt * (hottest > HOT_C)
        heat[4] = max(heat[4], hottest)
        return heat

    def take_heat(self, core: DriveCore, i: int) -> None:
        """``DriveCore._take_heat`` of car ``i``: its pending cooling steps taken (as
        ``CruiseCooling.taken``, the same bits)."""
        pending = core.cooling.pending[i].tolist()
        if pending == [0, 0]:
            return
        heat = [core.nodes[i].tolist(), core.estimate[i].tolist(), float(core.lost_j[i])]
        key = (pending[0], pending[1])
        m = self._pending.get(key)
        if m is None:
            m = self._pending[key] = self.cooling.pending_matrix(*key).tolist()
        self._advance(heat, m)
        core.nodes[i], core.estimate[i], core.lost_j[i] = heat
        core.cooling.pending[i] = 0

    def _advance(self, heat: list, m: list[list[float]]) -> None:
        amb = self.ambient
        truth = [a + amb for a in times([x - amb for x in heat[0]], m)]
        heat[1] = [a + amb for a in times([x - amb for x in heat[1]], m)]
        heat[2] += dot([b - a for b, a in zip(heat[0], truth, strict=True)], self.capacities)
        heat[0] = truth

    @staticmethod
    def _store_heat(core: DriveCore, i: int, heat: list) -> None:
        core.nodes[i], core.estimate[i] = heat[0], heat[1]
        core.lost_j[i], core.hot_s[i], core.peak_temp[i] = heat[2], heat[3], heat[4]
