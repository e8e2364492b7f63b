"""Batched matrix exponential for the exact discretization of the driveline."""

from __future__ import annotations

import math

import numpy as np

_TAYLOR_DEGREE = 12
_SCALED_NORM = 0.25  # after scaling, ||A||_1 <= 0.25: the degree-12 Taylor tail is < 1e-17
_BALANCE_SWEEPS = 4
_INV_FACTORIAL = [1.0 / math.factorial(k) for k in range(_TAYLOR_DEGREE + 1)]
_PS_COEFFICIENTS = np.array([_INV_FACTORIAL[0:4], _INV_FACTORIAL[4:8], _INV_FACTORIAL[8:12],
                             [_INV_FACTORIAL[12], 0.0, 0.0, 0.0]])


def _balance(a: np.ndarray) -> np.ndarray:
    """Power-of-two diagonal scaling d with small ||diag(1/d) A diag(d)|| (Osborne).

    The driveline mixes twists (rad) and speeds (rad/s) with stiffness over inertia near
    1e5 1/s^2; balancing cuts the norm, hence the squarings, by two orders of magnitude.
    """
    d = np.ones(a.shape[:-1])
    off = np.abs(a) * (1.0 - np.eye(a.shape[-1]))
    # Which rows and columns have off-diagonal entries does not change with positive scalings;
    # the others keep d = 1 (their ratio is set to 1).
    ok = (off.sum(axis=-2) > 0) & (off.sum(axis=-1) > 0)
    for _ in range(_BALANCE_SWEEPS):
        scaled = off * d[..., None, :] / d[..., :, None]
        ratio = np.where(ok, scaled.sum(axis=-1), 1.0)
        ratio /= np.where(ok, scaled.sum(axis=-2), 1.0)
        d = d * np.exp2(np.round(0.5 * np.log2(ratio)))
    return d


def balance(a: np.ndarray) -> np.ndarray:
    """The scaling ``expm`` uses for ``a``; it is the same for ``a * t``, any t > 0."""
    return _balance(np.asarray(a, dtype=float))


def expm(a: np.ndarray, scaling: np.ndarray | None = None) -> np.ndarray:
    """exp(A) for a stack of square matrices ``(..., n, n)``.

    Balancing (or the given ``scaling`` from ``balance``), then scaling and squaring with a
    Taylor polynomial. The number of squarings is chosen per matrix, so each result does
    not depend on what else is in the batch.
    """
    a = np.asarray(a, dtype=float)
    d = _balance(a) if scaling is None else scaling
    b = a * d[..., None, :] / d[..., :, None]
    norm = np.abs(b).sum(axis=-2).max(axis=-1)
    squarings = np.ceil(np.log2(np.maximum(norm, 1e-300) / _SCALED_NORM)).clip(0, 60).astype(int)
    scaled = b / np.ldexp(1.0, squarings)[..., None, None]
    # Degree-12 Taylor polynomial by Paterson-Stockmeyer: 6 matrix products.
    eye = np.broadcast_to(np.eye(a.shape[-1]), a.shape)
    a2 = scaled @ scaled
    powers = np.stack((eye, scaled, a2, a2 @ scaled), axis=-3)
    a4 = a2 @ a2
    blocks = np.einsum("kl,...lij->...kij", _PS_COEFFICIENTS, powers)
    result = blocks[..., 2, :, :] + a4 @ blocks[..., 3, :, :]
    result = blocks[..., 1, :, :] + a4 @ result
    result = blocks[..., 0, :, :] + a4 @ result
    for i in range(int(squarings.max(initial=0))):
        more = squarings > i
        square = result @ result
        result = square if more.all() else np.where(more[..., None, None], square, result)
    return result * d[..., :, None] / d[..., None, :]
