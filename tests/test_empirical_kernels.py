"""The compiled kernels of the empirical models (models.kernels.empirical) against their
numpy references (tests/reference_empirical.py): eval, pdf, eval_pdf and sample with the
same uniforms, over adversarial rows (zero, NaN, Inf, huge, subnormal, below the horizon,
unnormalised), one-row broadcasts and float32 input.

Tolerance: both sides evaluate the same formulas in float64 with different operation
orders (numpy's ``power`` and the kernels' ``math.pow``, a half vector normalised by
division in both, exp(-q) shared in the kernel), so they agree to a few ulp in each
factor; x^n multiplies the relative error of x by n (n <= 2000 in these cases), so
rtol = 1e-9 bounds every case with margin (as the microfacet kernels' check). A lobe's
cosine is a dot product of unit vectors, exact to an absolute 3 eps but not relatively
near 0, where the lobe's value is small: there the bound is absolute, 1e-9 of the
array's largest value (the lobe's derivative is at most n times its peak). Lambert and
the kernels' direction handling are exact: bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

import reference_empirical as ref
from model_cases import CASES, build
from test_directions import adversarial

MODELS = ("lambert", "phong", "phong-normalized", "blinn-phong", "ward", "ashikhmin-shirley", "oren-nayar")
CASE_PARAMS = [pytest.param(c, id=c.id) for m in MODELS for c in CASES[m]]
RTOL = 1e-9


def _inputs(rng, n):
    """Directions: mostly valid random pairs, every 3rd row adversarial."""
    wi = rng.normal(size=(n, 3)) * rng.uniform(0.2, 3.0, (n, 1))
    wo = rng.normal(size=(n, 3))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]), np.abs(wo[:, 2])
    wi[::3] = adversarial(rng, len(wi[::3]))
    wo[1::3] = adversarial(rng, len(wo[1::3]))
    return wi, wo


def _close(got, want):
    assert got.shape == want.shape and got.dtype == np.float64
    peak = float(np.max(np.abs(want))) if want.size else 0.0
    np.testing.assert_allclose(got, want, rtol=RTOL, atol=RTOL * peak)


@pytest.mark.parametrize("case", CASE_PARAMS)
@pytest.mark.parametrize("n", [7, 3000])  # serial and parallel kernels
def test_eval_pdf_and_eval_pdf_match_the_reference(case, n, rng):
    b = build(case)
    r = ref.of_brdf(b)
    wi, wo = _inputs(rng, n)
    for x, y in ((wi, wo), (wi[:1], wo), (wi, wo[-1:]), (wi[:0], wo[:0])):
        f, p = ref.brdf_pair(r, x, y)
        _close(b.eval(x, y), f)
        _close(b.pdf(x, y), p)
        f2, p2 = b.eval_pdf(x, y)
        _close(f2, f)
        _close(p2, p)


@pytest.mark.parametrize("case", CASE_PARAMS)
def test_float32_input_gives_what_its_float64_copy_gives(case, rng):
    b = build(case)
    wi, wo = _inputs(rng, 2500)
    with np.errstate(over="ignore"):
        rows = np.concatenate([wi, wo], axis=1).astype("<f4")
    a, c = rows[:, :3], rows[:, 3:]  # strided float32 views
    a64, c64 = a.astype(np.float64), c.astype(np.float64)
    for x, y, x64, y64 in ((a, c, a64, c64), (a[:1], c, a64[:1], c64)):
        for got, want in zip(b.eval_pdf(x, y), b.eval_pdf(x64, y64)):
            assert np.array_equal(got, want)
        assert np.array_equal(b.eval(x, y), b.eval(x64, y64))
        assert np.array_equal(b.pdf(x, y), b.pdf(x64, y64))


@pytest.mark.parametrize("case", CASE_PARAMS)
@pytest.mark.parametrize("n", [5, 4000])
def test_sample_matches_the_reference_with_the_same_uniforms(case, n, rng):
    b = build(case)
    r = ref.of_brdf(b)
    wo = rng.normal(size=(n, 3))
    wo[:, 2] = np.abs(wo[:, 2])
    wo[::4] = adversarial(rng, len(wo[::4]))
    u = rng.random((n, 3)) * 1.2 - 0.1  # some outside [0, 1): clamped
    u[::9, 1] = np.nan
    u[::11, 2] = np.inf
    for x, v in ((wo, u), (wo[2:3], u), (wo, u[:1]), (wo[:0], u[:0])):
        got = b.sample(x, v)
        want = ref.brdf_sample(r, x, v)
        np.testing.assert_array_equal(got.pdf > 0, want[1] > 0)
        np.testing.assert_allclose(got.wi, want[0], rtol=0, atol=1e-12)
        _close(got.pdf, want[1])
        _close(got.weight, want[2])


@pytest.mark.parametrize("case", [pytest.param(c, id=c.id) for c in CASES["lambert"]])
def test_lambert_is_exact(case, rng):
    """f = albedo / pi on every valid pair and 0 elsewhere, pdf = cos / pi, weight = albedo
    (to the rounding of z / (z / pi) / pi): Lambert's kernel path is its definition."""
    b = build(case)
    wi, wo = _inputs(rng, 3000)
    f, p = ref.brdf_pair(ref.of_brdf(b), wi, wo)
    assert np.array_equal(b.eval(wi, wo), f) and np.array_equal(b.pdf(wi, wo), p)
    s = b.sample(wo, rng.random(wo.shape))
    ok = s.pdf > 0
    np.testing.assert_allclose(s.weight[ok], np.broadcast_to(b.albedo_, s.weight[ok].shape), rtol=4e-16)
