"""Clutch events: where in a substep an event function crosses zero, and the substep's rest
after it (``EventResolution._resolve_events``, called by the substep paths of
``ddct_gym.integrator``; the mode change itself is ``ddct_gym.model``'s ``_transition``).

Each segment between events follows the linearized dynamics dz/dt = A z + f exactly: its flow is
the Taylor series of the matrix exponential applied to the start vector (``_Flow``, 32 terms built
by doubling in five batched products). The first segment of a substep ends at the product's own
result. The zero of each function that crossed is first guessed from the cubic Hermite
interpolant of its values and rates at the segment's two ends (three Newton steps on the cubic;
up to 24 such roots are computed in Python floats, which round each operation as numpy does,
because at that size a numpy call costs more than a root's arithmetic); the earliest guess is
refined by Newton steps on the exact flow (the slope from the dynamics), with bisection whenever
a step leaves the bracket, until |g| <= 1e-8 (rad/s or N m) or the bracket is 1e-13 s wide (at most 30 steps). A
function already negative at the segment's start fires at once. At the event the mode changes;
the function that fired starts the next segment at zero and is masked there. The rest of the
substep is integrated in the new mode, up to 8 events per substep; past that the substep is
finished in the mode reached, unchecked.

Friction work ``W_k = integral |T_clk s_k| dt``: within a segment the slip keeps its sign,
so each segment adds |T_clk| |q_k| and q restarts at zero after an event.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ddct_gym.kernels import clip, einsum
from ddct_gym.linalg import expm
from ddct_gym.model import B_TE, B_TROAD, N_STATE, Q1, Q2, U_TCL1, U_TCL2, W_E, W_W

_MAX_EVENTS_PER_SUBSTEP = 8
_MAX_NEWTON = 30
_SERIES_TERMS = 31   # Taylor terms of a segment's flow; with ||B h|| <= 4.5 the tail is < 1e-16
_SERIES_BLOCK = 16
_SERIES_NORM = 4.5
_SCALAR_ROOTS = 24  # up to this many Hermite roots are found in Python floats
_SERIES_POWERS = np.arange(_SERIES_TERMS + 1)
_SERIES_INV_FACTORIAL = 1.0 / np.cumprod(np.maximum(_SERIES_POWERS, 1)).astype(float)
_EVENT_TOL = 1e-8  # rad/s for slips, N m for capacities
_TIME_TOL = 1e-13  # s


def _event_values(cgz: np.ndarray, cg0: np.ndarray, z: np.ndarray, fresh: np.ndarray | None) -> np.ndarray:
    """Event functions g (n, 4) at states z; the one that just fired (``fresh`` >= 0; None:
    none did) is masked, since it starts at zero."""
    g = einsum("nij,nj->ni", cgz, z) + cg0
    if fresh is not None:
        rows = (fresh >= 0).nonzero()[0]
        g[rows, fresh[rows]] = np.inf
    return g


def _hermite_newton(s: Any, drop: Any, g0: Any, g1: Any, d0: Any, d1: Any) -> tuple[Any, Any]:
    """Value and slope (per unit s) at s of the cubic Hermite interpolant; arrays or floats."""
    # The Hermite basis as written, h00 = 2 s^3 - 3 s^2 + 1 and so on; the shared terms are
    # computed once (doubling is exact, so 2 * s3 rounds as 2 * s2 * s does).
    s2 = s * s
    s3 = s2 * s
    three_s2 = 3 * s2
    two_s3 = 2 * s3
    h00, h10, h01, h11 = two_s3 - three_s2 + 1, s3 - 2 * s2 + s, three_s2 - two_s3, s3 - s2
    p = h00 * g0 + h10 * d0 + h01 * g1 + h11 * d1
    dp = (2 * three_s2 - 6 * s) * drop + (three_s2 - 4 * s + 1) * d0 + (three_s2 - 2 * s) * d1
    return p, dp


def _clip_unit(x: float) -> float:
    """``np.clip(x, 0.0, 1.0)`` of one float, NaN kept."""
    if x != x:
        return x
    return (x if x < 1.0 else 1.0) if x > 0.0 else 0.0


def _hermite_root(g0: np.ndarray, g1: np.ndarray, d0: np.ndarray, d1: np.ndarray) -> np.ndarray:
    """Roots in [0, 1] of the cubics with values g0, g1 and slopes d0, d1 (per unit s) at the
    ends, where g0 > 0 > g1: Newton from the secant root, kept in [0, 1] (1-D arrays)."""
    if g0.size <= _SCALAR_ROOTS:
        # Python floats round every operation as numpy does; a few roots cost less this way
        # than the dozens of array calls of the path below.
        roots = []
        for a, b, c, d in zip(g0.tolist(), g1.tolist(), d0.tolist(), d1.tolist(), strict=True):
            drop = a - b  # > 0
            s = _clip_unit(a / drop)
            for _ in range(3):
                p, dp = _hermite_newton(s, drop, a, b, c, d)
                s = _clip_unit(s - p / dp if dp != 0.0 else s)
            roots.append(0.5 if s != s else s)
        return np.array(roots)
    with np.errstate(divide="ignore", invalid="ignore"):
        drop = g0 - g1
        s = clip(g0 / drop, 0.0, 1.0)
        for _ in range(3):
            p, dp = _hermite_newton(s, drop, g0, g1, d0, d1)
            s = clip(np.where(dp != 0.0, s - p / dp, s), 0.0, 1.0)
    s[np.isnan(s)] = 0.5
    return s


class _Flow:
    """Exact flows z(t), 0 <= t <= h, of linear segments dz/dt = A z + f from states z0.

    The flow is exp(aug t) [z0, 1] with aug = [[A, f], [0, 0]]. Balanced (D^-1 aug D, the
    scaling of ``linalg.balance``), ||aug h|| stays below 2 on this driveline, so the Taylor
    series of the flow applied to its start vector converges fast: the vectors (B h)^k x0
    (x0 = D^-1 [z0, 1]) are built once, by matrix-vector products, and every z(t) is then one
    weighted sum, instead of a matrix exponential per time asked for. Rows whose norm is
    too large for the series' terms fall back to ``expm``.
    """

    def __init__(self, aug: np.ndarray, scaling: np.ndarray, z0: np.ndarray, h: float) -> None:
        n = z0.shape[0]
        self.aug, self.scaling, self.z0, self.h = aug, scaling, z0, h
        b = aug * (h * scaling[:, None, :] / scaling[:, :, None])
        self.exact = (np.maximum.reduce(np.add.reduce(np.abs(b), axis=-2), axis=-1) > _SERIES_NORM).nonzero()[0]
        # Columns (B h)^k x0, k < 32, by doubling: [B^m x0 ... B^(2m-1) x0] = B^m [x0 ... B^(m-1) x0].
        u = np.empty((n, N_STATE + 1, 2 * _SERIES_BLOCK))
        u[:, :N_STATE, 0] = z0 / scaling[:, :N_STATE]
        u[:, N_STATE, 0] = 1.0 / scaling[:, N_STATE]
        power, m = b, 1
        while m < _SERIES_BLOCK * 2:
            np.matmul(power, u[:, :, :m], out=u[:, :, m:2 * m])
            m *= 2
            if m < _SERIES_BLOCK * 2:
                power = power @ power
        self.u = np.swapaxes(u[:, :, :_SERIES_TERMS + 1], 1, 2)

    def rows(self, rows: np.ndarray) -> _Flow:
        sub = object.__new__(_Flow)
        sub.aug, sub.scaling, sub.z0, sub.h, sub.u = (self.aug[rows], self.scaling[rows], self.z0[rows], self.h,
                                                      self.u[rows])
        sub.exact = np.flatnonzero(np.isin(rows, self.exact)) if self.exact.size else self.exact
        return sub

    def at(self, t: np.ndarray, rows: np.ndarray | slice = slice(None)) -> np.ndarray:
        """States at times t (s) of the segments ``rows``."""
        weights = np.power((t / self.h)[:, None], _SERIES_POWERS) * _SERIES_INV_FACTORIAL
        z = einsum("nk,nki->ni", weights, self.u[rows])[:, :N_STATE] * self.scaling[rows, :N_STATE]
        if self.exact.size:
            chosen = np.arange(self.u.shape[0])[rows]
            hit = np.flatnonzero(np.isin(chosen, self.exact))
            if hit.size:
                c = chosen[hit]
                e = expm(self.aug[c] * t[hit, None, None], self.scaling[c])
                z[hit] = einsum("nij,nj->ni", e[:, :N_STATE, :N_STATE], self.z0[c]) + e[:, :N_STATE, N_STATE]
        return z


def _locate(flow: _Flow, a: np.ndarray, f: np.ndarray, cgz: np.ndarray, cg0: np.ndarray,
            z0: np.ndarray, z1: np.ndarray, g_start: np.ndarray, g_end: np.ndarray, span: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First zero of the event functions in (0, span]: (time, state there, function index), from
    the segment's ends z0, z1 as the module docstring says."""
    n = z0.shape[0]
    rows = np.arange(n)
    rate0 = einsum("nij,nj->ni", cgz, einsum("nij,nj->ni", a, z0) + f) * span[:, None]
    rate1 = einsum("nij,nj->ni", cgz, einsum("nij,nj->ni", a, z1) + f) * span[:, None]
    cross = ((g_end < 0.0) & (g_start >= 0.0) & np.isfinite(g_start)).nonzero()
    guess = np.full(g_start.shape, np.inf)
    guess[cross] = span[cross[0]] * _hermite_root(g_start[cross], g_end[cross], rate0[cross], rate1[cross])
    guess[g_start < 0.0] = 0.0
    fired = guess.argmin(axis=1)
    t = clip(guess[rows, fired], 0.0, span)
    immediate = g_start[rows, fired] < 0.0
    z = z0.copy()
    # The open searches' brackets and rows, compacted as searches converge.
    o = (~immediate).nonzero()[0]
    t_o, lo_o, hi_o = t[o], np.zeros(o.size), span[o]
    c_o, c0_o, a_o, f_o = cgz[o, fired[o]], cg0[o, fired[o]], a[o], f[o]
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(_MAX_NEWTON):
            if o.size == 0:
                break
            z_t = flow.at(t_o, o)
            z[o] = z_t
            g = einsum("ni,ni->n", c_o, z_t) + c0_o
            slope = einsum("ni,ni->n", c_o, einsum("nij,nj->ni", a_o, z_t) + f_o)
            above = g > 0.0
            lo_o = np.where(above, t_o, lo_o)
            hi_o = np.where(above, hi_o, t_o)
            converged = (np.abs(g) <= _EVENT_TOL) | (hi_o - lo_o <= _TIME_TOL)
            step = t_o - g / slope
            inside = (step > lo_o) & (step < hi_o)
            t_next = np.where(converged, t_o, np.where(inside, step, 0.5 * (lo_o + hi_o)))
            t[o] = t_next
            if converged.any():
                keep = ~converged
                o, t_o, lo_o, hi_o = o[keep], t_next[keep], lo_o[keep], hi_o[keep]
                c_o, c0_o, a_o, f_o = c_o[keep], c0_o[keep], a_o[keep], f_o[keep]
            else:
                t_o = t_next
    # t and z are those of the last evaluation, where the function is zero to tolerance.
    t[immediate] = 0.0
    return t, z, fired


class EventResolution:
    """The event resolution of a ``Driveline`` (a base class of it)."""

    def _segment(self, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Linearized dynamics dz/dt = A z + f of vehicles ``ids`` in their current mode.

        Engine torque a + b omega_e and road torque alpha + beta omega_w are folded into A.
        Returns A (n, 8, 8), f (n, 8), event rows over z (n, 4, 8) and their constants (n, 4).
        """
        mode, keys = self.lock[ids], self._key[ids]
        a = self._tab["a"][keys, mode]
        b = self._tab["b"][keys, mode]
        slope = self._slope[ids]
        a[:, :, W_E] += b[:, :, B_TE] * slope[:, 0:1]
        a[:, :, W_W] += b[:, :, B_TROAD] * slope[:, 1:2]
        u = self._w[ids, N_STATE:].copy()
        u[:, B_TE:B_TROAD + 1] = self._offset[ids]
        cg = self._tab["cg"][keys, mode]
        cg[:, 0:2] *= self._event_dirs(ids)[:, :, None]
        return (a, einsum("nij,nj->ni", b, u), cg[:, :, :N_STATE],
                einsum("nij,nj->ni", cg[:, :, N_STATE:], self._w[ids, N_STATE:]))

    def _resolve_events(self, ids: np.ndarray, t_substep: np.ndarray) -> None:
        """Integrate the substeps starting at ``t_substep`` (s, per vehicle) of vehicles ``ids``
        through their clutch events (the module docstring). Writes the end-of-substep state into
        ``self._y``; updates mode, slip directions, friction work and current matrices."""
        z = self._w[ids, :N_STATE].copy()
        done = np.zeros(ids.size)
        fresh = np.full(ids.size, -1)  # event function that starts at zero after an event
        active = np.arange(ids.size)
        for segment in range(_MAX_EVENTS_PER_SUBSTEP):
            vid = ids[active]
            a, f, cgz, cg0 = self._segment(vid)
            aug = np.zeros((vid.size, N_STATE + 1, N_STATE + 1))
            aug[:, :N_STATE, :N_STATE], aug[:, :N_STATE, N_STATE] = a, f
            scaling = self._tab["scaling"][self._key[vid], self.lock[vid]]
            span = self.h - done[active]
            # The first segment's end is the substep's own result (it found the crossing);
            # after an event the rest of the substep is integrated exactly in the new mode.
            z_active = z[active]
            fresh_active = None if segment == 0 else fresh[active]  # no event has fired yet
            flow = None if segment == 0 else _Flow(aug, scaling, z_active, self.h)
            z_end = self._y[vid, 0, :N_STATE].copy() if flow is None else flow.at(span)
            g_start = _event_values(cgz, cg0, z_active, fresh_active)
            g_end = _event_values(cgz, cg0, z_end, fresh_active)
            crossing = (g_end.min(axis=1) < 0.0) | (g_start.min(axis=1) < 0.0)
            z[active[~crossing]] = z_end[~crossing]
            if not crossing.any():
                break
            c = crossing.nonzero()[0]
            if c.size < crossing.size:  # (every row crosses in the first segment: no gathers)
                aug, scaling, z_active, a, f, cgz, cg0, z_end, g_start, g_end, span, active, vid = (
                    aug[c], scaling[c], z_active[c], a[c], f[c], cgz[c], cg0[c], z_end[c], g_start[c], g_end[c],
                    span[c], active[c], vid[c])
                flow = None if flow is None else flow.rows(c)
            located = _Flow(aug, scaling, z_active, self.h) if flow is None else flow
            t_event, z_event, fired = _locate(located, a, f, cgz, cg0, z_active, z_end, g_start, g_end, span)
            # Friction work of the segment, then the slip integrals restart at zero.
            self.friction_work[vid] += np.abs(self._w[vid, U_TCL1:U_TCL2 + 1] * z_event[:, Q1:Q2 + 1])
            z_event[:, Q1:Q2 + 1] = 0.0
            done[active] += t_event
            fresh[active] = self._transition(vid, fired, z_event, t_substep[active] + done[active])
            z[active] = z_event
        else:  # pathological chatter: finish the substep in the mode reached, unchecked
            vid = ids[active]
            a, f, _, _ = self._segment(vid)
            aug = np.zeros((vid.size, N_STATE + 1, N_STATE + 1))
            aug[:, :N_STATE, :N_STATE], aug[:, :N_STATE, N_STATE] = a, f
            scaling = self._tab["scaling"][self._key[vid], self.lock[vid]]
            z[active] = _Flow(aug, scaling, z[active], self.h).at(self.h - done[active])
        self._y[ids, 0, :N_STATE] = z
