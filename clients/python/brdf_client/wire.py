"""The binary wire format (little-endian float32 rows) and batch splitting, shared by the
sync and async clients. The service documents the same layout in ``brdf.service.codec``.

Requests are N x 6 rows (``wi.xyz, wo.xyz``; ``wo.xyz, u0, u1, u2`` for sample). Answers
are N x columns rows, with headers ``X-Count`` (N) and ``X-Channels`` (C): eval C, pdf 1,
eval_pdf C + 1 (f, then the pdf), sample 3 + 1 + C (``wi.xyz, pdf, weight``).
"""

from __future__ import annotations

import re
import threading
from typing import NamedTuple

import numpy as np

from .errors import ProtocolError

MEDIA_TYPE = "application/octet-stream"
#: bytes of one request row (six float32)
ROW_BYTES = 6 * 4
#: rows per request when a batch is split (the server's limit is far larger)
DEFAULT_CHUNK = 1 << 18


class Sample(NamedTuple):
    """``wi`` (N, 3), ``pdf`` (N,), ``weight`` (N, C) = f cos(theta_i) / pdf."""

    wi: np.ndarray
    pdf: np.ndarray
    weight: np.ndarray


def _rows3(a, name: str) -> np.ndarray:
    a = np.asarray(a)  # cast once, while packing
    if a.dtype.kind not in "fiu":
        a = a.astype(np.float64)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3) or (3,), got {a.shape}")
    return a


def sides(a, b, names=("wi", "wo")) -> tuple[np.ndarray, np.ndarray, int]:
    """Both sides as (N, 3) or (1, 3) arrays (a single row broadcasts), and N."""
    a, b = _rows3(a, names[0]), _rows3(b, names[1])
    n = len(b) if len(a) == 1 else len(a)  # a one-row side broadcasts, to zero rows too
    if len(b) not in (1, n):
        raise ValueError(f"{names[0]} and {names[1]} must have the same number of rows, got {len(a)} and {len(b)}")
    return a, b, n


def pack(a, b, names=("wi", "wo")) -> np.ndarray:
    """Two (N, 3) arrays (a single row broadcasts) as contiguous (N, 6) float32 rows."""
    a, b, n = sides(a, b, names)
    return pack_span(a, b, 0, n)


def pack_span(a: np.ndarray, b: np.ndarray, start: int, stop: int, out: np.ndarray | None = None) -> np.ndarray:
    """Rows ``start:stop`` of two checked sides (see :func:`sides`) as (n, 6) float32,
    written into ``out`` (at least n rows; the first n are returned) when given, so that
    a thread sending many requests packs them into the same memory."""
    n = stop - start
    rows = np.empty((n, 6), dtype="<f4") if out is None else out[:n]
    for columns, side in ((slice(0, 3), a), (slice(3, 6), b)):
        np.copyto(rows[:, columns], side if len(side) == 1 else side[start:stop], casting="same_kind")
    return rows


def as_bytes(a: np.ndarray) -> memoryview:
    """The bytes of a C-contiguous array, without a copy (zero rows included)."""
    return memoryview(a.reshape(-1).view(np.uint8))


def spans(n: int, size: int) -> list[tuple[int, int]]:
    """(start, stop) of the requests a batch of ``n`` rows is split into (one when empty)."""
    return [(s, min(s + size, n)) for s in range(0, n, size)] or [(0, 0)]


#: columns of each answer for C channels
COLUMNS = {"eval": lambda c: c, "pdf": lambda c: 1, "eval_pdf": lambda c: c + 1, "sample": lambda c: 4 + c}
_NUMBER = re.compile(r"[0-9]{1,12}")


def _number(headers, name: str) -> int:
    """The one decimal value of header ``name``; a missing, repeated or malformed one is a
    protocol error."""
    values = headers.getlist(name)
    if len(values) != 1 or not _NUMBER.fullmatch(values[0].strip()):
        raise ProtocolError(f"answer header {name}: expected one decimal number, got {values!r:.80}")
    return int(values[0])


def answer_bytes(op: str, headers, rows: int, declared: int | None) -> tuple[int, int]:
    """(columns, bytes) of the answer to ``rows`` rows of ``op``, from its ``X-Count`` and
    ``X-Channels`` headers; an answer for other rows, or whose declared length (None when
    chunked) is not its rows x columns x 4 bytes, is a protocol error."""
    count, channels = _number(headers, "x-count"), _number(headers, "x-channels")
    columns = COLUMNS[op](channels)
    expect = count * columns * 4
    if count != rows or (declared is not None and declared != expect):
        raise ProtocolError(f"answer of {declared} bytes for {count} rows of {columns} float32; "
                            f"{rows} rows were sent")
    return columns, expect


class Answer:
    """The (n, columns) float32 answer of a split batch, which each request's body is read
    into directly (no per-request bytes, no joining); allocated when the first request's
    headers give the columns."""

    def __init__(self, op: str, n: int):
        self.op, self.n = op, n
        self.rows: np.ndarray | None = None
        self._lock = threading.Lock()

    def slot(self, span: tuple[int, int], headers, declared: int | None) -> memoryview:
        """The bytes of rows ``span`` of the answer, after checking the request's headers."""
        start, stop = span
        columns, _ = answer_bytes(self.op, headers, stop - start, declared)
        with self._lock:
            if self.rows is None:
                self.rows = np.empty((self.n, columns), dtype="<f4")
        if self.rows.shape[1] != columns:
            raise ProtocolError(f"answers of one batch disagree on their columns ({self.rows.shape[1]} and {columns})")
        return as_bytes(self.rows[start:stop])


def finish(op: str, rows: np.ndarray):
    """The user-facing result of ``op`` from its answer rows."""
    if op == "pdf":
        return rows[:, 0]
    if op == "eval_pdf":
        return rows[:, :-1], rows[:, -1]
    if op == "sample":
        return Sample(rows[:, :3], rows[:, 3], rows[:, 4:])
    return rows
