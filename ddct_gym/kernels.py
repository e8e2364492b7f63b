"""The two numpy kernels of the driveline's event path, chosen once at import.

``einsum`` and ``clip`` are the C functions behind ``np.einsum`` and ``np.clip`` where this
numpy has them (private API), else the public wrappers; every other module takes them from here.
"""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np


def array_kernels() -> tuple[Any, Any]:
    """(einsum, clip) for the event path: the C functions behind ``np.einsum`` and ``np.clip``
    where this numpy has them where numpy 1.x and 2.x keep them, else the public wrappers.

    The event path calls them hundreds of times per step on a few rows each, where the Python
    wrappers cost more than the arithmetic; the wrappers call these same functions, so the
    results are the same bit for bit (``tests/test_grouped_products.py`` runs both). The public
    fallback makes a step about 4 % slower under random actions at N = 64, where events are
    frequent, and never different.
    """
    for private in ("numpy._core", "numpy.core"):  # numpy >= 2, numpy 1.x
        try:
            multiarray = importlib.import_module(f"{private}.multiarray")
            umath = importlib.import_module(f"{private}.umath")
            return multiarray.c_einsum, umath.clip
        except (ImportError, AttributeError):
            continue
    return np.einsum, np.clip


einsum, clip = array_kernels()
