"""The compiled input preparation (models.kernels.directions) against the numpy form
(models.frame.normalize and masks) it replaces: identical bits, adversarial rows included."""

from __future__ import annotations

import numpy as np
import pytest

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
    wi, wo = np.broadcast_arrays(wi, wo)
    ui, oki = frame.normalize(wi)
    uo, oko = frame.normalize(wo)
    return ui, uo, oki & oko & (ui[:, 2] > 0) & (uo[:, 2] > 0)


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
    unit, okw = frame.normalize(wo)
    finite = np.all(np.isfinite(u), axis=1)
    assert np.array_equal(got_wo, unit)
    assert np.array_equal(ok, okw & finite & (unit[:, 2] > 0))
    want_u = np.clip(np.where(finite[:, None], u, 0.0), 0.0, np.nextafter(1.0, 0.0))
    assert np.array_equal(got_u, want_u)
    assert got_u.max() < 1.0


def test_table_kernels_unit_agrees_with_normalize(rng):
    """The per-query normalisation inside the table's kernels (tabulate.kernels._unit)
    gives frame.normalize's direction to rounding and the same validity, on the same
    adversarial rows (subnormal components once came back NaN and counted as valid)."""
    from brdf.tabulate.tables.lookup import _unit

    w = np.concatenate([adversarial(rng, 400), [[5e-324, 5e-324, 5e-324], [0.0, 1.0, 5e-324],
                                                [1e-300, 0.0, 1e-300], [1e300, 1e300, 1e300]]])
    unit, ok = frame.normalize(w)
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
