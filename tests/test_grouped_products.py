"""The grouped products of ``Driveline`` against its per-vehicle reference arithmetic.

``Driveline(reference=True)`` runs every substep as one per-vehicle 13 x 12 product with the
loads folded into the matrix; the default runs groups of vehicles that share a matrix as one
BLAS product, the loads as held inputs. Both resolve events with the same code, so the two
agree to rounding: states and friction work within 1e-12 of each quantity's scale in the
batch, signals within 1e-12 of the scale of the terms they sum, the same lock modes and
events, event times within 2e-12 s (the Newton search stops within |g| <= 1e-8, so rounding
can move an event by a few times its 1e-13 s bracket tolerance).
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

from ddct_gym import events, kernels
from ddct_gym.driveline import ActuatorConfig, Driveline
from ddct_gym.params import DDCTParams

BASE = DDCTParams()
HEAVY = DDCTParams(vehicle_mass=1.3 * BASE.vehicle_mass)


def _scenario(rng, n):
    """Random shift starts: three gear pairs, either clutch locked, nominal parameters, one
    shared heavier set (a second group) and per-vehicle masses (the stacked products)."""
    odd = rng.choice([1, 3, 5], n)
    locked = rng.integers(1, 3, n)
    speed = np.where(locked == 1, 3.0 + 4.0 * odd, 2.0 + 4.0 * odd) * rng.uniform(0.8, 1.2, n)
    kind = rng.random(n)
    params = [BASE if k < 0.7 else HEAVY if k < 0.85 else DDCTParams(vehicle_mass=BASE.vehicle_mass * (0.85 + 0.3 * k))
              for k in kind]
    return dict(odd_gear=odd, even_gear=odd + 1, locked_clutch=locked, speed=speed,
                throttle=rng.uniform(0.0, 0.8, n), params=params)


def _run_side_by_side(n=512, steps=300, seed=0):
    rng = np.random.default_rng(seed)
    ref, fast = Driveline(n, record=True, reference=True), Driveline(n, record=True)
    start = _scenario(rng, n)
    for dl in (ref, fast):
        dl.reset(**start)
    fmax = ref._force_max[:, 0]
    u = rng.uniform(-1.0, 1.0, (n, 3))
    worst = dict(state=0.0, work=0.0, signals=0.0)
    for k in range(steps):
        # actions held with some persistence, mapped as the environment's absolute mode
        u = np.where(rng.random((n, 1)) < 0.3, rng.uniform(-1.0, 1.0, (n, 3)), u)
        x = np.clip((u + 0.9) / 1.9, 0.0, 1.0)
        for dl in (ref, fast):
            dl.step(x[:, :2] * fmax[:, None], x[:, 2])
        np.testing.assert_array_equal(fast.lock, ref.lock, err_msg=f"step {k}: lock modes")
        np.testing.assert_array_equal(fast.slip_dir, ref.slip_dir, err_msg=f"step {k}: slip directions")
        for name, a, b in (("state", fast.state, ref.state), ("work", fast.friction_work, ref.friction_work)):
            err = (np.abs(a - b) / np.maximum(np.abs(b).max(axis=0), 1e-300)).max()
            worst[name] = max(worst[name], err)
            assert err <= 1e-12, f"step {k}: {name} differs by {err:.2e} of its scale"
        # a signal is a row times w: its rounding scale is the sum of the magnitudes it adds
        terms = np.matmul(np.abs(ref._w)[:, None, :], np.abs(ref._s_cur))[:, 0].max(axis=0)
        err = (np.abs(fast.signals - ref.signals) / np.maximum(terms, 1e-300)).max()
        worst["signals"] = max(worst["signals"], err)
        assert err <= 1e-12, f"step {k}: signals differ by {err:.2e} of their terms"
        np.testing.assert_allclose(fast.last_substeps, ref.last_substeps, rtol=0, atol=1e-9)
        if k % 7 == 3:  # some vehicles start new shifts: new groups, table rows and modes
            idx = np.flatnonzero(rng.random(n) < 0.02)
            if idx.size:
                again = _scenario(rng, idx.size)
                for dl in (ref, fast):
                    dl.reset(**again, index=idx)
    return ref, fast, worst


def test_grouped_products_match_the_reference_over_randomized_steps():
    ref, fast, worst = _run_side_by_side()
    ev_ref = sorted((v, t, kind) for t, v, kind in ref.events)
    ev_fast = sorted((v, t, kind) for t, v, kind in fast.events)
    assert len(ev_ref) > 10_000  # every kind of event, many times
    assert {kind for _, _, kind in ev_ref} == {"lock1", "lock2", "unlock1", "unlock2", "reverse1", "reverse2"}
    assert [(v, kind) for v, _, kind in ev_fast] == [(v, kind) for v, _, kind in ev_ref]
    dt = max(abs(a[1] - b[1]) for a, b in zip(ev_fast, ev_ref, strict=True))
    assert dt <= 2e-12, f"event times differ by {dt:.2e} s"
    print(f"\n{len(ev_ref)} events; worst: state {worst['state']:.1e}, work {worst['work']:.1e}, "
          f"signals {worst['signals']:.1e}, event time {dt:.1e} s")


def _crossover(params, steps=60, per_vehicle=False, vehicle=0):
    """A 1-2 crossover with slip, lock and unlock events; returns the trajectory of ``vehicle``."""
    dl = Driveline(len(params))
    dl.use_per_vehicle_products(per_vehicle)
    init = dl.reset(1, 2, 1, 17.51 / 3.6, 0.3, params=params)
    out = []
    for k in range(steps):
        a = min(k / 25.0, 1.0)
        force = np.stack((init["force"][:, 0] * (1.0 - a), np.full(dl.num_vehicles, 3500.0 * a)), axis=1)
        dl.step(force, init["throttle"])
        i = vehicle
        out.append(np.concatenate((dl.state[i], dl.signals[i], dl.friction_work[i], [dl.lock[i]])))
    return np.array(out)


@pytest.mark.parametrize("others", ["same", "many", "masses", "mixed"])
def test_a_vehicle_computes_the_same_in_any_batch(others):
    """Vehicle 0 alone (a product padded to four columns), within a group (one product of
    many columns), within a group too long for one product (pieces of 2048 columns) or among
    per-vehicle parameter sets (the stacked products): bit for bit."""
    alone = _crossover([BASE])
    n = 40
    if others == "same":
        params = [BASE] * n
    elif others == "many":
        params = [BASE] * 3001
    elif others == "masses":
        params = [BASE] + [DDCTParams(vehicle_mass=1000.0 + 20.0 * i) for i in range(1, n)]
    else:
        params = [BASE] + [HEAVY if i % 2 else DDCTParams(vehicle_mass=1100.0 + i) for i in range(1, n)]
    np.testing.assert_array_equal(_crossover(params), alone)


def test_product_columns_do_not_depend_on_the_other_columns():
    """What the grouped substeps rely on: with NumPy's BLAS a column of a matrix product of a
    multiple of four columns, at most 2048, is the same whatever the other columns and wherever
    it is, and the same in a stacked product of four columns (three of them zero)."""
    rng = np.random.default_rng(3)
    n = 4200
    a = rng.normal(size=(13, 15)) * np.exp(3.0 * rng.normal(size=(13, 15)))
    x = rng.normal(size=(15, n)) * np.exp(3.0 * rng.normal(size=(15, n)))
    padded = np.zeros((n, 15, 4))
    padded[:, :, 0] = x.T
    first = np.matmul(np.broadcast_to(a, (n, 13, 15)).copy(), padded)[:, :, 0].T
    spans = [(0, 4), (5, 17), (100, 104), (7, 259), (0, 2048), (2048, 4096), (104, 2152), (2152, 4200)]
    spans += [(lo, lo + width) for width in range(4, 84, 4) for lo in (0, 3)]
    for lo, hi in spans:
        np.testing.assert_array_equal(a @ x[:, lo:hi], first[:, lo:hi], err_msg=f"columns {lo}:{hi}")
    check = rng.normal(size=(2, 15))
    pieces = np.concatenate([check @ x[:, i:i + 4] for i in range(0, 2048, 4)], axis=1)
    np.testing.assert_array_equal(check @ x[:, :2048], pieces)


def test_matrix_table_drops_rows_no_vehicle_uses():
    """Past twice the batch (at least 1024 rows) the table keeps only the rows in use; the
    vehicles that kept theirs step as before."""
    n = 600
    dl = Driveline(n)
    first = [DDCTParams(vehicle_mass=1000.0 + i) for i in range(n)]
    dl.reset(1, 2, 1, 5.0, 0.3, params=first)
    rest = np.arange(1, n)
    for round_ in (1, 2):
        dl.reset(3, 4, 2, 12.0, 0.5, params=[DDCTParams(vehicle_mass=1000.0 + round_ * n + i) for i in rest],
                 index=rest)
    assert len(dl._keys) <= max(1024, 2 * n)
    fresh = Driveline(2)
    fresh.reset(np.array([1, 3]), np.array([2, 4]), np.array([1, 2]), np.array([5.0, 12.0]), np.array([0.3, 0.5]),
                params=[first[0], DDCTParams(vehicle_mass=1000.0 + 2 * n + 2)])
    for _ in range(5):
        dl.step(np.full((n, 2), 800.0), np.full(n, 0.4))
        fresh.step(np.full((2, 2), 800.0), np.full(2, 0.4))
    np.testing.assert_array_equal(dl.state[[0, 2]], fresh.state)
    np.testing.assert_array_equal(dl.signals[[0, 2]], fresh.signals)


def test_hermite_roots_in_python_floats_equal_the_array_path(monkeypatch):
    """Few roots are found in Python floats, many with arrays: the same numbers either way,
    also where a slope vanishes or the inputs overflow."""
    rng = np.random.default_rng(5)
    n = 400
    g0 = rng.uniform(0.0, 1.0, n) * 10.0 ** rng.integers(-12, 6, n)
    g1 = -rng.uniform(0.0, 1.0, n) * 10.0 ** rng.integers(-12, 6, n)
    d0, d1 = (rng.normal(0.0, 1.0, n) * 10.0 ** rng.integers(-12, 8, n) for _ in range(2))
    g0[:20], d0[20:40], d1[20:40], g1[40:50], d0[50:60] = 0.0, 0.0, 0.0, -np.inf, 1e300
    monkeypatch.setattr(events, "_SCALAR_ROOTS", 0)
    array = events._hermite_root(g0, g1, d0, d1)
    monkeypatch.setattr(events, "_SCALAR_ROOTS", n)
    floats = events._hermite_root(g0, g1, d0, d1)
    assert np.isnan(array).sum() == 0 and ((array >= 0.0) & (array <= 1.0)).all()
    np.testing.assert_array_equal(floats, array)


def test_the_public_numpy_kernels_give_the_same_bits_as_the_private_ones(monkeypatch):
    """Shifts under random actions on the grouped, the per-vehicle and the actuated substeps,
    once with the private kernels and once with every ddct_gym module's binding of them
    replaced by the public fallback: the same events and states, bit for bit."""
    def run(n=128, steps=120, seed=3, **kwargs):
        rng = np.random.default_rng(seed)
        dl = Driveline(n, record=True, **kwargs)
        dl.reset(**_scenario(rng, n))
        fmax = dl._force_max[:, 0]
        u = rng.uniform(-1.0, 1.0, (n, 3))
        for _ in range(steps):
            u = np.where(rng.random((n, 1)) < 0.3, rng.uniform(-1.0, 1.0, (n, 3)), u)
            x = np.clip((u + 0.9) / 1.9, 0.0, 1.0)
            dl.step(x[:, :2] * fmax[:, None], x[:, 2])
        return dl

    lag = ActuatorConfig(clutch_time_constant=0.02)
    paths = [{}, {"reference": True, "steps": 60}, {"actuators": lag, "steps": 30}]
    roots = []
    hermite_root = events._hermite_root
    monkeypatch.setattr(events, "_hermite_root", lambda g0, *rest: roots.append(g0.size) or hermite_root(g0, *rest))
    private = [run(**kwargs) for kwargs in paths]
    assert max(roots) > events._SCALAR_ROOTS  # the array path of the roots, where clip is called, ran
    assert kernels.einsum is not np.einsum  # this numpy has the C functions: the two paths differ
    patched = set()
    for attr, chosen, public in (("einsum", kernels.einsum, np.einsum), ("clip", kernels.clip, np.clip)):
        for name, module in list(sys.modules.items()):
            if name.startswith("ddct_gym") and getattr(module, attr, None) is chosen:
                monkeypatch.setattr(module, attr, public)
                patched.add(name)
    assert {"ddct_gym.kernels", "ddct_gym.model", "ddct_gym.events"} <= patched
    for kwargs, first in zip(paths, private, strict=True):
        again = run(**kwargs)
        assert len(first.events) > 200  # the event path, where the kernels are called, ran often
        assert again.events == first.events
        for name in ("state", "friction_work", "signals", "lock", "slip_dir"):
            np.testing.assert_array_equal(getattr(again, name), getattr(first, name), err_msg=name)


def test_without_the_c_functions_the_public_wrappers_are_chosen(monkeypatch):
    def missing(name):
        raise ImportError(name)

    monkeypatch.setattr(kernels.importlib, "import_module", missing)
    assert kernels.array_kernels() == (np.einsum, np.clip)


def test_per_vehicle_products_compute_a_vehicle_the_same_in_any_batch():
    """Switched on, the per-vehicle products give vehicle 0 the same trajectory alone and among
    40 other parameter sets, bit for bit, and the reference driveline's."""
    alone = _crossover([BASE], per_vehicle=True)
    masses = [BASE] + [DDCTParams(vehicle_mass=1000.0 + 20.0 * i) for i in range(1, 41)]
    np.testing.assert_array_equal(_crossover(masses, per_vehicle=True), alone)
    ref = Driveline(1, reference=True)
    init = ref.reset(1, 2, 1, 17.51 / 3.6, 0.3)
    for k in range(60):
        a = min(k / 25.0, 1.0)
        ref.step(np.stack((init["force"][:, 0] * (1.0 - a), np.full(1, 3500.0 * a)), axis=1), init["throttle"])
    np.testing.assert_array_equal(ref.state[0], alone[-1, :6])


def test_non_nominal_cars_run_their_own_products_and_nominal_cars_the_grouped_ones():
    """With ``"non-nominal"`` the path follows each vehicle's car: in a batch mixing nominal
    cars and cars of their own, a nominal car equals its grouped run alone and a heavier car
    its per-vehicle (reference) run alone, bit for bit, and a reset that changes a vehicle's
    car moves it to the other path."""
    params = [BASE, HEAVY] + [BASE if i % 3 else DDCTParams(vehicle_mass=1100.0 + i) for i in range(2, 40)]
    np.testing.assert_array_equal(_crossover(params, per_vehicle="non-nominal"), _crossover([BASE]))
    np.testing.assert_array_equal(_crossover(params, per_vehicle="non-nominal", vehicle=1),
                                  _crossover([HEAVY], per_vehicle=True))
    dl = Driveline(3)
    dl.use_per_vehicle_products("non-nominal")
    dl.reset(1, 2, 1, 5.0, 0.3, params=[BASE, HEAVY, BASE])
    assert dl.per_vehicle_products.tolist() == [False, True, False]
    dl.reset(3, 4, 2, 12.0, 0.3, params=[HEAVY, BASE], index=[0, 1])
    assert dl.per_vehicle_products.tolist() == [True, False, False]
    dl.reset(3, 4, 2, 12.0, 0.3, params=BASE.replace(road_grade=0.05), index=[2])
    assert not dl.per_vehicle_products[2]  # the road is no step-matrix parameter
    with pytest.raises(ValueError, match="non-nominal"):
        dl.use_per_vehicle_products("some")
