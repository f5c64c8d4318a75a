"""Compiled writing of a model's result rows into its answer: behind
:meth:`brdf.models.base.BRDF.eval` and :meth:`brdf.models.base.BRDF.eval_float32`.

One pass puts the float64 ``_eval`` result of the valid pairs into the answer array --
float64, or float32 clipped to the float32 range -- optionally times cos theta_i,
scattering the rows of valid pairs into a zeroed answer when some pairs are invalid. A
broadcast result (a constant lobe such as Lambert's, one row for every pair) is read
where it is: numpy's assignment of a broadcast row runs its inner loop once per row of
three and took 0.64 ms for 65,536 rows, this pass 0.05-0.1 ms. For float32 it also
replaces the float64 result array, the cosine product and the clip-and-cast pass.
Rounding is numpy's (``float64 * cos``, clip, round to nearest), so float32 rows are bit
for bit ``np.clip(f * cos, -max, max).astype(np.float32)`` and float64 rows are ``f``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .directions import PARALLEL_ROWS

F32_MAX = float(np.finfo(np.float32).max)
#: rows below which numpy writes them: dispatching a compiled call costs about 7 us, more
#: than numpy's work on a few rows
NUMPY_ROWS = 256
_NONE = np.zeros(0, dtype=np.int64)
_ONE = np.ones(1)
_jit = dict(cache=True, nogil=True, error_model="numpy")


@njit(inline="always", **_jit)
def _row(r, j, rows, scatter, cos_z, cosine, limit, out):
    q = rows[j] if scatter else np.int64(j)
    s = cos_z[q] if cosine else 1.0  # x * 1.0 is x: no rounding without the cosine
    for c in range(out.shape[1]):
        out[q, c] = min(max(r[j, c] * s, -limit), limit)


@njit(parallel=True, **_jit)
def _rows(r, rows, scatter, cos_z, cosine, limit, out, parallel):
    if parallel:
        for j in prange(r.shape[0]):
            _row(r, j, rows, scatter, cos_z, cosine, limit, out)
    else:  # no thread pool: it costs more than the work for small batches
        for j in range(r.shape[0]):
            _row(r, j, rows, scatter, cos_z, cosine, limit, out)


def write_rows(r, out: np.ndarray, rows: np.ndarray | None = None, cos_z: np.ndarray | None = None) -> np.ndarray:
    """Row ``rows[j]`` of ``out`` (row j without ``rows``) := ``r[j]`` times
    ``cos_z[rows[j]]`` when given; for a float32 ``out``, clipped to the float32 range.
    Rows not named keep what ``out`` holds (zeros from the caller). Returns ``out``.

    ``r``: float64 ``(m, C)``, or anything that broadcasts to it (``(1, C)``, ``(m, 1)``);
    ``out``: float64 or float32 ``(n, C)``; ``rows``: int64 ``(m,)`` row numbers of
    ``out``; ``cos_z``: float64 ``(n,)`` factors, e.g. cos theta_i of the unit ``wi``.
    """
    m = out.shape[0] if rows is None else rows.shape[0]
    if m == 0 or out.shape[1] == 0:
        return out
    r = np.asarray(r, dtype=np.float64)
    if m < NUMPY_ROWS:  # the same product, clip and rounding, broadcasting as it goes
        if cos_z is not None:
            r = r * (cos_z if rows is None else cos_z[rows])[:, None]
        if out.dtype == np.float32:
            r = np.clip(r, -F32_MAX, F32_MAX)
        if rows is None:
            out[...] = r
        else:
            out[rows] = r
        return out
    r = np.broadcast_to(r, (m, out.shape[1]))
    limit = F32_MAX if out.dtype == np.float32 else np.inf
    _rows(r, _NONE if rows is None else rows, rows is not None, _ONE if cos_z is None else cos_z,
          cos_z is not None, limit, out, m >= PARALLEL_ROWS)
    return out
