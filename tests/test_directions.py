"""The compiled direction handling (models.kernels.directions: the one normalisation of the
runtime) against its numpy reference (tests/reference_frame.py): identical bits,
adversarial rows included."""

from __future__ import annotations

import numpy as np
import pytest

import reference_frame as rf
from brdf.models import frame
from brdf.models.kernels import directions


def adversarial(rng, n):
    w = rng.normal(size=(n, 3)) * np.exp(rng.uniform(-320, 320, (n, 1)))
    w[::7] /= np.linalg.norm(w[::7], axis=1, keepdims=True)  # unit already: passed through
    w[::11, 1] = np.nan
    w[::13] = 0.0
    w[::17, 2] = np.inf
    w[::19, 0] = -np.inf
    w[::23] = (1e308, -1e308, 1e308)
    w[::29] = (5e-324, 0.0, 5e-324)
    w[::31, 2] = -np.abs(w[::31, 2])
    return w


def numpy_pair(wi, wo):
    return rf.prepare_pair(wi, wo)


@pytest.mark.parametrize("n", [1, 5, directions.PARALLEL_ROWS + 7])
def test_normalize_is_bitwise_the_numpy_form(n, rng):
    w = adversarial(rng, n)
    for got, want in zip(frame.normalize(w), rf.normalize(w)):
        assert got.shape == want.shape and np.array_equal(got, want)
    with np.errstate(over="ignore"):
        w32 = w.astype(np.float32)
    for got, want in zip(frame.normalize(w32), rf.normalize(w32.astype(np.float64))):
        assert np.array_equal(got, want)


def test_half_vector_is_the_numpy_form(rng):
    """kernels.directions.half_vector against the reference's (wi + wo) / |wi + wo|, +z
    where wi = -wo; to rounding (numpy sums h.h in another order)."""
    wi, _ = rf.normalize(rng.normal(size=(300, 3)))
    wo, _ = rf.normalize(rng.normal(size=(300, 3)))
    wo[::10] = -wi[::10]
    want, _ = rf.half_vector(wi, wo)
    got = np.array([directions.half_vector(*a, *b) for a, b in zip(wi, wo)])
    # h.h summed in another order: a few ulp of components <= 1
    np.testing.assert_allclose(got, want, rtol=0, atol=8 * np.finfo(float).eps)


@pytest.mark.parametrize("n", [1, 5, 300, directions.PARALLEL_ROWS + 7])
def test_prepare_pair_is_bitwise_the_numpy_form(n, rng):
    wi, wo = adversarial(rng, n), adversarial(rng, n)[::-1].copy()
    for a, b in ((wi, wo), (wi[:1], wo), (wi, wo[:1])):
        got = directions.prepare_pair(a, b)
        want = numpy_pair(a, b)
        for g, w in zip(got, want):
            assert g.shape == w.shape and np.array_equal(g, w)
    unit = np.array([[0.6, 0.0, 0.8]])
    assert directions.prepare_pair(unit, unit)[0].tobytes() == unit.tobytes()


@pytest.mark.parametrize("n", [1, 5, directions.PARALLEL_ROWS + 7])
def test_float32_rows_are_read_as_their_float64_copy(n, rng):
    """prepare_pair reads float32 (strided) directions in place, with the bits of their
    float64 copy; as_directions widens them to contiguous float64 exactly."""
    rows = np.concatenate([adversarial(rng, n), adversarial(rng, n)], axis=1)
    with np.errstate(over="ignore"):
        rows = rows.astype("<f4")  # beyond float32: +-inf, as a client would send
    a, b = rows[:, :3], rows[:, 3:]
    for x, y in ((a, b), (a[:1], b), (a, b[:1])):
        got = frame.prepare_pair(x, y)
        want = frame.prepare_pair(x.astype(np.float64), y.astype(np.float64))
        for g, w in zip(got, want):
            assert g.dtype == w.dtype and np.array_equal(g, w)
    wide = frame.as_directions(a)
    assert wide.dtype == np.float64 and wide.flags.c_contiguous
    assert np.array_equal(wide, a.astype(np.float64), equal_nan=True)


@pytest.mark.parametrize("n", [3, directions.PARALLEL_ROWS + 1])
def test_prepare_sample_args_matches_the_definition(n, rng):
    wo = adversarial(rng, n)
    u = rng.random((n, 3)) * 1.2 - 0.1
    u[::5, 1] = np.nan
    u[::9, 0] = np.inf
    got_wo, got_u, ok = directions.prepare_sample_args(wo, u)
    unit, okw = rf.normalize(wo)
    finite = np.all(np.isfinite(u), axis=1)
    assert np.array_equal(got_wo, unit)
    assert np.array_equal(ok, okw & finite & (unit[:, 2] > 0))
    want_u = np.clip(np.where(finite[:, None], u, 0.0), 0.0, np.nextafter(1.0, 0.0))
    assert np.array_equal(got_u, want_u)
    assert got_u.max() < 1.0


def test_table_kernels_unit_agrees_with_normalize(rng):
    """The per-query normalisation inside the table's kernels (tabulate.kernels._unit)
    gives the reference normalisation's direction to rounding and the same validity, on the same
    adversarial rows (subnormal components once came back NaN and counted as valid)."""
    from brdf.tabulate.tables.lookup import _unit

    w = np.concatenate([adversarial(rng, 400), [[5e-324, 5e-324, 5e-324], [0.0, 1.0, 5e-324],
                                                [1e-300, 0.0, 1e-300], [1e300, 1e300, 1e300]]])
    unit, ok = rf.normalize(w)
    up = ok & (unit[:, 2] > 0)
    for row, want, valid in zip(w, unit, up):
        x, y, z, good = _unit(*row)
        assert good == valid, row
        if valid:
            assert np.allclose((x, y, z), want, rtol=4e-16, atol=0), row


def test_table_kernels_branch_free_unit_is_unit(rng):
    """tabulate.kernels._unit_lane (the select form the vectorised pass uses) gives
    _unit's direction and validity bit for bit, on the same adversarial rows."""
    from brdf.tabulate.tables.lookup import _unit, _unit_lane

    w = np.concatenate([adversarial(rng, 400), [[5e-324, 5e-324, 5e-324], [0.0, 1.0, 5e-324],
                                                [1e-300, 0.0, 1e-300], [1e300, 1e300, 1e300],
                                                [0.0, 0.0, -0.0], [np.nan, 0.0, 1.0]]])
    for row in w:
        x, y, z, good = _unit(*row)
        x2, y2, z2, good2 = _unit_lane(*row)
        assert good == good2, row
        if good:
            assert (x, y, z) == (x2, y2, z2), row
