"""brdf_client.wire: the client's side of the binary format, against rows built one by
one from the format's definition (brdf.service.codec documents the same layout)."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from urllib3 import HTTPHeaderDict

from brdf_client import ProtocolError, wire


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
@pytest.mark.parametrize("n", [0, 1, 7, 5000])
def test_pack_is_the_rows_of_the_format(make, n, rng):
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


def test_values_beyond_float32_pack_as_the_cast_rounds_them(rng):
    """float64 beyond float32's range packs as inf, tiny values as subnormals or zero:
    the round-to-nearest cast of the format, value by value."""
    a = rng.normal(size=(300, 3)) * 10.0 ** rng.integers(-50, 50, (300, 1))
    a[::9] = 1e39
    b = rng.normal(size=(300, 3)).astype(np.float32)
    with np.errstate(over="ignore"):
        got = wire.pack(a, b)
        assert got.tobytes() == reference_rows(a, b.astype(np.float64))


def test_pack_refuses_shapes_that_are_not_rows_of_three():
    with pytest.raises(ValueError, match=r"wi must have shape \(N, 3\)"):
        wire.pack(np.zeros((4, 2)), np.zeros((4, 3)))
    with pytest.raises(ValueError, match="same number of rows"):
        wire.pack(np.zeros((2, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="u must have"):
        wire.pack(np.zeros((2, 3)), np.zeros((2, 3, 1)), ("wo", "u"))


def test_packing_into_reused_memory_gives_the_same_rows(rng):
    a, b = rng.normal(size=(900, 3)), rng.integers(-3, 3, (900, 3))
    memory = np.full((500, 6), np.nan, "<f4")
    for start, stop in [(0, 500), (500, 900), (100, 150)]:  # shorter spans use the first rows
        got = wire.pack_span(a, b, start, stop, memory)
        assert np.shares_memory(got, memory)
        np.testing.assert_array_equal(got, wire.pack(a[start:stop], b[start:stop]))
    one = np.array([[0.1, 0.2, 0.3]])
    np.testing.assert_array_equal(wire.pack_span(one, b, 10, 20, memory), wire.pack(one, b[10:20]))


def headers(fields) -> HTTPHeaderDict:
    """Answer headers as urllib3 gives them (a repeated field kept as two)."""
    h = HTTPHeaderDict()
    for name, value in fields:
        h.add(name, value)
    return h


def heads(count, channels, *more) -> HTTPHeaderDict:
    return headers([("x-count", str(count)), ("x-channels", str(channels)), *more])


def test_an_answer_is_read_into_its_rows_after_its_headers_are_checked():
    answer = wire.Answer("sample", 5)  # sample rows: wi.xyz, pdf, C weights
    view = answer.slot((0, 3), heads(3, 2), 3 * 6 * 4)
    view[:] = np.arange(18, dtype="<f4").tobytes()
    answer.slot((3, 5), heads(2, 2), None)[:] = np.full(12, -1, "<f4").tobytes()  # chunked: no length
    np.testing.assert_array_equal(answer.rows, np.concatenate([np.arange(18).reshape(3, 6), -np.ones((2, 6))]))
    with pytest.raises(ProtocolError, match="3 rows were sent"):
        answer.slot((0, 3), heads(4, 2), 4 * 6 * 4)
    with pytest.raises(ProtocolError, match="answer of 68 bytes for 3 rows of 6"):
        answer.slot((0, 3), heads(3, 2), 17 * 4)
    with pytest.raises(ProtocolError, match="disagree on their columns"):
        answer.slot((0, 3), heads(3, 3), 3 * 7 * 4)


@pytest.mark.parametrize("fields", [
    [("x-channels", "2")],                                    # no count
    [("x-count", "3"), ("x-count", "3"), ("x-channels", "2")],  # a repeated count
    [("x-count", "3"), ("x-channels", "2"), ("x-channels", "2")],
    [("x-count", "3,3"), ("x-channels", "2")],
    [("x-count", "-3"), ("x-channels", "2")],
    [("x-count", "3"), ("x-channels", "0x2")],
    [("x-count", "\u0663"), ("x-channels", "2")],  # an Arabic-Indic three
])
def test_missing_repeated_or_malformed_shape_headers_are_protocol_errors(fields):
    with pytest.raises(ProtocolError, match="expected one decimal number"):
        wire.Answer("eval", 3).slot((0, 3), headers(fields), None)


@pytest.mark.parametrize("op,columns", [("eval", 3), ("pdf", 1), ("eval_pdf", 4), ("sample", 7)])
def test_each_operation_has_its_columns_and_result(op, columns):
    """Answers for C = 3 channels: eval C, pdf 1, eval_pdf C + 1 (f then pdf), sample 4 + C."""
    answer = wire.Answer(op, 2)
    rows = np.arange(2 * columns, dtype="<f4").reshape(2, columns)
    answer.slot((0, 2), heads(2, 3), rows.nbytes)[:] = rows.tobytes()
    got = wire.finish(op, answer.rows)
    if op == "eval_pdf":
        f, pdf = got
        np.testing.assert_array_equal(f, rows[:, :3])
        np.testing.assert_array_equal(pdf, rows[:, 3])
    elif op == "sample":
        np.testing.assert_array_equal(np.column_stack([got.wi, got.pdf, got.weight]), rows)
    else:
        np.testing.assert_array_equal(got.reshape(2, -1), rows)
