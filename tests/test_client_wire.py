"""brdf_client.wire: the client's side of the binary format, against rows built one by
one from the format's definition (service.codec documents the same layout)."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from brdf_client import _compiled, wire


def reference_rows(a, b) -> bytes:
    """Little-endian float32 rows ``a[q].xyz, b[q].xyz``, a one-row side repeated."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    n = len(b) if len(a) == 1 else len(a)
    out = bytearray()
    for q in range(n):
        for side in (a, b):
            row = side[0] if len(side) == 1 else side[q]
            out += struct.pack("<3f", *(float(np.float32(x)) for x in row))
    return bytes(out)


@pytest.mark.parametrize("make", [
    lambda rng, n: (rng.normal(size=(n, 3)), rng.normal(size=(n, 3))),
    lambda rng, n: (rng.normal(size=(n, 3)).astype(np.float32), rng.random((n, 3))),
    lambda rng, n: (rng.integers(-5, 5, (n, 3)), rng.normal(size=(n, 3)).astype(">f8")),  # ints, big-endian
    lambda rng, n: (rng.normal(size=(2 * n, 3))[::2], rng.normal(size=(n, 4))[:, 1:]),  # strided views
    lambda rng, n: ([0.0, 0.0, 1.0], rng.normal(size=(n, 3))),  # a single wi broadcasts
    lambda rng, n: (rng.normal(size=(n, 3)), np.array([[0.3, -0.2, 0.9]])),  # a single wo broadcasts
])
@pytest.mark.parametrize("n", [0, 1, 7, 1000, _compiled.MIN_ROWS + 5])
@pytest.mark.parametrize("compiled", [True, False], ids=["numba", "numpy"])
def test_pack_is_the_rows_of_the_format(make, n, compiled, rng, monkeypatch):
    if compiled:
        pytest.importorskip("numba")
    else:
        monkeypatch.setattr(_compiled, "packer", lambda: None)
    a, b = make(rng, n)
    got = wire.pack(a, b)
    assert got.dtype == np.dtype("<f4") and got.flags.c_contiguous and got.shape == (n, 6)
    assert got.tobytes() == reference_rows(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))


def test_spans_tile_the_batch_and_pack_each_alike(rng):
    a, b = rng.normal(size=(1001, 3)), rng.normal(size=(1001, 3))
    spans = wire.spans(1001, 300)
    assert spans == [(0, 300), (300, 600), (600, 900), (900, 1001)]
    assert wire.spans(0, 300) == [(0, 0)]  # an empty batch is still one (empty) request
    whole = wire.pack(a, b)
    parts = [wire.pack_span(a, b, s, e) for s, e in spans]
    np.testing.assert_array_equal(np.concatenate(parts), whole)
    one = np.array([[0.0, 0.0, 1.0]])
    np.testing.assert_array_equal(wire.pack_span(one, b, 600, 900), wire.pack(one, b[600:900]))


def test_large_float_spans_are_packed_compiled_and_alike(rng, monkeypatch):
    """The compiled loop is taken for large float64 and float32 spans (any offset, strided
    or broadcast sides) and writes the bytes numpy writes."""
    pytest.importorskip("numba")
    n = 3 * _compiled.MIN_ROWS
    a = rng.normal(size=(2 * n, 3))[::2] * 10.0 ** rng.integers(-40, 40, (n, 1))
    b = rng.normal(size=(n, 3)).astype(np.float32)
    a[::9] = 1e39  # beyond float32: inf, as numpy casts it
    out = np.empty((n - 100, 6), "<f4")
    assert _compiled.pack_into(a, b, 100, n, out)
    assert not _compiled.pack_into(a, b, 0, _compiled.MIN_ROWS - 1, out)  # small: numpy
    assert not _compiled.pack_into(np.zeros((n, 3), np.float16), b, 0, n, out)  # other dtypes: numpy
    for one in (False, True):
        x = a[:1] if one else a
        got = wire.pack_span(x, b, 100, n)
        monkeypatch.setattr(_compiled, "packer", lambda: None)
        with np.errstate(over="ignore"):
            want = wire.pack_span(x, b, 100, n)
        monkeypatch.undo()
        assert got.tobytes() == want.tobytes()


def test_pack_refuses_shapes_that_are_not_rows_of_three():
    with pytest.raises(ValueError, match=r"wi must have shape \(N, 3\)"):
        wire.pack(np.zeros((4, 2)), np.zeros((4, 3)))
    with pytest.raises(ValueError, match="same number of rows"):
        wire.pack(np.zeros((2, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="u must have"):
        wire.pack(np.zeros((2, 3)), np.zeros((2, 3, 1)), ("wo", "u"))


def test_packing_into_reused_scratch_arrays_gives_the_same_rows(rng):
    a, b = rng.normal(size=(900, 3)), rng.integers(-3, 3, (900, 3))
    scratch = wire.Scratch()
    for start, stop in [(0, 500), (500, 900), (100, 150)]:  # shrinking spans reuse the arrays
        np.testing.assert_array_equal(wire.pack_span(a, b, start, stop, scratch), wire.pack(a[start:stop], b[start:stop]))
    one = np.array([[0.1, 0.2, 0.3]])
    np.testing.assert_array_equal(wire.pack_span(one, b, 10, 20, scratch), wire.pack(one, b[10:20]))


def test_an_answer_is_read_into_its_rows_after_its_headers_are_checked():
    answer = wire.Answer("sample", 5)  # sample rows: wi.xyz, pdf, C weights
    headers = {"x-count": "3", "x-channels": "2"}
    view = answer.slot((0, 3), headers, 3 * 6 * 4)
    view[:] = np.arange(18, dtype="<f4").tobytes()
    answer.slot((3, 5), {"x-count": "2", "x-channels": "2"}, 2 * 6 * 4)[:] = np.full(12, -1, "<f4").tobytes()
    np.testing.assert_array_equal(answer.rows, np.concatenate([np.arange(18).reshape(3, 6), -np.ones((2, 6))]))
    with pytest.raises(ValueError, match="3 rows were sent"):
        answer.slot((0, 3), {"x-count": "4", "x-channels": "2"}, 4 * 6 * 4)
    with pytest.raises(ValueError, match="answer holds 17 floats"):
        answer.slot((0, 3), headers, 17 * 4)
    with pytest.raises(ValueError, match="disagree on their columns"):
        answer.slot((0, 3), {"x-count": "3", "x-channels": "3"}, 3 * 7 * 4)
