"""The binary transport: little-endian float32, row-major, fixed columns per row.

Requests
  eval, pdf, eval_pdf: N x 6 rows ``wi.xyz, wo.xyz``; sample: N x 6 rows ``wo.xyz, u0, u1, u2``.
Responses
  eval: N x C; pdf: N x 1; eval_pdf: N x (C + 1) rows ``f[C], pdf``; sample: N x (3 + 1 + C)
  rows ``wi.xyz, pdf, weight[C]``. Headers ``X-Channels`` (C) and ``X-Count`` (N) describe
  the shape.

Every answer's size is checked before any work (:func:`check_answer`): rows x columns x 4
bytes at most ``BRDF_MAX_ANSWER_MB``, where the columns follow from the material's channels
as above; JSON requests and answers also have a row cap, ``BRDF_MAX_JSON_ROWS``
(:func:`check_json_rows`).

This is where the float64 results of the model layer become the wire's float32: values
outside the float32 range are clipped to the largest float32, then rounded to nearest
(the models never return NaN or Inf, so none is written), exactly
``np.clip(x, -max, max).astype("<f4")``. Both directions run as numpy's casting copies into
arrays allocated once per request (``np.copyto``, ``np.clip(..., out=)``).
"""

from __future__ import annotations

import numpy as np

MEDIA_TYPE = "application/octet-stream"
ROW_COLUMNS = 6
_F32 = np.dtype("<f4")
F32_MAX = float(np.finfo(np.float32).max)


class CodecError(ValueError):
    """A malformed binary body (answered 400)."""


class BatchTooLarge(Exception):
    """More rows than ``BRDF_MAX_BATCH`` (answered 413)."""


class AnswerTooLarge(BatchTooLarge):
    """An answer over ``BRDF_MAX_ANSWER_MB`` or, as JSON, over ``BRDF_MAX_JSON_ROWS`` rows
    (answered 413 before any work)."""


def check_rows(n: int, max_rows: int) -> None:
    """Raise :class:`BatchTooLarge` when ``n`` exceeds the batch limit."""
    if n > max_rows:
        raise BatchTooLarge(f"batch of {n} rows exceeds the limit of {max_rows} rows (BRDF_MAX_BATCH)")


def check_answer(rows: int, columns: int, max_bytes: int) -> None:
    """Raise :class:`AnswerTooLarge` when ``rows x columns`` float32 values (the binary
    answer's size, and the measure of a JSON one) exceed ``max_bytes``."""
    size = rows * columns * _F32.itemsize
    if size > max_bytes:
        raise AnswerTooLarge(f"answer of {rows} rows x {columns} columns ({size} bytes as float32) exceeds the "
                             f"limit of {max_bytes} bytes (BRDF_MAX_ANSWER_MB = {max_bytes / 2**20:g})")


def check_json_rows(rows: int, max_rows: int, what: str = "answer") -> None:
    """Raise :class:`AnswerTooLarge` when a JSON request or answer has more than ``max_rows``."""
    if rows > max_rows:
        raise AnswerTooLarge(f"JSON {what} of {rows} rows exceeds the limit of {max_rows} rows "
                             f"(BRDF_MAX_JSON_ROWS); send {MEDIA_TYPE} rows for larger batches")


def pair_views(body: bytes, max_rows: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A body of 6-column rows as two float32 ``(N, 3)`` views of it (columns 0-2 and
    3-5), with no copy: the BRDF interface takes float32 directions as they are."""
    raw = _rows32(body, ROW_COLUMNS, max_rows)
    return raw[:, :3], raw[:, 3:]


def decode_pairs(body: bytes, max_rows: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A body of 6-column rows as two C-contiguous float64 ``(N, 3)`` arrays (columns 0-2
    and 3-5), e.g. the uniforms of ``sample``, which the samplers take as float64."""
    raw = _rows32(body, ROW_COLUMNS, max_rows)
    a = np.empty((raw.shape[0], 3))
    b = np.empty((raw.shape[0], 3))
    np.copyto(a, raw[:, :3])
    np.copyto(b, raw[:, 3:])
    return a, b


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


def encode_rows(*columns: np.ndarray) -> bytes:
    """Arrays of shape (N,) or (N, k) side by side as float32 rows, each value clipped to
    the float32 range and rounded to nearest; the bytes of the rows. One casting pass per
    array into the answer's columns, then one copy into a ``bytes``: the HTTP server
    (granian) sends a ``bytes`` body as it is, and copies a ``memoryview`` at far greater
    cost than that one copy."""
    parts = [c[:, None] if c.ndim == 1 else c for c in map(np.asarray, columns)]
    out = np.empty((len(parts[0]), sum(p.shape[1] for p in parts)), dtype=_F32)
    if out.size == 0:
        return b""
    start = 0
    for p in parts:
        np.clip(p, -F32_MAX, F32_MAX, out=out[:, start:start + p.shape[1]])
        start += p.shape[1]
    return out.tobytes()


def headers(count: int, channels: int) -> dict[str, str]:
    """The shape headers every binary response carries."""
    return {"X-Count": str(count), "X-Channels": str(channels)}
