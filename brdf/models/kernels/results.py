"""Compiled writing of a model's result rows into its answer: behind
:meth:`brdf.models.base.BRDF.eval` for representations that implement ``_eval``.

One pass puts the float64 ``_eval`` result of the valid pairs into the (N, C) answer,
scattering the rows of valid pairs into a zeroed answer when some pairs are invalid. A
broadcast result (a constant lobe, one row for every pair) is read where it is (numpy's
assignment of a broadcast row runs its inner loop once per row of three). Values are
copied unchanged.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .directions import PARALLEL_ROWS

#: rows below which numpy writes them: dispatching a compiled call costs about 7 us, more
#: than numpy's work on a few rows
NUMPY_ROWS = 256
_NONE = np.zeros(0, dtype=np.int64)
_jit = dict(cache=True, nogil=True, error_model="numpy")


@njit(inline="always", **_jit)
def _row(r, j, rows, scatter, out):
    q = rows[j] if scatter else np.int64(j)
    for c in range(out.shape[1]):
        out[q, c] = r[j, c]


@njit(parallel=True, **_jit)
def _rows(r, rows, scatter, out, parallel):
    if parallel:
        for j in prange(r.shape[0]):
            _row(r, j, rows, scatter, out)
    else:  # no thread pool: it costs more than the work for small batches
        for j in range(r.shape[0]):
            _row(r, j, rows, scatter, out)


def write_rows(r, out: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
    """Row ``rows[j]`` of ``out`` (row j without ``rows``) := ``r[j]``. Rows not named keep
    what ``out`` holds (zeros from the caller). Returns ``out``.

    ``r``: float64 ``(m, C)``, or anything that broadcasts to it (``(1, C)``, ``(m, 1)``);
    ``out``: float64 ``(n, C)``; ``rows``: int64 ``(m,)`` row numbers of ``out``.
    """
    m = out.shape[0] if rows is None else rows.shape[0]
    if m == 0 or out.shape[1] == 0:
        return out
    r = np.asarray(r, dtype=np.float64)
    if m < NUMPY_ROWS:
        if rows is None:
            out[...] = r
        else:
            out[rows] = r
        return out
    r = np.broadcast_to(r, (m, out.shape[1]))
    _rows(r, _NONE if rows is None else rows, rows is not None, out, m >= PARALLEL_ROWS)
    return out
