"""Batched matrix exponential for the exact discretization of the driveline."""

from __future__ import annotations

import numpy as np

_TAYLOR_DEGREE = 12
_SCALED_NORM = 0.25  # after scaling, ||A||_1 <= 0.25: the degree-12 Taylor tail is < 1e-17


def expm(a: np.ndarray) -> np.ndarray:
    """exp(A) for a stack of square matrices ``(..., n, n)``.

    Scaling and squaring with a Taylor polynomial. The number of squarings is chosen per
    matrix, so each result does not depend on what else is in the batch.
    """
    a = np.asarray(a, dtype=float)
    norm = np.abs(a).sum(axis=-2).max(axis=-1)
    squarings = np.ceil(np.log2(np.maximum(norm, 1e-300) / _SCALED_NORM)).clip(0, 60).astype(int)
    scaled = a / np.ldexp(1.0, squarings)[..., None, None]
    eye = np.broadcast_to(np.eye(a.shape[-1]), a.shape)
    result = eye + scaled / _TAYLOR_DEGREE
    for k in range(_TAYLOR_DEGREE - 1, 0, -1):
        result = eye + (scaled @ result) / k
    for i in range(int(squarings.max(initial=0))):
        result = np.where((squarings > i)[..., None, None], result @ result, result)
    return result
