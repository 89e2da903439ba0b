"""Evaluate a plant's SDC factorisation over a grid of (pitch, pitch rate)."""
from __future__ import annotations

import numpy as np


def evaluate_grid(grid_kernel, n: int, m: int, x3, x4, c, form_code: int, switch_rad: float):
    """A(x), B(x) at every (x3, x4) [rad, rad/s] by a plant's compiled ``_sdc_grid``.

    Returns arrays of shape ``broadcast(x3, x4).shape + (n, n)`` and ``+ (n, m)``.
    """
    x3, x4 = np.broadcast_arrays(np.asarray(x3, dtype=float), np.asarray(x4, dtype=float))
    shape = x3.shape
    A = np.zeros((x3.size, n, n))
    B = np.zeros((x3.size, n, m))
    grid_kernel(np.ascontiguousarray(x3).ravel(), np.ascontiguousarray(x4).ravel(), c,
                form_code, switch_rad, A, B)
    return A.reshape(shape + (n, n)), B.reshape(shape + (n, m))
