"""Bilinear map interpolation (engine fuel, MG efficiency), compiled: one pass per point instead of
numpy's dozen whole-array passes (two binary searches, four table reads, the weights), with the
same arithmetic term by term, so the result is bit-identical to the numpy expression it replaced
(``tests/unit/test_components.py``)."""

from __future__ import annotations

import numpy as np

from splitsearch.jit import njit_cached


@njit_cached(inline="always")
def axis_cell(axis, v, inv_step):
    """numpy's ``clip(searchsorted(axis, v, side="right") - 1, 0, len(axis) - 2)`` for ``v`` up to the
    axis's end: the last index with ``axis[i] <= v`` (0 below the axis), guessed from the mean spacing (exact on an evenly
    spaced axis) and corrected by one step down and one up, branch-free: ``inv_step`` < 0 marks such a
    nearly even axis (:func:`inverse_step`), where the guess is at most one cell off (a
    data-dependent walk there costs a mispredicted branch about every other point: ~10 ns). On any
    other axis the guess is walked to the answer (measured faster than a branch-free bisection)."""
    n = axis.shape[0]
    if inv_step < 0.0:
        g = (v - axis[0]) * -inv_step
        i = int(g) if g > 0.0 else 0
        i = i if i < n - 2 else n - 2
        i -= np.int64((axis[i] > v) & (i > 0))
        i += np.int64((axis[i + 1] <= v) & (i < n - 2))
        return i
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


@njit_cached(inline="always")
def inverse_step(axis):
    """1 / the mean spacing of an increasing axis, negated where the axis is nearly even (every point
    within 0.4 of a step of its even place: the guess of :func:`axis_cell` is then at most one cell off)."""
    n = axis.shape[0]
    step = (axis[-1] - axis[0]) / (n - 1)
    even = True
    for i in range(n):
        even &= abs(axis[i] - (axis[0] + i * step)) < 0.4 * step
    return -1.0 / step if even else 1.0 / step


@njit_cached(inline="always")
def _bilinear_at(x_axis, y_axis, table, xv, yv, extrapolate_y_low, inv_x, inv_y):
    """The bilinear value at one point (x clamped; y clamped, or extrapolated below the first column)."""
    xc = min(max(xv, x_axis[0]), x_axis[-1])
    ix = axis_cell(x_axis, xc, inv_x)
    fx = (xc - x_axis[ix]) / (x_axis[ix + 1] - x_axis[ix])
    yc = min(yv, y_axis[-1]) if extrapolate_y_low else min(max(yv, y_axis[0]), y_axis[-1])
    iy = axis_cell(y_axis, yc, inv_y)
    fy = (yc - y_axis[iy]) / (y_axis[iy + 1] - y_axis[iy])
    return (1 - fx) * ((1 - fy) * table[ix, iy] + fy * table[ix, iy + 1]) + fx * ((1 - fy) * table[ix + 1, iy] + fy * table[ix + 1, iy + 1])


@njit_cached(error_model="numpy")
def _bilinear_flat(x_axis, y_axis, table, x, y, extrapolate_y_low):
    out = np.empty(x.shape[0])
    inv_x, inv_y = inverse_step(x_axis), inverse_step(y_axis)
    for k in range(x.shape[0]):
        out[k] = _bilinear_at(x_axis, y_axis, table, x[k], y[k], extrapolate_y_low, inv_x, inv_y)
    return out


@njit_cached(inline="always")
def electrical_power_at(speed_axis, torque_axis, efficiency_map, w, t, mirror, inv_x, inv_y):
    """Eq. (2.10) at one point: P = T·ω·η^k (k = −1 motoring, +1 generating), η from the map at
    (|ω|, ±T) where the map covers forward speeds only (``mirror``: a backwards-turning machine is
    the mirror image of a forwards-turning one); ``inv_*``: the axes' :func:`inverse_step`."""
    mech = t * w
    if mirror and w < 0:
        w, t = -w, -t
    eta = _bilinear_at(speed_axis, torque_axis, efficiency_map, w, t, False, inv_x, inv_y)
    return mech / eta if mech > 0 else mech * eta


@njit_cached(inline="always")
def speed_cell(speed_axis, w, mirror, inv_x):
    """The speed half of :func:`electrical_power_at` for a machine speed, shared by every torque at
    that speed: (the mirror's sign, the speed cell's index and weight)."""
    sign = -1.0 if (mirror and w < 0) else 1.0
    xc = min(max(sign * w, speed_axis[0]), speed_axis[-1])
    ix = axis_cell(speed_axis, xc, inv_x)
    return sign, ix, (xc - speed_axis[ix]) / (speed_axis[ix + 1] - speed_axis[ix])


@njit_cached(inline="always")
def electrical_power_from_cell(torque_axis, efficiency_map, w, t, cell, hint):
    """:func:`electrical_power_at` (the same value, bit for bit) with the speed's :func:`speed_cell`
    given and the torque's cell walked from index ``hint`` (a neighbouring torque's: a few steps at
    most); returns (power W, the torque cell as the next hint)."""
    sign, ix, fx = cell
    mech = t * w
    yc = min(max(sign * t, torque_axis[0]), torque_axis[-1])
    n = torque_axis.shape[0]
    iy = min(max(hint, 0), n - 2)
    while iy > 0 and yc < torque_axis[iy]:
        iy -= 1
    while iy < n - 2 and yc >= torque_axis[iy + 1]:
        iy += 1
    fy = (yc - torque_axis[iy]) / (torque_axis[iy + 1] - torque_axis[iy])
    e = efficiency_map
    eta = (1 - fx) * ((1 - fy) * e[ix, iy] + fy * e[ix, iy + 1]) + fx * ((1 - fy) * e[ix + 1, iy] + fy * e[ix + 1, iy + 1])
    return (mech / eta if mech > 0 else mech * eta), iy


@njit_cached(error_model="numpy")
def _electrical_power_flat(speed_axis, torque_axis, efficiency_map, speed, torque, mirror):
    """:func:`electrical_power_at` per point."""
    out = np.empty(speed.shape[0])
    inv_x, inv_y = inverse_step(speed_axis), inverse_step(torque_axis)
    for k in range(speed.shape[0]):
        out[k] = electrical_power_at(speed_axis, torque_axis, efficiency_map, speed[k], torque[k], mirror, inv_x, inv_y)
    return out


@njit_cached(inline="always")
def interp_at(x, xp, fp):
    """``np.interp(x, xp, fp)`` at a scalar with numpy's arithmetic (``compiled_base.c``): the ends'
    values outside and at the ends, ``fp[j]`` at a grid point, else slope·(x − xp[j]) + fp[j] (from
    the other end if that is NaN); NaN for a NaN ``x``."""
    n = xp.shape[0]
    if x != x:
        return x
    if x < xp[0]:
        return fp[0]
    if x >= xp[n - 1]:
        return fp[n - 1]
    lo, hi = 0, n - 1  # the last j with xp[j] <= x
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    j = lo
    if xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    r = slope * (x - xp[j]) + fp[j]
    if r != r:
        r = slope * (x - xp[j + 1]) + fp[j + 1]
        if r != r and fp[j] == fp[j + 1]:
            r = fp[j]
    return r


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


def electrical_power(speed_axis, torque_axis, efficiency_map, speed, torque, mirror: bool):
    """Eq. (2.10) for arrays that broadcast together (see :func:`_electrical_power_flat`): one
    compiled pass, the same arithmetic as the numpy expression
    ``where(T·ω > 0, T·ω / η, T·ω · η)`` with η from :func:`bilinear` (bit-identical)."""
    x, y = np.broadcast_arrays(np.asarray(speed, dtype=float), np.asarray(torque, dtype=float))
    shape = x.shape
    out = _electrical_power_flat(np.ascontiguousarray(speed_axis, dtype=float), np.ascontiguousarray(torque_axis, dtype=float),
                                 np.ascontiguousarray(efficiency_map, dtype=float), np.ascontiguousarray(x).ravel(),
                                 np.ascontiguousarray(y).ravel(), bool(mirror))
    return out.reshape(shape) if shape else out[0]
