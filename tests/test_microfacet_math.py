"""The microfacet distributions (brdf.models.microfacet, compiled) against quadrature,
closed forms, scipy and the numpy references of ``tests/reference_microfacet.py``."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate, special

import reference_microfacet as ref
from brdf.models.base import Sample
from brdf.models.kernels import special as ksp
from brdf.models.microfacet import SMITH, MicrofacetDistribution, gaussian_table

sys.path.insert(0, str(Path(__file__).parent))
import chi2  # noqa: E402


def _dist(name, ax, ay=None):
    return MicrofacetDistribution(name, ax, ay)

ALPHAS = [(0.3, 0.3), (1.0, 1.0), (0.05, 0.05), (1e-3, 1e-3), (1e-4, 1e-4), (0.1, 0.6), (1e-3, 0.5)]
_GLX, _GLW = np.polynomial.legendre.leggauss(32)


def _psi_grid(ax, ay):
    """Azimuths phi(psi) = atan2(ay sin psi, ax cos psi) on a composite GL grid, with weights dphi.

    The substitution spreads the narrow azimuthal features of strongly anisotropic
    distributions evenly over psi.
    """
    edges = np.linspace(0.0, 2 * np.pi, 9)
    a, b = edges[:-1, None], edges[1:, None]
    psi = (0.5 * (a + b) + 0.5 * (b - a) * _GLX[None, :]).ravel()
    wpsi = (0.5 * (b - a) * _GLW[None, :]).ravel()
    phi = np.arctan2(ay * np.sin(psi), ax * np.cos(psi))
    dphi = ax * ay / (ax**2 * np.cos(psi) ** 2 + ay**2 * np.sin(psi) ** 2)
    return phi, wpsi * dphi


def _hemisphere_integral(fn, ax, ay, epsrel=1e-10):
    """int fn(m) dm over the hemisphere, tan theta = alpha(phi) x / (1 - x), x in [0, 1)."""
    phi, wphi = _psi_grid(ax, ay)
    alpha = 1.0 / np.sqrt(np.cos(phi) ** 2 / ax**2 + np.sin(phi) ** 2 / ay**2)

    def inner(x):
        s = x / (1.0 - x)
        t = alpha * s
        theta = np.arctan(t)
        m = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=1)
        dtheta = alpha / (1.0 + t * t) / (1.0 - x) ** 2
        return fn(m) * np.sin(theta) * dtheta * wphi

    val, err = integrate.quad_vec(inner, 0.0, 1.0 - 1e-15, epsrel=epsrel, epsabs=1e-13, limit=400)
    return float(val.sum())


@pytest.mark.parametrize("dist", SMITH)
@pytest.mark.parametrize("ax,ay", ALPHAS)
def test_D_is_normalised(dist, ax, ay):
    d = _dist(dist, ax, ay)
    val = _hemisphere_integral(lambda m: d.D(m) * m[:, 2], ax, ay)
    assert val == pytest.approx(1.0, abs=1e-8)


def _dir(theta_deg, phi_deg):
    t, p = math.radians(theta_deg), math.radians(phi_deg)
    return np.array([[math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)]])


@pytest.mark.parametrize("dist", SMITH)
@pytest.mark.parametrize("ax,ay", [(0.3, 0.3), (0.1, 0.6)])
@pytest.mark.parametrize("theta,phi", [(0, 0), (70, 100), (89, 60)])
def test_visible_normals_integrate_to_one(dist, ax, ay, theta, phi):
    """Smith: G1(wo) = cos theta_o / int max(0, wo.wm) D(wm) dwm, i.e. int D_wo = 1."""
    wo = _dir(theta, phi)
    d = _dist(dist, ax, ay)
    val = _hemisphere_integral(lambda m: d.pdf(wo, m), ax, ay, epsrel=1e-6)
    assert val == pytest.approx(1.0, abs=2e-4)


def _alpha_o(ax, ay, phi):
    return math.sqrt((math.cos(phi) * ax) ** 2 + (math.sin(phi) * ay) ** 2)


@pytest.mark.parametrize("ax,ay", [(0.3, 0.3), (1e-4, 1e-4), (1.0, 1.0), (0.05, 0.7)])
def test_G1_closed_forms(ax, ay, rng):
    theta = np.arccos(rng.uniform(1e-4, 1.0, 200))
    phi = rng.uniform(-np.pi, np.pi, 200)
    w = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=1)
    g_ggx, lam_b = [], []
    for t, p in zip(theta, phi):
        at = _alpha_o(ax, ay, p) * math.tan(t)
        g_ggx.append(2.0 / (1.0 + math.sqrt(1.0 + at * at)))
        a = 1.0 / at if at > 0 else math.inf
        lam_b.append(0.0 if a == math.inf else
                     (special.erf(a) - 1.0) / 2.0 + math.exp(-a * a) / (2.0 * a * math.sqrt(math.pi)))
    ggx, beck = _dist("ggx", ax, ay), _dist("beckmann", ax, ay)
    np.testing.assert_allclose(ggx.G1(w), g_ggx, rtol=1e-13)
    np.testing.assert_allclose(1.0 / (1.0 + ggx.Lambda(w)), g_ggx, rtol=1e-13)
    np.testing.assert_allclose(beck.Lambda(w), lam_b, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(beck.G1(w), 1.0 / (1.0 + np.array(lam_b)), rtol=1e-13)
    np.testing.assert_allclose(ggx.G(w, w[::-1]), ggx.G1(w) * ggx.G1(w[::-1]), rtol=1e-15)
    # below the horizon nothing is visible
    below = w * np.array([1, 1, -1])
    assert np.all(ggx.G1(below) == 0) and np.all(beck.G1(below) == 0)
    assert np.all(ggx.Lambda(below) == np.inf)


def test_special_functions_against_scipy(rng):
    x = np.concatenate([rng.normal(0, 3, 500), [0.0, -30.0, 30.0]])
    np.testing.assert_allclose(ksp.erf(x), special.erf(x), rtol=1e-14, atol=1e-300)
    np.testing.assert_allclose(ksp.erfc(x), special.erfc(x), rtol=1e-13, atol=1e-300)


@pytest.mark.parametrize("a", [np.inf, 50.0, 2.0, 1.0, 0.5, 0.05, 1e-4])
def test_beckmann_slope_quantile_inverts_the_cdf(a, rng):
    """C(x(u)) = u with C built from scipy's erf (Heitz & d'Eon 2014, visible slopes)."""
    u = np.concatenate([rng.random(2000), [0.0, 1e-12, 0.5, 1 - 1e-12]])
    x = ksp.beckmann_slope_quantile(u, a)
    assert np.all(x <= min(a, 7.0))
    if np.isinf(a):
        c = 0.5 * special.erfc(-x)
    else:
        t = 1.0 / a
        norm = special.erfc(-a) + t * np.exp(-a * a) / np.sqrt(np.pi)
        c = (special.erfc(-x) + t * np.exp(-x * x) / np.sqrt(np.pi)) / norm
    inside = (x > -7.0)
    np.testing.assert_allclose(c[inside], u[inside], atol=3e-15)


class _VisibleNormals:
    """sample/pdf pair exposing wm ~ D_wo to the chi-square harness."""

    def __init__(self, dist, ax, ay):
        self.d = _dist(dist, ax, ay)

    def sample(self, wo, u):
        wm = self.d.sample_wm(wo, u[:, 1:])
        return Sample(wm, self.d.pdf(wo, wm), np.zeros((wo.shape[0], 1)))

    def pdf(self, wm, wo):
        return self.d.pdf(wo, np.atleast_2d(wm))


VNDF_CASES = [("ggx", 0.3, 0.3), ("ggx", 0.08, 0.5), ("beckmann", 0.3, 0.3), ("beckmann", 0.6, 0.08)]
VNDF_VIEWS = [(0, 0), (60, 0), (85, 0), (60, 45), (85, 110)]


@pytest.mark.parametrize("dist,ax,ay", VNDF_CASES)
@pytest.mark.parametrize("theta,phi", VNDF_VIEWS)
def test_visible_normal_sampler_chi2(dist, ax, ay, theta, phi):
    if ax == ay and phi != 0:
        pytest.skip("isotropic: azimuth irrelevant")
    v = _VisibleNormals(dist, ax, ay)
    wo = _dir(theta, phi)[0]
    level = chi2.sidak(0.01, len(VNDF_CASES) * len(VNDF_VIEWS))
    res = chi2.chi2_test(v, wo, n_samples=100_000, res=(20, 40), seed=7,
                         domain=chi2.equator_domain(np.array([0.0, 0.0, 1.0])))
    assert res.passed(level), res.report(level)


@pytest.mark.parametrize("m", [1e-3, 0.05, 0.2, 0.6, 1.0])
def test_half_vector_densities_are_normalised(m):
    """Each classic D, with the m mapping documented, satisfies int D cos b dh = 1."""
    gauss, tr, phong, beck = (_dist(name, m) for name in ("gaussian", "trowbridge-reitz", "phong", "beckmann"))

    def on_b(fn):
        def g(b):
            h = np.array([[math.sin(b), 0.0, math.cos(b)]])
            return float(fn(h)[0]) * math.cos(b) * math.sin(b) * 2 * math.pi
        return g

    pts = [min(m, 1.5)]
    for fn in (gauss.D, tr.D, phong.D, beck.D):
        val = integrate.quad(on_b(fn), 0, math.pi / 2, points=pts, limit=400, epsabs=1e-13, epsrel=1e-11)[0]
        assert val == pytest.approx(1.0, abs=1e-8)
    # Gaussian: C from an independent quadrature of exp(-(b/m)^2) cos b sin b
    i = integrate.quad(lambda b: math.exp(-(b / m) ** 2) * math.cos(b) * math.sin(b), 0, math.pi / 2,
                       points=pts, limit=400, epsabs=1e-16, epsrel=1e-13)[0]
    assert gauss.C == pytest.approx(1.0 / (2 * math.pi * i), rel=1e-10)


def test_cook_torrance_D_is_quarter_pi_normalised_beckmann(rng):
    h = rng.normal(size=(300, 3))
    h[:, 2] = np.abs(h[:, 2])
    h /= np.linalg.norm(h, axis=1)[:, None]
    for m in (0.01, 0.2, 1.0):
        np.testing.assert_allclose(ref.cook_torrance_D(h, m), np.pi / 4 * _dist("beckmann", m).D(h),
                                   rtol=1e-11, atol=1e-300)


@pytest.mark.parametrize("kind,m", [("beckmann", 0.2), ("trowbridge-reitz", 0.3), ("phong", 0.1),
                                    ("gaussian", 0.2), ("gaussian", 0.9), ("gaussian", 0.01)])
def test_half_vector_samplers_follow_D_cos(kind, m, rng):
    """The CDF of cos b of the h samplers matches 1 - int_0^b D cos dh by quadrature (KS)."""
    from scipy import stats
    u = rng.random((40_000, 2))
    d = _dist(kind, m)
    h, D = d.sample_normal(u), d.D
    assert np.allclose(np.linalg.norm(h, axis=1), 1.0) and np.all(h[:, 2] >= 0)
    b = np.arctan2(np.hypot(h[:, 0], h[:, 1]), h[:, 2])

    def dens(t):
        hh = np.array([[math.sin(t), 0.0, math.cos(t)]])
        return float(D(hh)[0]) * math.cos(t) * math.sin(t) * 2 * math.pi

    grid = np.quantile(b, np.linspace(0.02, 0.98, 25))
    cdf = np.cumsum([integrate.quad(dens, lo, hi, epsabs=1e-13)[0]
                     for lo, hi in zip(np.concatenate([[0.0], grid[:-1]]), grid)])
    emp = np.searchsorted(np.sort(b), grid, side="right") / b.size
    # Dvoretzky-Kiefer-Wolfowitz band at 1e-6
    eps = math.sqrt(math.log(2 / 1e-6) / (2 * b.size))
    assert np.max(np.abs(emp - cdf)) < eps
    # azimuth uniform
    assert stats.kstest((np.arctan2(h[:, 1], h[:, 0]) + np.pi) / (2 * np.pi), "uniform").pvalue > 1e-4


@pytest.mark.parametrize("p", [0.0, 1e-9, 0.05, 0.3, 0.5, 0.71, 0.97, 1.0 - 1e-9])
def test_fast_slope_quantile_matches_exact_solver(p, rng):
    """The tabulated-start Halley solver (used by the samplers) against the exact one and
    against the CDF built from scipy's erfc."""
    u = np.concatenate([rng.random(3000), [0.0, 1e-300, 1e-12, 0.5, 1 - 1e-12, 1 - 2**-53]])
    fast = ksp.beckmann_slope_quantile_array(u, np.full(u.size, p), ksp.slope_table())
    a = np.inf if p == 0 else (1 - p) / p
    exact = ksp.beckmann_slope_quantile(u, a)
    inner = (u > 1e-12) & (u < 1 - 1e-12)
    np.testing.assert_allclose(fast[inner], exact[inner], rtol=0, atol=1e-9)
    t = p / (1 - p)
    with np.errstate(over="ignore"):
        if p < 0.5:
            c = (special.erfc(-fast) + t * np.exp(-fast**2) / np.sqrt(np.pi)) / (
                special.erfc(-a) + (t * np.exp(-a * a) / np.sqrt(np.pi) if np.isfinite(a) else 0.0))
        else:
            c = (a * special.erfc(-fast) + np.exp(-fast**2) / np.sqrt(np.pi)) / (
                a * special.erfc(-a) + np.exp(-a * a) / np.sqrt(np.pi))
    free = fast > -7.0
    np.testing.assert_allclose(c[free], u[free], rtol=0, atol=1e-11)


# -- the compiled distributions against the numpy references ---------------------------------
def _unit_rows(rng, n, up=True):
    w = rng.normal(size=(n, 3))
    if up:
        w[:, 2] = np.abs(w[:, 2])
    w = np.concatenate([w, [[0, 0, 1], [1, 0, 0], [0.6, 0.8, 1e-12], [1e-9, 0, 1], [0, 1, 1e-200], [0, 0, -1]]])
    return w / np.linalg.norm(w, axis=1)[:, None]


@pytest.mark.parametrize("dist", SMITH)
@pytest.mark.parametrize("ax,ay", ALPHAS)
def test_smith_distributions_equal_the_references(dist, ax, ay, rng):
    d = _dist(dist, ax, ay)
    w, m = _unit_rows(rng, 500), _unit_rows(rng, 500, up=False)
    tol = 1e-11 if min(ax, ay) <= 1e-3 else 1e-12
    # atol 1e-300: below the normal range (2.2e-308) floats have no relative precision left
    np.testing.assert_allclose(d.D(m), ref.D(dist, m, ax, ay), rtol=tol, atol=1e-300)
    # G1 is in [0, 1]; at w = (0, 1, 1e-200) the reference's tan^2 overflows to G1 = 0 where
    # the runtime, written without tan, keeps 2 cos theta / (cos theta + alpha sin theta)
    np.testing.assert_allclose(d.G1(w), ref.G1(dist, w, ax, ay), rtol=1e-13, atol=1e-15)
    lam, lam_ref = d.Lambda(w), ref.Lambda(dist, w, ax, ay)
    assert np.all(lam[np.isinf(lam_ref)] > 1e150)
    fin = np.isfinite(lam_ref)
    # Beckmann: Lambda < 2e-17 (a > 5.6) is 0 in the runtime, where 1 + Lambda rounds to 1
    np.testing.assert_allclose(lam[fin], lam_ref[fin], rtol=1e-9, atol=2e-17)
    # D_w is continuous at grazing w, where the reference's tan^2 overflows: take its value
    # at cos theta = 1e-100 instead (the same to 1e-100 relative)
    w_ref = w.copy()
    w_ref[:, 2] = np.where((w[:, 2] > 0) & (w[:, 2] < 1e-100), 1e-100, w[:, 2])
    np.testing.assert_allclose(d.pdf(w, m), ref.D_visible(dist, w_ref, m, ax, ay), rtol=tol, atol=1e-300)
    np.testing.assert_allclose(d.pdf(w[:1], m), ref.D_visible(dist, np.broadcast_to(w[:1], m.shape), m, ax, ay),
                               rtol=tol, atol=1e-300)
    up = w[:, 2] > 0
    u = rng.random((up.sum(), 2))
    u[:3] = [[0.0, 0.0], [1 - 2**-53, 0.5], [0.5, 1 - 2**-53]]
    got = d.sample_wm(w[up], u)
    assert np.all(np.isfinite(got)) and np.all(got[:, 2] >= 0)
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-14)
    well = _conditioned(u)
    np.testing.assert_allclose(got[well], ref.sample_visible(dist, w[up], u, ax, ay)[well], rtol=0, atol=1e-9)


def _conditioned(u):
    """Rows of uniforms away from 0 and 1: there the samplers' inverse CDFs (b ~ sqrt(u) at 0,
    the tails at 1) have condition numbers beyond 1e6, and two inversions exact to 1e-16 in u
    differ visibly in the direction (the CDFs themselves are checked at those u against
    scipy in test_beckmann_slope_quantile_inverts_the_cdf and test_gaussian_quantile_inverts_the_cdf)."""
    return np.all((u >= 1e-6) & (u <= 1.0 - 1e-6), axis=1)


@pytest.mark.parametrize("kind,m", [("beckmann", 0.2), ("trowbridge-reitz", 0.3), ("phong", 0.1), ("phong", 1.0),
                                    ("gaussian", 0.2), ("gaussian", 1.0), ("gaussian", 1e-3), ("beckmann", 1e-4)])
def test_half_vector_distributions_equal_the_references(kind, m, rng):
    d = _dist(kind, m)
    h = _unit_rows(rng, 500, up=False)
    u = np.concatenate([rng.random((3000, 2)), [[0.0, 0.0], [1 - 2**-53, 0.5], [1e-300, 0.25]]])
    if kind == "beckmann":
        D, hs = ref.beckmann_iso_D(h, m), ref.sample_beckmann_h(u, m)
    elif kind == "trowbridge-reitz":
        D, hs = ref.trowbridge_reitz_D(h, m), ref.sample_trowbridge_reitz_h(u, m)
    elif kind == "phong":
        e = ref.phong_exponent(m)
        D, hs = ref.phong_D(h, e), ref.sample_phong_h(u, e)
    else:
        g = ref.GaussianLobe(m)
        D, hs = g.D(h), g.sample_h(u)
        assert d.C == pytest.approx(g.C, rel=1e-12)
    np.testing.assert_allclose(d.D(h), D, rtol=1e-11 if m <= 1e-3 else 1e-12, atol=1e-300)
    got = d.sample_normal(u)
    assert np.all(np.isfinite(got)) and np.all(got[:, 2] >= 0)
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-14)
    well = _conditioned(u[:, :1])
    np.testing.assert_allclose(got[well], hs[well], rtol=0, atol=1e-11)


@pytest.mark.parametrize("m", [1e-4, 0.01, 0.2, 0.7, 1.0])
def test_gaussian_quantile_inverts_the_cdf(m, rng):
    """CDF(b(u)) = u, the CDF by scipy quadrature of exp(-(b/m)^2) cos b sin b."""
    from brdf.models.kernels import distributions as kd
    t = gaussian_table(m)
    u = np.concatenate([rng.random(40), [0.0, 1e-9, 0.5, 1 - 1e-9]])
    b = np.empty_like(u)
    kd.gaussian_quantile_rows(u, t, b)
    assert np.all(np.diff(b[np.argsort(u)]) >= 0) and b.min() >= 0 and b.max() <= min(np.pi / 2, 9 * m)

    def g(x):
        return math.exp(-(x / m) ** 2) * math.cos(x) * math.sin(x)

    b_max = min(np.pi / 2, 9 * m)
    total = integrate.quad(g, 0, b_max, points=[min(m, b_max)], limit=400, epsabs=0, epsrel=1e-13)[0]
    cdf = np.array([integrate.quad(g, 0, x, points=[min(m, x)] if x > m else None, limit=400, epsabs=0,
                                   epsrel=1e-13)[0] for x in b]) / total
    np.testing.assert_allclose(cdf, u, rtol=0, atol=1e-12)


def test_distribution_arguments_are_checked():
    with pytest.raises(ValueError, match="one of"):
        MicrofacetDistribution("cauchy", 0.1)
    with pytest.raises(ValueError, match="isotropic"):
        MicrofacetDistribution("phong", 0.1, 0.2)
    with pytest.raises(ValueError, match="Smith"):
        MicrofacetDistribution("gaussian", 0.1).Lambda([0, 0, 1])
    with pytest.raises(ValueError, match="isotropic"):
        MicrofacetDistribution("ggx", 0.1, 0.2).sample_normal([0.5, 0.5])
    with pytest.raises(ValueError, match="rows"):
        MicrofacetDistribution("ggx", 0.1).pdf(np.ones((2, 3)), np.ones((3, 3)))
