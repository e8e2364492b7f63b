"""The integrator of the driveline model (``ddct_gym.model``): step matrices, the substep
paths and their products; events are resolved by ``ddct_gym.events``.

Step matrices. Per (parameters, gear pair) and mode the dynamics are linear in ``w`` and are
discretized exactly over one physics substep h: the matrix exponential (``linalg.expm``) of the
system augmented by its inputs and by two unit ramps. It gives a 15 x 12 matrix from ``w`` at
the substep's start to ``y`` (``z`` at its end and the four event functions of
``ddct_gym.model``) and the 12-column response to a ramp of the engine torque. The matrices are
computed at reset, in one batch for the keys not yet in the table that the vehicles share (each
vehicle holds its key's row number). The stiff input shaft (eigenvalues near -1170 1/s) and the
shuffle mode therefore carry no stability limit and no discretization error. Within a substep
both loads hold their values at the substep's start (the inputs T_e and T_road of ``w``); the
engine torque's rise over the substep, ``b`` times the change of omega_e, is added through the
ramp response (a first-order hold, second order in the weak engine-speed coupling).

Grouped substeps. The vehicles of a control step are ordered by (table row, mode, slip
directions); a group shares one 13 x 15 matrix (the step matrix with the slip signs folded
in and a 13th output, the rise of omega_e), so its substep is one matrix-matrix product
(BLAS) with the group's vectors ``w`` as columns. Groups shorter than 12 vehicles, when there
are more than six of them (per-vehicle parameters), form one stacked product of their own
matrices instead. OpenBLAS rounds a column differently by where it falls: its small-matrix
kernel (up to 13 x 15 x columns = 2^19, 2688 columns) takes the columns in blocks of four and
the last one to three of a product another way, and larger products a third way. Every
product therefore has a multiple of four columns, at most 2048 (a group is padded with its
neighbours' or spare zero columns up to a multiple of four, a long one is cut into pieces, a
stacked product carries three zero columns), and a column's values do not depend on the other
columns: each vehicle's result is the same in any batch, alone or not. Around the product a substep is two
element-wise calls for the loads and two for the hold; ``benchmarks/bench_driveline.py``
counts the calls of an event-free control step. The substeps of a control step do not fold
into one product per group: the slopes of the loads (b of the engine map cell, the tangent of
the drag) differ per vehicle and feed back in every substep (loop gain b h / I_e near 3e-3),
so the map over ten substeps is each vehicle's own, of degree 20 in the two slopes, and
forming it costs more than the ten grouped products.

Events, batched across substeps. Without actuator dynamics the inputs are constant within a
control step, so all its substeps run first without any check, every substep's event
functions kept; one reduction then finds the vehicles whose functions turned negative. Each
is taken back to the start of its first such substep, the events of all of them, whatever
substep they fall in, are resolved in one batched call, and those vehicles continue from
their next substep in a pass of their own (each vehicle running only its own remaining
substeps). A control step costs one resolution per pass (1 + the most events any vehicle
meets in it). Locked clutches are checked against the new forces at the start of every
control step (a product of the capacity rows with the start states); a clutch that no
longer holds unlocks there and its vehicle runs the step in a pass of its own.

Actuator dynamics (``ActuatorConfig``; per-vehicle clutch lag and rate limit through
``set_clutch_actuators``) change the forces or the engine torque every substep (an engine
lag replaces the map's torque by the lag's state, held over the substep). While any vehicle
has them, every vehicle runs the actuated substeps: one per-vehicle 13 x 12 product per
substep with the loads folded into the matrix and the locked clutches checked at each
substep's start. The clutch dynamics do not depend on the state, so the clutch inputs of all
ten substeps are computed first and events are batched across substeps as above (a clutch that
unlocks at a substep's start is taken back there and runs that substep in its new mode); an
engine lag follows the engine speed, and its events are resolved in the substep they occur
in. The friction work of a stretch without events uses the clutch torque of its last
substep. ``Driveline(reference=True)`` runs the same per-vehicle products without actuators,
events batched across substeps as above: the reference arithmetic the grouped products are
tested against; ``use_per_vehicle_products`` chooses the path per vehicle (the env's choice:
its own products for a car of its own).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ddct_gym.linalg import balance, expm
from ddct_gym.model import (
    _INACTIVE,
    _LOG_COLUMNS,
    B_TE,
    B_TROAD,
    G_CAP_MINUS,
    G_CAP_PLUS,
    G_SLIP1,
    G_SLIP2,
    N_INPUT,
    N_STATE,
    N_V,
    N_W,
    N_Y,
    Q1,
    Q2,
    SIGNALS,
    U_CAP1,
    U_CAP2,
    U_ONE,
    U_TCL1,
    U_TCL2,
    U_TE,
    U_TROAD,
    W_E,
    W_W,
    _continuous,
    _matrix_key,
)

# Rows of a slot of the grouped substeps (vehicles are columns): the outputs of a substep
# (event functions, the rise of omega_e, z), then the inputs of the next (z, the clutch
# inputs, the loads T_e and T_road); rows 5-19 are w in its own order.
_S_EV, _S_RISE, _S_Z, _S_U, _S_LOAD = slice(0, 4), 4, slice(5, 13), slice(13, 18), slice(18, 20)
_S_OUT, _S_IN, _S_OMEGA, _SLOT = slice(0, 13), slice(5, 20), slice(5, 7), 20
_MIN_RUN = 12         # groups shorter than this share one stacked product ...
_MAX_SHORT_RUNS = 6   # ... when there are more of them than this
_COLUMN_BLOCK = 4     # a product's columns are a multiple of this (OpenBLAS's block) ...
_MAX_COLUMNS = 2048   # ... and at most this (13 x 15 x 2048 < 2^19, its small-matrix bound)
_SPARE = _COLUMN_BLOCK - 1  # zero columns after a plan's vehicles, to pad the last group


def _discretize(a: np.ndarray, b: np.ndarray, cg: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Step matrices for y = w @ M + d @ G1 over one substep h (first-order hold in d).

    ``d`` holds the changes of engine torque and road torque over the substep. Works on
    stacks (..., 8, 8); returns M (..., 15, 12) and G1 (..., 2, 12).
    """
    shape = a.shape[:-2]
    size = N_STATE + N_INPUT + 4
    aug = np.zeros((*shape, size, size))
    aug[..., :N_STATE, :N_STATE] = a
    aug[..., :N_STATE, N_STATE:N_W] = b
    ramp = N_W
    aug[..., :N_STATE, ramp:ramp + 2] = b[..., :, B_TE:B_TROAD + 1]  # T_e, T_road ramps
    aug[..., ramp, ramp + 2] = aug[..., ramp + 1, ramp + 3] = 1.0
    e = expm(aug * h)
    top = e[..., :N_STATE, :N_W]  # [Phi, Gamma0]
    hold = e[..., :N_STATE, ramp + 2:ramp + 4] / h
    cg_z = np.swapaxes(cg[..., :N_STATE], -1, -2)
    m = np.zeros((*shape, N_W, N_Y))
    m[..., :N_STATE] = np.swapaxes(top, -1, -2)
    m[..., N_STATE:] = m[..., :N_STATE] @ cg_z
    m[..., N_STATE:, N_STATE:] += np.swapaxes(cg[..., N_STATE:], -1, -2)
    g1 = np.zeros((*shape, 2, N_Y))
    g1[..., :N_STATE] = np.swapaxes(hold, -1, -2)
    g1[..., N_STATE:] = g1[..., :N_STATE] @ cg_z
    return m, g1


def _held_product(v3: np.ndarray, m_eff: np.ndarray, y3: np.ndarray, g1_slope: np.ndarray, rise: np.ndarray,
                  hold: np.ndarray) -> None:
    """One per-vehicle substep into ``y3``: the product of w (``v3``, (n, 1, 13)) with its step
    matrix, plus the first-order hold of the engine torque, its rise b * (omega_e(end) - omega_e)
    times the hold response (``rise`` and ``hold`` are work arrays)."""
    np.matmul(v3, m_eff, out=y3)
    y = y3[:, 0, :]
    np.subtract(y[:, W_E], v3[:, 0, W_E], out=rise[:, 0])
    np.multiply(rise, g1_slope, out=hold)
    np.add(y, hold, out=y)


def _lowest_event(y: np.ndarray) -> Any:
    """A function giving each row's lowest event function of the outputs ``y`` (n, 12) as they
    are when it is called (into one buffer). Three element-wise minima of the four strided
    columns cost a fraction of one reduction along the rows."""
    events = [y[:, G_SLIP1 + i] for i in range(4)]
    low, other = np.empty(y.shape[0]), np.empty(y.shape[0])

    def lowest() -> np.ndarray:
        np.minimum(events[0], events[1], out=low)
        np.minimum(events[2], events[3], out=other)
        return np.minimum(low, other, out=low)

    return lowest


class _Plan:
    """The vehicles of one pass as columns, ordered by (table row, mode, slip directions).

    ``runs``: (first column, end column, signature) of each group that gets its own product
    (a group's end column is padded to a multiple of ``_COLUMN_BLOCK`` columns);
    ``stacked``: first column of the block of short groups that share one stacked product
    (``n`` when there is none). ``g1`` (13, n + _SPARE) is each column's hold response in the
    slot's output rows, slip signs folded in; the spare columns from n on stay zero.
    """

    __slots__ = ("any_locked", "buffers", "dirs", "g1", "identity", "ids", "keys", "locked", "modes", "n", "order",
                 "runs", "stacked", "stacked_mats", "views")

    def __init__(self, ids: np.ndarray, identity: bool) -> None:
        self.ids, self.n, self.identity = ids, ids.size, identity
        self.buffers: dict[str, np.ndarray] = {}
        self.views: dict[tuple, list] = {}
        self.stacked_mats: dict[str, np.ndarray] = {}

    def buffer(self, name: str, rows: int) -> np.ndarray:
        """A (rows, n + _SPARE) work array of this plan, zero when first made."""
        buf = self.buffers.get(name)
        if buf is None:
            buf = self.buffers[name] = np.zeros((rows, self.n + _SPARE))
        return buf


class Integrator:
    """The substep paths of a ``Driveline`` (a base class of it) and their matrix table."""

    def _init_integrator(self, n: int) -> None:
        """The work arrays, matrix table and product choice of ``n`` vehicles."""
        self._y = np.zeros((n, 1, N_Y))
        # Matrix table, one row per distinct (parameters, gear pair): continuous matrices,
        # event and signal rows, the grouped step matrix (13 x 15: event functions, rise of
        # omega_e, z) and hold response (13) of each mode, the event path's scaling.
        self._key = np.zeros(n, dtype=np.int64)  # each vehicle's table row
        self._keys: dict[tuple, int] = {}
        self._tab: dict[str, np.ndarray] = {}
        self._sig_mats: dict[int, tuple[np.ndarray, np.ndarray | None, np.ndarray]] = {}
        self._plan: _Plan | None = None  # all vehicles, grouped; None when a mode or key changed
        self._slots_flat = np.zeros((self.substeps + 1) * _SLOT * (n + _SPARE))
        self._per_vehicle = False  # per-vehicle step matrices allocated (reference or actuated)
        # Which vehicles run their own products: every one (reference), none, or those whose car
        # differs from the nominal one in a step-matrix parameter (``use_per_vehicle_products``).
        self._by_car = False
        self._non_nominal = np.zeros(n, dtype=bool)
        self._own = np.full(n, self.reference)
        self._own_ids = self._grouped_ids = self._all
        self._any_own = self._all_own = self.reference
        nominal = self.params
        self._nominal_key = np.array(_matrix_key(nominal, 1, 2))
        self._nominal_ratio = np.array([0.0, *(nominal.ratio(g) for g in range(1, 7))])

    # ------------------------------------------------------------ matrix table
    def _table_add(self, keys: list[tuple], in_use: np.ndarray, also_keep: np.ndarray | None = None) -> None:
        """Compute the table rows of ``keys`` (one batch); drop rows that no vehicle in ``in_use``
        holds and ``also_keep`` does not name when the table would outgrow twice the batch."""
        count = len(self._keys)
        if count + len(keys) > max(1024, 2 * self.num_vehicles):
            keep = np.unique(np.concatenate((self._key[in_use], also_keep if also_keep is not None else [])
                                            ).astype(np.int64))
            remap = np.zeros(max(count, 1), dtype=np.int64)
            remap[keep] = np.arange(keep.size)
            self._key[in_use] = remap[self._key[in_use]]
            kept = set(keep.tolist())
            self._keys = {t: int(remap[i]) for t, i in self._keys.items() if i in kept}
            self._tab = {name: arr[keep] for name, arr in self._tab.items()}
            self._sig_mats.clear()
            self._plan = None
            count = keep.size
        a, b, cg, s = _continuous(np.array(keys))
        m, g1 = _discretize(a, b, cg, self.h)
        # Balancing of the event path's augmented matrices, for typical torque inputs.
        typical = np.zeros(N_INPUT)
        typical[[U_TCL1 - N_STATE, U_TCL2 - N_STATE, B_TE, B_TROAD]] = 100.0
        aug = np.zeros((*a.shape[:2], N_STATE + 1, N_STATE + 1))
        aug[..., :N_STATE, :N_STATE], aug[..., :N_STATE, N_STATE] = a, b @ typical
        scaling = balance(aug * self.h)
        step = np.zeros((*a.shape[:2], _S_OUT.stop, N_W))
        step[..., _S_EV, :] = np.swapaxes(m[..., G_SLIP1:], -1, -2)
        step[..., _S_RISE, :] = m[..., W_E]
        step[..., _S_RISE, W_E] -= 1.0
        step[..., _S_Z, :] = np.swapaxes(m[..., :N_STATE], -1, -2)
        hold = np.zeros((*a.shape[:2], _S_OUT.stop))
        hold[..., _S_EV] = g1[..., 0, G_SLIP1:]
        hold[..., _S_Z] = g1[..., 0, :N_STATE]
        # The per-vehicle products' matrices in their own layout (``_load_mode`` copies them at
        # every mode change): the step matrix over w, the hold response, capacity and signal rows.
        own_step = np.zeros((*a.shape[:2], N_W, N_Y))
        own_step[..., :N_STATE] = np.swapaxes(step[..., _S_Z, :], -1, -2)
        own_step[..., G_SLIP1:] = np.swapaxes(step[..., _S_EV, :], -1, -2)
        own_hold = np.concatenate((hold[..., _S_Z], hold[..., _S_EV]), axis=-1)
        rows = dict(a=a, b=b, cg=cg, s=s, step=step, hold=hold, scaling=scaling, own_step=own_step, own_hold=own_hold,
                    own_check=np.swapaxes(cg[..., 2:4, :], -1, -2), own_signals=np.swapaxes(s, -1, -2))
        for name, arr in rows.items():
            old = self._tab.get(name)
            if old is None:
                old = np.zeros((0, *arr.shape[1:]))
            if old.shape[0] < count + len(keys):
                grown = np.zeros((max(2 * old.shape[0], count + len(keys), 8), *arr.shape[1:]))
                grown[:count] = old[:count]
                old = grown
            old[count:count + len(keys)] = arr
            self._tab[name] = old
        for i, t in enumerate(keys):
            self._keys[t] = count + i

    def _table_rows(self, idx: np.ndarray, keys: np.ndarray, odd: np.ndarray, even: np.ndarray) -> None:
        """The table rows of vehicles ``idx`` from their ``_matrix_keys``, new rows in one batch."""
        tkeys = [tuple(row) for row in keys.tolist()]
        missing = sorted({t for t in tkeys if t not in self._keys})
        if missing:
            others = np.ones(self.num_vehicles, dtype=bool)
            others[idx] = False
            # The batch's rows that are already in the table stay through a compaction too.
            present = np.array([self._keys[t] for t in tkeys if t in self._keys], dtype=np.int64)
            self._table_add(missing, np.flatnonzero(others & self._valid), present)
        self._key[idx] = [self._keys[t] for t in tkeys]
        other = keys != self._nominal_key
        other[:, 2], other[:, 3] = keys[:, 2] != self._nominal_ratio[odd], keys[:, 3] != self._nominal_ratio[even]
        self._non_nominal[idx] = other.any(axis=1)

    def _signature_mats(self, sig: int) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """Step matrix (slip signs folded in), capacity rows (None while no clutch is locked) and
        signal rows of group signature ``sig`` = (table row * 3 + mode) * 4 + sign code."""
        mats = self._sig_mats.get(sig)
        if mats is None:
            key, mode, code = sig // 12, (sig // 4) % 3, sig % 4
            step = self._tab["step"][key, mode].copy()
            if code & 2:
                step[0] *= -1.0
            if code & 1:
                step[1] *= -1.0
            check = self._tab["cg"][key, mode, 2:4].copy() if mode else None
            mats = self._sig_mats[sig] = (step, check, self._tab["s"][key, mode].copy())
        return mats

    def _build_plan(self, ids: np.ndarray | None) -> _Plan:
        """Order vehicles ``ids`` (None: all) into groups for the grouped products."""
        vid = self._all if ids is None else ids
        n = vid.size
        keys, modes = self._key[vid], self.lock[vid].astype(np.int64)
        dirs = self._event_dirs(vid)
        sig = (keys * 3 + modes) * 4 + (dirs[:, 0] < 0.0) * 2 + (dirs[:, 1] < 0.0)
        if n == 1:
            order, starts, lengths = np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64), np.ones(1, np.int64)
        else:
            # small signatures sort by radix
            order = np.argsort(sig.astype(np.int16) if len(self._keys) < 2730 else sig, kind="stable")
            s = sig[order]
            bounds = np.concatenate(([True], s[1:] != s[:-1], [True])).nonzero()[0]
            starts = bounds[:-1]
            lengths = bounds[1:] - starts
        short = lengths < _MIN_RUN
        stacked = n
        if np.count_nonzero(short) > _MAX_SHORT_RUNS:
            grouped = np.repeat(~short, lengths)
            order = np.concatenate((order[grouped], order[~grouped]))
            lengths = lengths[~short]
            starts = np.cumsum(lengths) - lengths
            stacked = int(lengths.sum())
        plan = _Plan(vid[order], ids is None and bool((order == self._all).all()))
        plan.order = order
        sig_sorted = sig[order]
        plan.runs = []
        for lo, length in zip(starts.tolist(), lengths.tolist(), strict=True):
            sig_run = int(sig_sorted[lo])
            while length > _MAX_COLUMNS:
                plan.runs.append((lo, lo + _MAX_COLUMNS, sig_run))
                lo, length = lo + _MAX_COLUMNS, length - _MAX_COLUMNS
            # Padded with the next columns (overwritten by their own products after this one)
            # or spare zero columns.
            plan.runs.append((lo, lo + -(-length // _COLUMN_BLOCK) * _COLUMN_BLOCK, sig_run))
        plan.stacked = stacked
        plan.keys, plan.modes, plan.dirs = keys[order], modes[order], dirs[order]
        plan.locked = [(lo, hi, sig) for lo, hi, sig in plan.runs if (sig // 4) % 3]
        plan.any_locked = bool(plan.locked) or bool((plan.modes[stacked:] != 0).any())
        hold = self._tab["hold"][plan.keys, plan.modes]
        hold[:, :2] *= plan.dirs
        plan.g1 = np.zeros((_S_OUT.stop, n + _SPARE))
        plan.g1[:, :n] = hold.T
        return plan

    def _stacked(self, plan: _Plan, name: str) -> np.ndarray:
        """The stacked block's own matrices: ``step`` (slip signs folded in), ``check`` or
        ``signals``, one (rows, 15) matrix per vehicle."""
        mats = plan.stacked_mats.get(name)
        if mats is None:
            keys, modes = plan.keys[plan.stacked:], plan.modes[plan.stacked:]
            if name == "step":
                mats = self._tab["step"][keys, modes]
                mats[:, :2] *= plan.dirs[plan.stacked:, :, None]
            elif name == "check":
                mats = self._tab["cg"][keys, modes, 2:4]
            else:
                mats = self._tab["s"][keys, modes]
            plan.stacked_mats[name] = mats
        return mats

    def _products(self, plan: _Plan, name: str, x: np.ndarray, out: np.ndarray, runs: list | None = None) -> None:
        """out[:, :n] = each column's matrix ``name`` (step, check or signals) times x[:, column],
        for the groups ``runs`` (default: all) and the stacked block."""
        which = ("step", "check", "signals").index(name)
        for lo, hi, sig in plan.runs if runs is None else runs:
            mat = self._signature_mats(sig)[which]
            if mat is not None:
                np.matmul(mat, x[:, lo:hi], out=out[:, lo:hi])
        if plan.stacked < plan.n:
            lo = plan.stacked
            mats = self._stacked(plan, name)
            padded = np.zeros((plan.n - lo, N_W, _COLUMN_BLOCK))
            padded[:, :, 0] = x[:, lo:plan.n].T
            out[:, lo:plan.n] = np.matmul(mats, padded)[:, :, 0].T

    def use_per_vehicle_products(self, on: bool | str) -> None:
        """Run every vehicle's substeps as its own product (True: the reference arithmetic), as
        grouped products (False), or, with ``"non-nominal"``, each vehicle whose car differs from
        the nominal one in a step-matrix parameter (mass, inertias, stiffnesses, ratios) as its
        own product and the others grouped. Grouping gains only where vehicles share a matrix:
        a drawn car is a group of one, where the per-vehicle product is the faster path. Both
        are exact and agree to rounding. The choice for a vehicle follows from its own car
        alone, and each path computes a vehicle the same in any batch, so a vehicle's result
        never depends on the other vehicles."""
        if not (isinstance(on, (bool, np.bool_)) or on == "non-nominal"):
            raise ValueError(f"per-vehicle products must be True, False or 'non-nominal', got {on!r}")
        self.reference = on is True or on is np.True_
        self._by_car = on == "non-nominal"
        self._choose_products()

    @property
    def per_vehicle_products(self) -> np.ndarray:
        """(N,) bool: which vehicles run their own products (a copy)."""
        return self._own.copy()

    def _choose_products(self) -> None:
        """Which vehicles run their own products, from the mode and the cars (at each reset)."""
        own = self._own
        if self.reference or self._actuated:
            own[:] = True
        elif self._by_car:
            np.copyto(own, self._non_nominal)
        else:
            own[:] = False
        self._any_own, self._all_own = bool(own.any()), bool(own.all())
        self._own_ids, self._grouped_ids = np.flatnonzero(own), np.flatnonzero(~own)
        self._plan = None
        if self._any_own:
            self._use_per_vehicle()

    def _use_per_vehicle(self) -> None:
        """Allocate (and fill for the vehicles already reset) the per-vehicle step matrices of
        the reference and actuated substeps."""
        if self._per_vehicle:
            return
        n = self.num_vehicles
        self._per_vehicle = True
        self._m_eff = np.zeros((n, N_V, N_Y))
        # Step matrix of a vehicle waiting for its event resolution: state unchanged, events off.
        self._hold_matrix = np.zeros((N_V, N_Y))
        self._hold_matrix[:N_STATE, :N_STATE] = np.eye(N_STATE)
        self._hold_matrix[U_ONE, G_SLIP1:] = _INACTIVE
        # rows omega_e, omega_w and one of the step matrix before folding
        self._m_engine_row, self._m_wheel_row, self._m_one_row = (np.zeros((n, N_Y)) for _ in range(3))
        self._fold_tmp, self._m_te, self._m_troad, self._g1_cur, self._g1_slope = (np.zeros((n, N_Y)) for _ in range(5))
        self._check_cur = np.zeros((n, N_W, 2))
        self._s_cur = np.zeros((n, N_W, len(SIGNALS)))
        ready = np.flatnonzero(self._valid)
        if ready.size:
            self._load_mode(ready)

    def _load_mode(self, idx: np.ndarray) -> None:
        """The current mode of vehicles ``idx`` changed: regroup, and copy their per-vehicle
        matrices (slip directions folded in) where those are in use."""
        self._plan = None
        if not self._per_vehicle:
            return
        keys, mode = self._key[idx], self.lock[idx]
        dirs = self._event_dirs(idx)
        m = self._tab["own_step"][keys, mode]
        m[:, :, G_SLIP1:G_SLIP2 + 1] *= dirs[:, None, :]
        self._m_eff[idx] = m[:, :N_V]
        self._m_engine_row[idx], self._m_wheel_row[idx], self._m_one_row[idx] = m[:, W_E], m[:, W_W], m[:, U_ONE]
        self._m_te[idx], self._m_troad[idx] = m[:, U_TE], m[:, U_TROAD]
        g1 = self._tab["own_hold"][keys, mode]
        g1[:, G_SLIP1:G_SLIP2 + 1] *= dirs
        self._g1_cur[idx] = g1
        self._check_cur[idx] = self._tab["own_check"][keys, mode]
        self._s_cur[idx] = self._tab["own_signals"][keys, mode]
        self._fold(idx)

    def _fold(self, idx: np.ndarray | slice) -> None:
        """Fold T_e = a + b omega_e and T_road = alpha + beta omega_w into the step matrix."""
        if not isinstance(idx, slice):
            offset, slope, m_te, m_troad = self._offset[idx], self._slope[idx], self._m_te[idx], self._m_troad[idx]
            self._m_eff[idx, W_E] = self._m_engine_row[idx] + slope[:, 0:1] * m_te
            self._m_eff[idx, W_W] = self._m_wheel_row[idx] + slope[:, 1:2] * m_troad
            self._m_eff[idx, U_ONE] = self._m_one_row[idx] + offset[:, 0:1] * m_te + offset[:, 1:2] * m_troad
            self._g1_slope[idx] = slope[:, 0:1] * self._g1_cur[idx]
            return
        # Whole batch: the same arithmetic without temporaries (this runs every step).
        tmp, m = self._fold_tmp, self._m_eff
        engine_slope, wheel_slope = self._slope[:, 0:1], self._slope[:, 1:2]
        np.multiply(engine_slope, self._m_te, out=tmp)
        np.add(self._m_engine_row, tmp, out=m[:, W_E])
        np.multiply(engine_slope, self._g1_cur, out=self._g1_slope)
        np.multiply(wheel_slope, self._m_troad, out=tmp)
        np.add(self._m_wheel_row, tmp, out=m[:, W_W])
        np.multiply(self._offset[:, 0:1], self._m_te, out=tmp)
        np.add(self._m_one_row, tmp, out=m[:, U_ONE])
        np.multiply(self._offset[:, 1:2], self._m_troad, out=tmp)
        np.add(m[:, U_ONE], tmp, out=m[:, U_ONE])

    def _advance(self) -> None:
        n = self.num_vehicles
        w = self._w
        if not self._actuated:
            self.force[:] = self.force_command
            self._set_inputs(slice(None))
        self._linearize_loads(slice(None))
        w[:, Q1:Q2 + 1] = 0.0
        log = np.empty((n, self.substeps + 1, len(_LOG_COLUMNS))) if self.record else None
        if log is not None:
            log[:, 0] = w[:, _LOG_COLUMNS]
        if self._actuated:
            self._fold(slice(None))
            self._substeps_actuated(log)
        elif self._all_own:
            self._fold(slice(None))
            self._unlock_at_step_start()
            self._substeps_deferred(log)
        elif self._any_own:
            own = self._own_ids
            self._fold(own)
            self._unlock_at_step_start(ids=own)
            self._substeps_deferred(log, own)
            self._substeps_grouped(log)
        else:
            self._substeps_grouped(log)
        # |T s| integrated: the slip keeps its sign within a segment, so |T| |q| is exact;
        # the absolute value only keeps rounding (a locked clutch's q ~ 1e-16) from subtracting.
        self.friction_work += np.abs(w[:, U_TCL1:U_TCL2 + 1] * w[:, Q1:Q2 + 1])
        self.steps += 1
        np.multiply(self.steps, self.control_dt, out=self.time)
        self.last_substeps = log
        if self._all_own:
            self._update_signals(slice(None))
        elif self._any_own:
            self._update_signals(self._own_ids)

    # ------------------------------------------------------- grouped substeps
    def _slots(self, substeps: int, n: int) -> np.ndarray:
        """Work array (substeps + 1, rows, n + _SPARE): slot j holds the inputs of substep j (rows
        5-19: z, clutch inputs, loads) and the outputs of substep j - 1 (rows 0-12: event
        functions, rise of omega_e, z)."""
        width = n + _SPARE
        return self._slots_flat[:(substeps + 1) * _SLOT * width].reshape(substeps + 1, _SLOT, width)

    def _views(self, plan: _Plan, substeps: int) -> list:
        """Per slot: the products of the substep that ends there (matrix, inputs, outputs), its
        stacked block's inputs and outputs, its rise and output rows, omega_e and omega_w, loads."""
        views = plan.views.get(substeps)
        if views is None:
            slots, n, st = self._slots(substeps, plan.n), plan.n, plan.stacked
            views = []
            for j in range(substeps + 1):
                s, prev = slots[j], slots[j - 1]
                products = [] if j == 0 else [(self._signature_mats(sig)[0], prev[_S_IN, lo:hi], s[_S_OUT, lo:hi])
                                              for lo, hi, sig in plan.runs]
                views.append((products, prev[_S_IN, st:n], s[_S_OUT, st:n], s[_S_RISE], s[_S_OUT], s[_S_OMEGA],
                              s[_S_LOAD]))
            if len(plan.views) > 2:
                plan.views.clear()
            plan.views[substeps] = views
        return views

    def _substeps_grouped(self, log: np.ndarray | None) -> None:
        """The substeps of one control step as grouped products, events resolved in batches
        across substeps (see the module docstring)."""
        plan = self._grouped_plan()
        slots, ids, start = self._pass(plan, None, log)
        while ids.size:
            sub = self._build_plan(ids)
            slots, ids, start = self._pass(sub, start[sub.order], log)
        if slots is not None and self._plan is plan:
            x = slots[self.substeps, _S_IN]
        else:
            w = self._w
            plan = self._grouped_plan()
            if plan.n == self.num_vehicles:
                np.multiply(self._slope, w[:, W_E:W_W + 1], out=w[:, U_TE:U_TROAD + 1])
                w[:, U_TE:U_TROAD + 1] += self._offset
            else:
                ids = plan.ids
                w[ids, U_TE:U_TROAD + 1] = self._slope[ids] * w[ids, W_E:W_W + 1] + self._offset[ids]
            x = plan.buffer("w", N_W)
            x[:, :plan.n] = (w if plan.identity else w[plan.ids]).T
        self._grouped_signals(plan, x)

    def _grouped_plan(self) -> _Plan:
        """The plan of the vehicles on grouped products (all of them unless some run their own)."""
        plan = self._plan
        if plan is None:
            plan = self._plan = self._build_plan(self._grouped_ids if self._any_own else None)
        return plan

    def _grouped_signals(self, plan: _Plan, x: np.ndarray) -> None:
        """Signals of the vehicles of ``plan`` from their vectors w, the columns of ``x``."""
        out = plan.buffer("signals", len(SIGNALS))
        self._products(plan, "signals", x, out)
        if plan.identity:
            self._signals[:, 0, :] = out[:, :plan.n].T
        else:
            self._signals[plan.ids, 0, :] = out[:, :plan.n].T

    def _pass(self, plan: _Plan, start: np.ndarray | None, log: np.ndarray | None
              ) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        """Run the vehicles of ``plan`` from substep ``start`` (per column; None: all from 0,
        after the start-of-step capacity check) to the step's end and resolve the events met.

        Returns the work array (None if a vehicle met an event or unlocked) and the vehicles
        that go on in a pass of their own with their next substeps.
        """
        n, ids = plan.n, plan.ids
        whole = start is None
        count = self.substeps if whole else self.substeps - start
        total = self.substeps if whole else int(count.max())
        slots = self._slots(total, n)
        w = self._w
        first = slots[0]
        inputs = slice(_S_Z.start, _S_U.stop)  # rows of z and the clutch inputs: w[:, :13]
        first[inputs, :n] = (w[:, :N_V] if plan.identity else w[ids, :N_V]).T
        first[_S_IN, n:] = 0.0
        slots[1:, _S_U] = first[_S_U]
        slope, offset = plan.buffer("slope", 2), plan.buffer("offset", 2)
        slope[:, :n] = (self._slope if plan.identity else self._slope[ids]).T
        offset[:, :n] = (self._offset if plan.identity else self._offset[ids]).T
        g1s = np.multiply(plan.g1, slope[0], out=plan.buffer("g1s", _S_OUT.stop))
        hold = plan.buffer("hold", _S_OUT.stop)
        views = self._views(plan, total)
        omega, loads = views[0][5], views[0][6]
        np.multiply(slope, omega, out=loads)
        np.add(loads, offset, out=loads)
        unlock = self._grouped_unlock_check(plan, first) if whole else None
        stacked = plan.stacked < n
        if stacked:
            mats = self._stacked(plan, "step")
            padded = np.zeros((n - plan.stacked, N_W, _COLUMN_BLOCK))
            padded_in, padded_out = padded[:, :, 0], np.empty((n - plan.stacked, _S_OUT.stop, _COLUMN_BLOCK))
        for products, x_stacked, y_stacked, rise, out, omega, loads in views[1:]:
            for mat, x, y in products:
                np.matmul(mat, x, out=y)
            if stacked:
                np.copyto(padded_in, x_stacked.T)
                np.matmul(mats, padded, out=padded_out)
                np.copyto(y_stacked, padded_out[:, :, 0].T)
            np.multiply(rise, g1s, out=hold)
            np.add(out, hold, out=out)
            np.multiply(slope, omega, out=loads)
            np.add(loads, offset, out=loads)
        low = np.minimum.reduce(slots[1:, _S_EV, :n], axis=1)  # (substeps, n)
        if not whole:
            low[np.arange(total)[:, None] >= count[None, :]] = np.inf
        if unlock is not None:
            low[:, unlock[0]] = np.inf
        met = bool(low.min() < 0.0)
        # Each vehicle's w at the end of its last substep (replaced below for those that met
        # an event or unlocked).
        if not whole:
            w[ids] = slots[count, _S_IN, np.arange(n)]
        elif plan.identity:
            w[:] = slots[total, _S_IN, :n].T
        else:
            w[ids] = slots[total, _S_IN, :n].T
        hit = at = local = np.zeros(0, dtype=np.int64)
        if met:
            crossed = low < 0.0
            hit = crossed.any(axis=0).nonzero()[0]
            local = crossed[:, hit].argmax(axis=0)
            at = local if whole else start[hit] + local
            w[ids[hit], :N_STATE] = slots[local, _S_Z, hit]
            self._y[ids[hit], 0, :N_STATE] = slots[local + 1, _S_Z, hit]
        if log is not None:
            ran = np.full(n, total) if whole else count.copy()
            ran[hit] = local
            self._log_pass(log, slots, ids, np.zeros(n, dtype=np.int64) if whole else start, ran)
        go_ids, go_start = [], []
        if unlock is not None:
            cols, fired = unlock
            veh = ids[cols]
            w[veh, :N_V] = first[inputs, cols].T
            self._transition(veh, fired, w[veh, :N_STATE].copy(), np.zeros(veh.size))
            go_ids.append(veh)
            go_start.append(np.zeros(veh.size, dtype=np.int64))
        if hit.size:
            veh, on = self._resolve_frozen(ids[hit], at, log)
            go_ids.append(veh)
            go_start.append(on)
        if not go_ids:
            return slots, np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        return None, np.concatenate(go_ids), np.concatenate(go_start)

    def _grouped_unlock_check(self, plan: _Plan, first: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Columns whose locked clutch no longer holds at the step's start, and the capacity
        function that fired; None if every clutch holds."""
        if not plan.any_locked:
            return None
        check = plan.buffer("check", 2)
        self._products(plan, "check", first[_S_IN], check, plan.locked)
        low = check[:, :plan.n].min(axis=0)
        if not low.min() < 0.0:
            return None
        cols = np.flatnonzero((low < 0.0) & (plan.modes != 0))  # only locked columns are computed
        if not cols.size:
            return None
        g = check[:, :plan.n]
        # Event function 2 is capacity minus the constraint torque: its breach unlocks in the
        # positive direction, function 3's in the negative one.
        return cols, np.where(g[0, cols] < 0.0, G_CAP_MINUS - G_SLIP1, G_CAP_PLUS - G_SLIP1)

    def _log_pass(self, log: np.ndarray, slots: np.ndarray, ids: np.ndarray, start: np.ndarray,
                  ran: np.ndarray) -> None:
        """Substep log of a pass: each column's state after each of its first ``ran`` substeps."""
        rows = [_S_Z.start + c for c in _LOG_COLUMNS]
        for j in range(int(ran.max(initial=0))):
            live = (j < ran).nonzero()[0]
            log[ids[live], start[live] + j + 1] = slots[j + 1][rows][:, live].T

    def _substeps_deferred(self, log: np.ndarray | None, first: np.ndarray | None = None) -> None:
        """The substeps of one control step of vehicles ``first`` (None: all), events resolved
        in batches across substeps (the module docstring's "Events, batched across substeps")."""
        ids, start = (None, None) if first is None else (first, np.zeros(first.size, dtype=np.int64))
        while True:
            frozen, at = self._substep_pass(ids, start, log)
            if frozen.size == 0:
                return
            ids, start = self._resolve_frozen(frozen, at, log)
            if ids.size == 0:
                return

    def _resolve_frozen(self, veh: np.ndarray, at: np.ndarray, log: np.ndarray | None
                        ) -> tuple[np.ndarray, np.ndarray]:
        """Resolve the events of vehicles ``veh``, each in its substep ``at``; returns those with
        substeps left and the substep each goes on from."""
        self._resolve_events(veh, at * self.h)
        self._w[veh, :N_STATE] = self._y[veh, 0, :N_STATE]
        if log is not None:
            log[veh, at + 1] = self._w[veh][:, _LOG_COLUMNS]
        more = at + 1 < self.substeps
        return veh[more], at[more] + 1

    def _substep_pass(self, ids: np.ndarray | None, start: np.ndarray | None, log: np.ndarray | None
                      ) -> tuple[np.ndarray, np.ndarray]:
        """Run vehicles ``ids`` (None: all, from substep 0, in place) from substep ``start``
        to the step's end or their first event. Returns the vehicles stopped by an event and
        the substep each stopped in; their state is left at that substep's start and
        ``self._y`` holds the substep's event-free result (where the event search starts)."""
        whole = ids is None
        if whole:
            w, m_eff, y3, g1_slope = self._w, self._m_eff, self._y, self._g1_slope
            first, count = np.zeros(self.num_vehicles, dtype=int), self.substeps
        else:
            w, m_eff, g1_slope = self._w[ids], self._m_eff[ids], self._g1_slope[ids]
            y3 = np.empty((ids.size, 1, N_Y))
            first, count = start, self.substeps - int(start.min())
        v3, y = w[:, None, :N_V], y3[:, 0, :]
        y_state, w_state = y[:, :N_STATE], w[:, :N_STATE]
        rise = np.empty((w.shape[0], 1))
        hold = np.empty((w.shape[0], N_Y))
        lowest = _lowest_event(y)
        stopped: list[np.ndarray] = []
        stopped_at: list[np.ndarray] = []
        stopped_end: list[np.ndarray] = []
        saved: list[np.ndarray] = []
        for j in range(count):
            if not whole:
                ended = np.flatnonzero(first + j == self.substeps)
                if ended.size:
                    m_eff[ended] = self._hold_matrix
            _held_product(v3, m_eff, y3, g1_slope, rise, hold)
            if lowest().min() < 0.0:
                hit = np.flatnonzero(lowest() < 0.0)
                stopped.append(hit)
                stopped_at.append(first[hit] + j)
                stopped_end.append(y[hit].copy())
                if whole:
                    saved.append(m_eff[hit].copy())
                # Frozen: its state maps to itself and its event functions stay inactive.
                m_eff[hit] = self._hold_matrix
                y_state[hit] = w_state[hit]
            w_state[...] = y_state
            if log is not None:
                if whole:
                    log[:, j + 1] = w[:, _LOG_COLUMNS]
                else:
                    live = np.flatnonzero(first + j < self.substeps)
                    log[ids[live], first[live] + j + 1] = w[live][:, _LOG_COLUMNS]
        if whole:
            for hit, rows in zip(stopped, saved, strict=True):
                m_eff[hit] = rows
        else:
            self._w[ids] = w
        if not stopped:
            return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
        local, at = np.concatenate(stopped), np.concatenate(stopped_at)
        vehicles = local if whole else ids[local]
        self._y[vehicles, 0] = np.concatenate(stopped_end)
        return vehicles, at

    def _substeps_actuated(self, log: np.ndarray | None) -> None:
        """The substeps of one control step with actuator dynamics (the module docstring's
        "Actuator dynamics")."""
        if self._engine_lag > 0:
            self._substeps_engine_lag(log)
            return
        inputs = self._clutch_inputs()
        ids, start = None, None
        while True:
            frozen, at, unlock = self._actuated_pass(ids, start, inputs, log)
            if frozen.size == 0:
                break
            fired = at[unlock] // self.substeps
            at[unlock] %= self.substeps
            self._set_substep_inputs(frozen, at, inputs)
            if unlock.size:
                # A clutch that no longer holds at its substep's start unlocks there and runs
                # that substep in the new mode.
                veh = frozen[unlock]
                self._transition(veh, fired, self._w[veh, :N_STATE].copy(), at[unlock] * self.h)
                at[unlock] -= 1
            met = np.setdiff1d(np.arange(frozen.size), unlock, assume_unique=True)
            if met.size:
                self._resolve_frozen(frozen[met], at[met], log)
            more = at + 1 < self.substeps
            ids, start = frozen[more], at[more] + 1
            if ids.size == 0:
                break
        self._set_substep_inputs(self._all, np.full(self.num_vehicles, self.substeps - 1), inputs)

    def _clutch_inputs(self) -> tuple[np.ndarray, np.ndarray]:
        """Kinetic torques and static capacities (substeps, N, 2) of every substep of this
        control step from the clutch dynamics; leaves ``force`` at the last substep's."""
        kinetic = np.empty((self.substeps, self.num_vehicles, 2))
        capacity = np.empty_like(kinetic)
        for i in range(self.substeps):
            self.force[:] = self._clutch_step()
            np.multiply(self.force, self._kinetic_per_newton, out=kinetic[i])
            np.multiply(self.force, self._static_per_newton, out=capacity[i])
        return kinetic, capacity

    def _set_substep_inputs(self, veh: np.ndarray, at: np.ndarray, inputs: tuple[np.ndarray, np.ndarray]) -> None:
        """The clutch inputs of substep ``at`` (per vehicle) into w for vehicles ``veh``."""
        kinetic, capacity = inputs[0][at, veh], inputs[1][at, veh]
        self._kinetic[veh] = kinetic
        self._w[veh, U_TCL1:U_TCL2 + 1] = kinetic * self.slip_dir[veh]
        self._w[veh, U_CAP1:U_CAP2 + 1] = capacity

    def _actuated_pass(self, ids: np.ndarray | None, start: np.ndarray | None,
                       inputs: tuple[np.ndarray, np.ndarray], log: np.ndarray | None
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``_substep_pass`` with the clutch inputs of each substep and the capacity check at
        each substep's start. Returns the stopped vehicles, the substep each stopped in, and
        the positions among them of those whose clutch unlocked (their ``at`` is the capacity
        function that fired times ``substeps`` plus the substep)."""
        whole = ids is None
        kinetic, capacity = inputs
        if whole:
            veh, n, first = self._all, self.num_vehicles, np.zeros(self.num_vehicles, dtype=np.int64)
            w, m_eff, g1_slope, check, dirs = self._w, self._m_eff, self._g1_slope, self._check_cur, self.slip_dir
        else:
            veh, n, first = ids, ids.size, start
            w, m_eff, g1_slope, check, dirs = (self._w[ids], self._m_eff[ids], self._g1_slope[ids],
                                               self._check_cur[ids], self.slip_dir[ids])
        y3 = np.empty((n, 1, N_Y))
        v3, y = w[:, None, :N_V], y3[:, 0, :]
        y_state, w_state = y[:, :N_STATE], w[:, :N_STATE]
        w_torque, w_capacity = w[:, U_TCL1:U_TCL2 + 1], w[:, U_CAP1:U_CAP2 + 1]
        lowest = _lowest_event(y)
        rise, hold = np.empty((n, 1)), np.empty((n, N_Y))
        running = np.ones(n, dtype=bool)
        stopped: list[np.ndarray] = []
        stopped_at: list[np.ndarray] = []
        stopped_end: list[np.ndarray | None] = []
        saved: list[np.ndarray] = []
        for j in range(self.substeps - int(first.min())):
            sub = first + j
            if whole:
                np.multiply(kinetic[j], dirs, out=w_torque)
                w_capacity[...] = capacity[j]
                live = running
            else:
                np.minimum(sub, self.substeps - 1, out=sub)
                live = running & (first + j < self.substeps)
                m_eff[~live] = self._hold_matrix
                np.multiply(kinetic[sub, veh], dirs, out=w_torque)
                w_capacity[...] = capacity[sub, veh]
            g = np.matmul(w[:, None, :], check)[:, 0]
            if g.min() < 0.0:
                cols = np.flatnonzero((g.min(axis=1) < 0.0) & live)
                if cols.size:
                    fired = np.where(g[cols, 0] < 0.0, G_CAP_MINUS - G_SLIP1, G_CAP_PLUS - G_SLIP1)
                    stopped.append(cols)
                    stopped_at.append(fired * self.substeps + sub[cols])
                    stopped_end.append(None)
                    if whole:
                        saved.append(m_eff[cols].copy())
                    running[cols] = False
                    m_eff[cols] = self._hold_matrix
            _held_product(v3, m_eff, y3, g1_slope, rise, hold)
            if lowest().min() < 0.0:
                hit = np.flatnonzero(lowest() < 0.0)
                stopped.append(hit)
                stopped_at.append(sub[hit])
                stopped_end.append(y[hit].copy())
                if whole:
                    saved.append(m_eff[hit].copy())
                running[hit] = False
                m_eff[hit] = self._hold_matrix
                y_state[hit] = w_state[hit]
            w_state[...] = y_state
            if log is not None:
                on = np.flatnonzero(live & running) if not whole or stopped else slice(None)
                log[veh[on], sub[on] + 1] = w[on][:, _LOG_COLUMNS]
        if whole:
            for cols, rows in zip(stopped, saved, strict=True):
                m_eff[cols] = rows
        else:
            self._w[veh, :N_STATE] = w_state
        if not stopped:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        met = [(c, e) for c, e in zip(stopped, stopped_end, strict=True) if e is not None]
        if met:
            self._y[veh[np.concatenate([c for c, _ in met])], 0] = np.concatenate([e for _, e in met])
        unlocked = np.concatenate([np.full(c.size, e is None) for c, e in zip(stopped, stopped_end, strict=True)])
        return veh[np.concatenate(stopped)], np.concatenate(stopped_at), np.flatnonzero(unlocked)

    def _substeps_engine_lag(self, log: np.ndarray | None) -> None:
        """The substeps of one control step with an engine lag: the inputs change every
        substep with the engine speed, so events are resolved in the substep they occur in."""
        w = self._w
        v3, y3 = w[:, None, :N_V], self._y
        y = y3[:, 0, :]
        y_state, w_state = y[:, :N_STATE], w[:, :N_STATE]
        lowest = _lowest_event(y)
        rise = np.empty((self.num_vehicles, 1))
        hold = np.empty((self.num_vehicles, N_Y))
        for i in range(self.substeps):
            self._actuate()
            self._fold(slice(None))
            self._unlock_at_step_start(i * self.h)
            _held_product(v3, self._m_eff, y3, self._g1_slope, rise, hold)
            if lowest().min() < 0.0:
                ids = np.flatnonzero(lowest() < 0.0)
                self._resolve_events(ids, np.full(ids.size, i * self.h))
            w_state[...] = y_state
            if log is not None:
                log[:, i + 1] = w[:, _LOG_COLUMNS]

    def _unlock_at_step_start(self, t0: float = 0.0, ids: np.ndarray | None = None) -> None:
        """Unlock clutches (of vehicles ``ids``; None: all) whose capacity no longer holds the
        constraint torque at t0."""
        if ids is None:
            g = np.matmul(self._w[:, None, :], self._check_cur)[:, 0]  # inactive unless locked
        else:
            g = np.matmul(self._w[ids, None, :], self._check_cur[ids])[:, 0]
        if g.min(initial=0.0) < 0.0:
            rows = np.flatnonzero(g.min(axis=1) < 0.0)
            ids = rows if ids is None else ids[rows]
            g = g[rows]
            # Event function 2 is capacity minus the constraint torque: its breach unlocks
            # in the positive direction, function 3's in the negative one.
            fired = np.where(g[:, 0] < 0.0, G_CAP_MINUS - G_SLIP1, G_CAP_PLUS - G_SLIP1)
            self._transition(ids, fired, self._w[ids, :N_STATE].copy(), np.full(ids.size, t0))

    def _update_signals(self, idx: np.ndarray | slice) -> None:
        """Truth signals of vehicles ``idx`` (a slice: all, every one on its own products); engine
        and road torque from the step's linearization (exact in the engine map cell the step
        started in)."""
        w = self._w
        if isinstance(idx, slice):
            np.multiply(self._slope, w[:, W_E:W_W + 1], out=w[:, U_TE:U_TROAD + 1])
            w[:, U_TE:U_TROAD + 1] += self._offset
            np.matmul(w[:, None, :], self._s_cur, out=self._signals)
            return
        w[idx, U_TE:U_TROAD + 1] = self._offset[idx] + self._slope[idx] * w[idx, W_E:W_W + 1]
        own = self._own[idx]
        if own.any():
            ids = idx[own]
            self._signals[ids] = np.matmul(w[ids, None, :], self._s_cur[ids])
        if not own.all():
            plan = self._build_plan(idx[~own])
            x = plan.buffer("w", N_W)
            x[:, :plan.n] = w[plan.ids].T
            self._grouped_signals(plan, x)
