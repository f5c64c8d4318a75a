"""The binary transport (service.codec) against the format read with plain numpy."""

from __future__ import annotations

import numpy as np
import pytest

from brdf.service import codec


@pytest.mark.parametrize("n", [0, 1, 5, 5000])
def test_decode_pairs_is_the_float32_rows_split_and_widened(n, rng):
    raw = (rng.normal(size=(n, 6)) * 10.0 ** rng.integers(-30, 30, (n, 1))).astype("<f4")
    raw[::7, 1] = np.nan
    a, b = codec.decode_pairs(raw.tobytes())
    for got, want in ((a, raw[:, :3]), (b, raw[:, 3:])):
        assert got.dtype == np.float64 and got.flags.c_contiguous and got.shape == (n, 3)
        np.testing.assert_array_equal(got, want.astype(np.float64))


def test_decode_refuses_partial_rows_and_large_batches():
    with pytest.raises(codec.CodecError, match="not a whole number of rows"):
        codec.decode_pairs(b"\x00" * 25)
    with pytest.raises(codec.BatchTooLarge, match="BRDF_MAX_BATCH"):
        codec.decode_pairs(b"\x00" * 24 * 3, max_rows=2)


def test_encode_rows_packs_columns_side_by_side_and_clips_to_float32():
    wi = np.array([[0.1, 0.2, 0.3], [1.0, 2.0, 3.0]])
    pdf = np.array([1e300, -1e300])
    w = np.array([[7.0], [8.0]])
    out = np.frombuffer(codec.encode_rows(wi, pdf, w), "<f4").reshape(2, 5)
    big = np.finfo(np.float32).max
    np.testing.assert_array_equal(out, np.array([[0.1, 0.2, 0.3, big, 7.0], [1.0, 2.0, 3.0, -big, 8.0]], "<f4"))
    assert codec.encode_rows(np.zeros((0, 3))) == b""


@pytest.mark.parametrize("n", [0, 1, 7, 5000])
def test_encode_rows_is_the_float32_cast_of_the_clipped_columns(n, rng):
    """Against numpy's cast of the columns put side by side, clipped in float64 first:
    values around and beyond the float32 range included, strided, float32 and broadcast
    columns too."""
    big = float(np.finfo(np.float32).max)
    wi = rng.normal(size=(n, 6))[:, ::2]
    pdf = rng.normal(size=n) * 10.0 ** rng.integers(-50, 300, n)
    w = rng.normal(size=(n, 2))
    w[::5] = big * (1 + 1e-9)  # rounds to the max, or above it
    pdf[::4] = 1e300  # beyond float32
    w[::7] = -np.inf
    pdf[::3] = 0.0
    extra = rng.normal(size=n).astype(np.float32)
    row = np.broadcast_to(np.array([[1e39, 0.25]]), (n, 2))  # a constant lobe's one row, read in place
    got = np.frombuffer(codec.encode_rows(wi, pdf, w, extra, row), "<f4").reshape(n, 9)
    want = np.concatenate([wi, pdf[:, None], w, extra[:, None], row], axis=1)
    want = np.clip(want, -big, big).astype("<f4")
    np.testing.assert_array_equal(got, want)
    assert np.all(np.isfinite(got))
