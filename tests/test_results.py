"""The compiled writing of result rows (models.kernels.results) against numpy's assignment,
product, clip and cast; and BRDF.eval / eval_float32 on results beyond the float32 range."""

from __future__ import annotations

import numpy as np
import pytest

from brdf.models import BRDF
from brdf.models.kernels import directions, results

F32_MAX = float(np.finfo(np.float32).max)


def reference(r, n, c, rows, cos_z, dtype):
    """The slow loop the kernel replaces."""
    r = np.broadcast_to(r, (n if rows is None else len(rows), c))
    out = np.zeros((n, c), dtype=dtype)
    for j in range(r.shape[0]):
        q = j if rows is None else rows[j]
        v = r[j] * (1.0 if cos_z is None else cos_z[q])
        out[q] = np.clip(v, -F32_MAX, F32_MAX) if dtype == np.float32 else v
    return out


@pytest.mark.parametrize("n", [1, 6, results.NUMPY_ROWS + 5, directions.PARALLEL_ROWS + 3])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_write_rows_is_the_assignment_product_and_clipped_cast(n, dtype, rng):
    """numpy (few rows), serial and parallel compiled passes alike."""
    c = 3
    full = rng.normal(size=(n, c)) * np.exp(rng.uniform(-200, 200, (n, 1)))  # beyond float32 too
    cos_z = rng.random(n)
    rows = rng.permutation(n)[: max(1, n // 2)]
    for r in (full, full[:1], full[:, :1], full[:, ::-1]):  # C, one row, one column, strided
        for scatter in (None, rows):
            m = n if scatter is None else len(scatter)
            part = r if r.shape[0] == 1 else r[:m]
            for cz in (None, cos_z):
                out = np.zeros((n, c), dtype=dtype)
                got = results.write_rows(part, out, scatter, cz)
                assert got is out
                assert got.tobytes() == reference(part, n, c, scatter, cz, dtype).tobytes()


def test_write_rows_of_nothing_leaves_the_answer():
    out = np.full((4, 3), 7.0, dtype=np.float32)
    results.write_rows(np.zeros((0, 3)), out, np.zeros(0, dtype=np.int64))
    assert np.all(out == 7.0)
    assert results.write_rows(np.zeros((0, 3)), np.empty((0, 3))).shape == (0, 3)


class _Huge(BRDF):
    """A result beyond the float32 range (and its negative), constant per channel."""

    channels = 2

    def _eval(self, wi, wo):
        return np.broadcast_to(np.array([1e300, -1e300]), (wi.shape[0], 2))


def test_eval_keeps_float64_and_eval_float32_clips():
    b = _Huge()
    wi = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.3, 0.0, 0.9]])
    f = b.eval(wi, [0.0, 0.0, 1.0])
    assert np.array_equal(f, [[1e300, -1e300], [0.0, 0.0], [1e300, -1e300]])
    g = b.eval_float32(wi, [0.0, 0.0, 1.0], cosine=True)
    assert g.dtype == np.float32
    assert np.array_equal(g, np.float32([[F32_MAX, -F32_MAX], [0.0, 0.0], [F32_MAX, -F32_MAX]]))


def test_scene_preparation_builds_the_compiled_pass_of_large_answers():
    """After service.compute.prepare, binary eval answers of large batches (with and without
    the cosine, with invalid rows) and large float64 evals compile nothing more (in a fresh
    process: compiled variants are per process)."""
    import subprocess
    import sys

    code = """
import numpy as np, models
from brdf.models.kernels import results
from brdf.service import codec, compute
for spec in ({"model": "lambert", "albedo": 0.8}, {"model": "phong", "kd": 0.3, "ks": 0.5, "n": 20},
             {"model": "microfacet", "distribution": "ggx", "alpha": 0.2, "ior": "Au"}):
    b = models.from_spec(spec)
    compute.prepare(b, ["eval"])
    before = len(results._rows.signatures)
    rows = np.random.default_rng(0).normal(size=(5000, 6)).astype("<f4")
    rows[:, 2] = abs(rows[:, 2]); rows[:, 5] = abs(rows[:, 5])
    for bad in (False, True):
        if bad:
            rows[::7, 2] = -1.0
        wi, wo = codec.pair_views(rows.tobytes())
        b.eval_float32(wi, wo); b.eval_float32(wi, wo, cosine=True); b.eval(wi, wo)
    assert len(results._rows.signatures) == before, (spec, before, results._rows.signatures)
print("ok")
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]
