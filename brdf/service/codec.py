"""The binary transport: little-endian float32, row-major, fixed columns per row.

Requests
  eval, pdf: N x 6 rows ``wi.xyz, wo.xyz``; sample: N x 6 rows ``wo.xyz, u0, u1, u2``.
Responses
  eval: N x C; pdf: N x 1; sample: N x (3 + 1 + C) rows ``wi.xyz, pdf, weight[C]``.
  Headers ``X-Channels`` (C) and ``X-Count`` (N) describe the shape.

Values outside the float32 range are clipped to the largest float32 (the models never
return NaN or Inf, so none is written).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

MEDIA_TYPE = "application/octet-stream"
ROW_COLUMNS = 6
#: rows from which decoding and encoding run compiled and in parallel (numpy's strided casts are slow)
PARALLEL_ROWS = 4096
_F32 = np.dtype("<f4")
_F32_MAX = float(np.finfo(np.float32).max)


class CodecError(ValueError):
    """A malformed binary body (answered 400)."""


class BatchTooLarge(Exception):
    """More rows than ``BRDF_MAX_BATCH`` (answered 413)."""


def check_rows(n: int, max_rows: int) -> None:
    """Raise :class:`BatchTooLarge` when ``n`` exceeds the batch limit."""
    if n > max_rows:
        raise BatchTooLarge(f"batch of {n} rows exceeds the limit of {max_rows} rows (BRDF_MAX_BATCH)")


def decode_pairs(body: bytes, max_rows: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A body of 6-column rows as two C-contiguous float64 ``(N, 3)`` arrays (columns 0-2
    and 3-5), converted in one pass each: what the model kernels take without a copy."""
    raw = _rows32(body, ROW_COLUMNS, max_rows)
    if raw.shape[0] >= PARALLEL_ROWS:
        return _split(raw)
    a = np.empty((raw.shape[0], 3))
    b = np.empty((raw.shape[0], 3))
    a[...] = raw[:, :3]
    b[...] = raw[:, 3:]
    return a, b


@njit(parallel=True, cache=True, nogil=True)
def _split(raw):
    """The two halves of float32 (N, 6) rows as float64 (N, 3) arrays, in one pass."""
    n = raw.shape[0]
    a = np.empty((n, 3))
    b = np.empty((n, 3))
    for q in prange(n):
        for k in range(3):
            a[q, k] = raw[q, k]
            b[q, k] = raw[q, 3 + k]
    return a, b


def pair_views(body: bytes, max_rows: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A body of 6-column rows as two float32 ``(N, 3)`` views of it (columns 0-2 and
    3-5), with no copy: the BRDF interface reads float32 directions as they are (base
    models in their one preparation pass, the others through one compiled widening)."""
    raw = _rows32(body, ROW_COLUMNS, max_rows)
    return raw[:, :3], raw[:, 3:]


def _rows32(body: bytes, columns: int, max_rows: int | None) -> np.ndarray:
    row_bytes = columns * _F32.itemsize
    if len(body) % row_bytes:
        raise CodecError(
            f"binary body of {len(body)} bytes is not a whole number of rows "
            f"({columns} little-endian float32 = {row_bytes} bytes per row)"
        )
    n = len(body) // row_bytes
    if max_rows is not None:
        check_rows(n, max_rows)
    return np.frombuffer(body, dtype=_F32).reshape(n, columns)


def encode_rows(*columns: np.ndarray) -> memoryview:
    """Pack arrays of shape (N,) or (N, k) side by side into float32 rows, a value beyond
    the float32 range becoming its max; the bytes of the rows as a memoryview of them
    (no copy into a ``bytes``). One compiled pass per array -- in parallel from
    ``PARALLEL_ROWS`` rows -- casts and clips together (numpy's cast into a strided slice,
    then its clip and the copy out, were three passes, and cost 10 us for a single row)."""
    n = len(columns[0])
    width = sum(1 if c.ndim == 1 else c.shape[1] for c in columns)
    out = np.empty((n, width), dtype=_F32)
    if n == 0 or width == 0:
        return memoryview(b"")
    put = _put_clipped if n >= PARALLEL_ROWS else _put_clipped_serial
    start = 0
    for c in columns:
        p = np.asarray(c, dtype=np.float64)
        p = p.reshape(n, -1) if p.ndim == 1 else p
        put(p, out, start)
        start += p.shape[1]
    return memoryview(out).cast("B")


def row_bytes(rows: np.ndarray) -> memoryview:
    """The bytes of float32 answer rows already in the wire's range (e.g.
    :meth:`brdf.models.base.BRDF.eval_float32`), without a copy where they are little-endian
    and C-contiguous."""
    rows = np.ascontiguousarray(rows, dtype=_F32)
    return memoryview(rows).cast("B") if rows.size else memoryview(b"")


@njit(parallel=True, cache=True, nogil=True)
def _put_clipped(part, out, start):
    """out[:, start:start + k] = part clipped to the float32 range, then rounded."""
    for q in prange(part.shape[0]):
        for k in range(part.shape[1]):
            out[q, start + k] = min(max(part[q, k], -_F32_MAX), _F32_MAX)


@njit(cache=True, nogil=True)
def _put_clipped_serial(part, out, start):
    """:func:`_put_clipped` without the thread pool (it costs more than small batches)."""
    for q in range(part.shape[0]):
        for k in range(part.shape[1]):
            out[q, start + k] = min(max(part[q, k], -_F32_MAX), _F32_MAX)


def headers(count: int, channels: int) -> dict[str, str]:
    """The shape headers every binary response carries."""
    return {"X-Count": str(count), "X-Channels": str(channels)}
