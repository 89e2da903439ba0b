"""Gains looked up in a table: nearest neighbour and bilinear, compiled.

The thesis's robot read its table by nearest neighbour (appendix A.6.14, the
cell ``[v - s/2, v + s/2)`` of each node: ties go up); bilinear interpolation is
the alternative the implementation section offers. Both clamp to the table's
range. The compiled lookups are called by the sampled simulator at every tick;
:func:`lookup` evaluates them at arrays of points.
"""
from __future__ import annotations

import math

import numpy as np
from ..jit import njit

from .table import LookupTable


@njit(cache=True)
def _nearest_index(x, lo, step, n):
    k = int(math.floor((x - lo) / step + 0.5))  # ties up, as the thesis's [v-s/2, v+s/2)
    if k < 0:
        return 0
    if k > n - 1:
        return n - 1
    return k


@njit(cache=True)
def lookup_nearest(gains, lo3, st3, lo4, st4, x3, x4, out):
    """Nearest cell's gains at pitch x3 [deg], rate x4 [deg/s]; clamps to the range."""
    i = _nearest_index(x3, lo3, st3, gains.shape[0])
    j = _nearest_index(x4, lo4, st4, gains.shape[1])
    for k in range(gains.shape[2]):
        out[k] = gains[i, j, k]


@njit(cache=True)
def _cell(x, lo, step, n):
    s = (x - lo) / step
    if s < 0.0:
        s = 0.0
    if s > n - 1:
        s = n - 1.0
    i = int(math.floor(s))
    if i > n - 2:
        i = n - 2
    if i < 0:
        i = 0
    return i, s - i


@njit(cache=True)
def lookup_bilinear(gains, lo3, st3, lo4, st4, x3, x4, out):
    """Bilinear interpolation at (x3 [deg], x4 [deg/s]) clamped to the table's range."""
    n3 = gains.shape[0]
    n4 = gains.shape[1]
    i, a = _cell(x3, lo3, st3, n3)
    j, b = _cell(x4, lo4, st4, n4)
    i1 = i + 1 if n3 > 1 else i
    j1 = j + 1 if n4 > 1 else j
    for k in range(gains.shape[2]):
        out[k] = ((1.0 - a) * ((1.0 - b) * gains[i, j, k] + b * gains[i, j1, k])
                  + a * ((1.0 - b) * gains[i1, j, k] + b * gains[i1, j1, k]))


@njit(cache=True)
def _lookup_many(gains, lo3, st3, lo4, st4, x3, x4, bilinear, out):
    for p in range(x3.shape[0]):
        if bilinear:
            lookup_bilinear(gains, lo3, st3, lo4, st4, x3[p], x4[p], out[p])
        else:
            lookup_nearest(gains, lo3, st3, lo4, st4, x3[p], x4[p], out[p])


def lookup(table: LookupTable, x3_deg, x4_deg_s, method: str = "nearest") -> np.ndarray:
    """Gains at arrays of points (degrees, deg/s); shape ``broadcast + (g,)``."""
    x3, x4 = np.broadcast_arrays(np.asarray(x3_deg, float), np.asarray(x4_deg_s, float))
    out = np.empty((x3.size, table.gains.shape[2]))
    lo3, _, st3 = table.axis("x3")
    lo4, _, st4 = table.axis("x4")
    _lookup_many(np.ascontiguousarray(table.gains, float), lo3, st3 or 1.0, lo4, st4 or 1.0,
                 np.ascontiguousarray(x3).ravel(), np.ascontiguousarray(x4).ravel(),
                 method == "bilinear", out)
    return out.reshape(x3.shape + (table.gains.shape[2],))
