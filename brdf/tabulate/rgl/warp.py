"""The 2D marginal/conditional warp of the RGL format, with linear interpolation in its
parameters: forward, inverse and exact density, compiled.

This is the continuous variant of Mitsuba 3's ``Marginal2D`` (``include/mitsuba/core/
distr_2d.h``, ``Marginal2D<Float, Dimension, Continuous=true>``), the warp the ``measured``
plugin builds over the ``vndf`` and ``luminance`` fields of a ``.bsdf`` file (Dupuy and Jakob
2018, "An Adaptive Parameterization for Efficient Material Acquisition and Rendering", sec.
5; pbrt-v4 calls the same scheme ``PiecewiseLinear2D``). It is defined by:

* A table ``data`` (P, T, H, W) of non-negative values on the nodes of a regular H x W grid
  over [0, 1]^2 (x along the last axis), for each node (phi, theta) of a P x T parameter
  grid (``phi_values`` (P,), ``theta_values`` (T,), strictly increasing). Between nodes the
  density is the bilinear interpolant; each of the P x T slices is normalised so that its
  interpolant integrates to 1 over the square.
* Between parameter nodes everything (density, CDFs) is interpolated linearly in phi and
  theta, with weights clamped to [0, 1] outside the grid (a parameter axis with one node has
  weight 1 on it). A linear blend of normalised densities is a normalised density, and the
  blended CDFs are its CDFs, so the blend is sampled exactly.
* :func:`sample_point` inverts first the marginal CDF over y (piecewise quadratic: the row
  integrals are linear in y between rows), then the conditional CDF over x at that y, each
  segment by the quadratic formula (Mitsuba's ``sample_segment``, whose near-constant
  branch, |v0 - v1| <= 1e-4 (v0 + v1), takes the constant density's inverse).
  :func:`invert_point` is its inverse; both return the exact density at the point, the
  bilinear interpolant of the normalised table.

The scalar functions are inlined into the kernels of :mod:`brdf.tabulate.rgl.model`;
:class:`Marginal2D` holds the tables and maps whole batches. Computed in float64 (Mitsuba
works in float32: its results agree with these to about 1e-6 relative).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

_jit = dict(cache=True, nogil=True, error_model="numpy")
#: uniforms are clamped to [EPS, 1 - EPS] before sampling, as Mitsuba does (its float32 epsilon)
EPS = 2.0 ** -53
#: batch rows from which the parallel kernels are used
PARALLEL_ROWS = 2048


# -- parameter interpolation ------------------------------------------------------------------
@njit(**_jit)
def _axis(values, x):
    """(node i, step to node i + 1 (0 on a one-node axis), weight of node i + 1) of x."""
    n = values.shape[0]
    if n == 1:
        return 0, 0, 0.0
    lo, hi = 0, n
    while lo < hi:  # first node >= x (Mitsuba's find_interval: values[i] < x)
        mid = (lo + hi) >> 1
        if values[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    i = min(max(lo - 1, 0), n - 2)
    t = (x - values[i]) / (values[i + 1] - values[i])
    return i, 1, min(max(t, 0.0), 1.0)


@njit(**_jit)
def slices(phi_values, theta_values, phi, theta):
    """The four slices (index into the P x T slices, phi-major) around (phi, theta), and
    their bilinear weights."""
    i, di, wp = _axis(phi_values, phi)
    j, dj, wt = _axis(theta_values, theta)
    nt = theta_values.shape[0]
    k = i * nt + j
    return ((k, k + dj, k + di * nt, k + di * nt + dj),
            ((1.0 - wp) * (1.0 - wt), (1.0 - wp) * wt, wp * (1.0 - wt), wp * wt))


@njit(**_jit)
def _at(a, k, w, y, x):
    """a[slice, y, x] blended over the four slices."""
    return w[0] * a[k[0], y, x] + w[1] * a[k[1], y, x] + w[2] * a[k[2], y, x] + w[3] * a[k[3], y, x]


@njit(**_jit)
def _marg(a, k, w, y):
    return w[0] * a[k[0], y] + w[1] * a[k[1], y] + w[2] * a[k[2], y] + w[3] * a[k[3], y]


@njit(**_jit)
def _sample_segment(s, inv_width, v0, v1):
    """t in [0, 1] with int_0^t lerp(v0, v1, .) / inv_width = s (Mitsuba's sample_segment)."""
    non_const = abs(v0 - v1) > 1e-4 * (v0 + v1)
    divisor = v0 - v1 if non_const else v0 + v1
    s *= 2.0 * inv_width
    if non_const:
        s = v0 - math.sqrt(max(v0 * v0 + s * (v1 - v0), 0.0))
    if divisor != 0.0:
        s /= divisor
    return s


@njit(**_jit)
def _invert_segment(t, width, v0, v1):
    """The integral of lerp(v0, v1, .) over [0, t] of a segment of ``width``."""
    return t * (v0 + (v1 - v0) * 0.5 * t) * width


# -- one point ---------------------------------------------------------------------------
@njit(**_jit)
def _cell(x, n):
    """(cell, fraction in it) of x in [0, 1] on a grid of n nodes (x clamped first)."""
    x = min(max(x, 0.0), 1.0) * (n - 1.0)
    i = min(int(x), n - 2)
    return i, x - i


@njit(**_jit)
def _columns(data, k, w, row, col, ty):
    """(c0, c1): the interpolant at height row + ty on the columns col and col + 1."""
    v00 = _at(data, k, w, row, col)
    v10 = _at(data, k, w, row, col + 1)
    v01 = _at(data, k, w, row + 1, col)
    v11 = _at(data, k, w, row + 1, col + 1)
    return v00 + (v01 - v00) * ty, v10 + (v11 - v10) * ty


@njit(**_jit)
def sample_point(data, marg, cond, k, w, sx, sy):
    """(x, y, density) of the uniforms (sx, sy) in the slices k, w (see :func:`slices`)."""
    h, wd = data.shape[1], data.shape[2]
    sx = min(max(sx, EPS), 1.0 - EPS)
    sy = min(max(sy, EPS), 1.0 - EPS)
    lo, hi = 0, h - 2
    while lo < hi:  # the row: first marginal CDF value >= sy
        mid = (lo + hi) >> 1
        if _marg(marg, k, w, mid) < sy:
            lo = mid + 1
        else:
            hi = mid
    row = lo
    if row > 0:
        sy -= _marg(marg, k, w, row - 1)
    r0 = _at(cond, k, w, row, wd - 2)
    r1 = _at(cond, k, w, row + 1, wd - 2)
    ty = _sample_segment(sy, h - 1.0, r0, r1)
    sx *= r0 + (r1 - r0) * ty
    lo, hi = 0, wd - 2
    while lo < hi:  # the column: first conditional CDF value (at ty) >= sx
        mid = (lo + hi) >> 1
        c = _at(cond, k, w, row, mid)
        if c + (_at(cond, k, w, row + 1, mid) - c) * ty < sx:
            lo = mid + 1
        else:
            hi = mid
    col = lo
    if col > 0:
        c = _at(cond, k, w, row, col - 1)
        sx -= c + (_at(cond, k, w, row + 1, col - 1) - c) * ty
    c0, c1 = _columns(data, k, w, row, col, ty)
    tx = _sample_segment(sx, wd - 1.0, c0, c1)
    return (col + tx) / (wd - 1.0), (row + ty) / (h - 1.0), c0 + (c1 - c0) * tx


@njit(**_jit)
def invert_point(data, marg, cond, k, w, x, y):
    """(sx, sy, density): the uniforms that :func:`sample_point` maps to (x, y)."""
    h, wd = data.shape[1], data.shape[2]
    px, tx = _cell(x, wd)
    py, ty = _cell(y, h)
    c0, c1 = _columns(data, k, w, py, px, ty)
    pdf = c0 + (c1 - c0) * tx
    sx = _invert_segment(tx, 1.0 / (wd - 1.0), c0, c1)
    if px > 0:
        c = _at(cond, k, w, py, px - 1)
        sx += c + (_at(cond, k, w, py + 1, px - 1) - c) * ty
    r0 = _at(cond, k, w, py, wd - 2)
    r1 = _at(cond, k, w, py + 1, wd - 2)
    row = r0 + (r1 - r0) * ty
    sx = sx / row if row > 0.0 else tx / (wd - 1.0) + px / (wd - 1.0)
    sy = _invert_segment(ty, 1.0 / (h - 1.0), r0, r1)
    if py > 0:
        sy += _marg(marg, k, w, py - 1)
    return sx, sy, pdf


@njit(**_jit)
def _bilinear(data, s, c, py, px, ty, tx):
    """Channel c of slice s of ``data`` (S, C, H, W), bilinear in the cell (py, px)."""
    return ((1.0 - ty) * ((1.0 - tx) * data[s, c, py, px] + tx * data[s, c, py, px + 1])
            + ty * ((1.0 - tx) * data[s, c, py + 1, px] + tx * data[s, c, py + 1, px + 1]))


@njit(**_jit)
def eval_point(data, c, k, w, x, y):
    """Bilinear interpolant of channel ``c`` of ``data`` (S, C, H, W) at (x, y), blended over
    the slices k, w (Mitsuba's ``Marginal2D::eval``)."""
    px, tx = _cell(x, data.shape[3])
    py, ty = _cell(y, data.shape[2])
    v = 0.0
    for q in range(4):
        if w[q] != 0.0:
            v += w[q] * _bilinear(data, k[q], c, py, px, ty, tx)
    return v


@njit(**_jit)
def eval_channels(data, k, w, x, y, scale, out, r):
    """out[r, c] = max(scale * (:func:`eval_point` of channel c), 0) for every channel."""
    px, tx = _cell(x, data.shape[3])
    py, ty = _cell(y, data.shape[2])
    for c in range(data.shape[1]):
        v = 0.0
        for q in range(4):
            if w[q] != 0.0:
                v += w[q] * _bilinear(data, k[q], c, py, px, ty, tx)
        out[r, c] = max(v * scale, 0.0)


# -- batches -----------------------------------------------------------------------------
@njit(parallel=True, **_jit)
def _map(data, marg, cond, pv, tv, a, params, forward, out):
    for r in prange(a.shape[0]):
        k, w = slices(pv, tv, params[r, 0], params[r, 1])
        if forward:
            x, y, p = sample_point(data, marg, cond, k, w, a[r, 0], a[r, 1])
        else:
            x, y, p = invert_point(data, marg, cond, k, w, a[r, 0], a[r, 1])
        out[r, 0] = x
        out[r, 1] = y
        out[r, 2] = p


@njit(parallel=True, **_jit)
def _eval(data, pv, tv, a, params, out):
    for r in prange(a.shape[0]):
        k, w = slices(pv, tv, params[r, 0], params[r, 1])
        for c in range(data.shape[1]):
            out[r, c] = eval_point(data, c, k, w, a[r, 0], a[r, 1])


class Marginal2D:
    """The warp of a table ``data`` (P, T, H, W) over the parameter nodes ``phi_values``
    (P,), ``theta_values`` (T,); see the module docstring.

    ``normalize=False`` keeps the values as given and builds no CDFs: an interpolant for
    :meth:`eval` only (as Mitsuba's ``normalize=false, enable_sampling=false``, used for the
    ``ndf``, ``sigma`` and ``spectra`` fields); ``data`` may then carry a channel axis,
    (P, T, C, H, W). The tables are read-only float64 arrays: ``data`` (P T, [C,] H, W),
    ``marg`` (P T, H - 1), ``cond`` (P T, H, W - 1).
    """

    def __init__(self, data, phi_values=(0.0,), theta_values=(0.0,), normalize: bool = True, name: str = "data"):
        data = np.asarray(data, dtype=np.float64)
        pv = np.ascontiguousarray(phi_values, dtype=np.float64).reshape(-1)
        tv = np.ascontiguousarray(theta_values, dtype=np.float64).reshape(-1)
        if data.ndim == 2:
            data = data[None, None]
        if data.ndim not in ((4,) if normalize else (4, 5)) or data.shape[:2] != (pv.size, tv.size):
            raise ValueError(f"{name}: shape {data.shape} does not fit {pv.size} x {tv.size} parameter nodes")
        h, w = data.shape[-2:]
        if h < 2 or w < 2:
            raise ValueError(f"{name}: each table is {h} x {w}, at least 2 x 2 is needed")
        for axis, v in (("phi", pv), ("theta", tv)):
            if v.size > 1 and not np.all(np.diff(v) > 0):
                raise ValueError(f"{name}: the {axis} nodes must be strictly increasing")
        s = pv.size * tv.size
        self.phi_values, self.theta_values, self.shape = pv, tv, (h, w)
        if normalize:
            d = data.reshape(s, h, w)
            cond = np.cumsum(0.5 / (w - 1) * (d[:, :, 1:] + d[:, :, :-1]), axis=2)
            rows = cond[:, :, -1]
            marg = np.cumsum(0.5 / (h - 1) * (rows[:, 1:] + rows[:, :-1]), axis=1)
            total = marg[:, -1]
            if not np.all(total > 0):
                bad = int(np.flatnonzero(~(total > 0))[0])
                raise ValueError(f"{name}: the table at parameter node {divmod(bad, tv.size)} integrates to 0")
            norm = (1.0 / total)[:, None]
            self.data = np.ascontiguousarray(d * norm[:, :, None])
            self.cond = np.ascontiguousarray(cond * norm[:, :, None])
            self.marg = np.ascontiguousarray(marg * norm)
        else:
            self.data = np.ascontiguousarray(data.reshape((s,) + (data.shape[2:] if data.ndim == 5 else (1, h, w))))
            self.cond = self.marg = None
        for a in (self.data, self.cond, self.marg, pv, tv):
            if a is not None:
                a.setflags(write=False)

    def _args(self, a, params):
        a = np.ascontiguousarray(a, dtype=np.float64).reshape(-1, 2)
        if params is None:
            params = np.zeros((a.shape[0], 2))
        params = np.ascontiguousarray(np.broadcast_to(np.asarray(params, dtype=np.float64), a.shape))
        return a, params

    def _warp(self, a, params, forward):
        if self.cond is None:
            raise ValueError("Marginal2D: built with normalize=False, it has no CDFs to sample")
        a, params = self._args(a, params)
        out = np.empty((a.shape[0], 3))
        _map(self.data, self.marg, self.cond, self.phi_values, self.theta_values, a, params, forward, out)
        return out[:, :2], out[:, 2]

    def sample(self, u, params=None):
        """(points (N, 2), densities (N,)) of the uniforms ``u`` (N, 2) at ``params`` (N, 2)
        = (phi, theta)."""
        return self._warp(u, params, True)

    def invert(self, x, params=None):
        """(uniforms (N, 2), densities (N,)) that :meth:`sample` maps to the points ``x``."""
        return self._warp(x, params, False)

    def eval(self, x, params=None):
        """The (normalised, with CDFs) interpolant at the points ``x`` (N, 2): (N, C)."""
        a, params = self._args(x, params)
        data = self.data if self.data.ndim == 4 else self.data[:, None]
        out = np.empty((a.shape[0], data.shape[1]))
        _eval(data, self.phi_values, self.theta_values, a, params, out)
        return out
