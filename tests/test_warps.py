"""The compiled warps (models.kernels.warps, each sampler beside its pdf) against their numpy
references (tests/reference_warps.py), and the array forms of models.warps.

Both sides evaluate the same closed forms in float64 (libm's pow, atan2, log1p, sin/cos
on the compiled side; numpy's on the other), so they agree to a few ulp: directions (unit
vectors) to 8 eps absolute, densities to 1e-12 relative (a density x^e with e up to 1000
multiplies the relative error of x by e)."""

from __future__ import annotations

import numpy as np
import pytest

import kernel_warps as kw
import reference_warps as ref
from brdf.models import warps

EPS = np.finfo(float).eps


@pytest.fixture
def u(rng):
    u = rng.random((3000, 2))
    u[:4] = [[0.0, 0.0], [0.5, 0.5], [np.nextafter(1.0, 0.0), 0.25], [0.0, np.nextafter(1.0, 0.0)]]
    return u


def _unit_rows(rng, n, upper=True):
    w = rng.normal(size=(n, 3))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    if upper:
        w[:, 2] = np.abs(w[:, 2])
    return w


def test_hemisphere_warps_and_their_pdfs(u, rng):
    for got, want in ((warps.sample_cosine_hemisphere(u), ref.sample_cosine_hemisphere(u)),
                      (warps.sample_uniform_hemisphere(u), ref.sample_uniform_hemisphere(u))):
        np.testing.assert_allclose(got, want, rtol=0, atol=8 * EPS)
    w = _unit_rows(rng, 500, upper=False)
    assert np.array_equal(warps.cosine_hemisphere_pdf(w), ref.cosine_hemisphere_pdf(w))
    assert np.array_equal(warps.uniform_hemisphere_pdf(w), ref.uniform_hemisphere_pdf(w))


@pytest.mark.parametrize("n", [0.0, 1.0, 37.5, 1000.0])
def test_power_cosine_lobes(u, rng, n):
    np.testing.assert_allclose(kw.sample_power_cosine(u, n), ref.sample_power_cosine(u, n), rtol=0, atol=8 * EPS)
    axis = _unit_rows(rng, len(u), upper=False)
    np.testing.assert_allclose(kw.sample_power_cosine_about(u, n, axis), ref.sample_power_cosine_about(u, n, axis),
                               rtol=0, atol=8 * EPS)
    w = _unit_rows(rng, len(u), upper=False)
    np.testing.assert_allclose(kw.power_cosine_about_pdf(w, axis, n), ref.power_cosine_about_pdf(w, axis, n),
                               rtol=1e-12, atol=0)
    np.testing.assert_allclose(kw.power_cosine_pdf(w[:, 2], n), ref.power_cosine_pdf(w[:, 2], n),
                               rtol=1e-12, atol=0)


@pytest.mark.parametrize("ax, ay", [(0.1, 0.1), (1e-4, 1.0), (0.7, 0.05)])
def test_ward_half_vector_lobe(u, rng, ax, ay):
    np.testing.assert_allclose(kw.sample_ward_half(u, ax, ay), ref.sample_ward_half(u, ax, ay), rtol=0, atol=8 * EPS)
    h = _unit_rows(rng, 2000, upper=False)
    h[:5] = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.6, 0.0, 1e-200], [0.0, 0.8, -0.6], [0.3, 0.4, np.sqrt(0.75)]]
    # the compiled density multiplies exp(-q) by (1 + tan^2)^(3/2) (the reference adds their
    # logarithms): where exp(-q) is subnormal it has lost relative precision, an absolute
    # 5e-324 times (1 + tan^2)^(3/2) <= 2e4 (exp(-q) >= 5e-324 needs q < 745, and
    # tan^2 <= q alpha^2 <= 745): atol 1e-300 covers it with margin
    np.testing.assert_allclose(kw.ward_half_pdf(h, ax, ay), ref.ward_half_pdf(h, ax, ay), rtol=1e-12, atol=1e-300)


@pytest.mark.parametrize("nu, nv", [(0.0, 0.0), (10.0, 1000.0), (100.0, 3.0)])
def test_anisotropic_power_cosine_lobe(u, rng, nu, nv):
    np.testing.assert_allclose(kw.sample_anisotropic_power_cosine(u, nu, nv),
                               ref.sample_anisotropic_power_cosine(u, nu, nv), rtol=0, atol=8 * EPS)
    h = _unit_rows(rng, 2000, upper=False)
    h[:2] = [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]
    np.testing.assert_allclose(kw.anisotropic_power_cosine_pdf(h, nu, nv),
                               ref.anisotropic_power_cosine_pdf(h, nu, nv), rtol=1e-12, atol=0)


def test_reflection_and_its_jacobian(rng):
    w, h = _unit_rows(rng, 500), _unit_rows(rng, 500)
    from brdf.models.kernels import warps as compiled

    got = np.array([compiled.reflect(*a, *b) for a, b in zip(w, h)])
    np.testing.assert_allclose(got, ref.reflect_about(w, h), rtol=0, atol=8 * EPS)
    p = rng.random(500) * 10
    c = np.einsum("ij,ij->i", w, h)
    c[:3] = [0.0, -0.0, 1e-310]  # floored: finite
    np.testing.assert_allclose(kw.half_to_incident_pdf(p, c), ref.half_to_incident_pdf(p, c), rtol=EPS, atol=0)
    assert np.all(np.isfinite(kw.half_to_incident_pdf(p, c)))


def test_to_world_is_the_reference_frame(rng):
    local, z = _unit_rows(rng, 500, upper=False), _unit_rows(rng, 500, upper=False)
    z[:2] = [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]
    np.testing.assert_allclose(kw.to_world(local, z), ref.to_world(local, z), rtol=0, atol=8 * EPS)
