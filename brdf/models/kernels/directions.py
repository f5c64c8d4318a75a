"""Compiled direction handling of :class:`brdf.models.base.BRDF`: the one normalisation.

:func:`_normalize` (scalar, inlined into every model kernel) is the project's
normalisation of a direction: reject non-finite and zero-length vectors, keep vectors
that are unit to rounding bit for bit (so normalising twice never moves a direction),
else scale by the largest component first (so that huge or tiny finite components
neither overflow nor underflow) and divide by the length. :func:`unit_pair` and
:func:`unit_sample_row` read one row of a model's arguments with it (a one-row side
broadcasting, float32 widened exactly), :func:`half_vector` is the normalised wi + wo.
The array kernels behind :func:`brdf.models.frame.normalize`,
:func:`brdf.models.frame.prepare_pair` and :func:`brdf.models.frame.prepare_sample_args`
apply them to whole batches (small batches serially: starting the thread pool costs more
than the work).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

#: as models.frame.UNIT_TOLERANCE
_UNIT_TOLERANCE = 4 * np.finfo(np.float64).eps
_ONE_MINUS = float(np.nextafter(1.0, 0.0))
#: rows from which the parallel kernels are used
PARALLEL_ROWS = 2048

_jit = dict(cache=True, nogil=True, error_model="numpy")


@njit(inline="always", **_jit)
def _normalize(x, y, z):
    """(valid, unit x, y, z) as models.frame.normalize: +z for invalid input."""
    if abs(x * x + y * y + z * z - 1.0) <= _UNIT_TOLERANCE:
        return True, x, y, z
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        return False, 0.0, 0.0, 1.0
    s = max(abs(x), abs(y), abs(z))
    if not s > 0.0:
        return False, 0.0, 0.0, 1.0
    x = x / s
    y = y / s
    z = z / s
    length = math.sqrt(x * x + y * y + z * z)
    return True, x / length, y / length, z / length


@njit(inline="always", **_jit)
def _unit_row(w, r):
    # np.float64(): float32 rows are widened before any arithmetic (exactly), so they give
    # what their float64 copy gives
    return _normalize(np.float64(w[r, 0]), np.float64(w[r, 1]), np.float64(w[r, 2]))


@njit(inline="always", **_jit)
def unit_pair(wi, wo, si, so, q):
    """(ok, unit wi, unit wo) of row q of (wi, wo): ok when both are valid and above the
    horizon; ``si``/``so`` are 0 for a one-row side (it broadcasts), else 1."""
    a, ix, iy, iz = _unit_row(wi, q * si)
    b, ox, oy, oz = _unit_row(wo, q * so)
    return a and b and iz > 0.0 and oz > 0.0, ix, iy, iz, ox, oy, oz


@njit(inline="always", **_jit)
def unit_sample_row(wo, u, so, su, q):
    """(ok, unit wo, u0, u1, u2) of row q of ``sample``'s arguments: the uniforms clamped
    into [0, 1) (0 where any is not finite, and the row not ok), ok when wo is valid and
    above the horizon and the uniforms finite."""
    a, ox, oy, oz = _unit_row(wo, q * so)
    r = q * su
    u0 = u[r, 0]
    u1 = u[r, 1]
    u2 = u[r, 2]
    finite = math.isfinite(u0) and math.isfinite(u1) and math.isfinite(u2)
    if finite:
        u0 = min(max(u0, 0.0), _ONE_MINUS)
        u1 = min(max(u1, 0.0), _ONE_MINUS)
        u2 = min(max(u2, 0.0), _ONE_MINUS)
    else:
        u0 = u1 = u2 = 0.0
    return a and finite and oz > 0.0, ox, oy, oz, u0, u1, u2


@njit(inline="always", **_jit)
def half_vector(ix, iy, iz, ox, oy, oz):
    """The unit half vector (wi + wo) / |wi + wo| of unit wi, wo; +z where wi = -wo."""
    hx = ix + ox
    hy = iy + oy
    hz = iz + oz
    n2 = hx * hx + hy * hy + hz * hz
    if not n2 > 1e-300:
        return 0.0, 0.0, 1.0
    length = math.sqrt(n2)
    return hx / length, hy / length, hz / length


@njit(inline="always", **_jit)
def _pair_row(wi, wo, si, so, ui, uo, ok, q):
    ok[q], ui[q, 0], ui[q, 1], ui[q, 2], uo[q, 0], uo[q, 1], uo[q, 2] = unit_pair(wi, wo, si, so, q)


@njit(parallel=True, **_jit)
def _pair(wi, wo, parallel):
    n = wo.shape[0] if wi.shape[0] == 1 else wi.shape[0]  # a one-row side broadcasts
    si = 0 if wi.shape[0] == 1 else 1
    so = 0 if wo.shape[0] == 1 else 1
    ui = np.empty((n, 3))
    uo = np.empty((n, 3))
    ok = np.empty(n, dtype=np.bool_)
    if parallel:
        for q in prange(n):
            _pair_row(wi, wo, si, so, ui, uo, ok, q)
    else:  # no thread pool: it costs more than the work for small batches
        for q in range(n):
            _pair_row(wi, wo, si, so, ui, uo, ok, q)
    return ui, uo, ok


@njit(inline="always", **_jit)
def _sample_row(wo, u, so, su, uo, uu, ok, q):
    ok[q], uo[q, 0], uo[q, 1], uo[q, 2], uu[q, 0], uu[q, 1], uu[q, 2] = unit_sample_row(wo, u, so, su, q)


@njit(parallel=True, **_jit)
def _sample(wo, u, parallel):
    n = u.shape[0] if wo.shape[0] == 1 else wo.shape[0]  # a one-row side broadcasts
    so = 0 if wo.shape[0] == 1 else 1
    su = 0 if u.shape[0] == 1 else 1
    uo = np.empty((n, 3))
    uu = np.empty((n, 3))
    ok = np.empty(n, dtype=np.bool_)
    if parallel:
        for q in prange(n):
            _sample_row(wo, u, so, su, uo, uu, ok, q)
    else:
        for q in range(n):
            _sample_row(wo, u, so, su, uo, uu, ok, q)
    return uo, uu, ok


def prepare_pair(wi: np.ndarray, wo: np.ndarray):
    """Unit float64 (wi, wo) (N, 3) and the mask of valid, above-horizon pairs; ``wi`` and
    ``wo`` are float64 or float32 (N, 3) / (1, 3) arrays of matching row counts (checked
    by the caller). float32 is read in place, strided or not (e.g. the two halves of
    binary request rows: no conversion pass)."""
    wi = _layout(wi)
    wo = _layout(wo)
    return _pair(wi, wo, max(wi.shape[0], wo.shape[0]) >= PARALLEL_ROWS)


@njit(parallel=True, **_jit)
def _widen(w, parallel):
    n = w.shape[0]
    out = np.empty((n, 3))
    if parallel:
        for q in prange(n):
            for k in range(3):
                out[q, k] = w[q, k]
    else:
        for q in range(n):
            for k in range(3):
                out[q, k] = w[q, k]
    return out


def widen(w: np.ndarray) -> np.ndarray:
    """float32 (N, 3) rows, strided or not, as C-contiguous float64 (numpy's cast of a
    strided (N, 3) view runs one short inner loop per row: 5x slower)."""
    return _widen(w, w.shape[0] >= PARALLEL_ROWS)


@njit(parallel=True, **_jit)
def _normalize_rows(w, parallel):
    n = w.shape[0]
    out = np.empty((n, 3))
    ok = np.empty(n, dtype=np.bool_)
    if parallel:
        for q in prange(n):
            ok[q], out[q, 0], out[q, 1], out[q, 2] = _unit_row(w, q)
    else:
        for q in range(n):
            ok[q], out[q, 0], out[q, 1], out[q, 2] = _unit_row(w, q)
    return out, ok


def normalize_rows(w: np.ndarray):
    """:func:`_normalize` of each row of float64 or float32 (N, 3): (unit (N, 3), valid (N,))."""
    w = _layout(w)
    return _normalize_rows(w, w.shape[0] >= PARALLEL_ROWS)


def _layout(w: np.ndarray) -> np.ndarray:
    # float64 contiguous as always; float32 as given (one more compiled variant, not a copy)
    return w if w.dtype == np.float32 else np.ascontiguousarray(w)


def prepare_sample_args(wo: np.ndarray, u: np.ndarray):
    """Unit ``wo``, uniforms clamped into [0, 1) and the mask of valid rows (finite
    uniforms, valid wo above the horizon); a row with a non-finite uniform gets u = 0."""
    wo = np.ascontiguousarray(wo)
    u = np.ascontiguousarray(u)
    return _sample(wo, u, max(wo.shape[0], u.shape[0]) >= PARALLEL_ROWS)
