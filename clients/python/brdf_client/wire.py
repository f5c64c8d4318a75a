"""The binary wire format (little-endian float32 rows) and batch splitting, shared by the
sync and async clients. The service documents the same layout in ``service.codec``."""

from __future__ import annotations

import threading
from typing import NamedTuple

import numpy as np

from . import _compiled

MEDIA_TYPE = "application/octet-stream"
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


def pack_span(a: np.ndarray, b: np.ndarray, start: int, stop: int, scratch: "Scratch | None" = None) -> np.ndarray:
    """Rows ``start:stop`` of two checked sides (see :func:`sides`) as (n, 6) float32.

    Each side is cast to contiguous float32 triples first, then the triples are
    interleaved as opaque 12-byte items: numpy copies them in one loop over the rows,
    where assigning ``out[:, :3]`` runs its inner loop once per row of 3 (2x slower).
    With ``scratch``, the rows and the cast triples are written into its arrays (the
    rows returned are valid until its next use), so packing allocates nothing. Where
    numba is installed, large float64 and float32 batches are packed in one compiled
    loop instead (:mod:`brdf_client._compiled`; the same bytes).
    """
    n = stop - start
    out, tmp = scratch.arrays(n) if scratch is not None else (np.empty((n, 6), dtype="<f4"), None)
    if _compiled.pack_into(a, b, start, stop, out):
        return out
    triples = out.view("V12")  # (n, 2): the row's first and second triple
    for k, side in enumerate((a, b)):
        part = side if len(side) == 1 else side[start:stop]
        if tmp is not None and len(part) == n:
            np.copyto(tmp, part, casting="unsafe")  # the cast astype makes, into reused memory
            cast = tmp
        else:
            cast = np.ascontiguousarray(part, dtype="<f4")
        triples[:, k] = cast.view("V12")[:, 0]
    return out


class Scratch:
    """Packing arrays reused across the requests one thread sends: fresh arrays of a
    batch's size cost a page fault per 4 KiB on first touch, which was a third of the
    client's packing time."""

    def __init__(self):
        self._rows = np.empty((0, 6), dtype="<f4")
        self._cast = np.empty((0, 3), dtype="<f4")

    def arrays(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        if len(self._rows) < n:
            self._rows = np.empty((n, 6), dtype="<f4")
            self._cast = np.empty((n, 3), dtype="<f4")
        return self._rows[:n], self._cast[:n]


def spans(n: int, size: int) -> list[tuple[int, int]]:
    """(start, stop) of the requests a batch of ``n`` rows is split into (one when empty)."""
    return [(s, min(s + size, n)) for s in range(0, n, size)] or [(0, 0)]


#: columns of each answer for C channels
COLUMNS = {"eval": lambda c: c, "pdf": lambda c: 1, "sample": lambda c: 4 + c}


def unpack(op: str, content: bytes, headers, expect_rows: int) -> np.ndarray:
    """A binary answer as an (N, columns) float32 array, checked against its headers."""
    columns = _columns(op, headers, expect_rows, len(content))
    return np.frombuffer(content, dtype="<f4").reshape(expect_rows, columns)


def _columns(op: str, headers, expect_rows: int, nbytes: int) -> int:
    """Columns of an answer of ``nbytes`` bytes, checked against its headers and the rows sent."""
    count, channels = int(headers["x-count"]), int(headers["x-channels"])
    columns = COLUMNS[op](channels)
    if count != expect_rows or nbytes != count * columns * 4:
        raise ValueError(f"answer holds {nbytes // 4} floats for {count} rows of {columns}; "
                         f"{expect_rows} rows were sent")
    return columns


class Answer:
    """The (n, columns) float32 answer of a split batch, which each request's body is read
    into directly (no per-request bytes, no joining); allocated when the first request's
    headers give the columns."""

    def __init__(self, op: str, n: int):
        self.op, self.n = op, n
        self.rows: np.ndarray | None = None
        self._lock = threading.Lock()

    def slot(self, span: tuple[int, int], headers, nbytes: int) -> memoryview:
        """The bytes of rows ``span`` of the answer, after checking the request's headers."""
        start, stop = span
        columns = _columns(self.op, headers, stop - start, nbytes)
        with self._lock:
            if self.rows is None:
                self.rows = np.empty((self.n, columns), dtype="<f4")
        if self.rows.shape[1] != columns:
            raise ValueError(f"answers of one batch disagree on their columns ({self.rows.shape[1]} and {columns})")
        return memoryview(self.rows[start:stop]).cast("B")


def join(parts: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(parts, axis=0) if len(parts) > 1 else parts[0]


def finish(op: str, rows: np.ndarray):
    """The user-facing result of ``op`` from its answer rows."""
    if op == "pdf":
        return rows[:, 0]
    if op == "sample":
        return split_sample(rows)
    return rows


def split_sample(rows: np.ndarray) -> Sample:
    return Sample(rows[:, :3], rows[:, 3], rows[:, 4:])
