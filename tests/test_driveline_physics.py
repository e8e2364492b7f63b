"""Physics checks of the batched integrator (ddct_gym.driveline) that need no reference run:
analytic coast-down, quasi-steady start, energy balance over a shift, batch = singles, and
bad-input errors."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from cases import CASES, CONTROL_DT, STATE_KEYS, ramp, run_integrator

from ddct_gym.engine import EngineMap
from ddct_gym.params import DDCTParams


def _driveline(n=1, **kw):
    from ddct_gym.driveline import Driveline

    return Driveline(num_vehicles=n, params=kw.pop("params", DDCTParams()), control_dt=CONTROL_DT,
                     substeps=kw.pop("substeps", 10), record=kw.pop("record", False))


def _reflected_output_inertia(p: DDCTParams, odd: int, even: int) -> float:
    r1, r2 = p.ratio(odd), p.ratio(even)
    return (p.inertia_output + p.final_drive**2 * (p.inertia_odd_gear + p.inertia_even_gear)
            + r1**2 * p.inertia_cl1 + r2**2 * p.inertia_cl2)


def _scalar(x):
    return float(np.asarray(x, dtype=float).reshape(-1)[0])


# ------------------------------------------------------------------------ analytic coast-down
@pytest.mark.parametrize("grade", [0.0, 0.03])
def test_coast_down_closed_form(grade):
    """Both clutches open, throttle 0: m_eff dv/dt = -(a + b v^2) for v > 0, with
    a = xi m g cos(grade) + m g sin(grade), b = rho C_D A / 2, m_eff = m + (I_w + J_o)/R^2.
    Separating variables: v(t) = sqrt(a/b) tan(atan(v0 sqrt(b/a)) - t sqrt(a b) / m_eff)."""
    p = DDCTParams(road_grade=grade)
    dl = _driveline(params=p)
    dl.reset(odd_gear=3, even_gear=4, locked_clutch=1, speed=50.0 / 3.6, throttle=0.0)
    v0 = _scalar(dl.truth()["v"])
    steps = 500
    v = np.empty(steps)
    for k in range(steps):
        dl.step(np.zeros((1, 2)), np.zeros(1))
        v[k] = _scalar(dl.truth()["v"])
    m, g = p.vehicle_mass, p.gravity
    a = p.rolling_resistance * m * g * math.cos(grade) + m * g * math.sin(grade)
    b = 0.5 * p.air_density * p.drag_coefficient * p.frontal_area
    m_eff = m + (p.inertia_wheel + _reflected_output_inertia(p, 3, 4)) / p.wheel_radius**2
    t = CONTROL_DT * np.arange(1, steps + 1)
    v_cf = math.sqrt(a / b) * np.tan(math.atan(v0 * math.sqrt(b / a)) - t * math.sqrt(a * b) / m_eff)
    assert np.all(v_cf > 0)
    rel = np.max(np.abs(v / v_cf - 1.0))
    print(f"\ncoast-down grade {grade}: v {v0:.3f} -> {v[-1]:.3f} m/s, max rel err {rel:.2e} (bound 2e-3)")
    assert v0 - v[-1] > 0.5, "the car must actually slow down"
    assert rel < 2e-3


# ------------------------------------------------------------------------ quasi-steady start
@pytest.mark.parametrize("odd,even,locked,speed_kmh,pedal", [
    (1, 2, 1, 11.5 + 20 * 0.3, 0.3),   # 1-2 at the schedule speed
    (1, 2, 1, 11.5 + 20 * 0.9, 0.9),
    (1, 2, 2, 5.0 + 7 * 0.3, 0.3),     # 2-1 at the schedule speed, CL2 locked
    (3, 4, 1, 30.0 + 45 * 0.9, 0.9),
    (1, 2, 1, 11.5, 0.0),              # coasting
])
def test_quasi_steady_start(odd, even, locked, speed_kmh, pedal):
    dl = _driveline()
    init = dl.reset(odd_gear=odd, even_gear=even, locked_clutch=locked, speed=speed_kmh / 3.6, throttle=pedal)
    force = np.asarray(init["force"], dtype=float).reshape(1, 2)
    throttle = np.asarray(init["throttle"], dtype=float).reshape(1)
    assert abs(throttle[0] - pedal) < 1e-12
    assert force[0, 2 - locked] == 0.0 and force[0, locked - 1] > 0.0
    acc = [_scalar(dl.truth()["accel"])]
    locks = []
    for _ in range(20):
        dl.step(force, throttle)
        t = dl.truth()
        acc.append(_scalar(t["accel"]))
        locks.append(_scalar(t["lock"]))
    jerk = np.abs(np.diff(acc)) / CONTROL_DT
    print(f"\n{odd}/{even} lock {locked} {speed_kmh:.2f} km/h pedal {pedal}: accel {acc[0]:.4f} m/s^2, "
          f"max |jerk| {jerk.max():.4f} m/s^3 (bound 0.5)")
    assert np.all(np.array(locks) == locked), "holding the initial action keeps the clutch locked"
    assert jerk.max() < 0.5


# ------------------------------------------------------------------------ energy balance
def _energy_account(p: DDCTParams, odd: int, even: int, out: dict, substeps: int) -> dict[str, float]:
    """Engine work, change of the stored energy, friction work, damper and road losses (J) over
    a recorded run (``run_integrator``'s ``out``), from the substep states by the trapezoid
    rule, and the residual of engine work = the rest."""
    from ddct_gym.driveline import rolling_direction

    eng = EngineMap(p)
    J_o = _reflected_output_inertia(p, odd, even)
    M_w = p.inertia_wheel + p.vehicle_mass * p.wheel_radius**2
    R = p.wheel_radius
    m, g, th = p.vehicle_mass, p.gravity, p.road_grade
    b = 0.5 * p.air_density * p.drag_coefficient * p.frontal_area

    def energy(y):
        th_in, we, win, wout, th_out, ww = y
        kin = 0.5 * (p.inertia_engine * we**2 + p.inertia_input * win**2 + J_o * wout**2 + M_w * ww**2)
        return kin + 0.5 * p.stiffness_input * th_in**2 + 0.5 * p.stiffness_output * th_out**2

    h = CONTROL_DT / substeps
    w_eng = w_damp = w_road = 0.0
    prev_end = np.array([_scalar(out["truth0"][k]) for k in STATE_KEYS])
    for k, sub in enumerate(out["substeps"]):
        s = np.asarray(sub)[0]
        assert s.shape == (substeps + 1, 6)
        assert np.allclose(s[0], prev_end, rtol=1e-12, atol=1e-12), "substeps start at the previous step's end"
        we, win, wout, ww = s[:, 1], s[:, 2], s[:, 3], s[:, 5]
        v = R * ww
        T_e = eng.torque(we, np.full_like(we, out["throttle"][k]))
        # the rolling resistance of a step is the one of its start (the integrator holds its load)
        T_road = R * (p.rolling_resistance * m * g * math.cos(th) * rolling_direction(ww[0]) + m * g * math.sin(th)
                      + b * v * np.abs(v))
        w_eng += np.trapezoid(T_e * we, dx=h)
        w_damp += np.trapezoid(p.damping_input * (we - win) ** 2 + p.damping_output * (wout - ww) ** 2, dx=h)
        w_road += np.trapezoid(T_road * ww, dx=h)
        end = np.array([_scalar(out["truths"][k][key]) for key in STATE_KEYS])
        assert np.allclose(s[-1], end, rtol=1e-12, atol=1e-12), "substeps end at the step's truth"
        prev_end = end
    y0 = np.array([_scalar(out["truth0"][k]) for k in STATE_KEYS])
    w_fric = _scalar(out["truths"][-1]["friction_work"]) - _scalar(out["truth0"]["friction_work"])
    d_energy = energy(prev_end) - energy(y0)
    return {"engine": w_eng, "stored": d_energy, "friction": w_fric, "dampers": w_damp, "road": w_road,
            "residual": w_eng - (d_energy + w_fric + w_damp + w_road)}


def test_energy_balance_over_a_shift():
    p = DDCTParams()
    case = CASES["crossover_12"]
    out = run_integrator(case, p, substeps=100, record=True)
    e = _energy_account(p, case.odd_gear, case.even_gear, out, 100)
    print(f"\nenergy over the 1-2 shift: {e}")
    kinds = [k for _, k in out["events"]]
    assert "lock2" in kinds, "the run must contain the whole shift up to the CL2 lock"
    assert e["friction"] > 100.0
    assert abs(e["residual"]) < 5e-3 * abs(e["engine"])


def test_energy_balance_over_a_launch_with_fading_friction():
    """A launch from standstill up a 12 % grade (the car rolls back first) while the clutch
    coefficients move every step (``scale_friction``, as a fade does): the engine's work is the
    stored energy, the friction work, the damper and the road losses, to the quadrature's
    accuracy, and CL1 locks."""
    p = DDCTParams(road_grade=math.atan(0.12))
    dl = _driveline(params=p, substeps=100, record=True)
    init = dl.reset_standstill(1, 2, 800.0)
    truth0 = {k: np.array(v, dtype=float, copy=True) for k, v in dl.truth().items()}
    truths, subs, throttles = [], [], []
    for k in range(260):
        factor = np.array([[1.0 - 0.4 * min(k / 150.0, 1.0), 1.0]])  # 40 % fade over 1.5 s
        dl.scale_friction(np.array([0]), factor, factor)
        force = min(k * 40.0, 4000.0)
        throttle = float(init["throttle"][0]) + min(k / 30.0, 0.8)
        dl.step(np.array([[force, 0.0]]), np.array([throttle]))
        throttles.append(throttle)
        truths.append({key: np.array(v, dtype=float, copy=True) for key, v in dl.truth().items()})
        subs.append(np.array(dl.last_substeps, dtype=float, copy=True))
    out = {"truth0": truth0, "truths": truths, "substeps": subs, "throttle": throttles}
    e = _energy_account(p, 1, 2, out, 100)
    assert min(_scalar(t["omega_w"]) for t in truths) < 0.0  # it rolled back
    assert _scalar(truths[-1]["lock"]) == 1 and e["friction"] > 3e3
    assert abs(e["residual"]) < 5e-3 * abs(e["engine"]), e


# ------------------------------------------------------------------------ batch = singles
BATCH = [
    # params, odd, even, locked, speed km/h, pedal
    (DDCTParams(), 1, 2, 1, 17.51, 0.3),
    (DDCTParams(vehicle_mass=1900.0, road_grade=0.04), 3, 4, 1, 50.0, 0.5),
    (DDCTParams(vehicle_mass=1450.0, mu_kinetic=0.27, mu_static=0.30), 3, 2, 2, 35.0, 0.6),
    (DDCTParams(mu_kinetic=0.33, mu_static=0.35, road_grade=-0.03), 5, 6, 2, 95.0, 0.2),
]


def _batch_inputs(init_force, locked, pedal, steps=60):
    """Generic clutch-to-clutch swap: off-going out over 15 steps, oncoming in over 20."""
    F0 = float(init_force[locked - 1])
    off = np.concatenate([ramp(15, F0, 0.0), np.zeros(steps - 15)])
    on = np.concatenate([ramp(20, 0.0, max(2.5 * F0, 1500.0)), np.full(steps - 20, max(2.5 * F0, 1500.0))])
    forces = np.zeros((steps, 2))
    forces[:, locked - 1] = off
    forces[:, 2 - locked] = on
    return forces, np.full(steps, pedal)


def test_batch_equals_singles():
    from cases import EventLog

    n = len(BATCH)
    dl = _driveline(n, record=True)
    init = dl.reset(odd_gear=np.array([b[1] for b in BATCH]), even_gear=np.array([b[2] for b in BATCH]),
                    locked_clutch=np.array([b[3] for b in BATCH]), speed=np.array([b[4] for b in BATCH]) / 3.6,
                    throttle=np.array([b[5] for b in BATCH]), params=[b[0] for b in BATCH])
    inputs = [_batch_inputs(np.asarray(init["force"])[i], BATCH[i][3], BATCH[i][5]) for i in range(n)]
    steps = inputs[0][1].size
    forces = np.stack([inp[0] for inp in inputs], axis=1)       # (steps, n, 2)
    throttle = np.stack([inp[1] for inp in inputs], axis=1)     # (steps, n)
    log = EventLog(dl.events)
    batch = [{k: np.array(v, dtype=float, copy=True) for k, v in dl.truth().items()}]
    for k in range(steps):
        dl.step(forces[k], throttle[k])
        log.update(dl.events)
        batch.append({key: np.array(v, dtype=float, copy=True) for key, v in dl.truth().items()})
    keys = sorted(batch[0])
    worst = 0.0
    for i, (p, odd, even, locked, v_kmh, pedal) in enumerate(BATCH):
        one = _driveline(1, params=p, record=True)
        init1 = one.reset(odd_gear=odd, even_gear=even, locked_clutch=locked, speed=v_kmh / 3.6, throttle=pedal)
        np.testing.assert_allclose(np.asarray(init1["force"])[0], np.asarray(init["force"])[i], rtol=1e-12)
        log1 = EventLog(one.events)
        single = [{k: np.array(v, dtype=float, copy=True) for k, v in one.truth().items()}]
        for k in range(steps):
            one.step(forces[k, i][None], throttle[k, i][None])
            log1.update(one.events)
            single.append({key: np.array(v, dtype=float, copy=True) for key, v in one.truth().items()})
        for key in keys:
            b = np.array([np.asarray(s[key]).reshape(-1)[i] for s in batch])
            s = np.array([np.asarray(s[key]).reshape(-1)[0] for s in single])
            scale = max(np.max(np.abs(s)), 1e-300)
            err = np.max(np.abs(b - s)) / scale
            worst = max(worst, err)
            assert err <= 1e-12, f"vehicle {i}, {key}: batch differs from single by {err:.2e} relative"
        ev_b = [(t, kind) for t, j, kind in log.events if int(j) == i]
        ev_s = [(t, kind) for t, j, kind in log1.events]
        assert [k for _, k in ev_b] == [k for _, k in ev_s], f"vehicle {i}: events differ"
        assert np.allclose([t for t, _ in ev_b], [t for t, _ in ev_s], rtol=1e-12, atol=1e-12)
        assert any(k.startswith("unlock") for _, k in ev_s), f"vehicle {i}: the swap must unlock the old clutch"
    # the vehicles really differ from one another
    v_end = np.asarray(batch[-1]["v"])
    assert len(set(np.round(v_end, 6))) == n
    print(f"\nbatch of {n} vs singles: worst relative difference {worst:.2e} (bound 1e-12)")


# ------------------------------------------------------------------------ bad input
def _reset_ok(dl, **kw):
    args = dict(odd_gear=1, even_gear=2, locked_clutch=1, speed=17.51 / 3.6, throttle=0.3)
    args.update(kw)
    return dl.reset(**args)


def test_nan_force_raises():
    dl = _driveline()
    init = _reset_ok(dl)
    force = np.asarray(init["force"], dtype=float).reshape(1, 2).copy()
    force[0, 1] = np.nan
    with pytest.raises(ValueError, match=re.compile(r"force|nan|finite", re.I)):
        dl.step(force, np.full(1, 0.3))


def test_nan_throttle_raises():
    dl = _driveline()
    init = _reset_ok(dl)
    with pytest.raises(ValueError, match=re.compile(r"throttle|nan|finite", re.I)):
        dl.step(np.asarray(init["force"], dtype=float).reshape(1, 2), np.full(1, np.nan))


@pytest.mark.parametrize("kw", [dict(odd_gear=7), dict(odd_gear=0), dict(even_gear=8), dict(odd_gear=-1)])
def test_gear_out_of_range_raises(kw):
    with pytest.raises(ValueError, match=re.compile(r"gear", re.I)):
        _reset_ok(_driveline(), **kw)


def test_odd_gear_not_odd_raises():
    with pytest.raises(ValueError, match=re.compile(r"odd", re.I)):
        _reset_ok(_driveline(), odd_gear=2)


def test_even_gear_not_even_raises():
    with pytest.raises(ValueError, match=re.compile(r"even", re.I)):
        _reset_ok(_driveline(), even_gear=3)


def test_unknown_param_name_raises():
    with pytest.raises(ValueError, match="foo"):
        DDCTParams().replace(foo=1)


@pytest.mark.parametrize("name", ["inertia_engine", "inertia_input", "inertia_cl1", "inertia_wheel", "vehicle_mass"])
@pytest.mark.parametrize("value", [0.0, -1.0])
def test_non_positive_inertia_or_mass_raises(name, value):
    with pytest.raises(ValueError, match=name):
        DDCTParams().replace(**{name: value})


def test_mu_static_below_kinetic_raises():
    with pytest.raises(ValueError, match="mu_static"):
        DDCTParams(mu_kinetic=0.3, mu_static=0.25)
    DDCTParams(mu_kinetic=0.3, mu_static=0.33)  # the documented option is fine
