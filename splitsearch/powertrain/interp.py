"""Bilinear map interpolation (engine fuel, MG efficiency), compiled: one pass per point instead of
numpy's dozen whole-array passes (two binary searches, four table reads, the weights), with the
same arithmetic term by term, so the result is bit-identical to the numpy expression it replaced
(``tests/unit/test_components.py``)."""

from __future__ import annotations

import numpy as np

from splitsearch.jit import njit_cached


@njit_cached(inline="always")
def _cell(axis, v, inv_step):
    """numpy's ``clip(searchsorted(axis, v, side="right") - 1, 0, len(axis) - 2)``: the last index
    with ``axis[i] <= v``, guessed from the mean spacing (exact on an evenly spaced axis) and then
    walked to the exact answer."""
    n = axis.shape[0]
    g = (v - axis[0]) * inv_step
    i = int(g) if g > 0.0 else 0
    if i > n - 1:
        i = n - 1
    while i > 0 and axis[i] > v:
        i -= 1
    while i < n - 1 and axis[i + 1] <= v:
        i += 1
    if i > n - 2:
        i = n - 2
    return i


@njit_cached()
def _bilinear_flat(x_axis, y_axis, table, x, y, extrapolate_y_low):
    out = np.empty(x.shape[0])
    x0, x1, y0, y1 = x_axis[0], x_axis[-1], y_axis[0], y_axis[-1]
    inv_x, inv_y = (x_axis.shape[0] - 1) / (x1 - x0), (y_axis.shape[0] - 1) / (y1 - y0)
    for k in range(x.shape[0]):
        xc = min(max(x[k], x0), x1)
        ix = _cell(x_axis, xc, inv_x)
        fx = (xc - x_axis[ix]) / (x_axis[ix + 1] - x_axis[ix])
        yc = min(y[k], y1) if extrapolate_y_low else min(max(y[k], y0), y1)
        iy = _cell(y_axis, yc, inv_y)
        fy = (yc - y_axis[iy]) / (y_axis[iy + 1] - y_axis[iy])
        out[k] = (1 - fx) * ((1 - fy) * table[ix, iy] + fy * table[ix, iy + 1]) + fx * ((1 - fy) * table[ix + 1, iy] + fy * table[ix + 1, iy + 1])
    return out


def bilinear(x_axis, y_axis, table, x, y, extrapolate_y_low: bool = False):
    """Bilinear interpolation on a grid (x rows, y columns); clamped at the edges.

    With ``extrapolate_y_low`` values below the first y point are extrapolated linearly from
    the first two columns (used for fuel rate below the lowest mapped torque: a Willans line).
    ``x`` and ``y`` broadcast together; the result has their broadcast shape.
    """
    x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    shape = x.shape
    out = _bilinear_flat(np.ascontiguousarray(x_axis, dtype=float), np.ascontiguousarray(y_axis, dtype=float),
                         np.ascontiguousarray(table, dtype=float), np.ascontiguousarray(x).ravel(), np.ascontiguousarray(y).ravel(),
                         bool(extrapolate_y_low))
    return out.reshape(shape) if shape else out[0]
