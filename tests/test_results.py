"""The compiled writing of result rows (models.kernels.results) against numpy's assignment,
and BRDF.eval on results far beyond the float32 range (kept: float64 answers)."""

from __future__ import annotations

import numpy as np
import pytest

from brdf.models import BRDF
from brdf.models.kernels import directions, results


def reference(r, n, c, rows):
    """The slow loop the kernel replaces."""
    r = np.broadcast_to(r, (n if rows is None else len(rows), c))
    out = np.zeros((n, c))
    for j in range(r.shape[0]):
        out[j if rows is None else rows[j]] = r[j]
    return out


@pytest.mark.parametrize("n", [1, 6, results.NUMPY_ROWS + 5, directions.PARALLEL_ROWS + 3])
def test_write_rows_is_the_assignment(n, rng):
    """numpy (few rows), serial and parallel compiled passes alike."""
    c = 3
    full = rng.normal(size=(n, c)) * np.exp(rng.uniform(-200, 200, (n, 1)))
    rows = rng.permutation(n)[: max(1, n // 2)]
    for r in (full, full[:1], full[:, :1], full[:, ::-1]):  # C, one row, one column, strided
        for scatter in (None, rows):
            m = n if scatter is None else len(scatter)
            part = r if r.shape[0] == 1 else r[:m]
            out = np.zeros((n, c))
            got = results.write_rows(part, out, scatter)
            assert got is out
            assert got.tobytes() == reference(part, n, c, scatter).tobytes()


def test_write_rows_of_nothing_leaves_the_answer():
    out = np.full((4, 3), 7.0)
    results.write_rows(np.zeros((0, 3)), out, np.zeros(0, dtype=np.int64))
    assert np.all(out == 7.0)
    assert results.write_rows(np.zeros((0, 3)), np.empty((0, 3))).shape == (0, 3)


class _Huge(BRDF):
    """A result beyond the float32 range (and its negative), constant per channel."""

    channels = 2

    def _eval(self, wi, wo):
        return np.broadcast_to(np.array([1e300, -1e300]), (wi.shape[0], 2))


def test_eval_keeps_float64():
    b = _Huge()
    wi = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.3, 0.0, 0.9]])
    f = b.eval(wi, [0.0, 0.0, 1.0])
    assert f.dtype == np.float64
    assert np.array_equal(f, [[1e300, -1e300], [0.0, 0.0], [1e300, -1e300]])
    f, p = b.eval_pdf(wi, [0.0, 0.0, 1.0])
    assert np.array_equal(f, [[1e300, -1e300], [0.0, 0.0], [1e300, -1e300]])
    cos = 0.9 / np.hypot(0.3, 0.9)  # the default cosine-weighted pdf of the unit wi
    np.testing.assert_allclose(p, [1 / np.pi, 0.0, cos / np.pi], rtol=4 * np.finfo(float).eps)


def test_interface_has_no_wire_format():
    """float32 conversion for the wire is the service codec's concern (issue 17), not the
    model interface's."""
    assert not hasattr(BRDF, "eval_float32")
