"""The batched integrator (ddct_gym.driveline) against the independent stiff reference.

Each open-loop case starts both models from the integrator's reset state and feeds both
the same piecewise-constant inputs. Bounds: cumulative friction work within 1 %, vehicle
speed within 0.05 %, engine speed RMS error below 5 rpm, and every lock/unlock instant of
the reference matched by one of the integrator within one physics substep (1 ms).
The tests also check that each case really does what it claims (on the reference), and
that the reference itself balances its energy and follows the analytic coast-down.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
import reference
from cases import CASES, CONTROL_DT, STATE_KEYS, series

from ddct_gym.params import DDCTParams

SUBSTEPS = 10
SUBSTEP_DT = CONTROL_DT / SUBSTEPS
RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)
CASE_NAMES = list(CASES)


@functools.cache
def run_case(name):
    from cases import run_integrator

    case = CASES[name]
    params = DDCTParams()
    out = run_integrator(case, params, substeps=SUBSTEPS, record=True)
    t0 = out["truth0"]
    y0 = [float(np.asarray(t0[k]).reshape(-1)[0]) for k in STATE_KEYS]
    lock0 = round(float(np.asarray(t0["lock"]).reshape(-1)[0]))
    assert lock0 == case.locked_clutch, f"reset should lock clutch {case.locked_clutch}, truth says {lock0}"
    ref = reference.simulate(params, case.odd_gear, case.even_gear, y0, lock0, out["forces"], out["throttle"],
                             control_dt=CONTROL_DT)
    return case, out, ref


def _lock_events(events):
    return [(t, k) for t, k in events if k.startswith(("lock", "unlock"))]


# ---------------------------------------------------------------- the cases are what they claim
@pytest.mark.parametrize("name", CASE_NAMES)
def test_case_does_what_it_claims(name):
    case, out, ref = run_case(name)
    kinds = tuple(k for _, k in _lock_events(ref.events))
    print(f"\n{name}: reference events {[(round(t, 6), k) for t, k in ref.events]}")
    assert kinds == case.expect, f"{name}: reference lock/unlock sequence {kinds}, case expects {case.expect}"
    assert ref.lock_ctrl[-1] == int(case.expect[-1][-1]), "the case must end in the announced lock"
    m = ref.model
    if name == "crossover_12":
        t_lock = ref.times("lock2")[0]
        t_clamp = CONTROL_DT * np.argmax(out["forces"][:, 1] >= 3000.0)
        assert t_lock < t_clamp, "CL2 must lock before it is clamped"
        # torque phase: CL1 force falling while CL2 force rising
        assert np.all(np.diff(out["forces"][:15, 0]) < 0) and np.all(np.diff(out["forces"][:15, 1]) > 0)
        # the inertia phase pulled the engine down to the CL2 disc speed
        rpm = ref.y_ctrl[:, 1] * RAD_S_TO_RPM
        assert rpm[0] - rpm[-1] > 500.0
    elif name == "unlock_mid_step":
        t_un = ref.times("unlock1")[0]
        frac = (t_un / CONTROL_DT) % 1.0
        print(f"  unlock1 at {t_un:.6f} s, {frac * CONTROL_DT * 1e3:.2f} ms into its control step")
        assert 0.1 < frac < 0.9, "the unlock must fall inside a control step, not at its boundary"
        assert ref.friction_work1[-1] > 5.0
    elif name == "downshift_21":
        t_lock = ref.times("lock1")[0]
        i = np.searchsorted(ref.t, t_lock)
        y = ref.y[i]
        assert ref.y_ctrl[0, 1] * RAD_S_TO_RPM < 500.0, "the paper's case starts near 450 rpm"
        assert abs(y[2] - m.r1 * y[3]) < 1e-6, "at the lock the flywheel runs at the CL1 disc speed"
        assert y[1] > 1.4 * ref.y_ctrl[0, 1], "the engine flared up to the CL1 disc speed"
    elif name == "tie_up":
        both = (np.abs(ref.T_cl1) > 50.0) & (np.abs(ref.T_cl2) > 50.0)
        t_both = np.sum(np.diff(ref.t) * both[:-1])
        print(f"  both clutches above 50 N m for {t_both:.3f} s")
        assert t_both > 0.2, "both clutches must carry torque at once for a while"


# ---------------------------------------------------------------- integrator against reference
@pytest.mark.parametrize("name", CASE_NAMES)
def test_friction_work(name):
    _case, out, ref = run_case(name)
    last = out["truths"][-1]
    w_int = [float(np.asarray(last["friction_work1"]).reshape(-1)[0]),
             float(np.asarray(last["friction_work2"]).reshape(-1)[0])]
    w_ref = [float(ref.friction_work1[-1]), float(ref.friction_work2[-1])]
    total_int, total_ref = sum(w_int), sum(w_ref)
    rel_total = abs(total_int - total_ref) / total_ref
    print(f"\n{name}: friction work int {w_int} ref {w_ref} J; total rel err {rel_total:.2e} (bound 1e-2)")
    assert total_ref > 1.0
    assert rel_total < 0.01
    total_field = float(np.asarray(last["friction_work"]).reshape(-1)[0])
    assert abs(total_field - total_int) <= 1e-9 * max(1.0, total_int), "friction_work = work1 + work2"
    for k in range(2):
        tol = 0.01 * w_ref[k] + 1e-4 * total_ref
        print(f"  clutch {k + 1}: err {w_int[k] - w_ref[k]:+.4f} J, bound {tol:.4f} J")
        assert abs(w_int[k] - w_ref[k]) <= tol, f"clutch {k + 1} friction work"
    # cumulative work along the way, too (at every control step)
    w_int_t = series(out["truths"], "friction_work")
    err_t = np.max(np.abs(w_int_t - ref.friction_work[1:]))
    print(f"  max error of cumulative work along the run {err_t:.4f} J (bound {0.01 * total_ref:.3f})")
    assert err_t < 0.01 * total_ref


@pytest.mark.parametrize("name", CASE_NAMES)
def test_vehicle_speed(name):
    _case, out, ref = run_case(name)
    v_int = series(out["truths"], "v")
    v_ref = ref.v_ctrl[1:]
    rel = np.max(np.abs(v_int - v_ref) / np.abs(v_ref))
    print(f"\n{name}: max rel vehicle-speed error {rel:.2e} (bound 5e-4)")
    assert rel < 5e-4


@pytest.mark.parametrize("name", CASE_NAMES)
def test_engine_speed(name):
    _case, out, ref = run_case(name)
    we_int = series(out["truths"], "omega_e")
    err = (we_int - ref.y_ctrl[1:, 1]) * RAD_S_TO_RPM
    rms = float(np.sqrt(np.mean(err**2)))
    print(f"\n{name}: engine speed RMS error {rms:.3f} rpm, max {np.max(np.abs(err)):.3f} rpm (bound RMS 5)")
    assert rms < 5.0


@pytest.mark.parametrize("name", CASE_NAMES)
def test_lock_events(name):
    _case, out, ref = run_case(name)
    ref_ev = _lock_events(ref.events)
    int_ev = _lock_events(out["events"])
    print(f"\n{name}: reference {[(round(t, 5), k) for t, k in ref_ev]}\n"
          f"   integrator {[(round(t, 5), k) for t, k in int_ev]}")
    assert ref_ev, "the case has lock events"
    used = set()
    for t_ref, kind in ref_ev:
        cands = [(abs(t - t_ref), i) for i, (t, k) in enumerate(int_ev) if k == kind and i not in used]
        assert cands, f"{name}: reference {kind} at {t_ref:.5f} s has no counterpart in the integrator"
        dt, i = min(cands)
        print(f"  {kind}: ref {t_ref:.6f} s, integrator {int_ev[i][0]:.6f} s, |dt| {dt * 1e3:.3f} ms (bound 1 ms)")
        assert dt <= SUBSTEP_DT + 1e-12, f"{name}: {kind} off by {dt * 1e3:.3f} ms"
        used.add(i)
    extra = [e for i, e in enumerate(int_ev) if i not in used]
    assert not extra, f"{name}: integrator lock/unlock events the reference does not have: {extra}"
    # and the lock state at the control-step boundaries agrees wherever no event is near
    lock_int = series(out["truths"], "lock")
    t_k = ref.t_ctrl[1:]
    near = np.zeros(t_k.size, bool)
    for t_ev, _ in ref_ev:
        near |= np.abs(t_k - t_ev) <= SUBSTEP_DT
    assert np.array_equal(lock_int[~near], ref.lock_ctrl[1:][~near])


@pytest.mark.parametrize("name", CASE_NAMES)
def test_other_speeds(name):
    """Shaft speeds at the control-step ends (loose: 2 % of their range) and the disc kinematics."""
    _case, out, ref = run_case(name)
    m = ref.model
    for key, idx in (("omega_in", 2), ("omega_out", 3), ("omega_w", 5)):
        x = series(out["truths"], key)
        scale = np.ptp(ref.y_ctrl[:, idx]) + 1e-3 * np.max(np.abs(ref.y_ctrl[:, idx]))
        err = np.max(np.abs(x - ref.y_ctrl[1:, idx])) / scale
        print(f"\n{name}: {key} max err / range {err:.2e}", end="")
        assert err < 0.02
    for key, ratio in (("omega_cl1", m.r1), ("omega_cl2", m.r2)):
        x = series(out["truths"], key)
        assert np.allclose(x, ratio * series(out["truths"], "omega_out"), rtol=1e-9, atol=1e-9)


# ---------------------------------------------------------------- the reference checks itself
@pytest.mark.parametrize("name", CASE_NAMES)
def test_reference_energy_balance(name):
    _case, _out, ref = run_case(name)
    resid, w_eng = ref.energy_residual()
    print(f"\n{name}: reference energy residual {resid:.3e} J of engine work {w_eng:.1f} J")
    assert abs(resid) < 1e-7 * max(abs(w_eng), 1.0) + 1e-5


def test_reference_coast_down():
    p = DDCTParams(road_grade=0.02)
    y0, _ = reference.quasi_steady_state(p, 3, 4, 1, 50.0 / 3.6, 0.0)
    steps = 200
    ref = reference.simulate(p, 3, 4, y0, 1, np.zeros((steps, 2)), np.zeros(steps))
    m = ref.model
    a = m.road_roll + m.road_grade
    b = m.road_drag
    m_eff = p.vehicle_mass + (p.inertia_wheel + m.Jo) / m.R**2
    v0, t = ref.v_ctrl[0], ref.t_ctrl
    v_cf = math.sqrt(a / b) * np.tan(math.atan(v0 * math.sqrt(b / a)) - t * math.sqrt(a * b) / m_eff)
    rel = np.max(np.abs(ref.v_ctrl / v_cf - 1.0))
    print(f"\nreference coast-down rel err {rel:.2e}; events {ref.events}")
    assert ref.kinds()[0] == "unlock1"
    assert rel < 5e-4
    assert v_cf[-1] < v0 - 0.5
