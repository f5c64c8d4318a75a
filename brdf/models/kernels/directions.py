"""Compiled input preparation of :class:`brdf.models.base.BRDF`: one pass over the rows.

Behind :func:`brdf.models.frame.prepare_pair` and :func:`brdf.models.frame.prepare_sample_args`.
In numpy (:func:`brdf.models.frame.normalize` and masks) this takes about fifteen array
passes; these kernels do the same per row -- broadcast a one-row
side, reject non-finite and zero-length directions, normalise (scaling by the largest
component first, so that huge or tiny finite components neither overflow nor underflow),
keep vectors that are unit to rounding bit for bit -- with the same arithmetic as
:func:`brdf.models.frame.normalize`, so both give identical results. Small batches run
serially (starting the thread pool costs more than the work).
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
def _pair_row(wi, wo, si, so, ui, uo, ok, q):
    # np.float64(): float32 rows are widened before any arithmetic (exactly), so they give
    # what their float64 copy gives
    r = q * si
    a, x, y, z = _normalize(np.float64(wi[r, 0]), np.float64(wi[r, 1]), np.float64(wi[r, 2]))
    ui[q, 0] = x
    ui[q, 1] = y
    ui[q, 2] = z
    r = q * so
    b, x2, y2, z2 = _normalize(np.float64(wo[r, 0]), np.float64(wo[r, 1]), np.float64(wo[r, 2]))
    uo[q, 0] = x2
    uo[q, 1] = y2
    uo[q, 2] = z2
    ok[q] = a and b and z > 0.0 and z2 > 0.0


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
    r = q * so
    a, x, y, z = _normalize(wo[r, 0], wo[r, 1], wo[r, 2])
    uo[q, 0] = x
    uo[q, 1] = y
    uo[q, 2] = z
    r = q * su
    finite = math.isfinite(u[r, 0]) and math.isfinite(u[r, 1]) and math.isfinite(u[r, 2])
    for k in range(3):
        uu[q, k] = min(max(u[r, k], 0.0), _ONE_MINUS) if finite else 0.0
    ok[q] = a and finite and z > 0.0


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


def _layout(w: np.ndarray) -> np.ndarray:
    # float64 contiguous as always; float32 as given (one more compiled variant, not a copy)
    return w if w.dtype == np.float32 else np.ascontiguousarray(w)


def prepare_sample_args(wo: np.ndarray, u: np.ndarray):
    """Unit ``wo``, uniforms clamped into [0, 1) and the mask of valid rows (finite
    uniforms, valid wo above the horizon); a row with a non-finite uniform gets u = 0."""
    wo = np.ascontiguousarray(wo)
    u = np.ascontiguousarray(u)
    return _sample(wo, u, max(wo.shape[0], u.shape[0]) >= PARALLEL_ROWS)
