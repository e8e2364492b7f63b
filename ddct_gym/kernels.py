"""Two numpy kernels, ``einsum`` and ``clip``, chosen at import: the driveline's event path, and
the env and controllers that clip a few rows every control step, call them."""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np


def array_kernels() -> tuple[Any, Any]:
    """(einsum, clip) for the event path: the C functions behind ``np.einsum`` and ``np.clip``
    where numpy 2.x and 1.x keep them (private API), else the public wrappers.

    The event path calls them hundreds of times per step on a few rows each (the controllers
    and the env's action maps some twenty times), where the Python wrappers cost more than the
    arithmetic; the wrappers call these same functions, so the results are the same bit for bit
    (``tests/test_grouped_products.py`` runs both).
    """
    for private in ("numpy._core", "numpy.core"):  # numpy >= 2, numpy 1.x
        try:
            multiarray = importlib.import_module(f"{private}.multiarray")
            umath = importlib.import_module(f"{private}.umath")
            return multiarray.c_einsum, umath.clip
        except (ImportError, AttributeError):
            continue
    # The fallback costs more than 3 %: an env step under random actions (events frequent) is
    # about 9 % slower at N = 64 and 3 % at N = 1024 (paired A/B in one process, both interleaved).
    return np.einsum, np.clip


einsum, clip = array_kernels()
