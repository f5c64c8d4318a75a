"""microfacet / cook-torrance / blinn-torrance-sparrow against slow scalar references
written from the papers, sampling consistency, and the compiled kernels against the numpy
references of ``tests/reference_microfacet.py`` (invalid rows, broadcasts, float32)."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from scipy import integrate

import reference_empirical as harness
import reference_microfacet as ref
from brdf import models
from brdf.models import optics

CU = dict(eta=[0.27105, 0.67693, 1.31640], k=[3.60920, 2.62480, 2.29210])  # copper, explicit


# -- scalar references ---------------------------------------------------------------------
def _unit(v):
    n = math.sqrt(sum(x * x for x in v))
    return [x / n for x in v]


def _dot(a, b):
    return sum(x * y for x, y in zip(a, b))


def fresnel_born_wolf(c, eta, k):
    """Unpolarised Fresnel reflectance (Born & Wolf form): sqrt(n^2 - sin^2) = n cos_t."""
    n2 = complex(eta, k) ** 2
    root = cmath.sqrt(n2 - (1.0 - c * c))
    rs = (c - root) / (c + root)
    rp = (n2 * c - root) / (n2 * c + root)
    return 0.5 * (abs(rs) ** 2 + abs(rp) ** 2)


def fresnel_cook_torrance(c, n):
    g = math.sqrt(n * n + c * c - 1.0)
    return 0.5 * (g - c) ** 2 / (g + c) ** 2 * (1 + (c * (g + c) - 1) ** 2 / (c * (g - c) + 1) ** 2)


def ref_microfacet(wi, wo, dist, ax, ay, eta, k):
    """Walter et al. 2007 eq. 20 with Heitz 2014 anisotropic D and Lambda."""
    wi, wo = _unit(wi), _unit(wo)
    if wi[2] <= 0 or wo[2] <= 0:
        return [0.0] * len(eta)
    h = _unit([a + b for a, b in zip(wi, wo)])
    ct = h[2]
    tan2 = (h[0] ** 2 + h[1] ** 2) / ct**2
    phi = math.atan2(h[1], h[0])
    e = tan2 * (math.cos(phi) ** 2 / ax**2 + math.sin(phi) ** 2 / ay**2)
    if dist == "ggx":
        D = 1.0 / (math.pi * ax * ay * ct**4 * (1 + e) ** 2)
    else:
        D = math.exp(-e) / (math.pi * ax * ay * ct**4)

    def lam(w):
        t = math.sqrt(w[0] ** 2 + w[1] ** 2) / w[2]
        p = math.atan2(w[1], w[0])
        alpha_o = math.sqrt(math.cos(p) ** 2 * ax**2 + math.sin(p) ** 2 * ay**2)
        if t == 0:
            return 0.0
        a = 1.0 / (alpha_o * t)
        if dist == "ggx":
            return (-1 + math.sqrt(1 + 1 / (a * a))) / 2
        return (math.erf(a) - 1) / 2 + math.exp(-a * a) / (2 * a * math.sqrt(math.pi))

    G = 1 / (1 + lam(wi)) / (1 + lam(wo))
    c = _dot(wo, h)
    return [fresnel_born_wolf(c, eta[j], k[j]) * D * G / (4 * wi[2] * wo[2]) for j in range(len(eta))]


def _vcavity(wi, wo, h):
    return min(1.0, 2 * h[2] * wo[2] / _dot(wo, h), 2 * h[2] * wi[2] / _dot(wo, h))


def ref_cook_torrance(wi, wo, ks, ka, rho, ms, ws, eta, k):
    """Cook & Torrance 1982: (1 - ka - ks) rho/pi + ks D G F / (pi (n.l)(n.v))."""
    wi, wo = _unit(wi), _unit(wo)
    if wi[2] <= 0 or wo[2] <= 0:
        return [0.0] * len(eta)
    h = _unit([a + b for a, b in zip(wi, wo)])
    b = math.acos(min(1.0, h[2]))
    D = sum(w * math.exp(-(math.tan(b) / m) ** 2) / (4 * m * m * math.cos(b) ** 4) for m, w in zip(ms, ws))
    G = _vcavity(wi, wo, h)
    c = _dot(wi, h)
    out = []
    for j in range(len(eta)):
        F = fresnel_cook_torrance(c, eta[j]) if k[j] == 0 and eta[j] >= 1 else fresnel_born_wolf(c, eta[j], k[j])
        out.append((1 - ka - ks) * rho[j] / math.pi + ks * D * G * F / (math.pi * wi[2] * wo[2]))
    return out


_GAUSS_NORM = {}


def _gauss_norm(m):
    if m not in _GAUSS_NORM:
        i = integrate.quad(lambda b: math.exp(-(b / m) ** 2) * math.cos(b) * math.sin(b), 0, math.pi / 2,
                           points=[min(m, 1.5)], epsabs=1e-16, epsrel=1e-13, limit=400)[0]
        _GAUSS_NORM[m] = 1 / (2 * math.pi * i)
    return _GAUSS_NORM[m]


def ref_blinn(wi, wo, dist, m, ks, kd, eta, k):
    """Blinn 1977: kd/pi + ks D G F / (4 (n.l)(n.v)), D normalised as documented."""
    wi, wo = _unit(wi), _unit(wo)
    if wi[2] <= 0 or wo[2] <= 0:
        return [0.0] * len(eta)
    h = _unit([a + b for a, b in zip(wi, wo)])
    cb = h[2]
    if dist == "gaussian":
        b = math.atan2(math.hypot(h[0], h[1]), h[2])
        D = _gauss_norm(m) * math.exp(-(b / m) ** 2)
    elif dist == "trowbridge-reitz":
        c2 = m * m  # Blinn's eq. with eccentricity c = m, normalised by 1/(pi m^2)
        D = (c2 / (cb * cb * (c2 - 1) + 1)) ** 2 / (math.pi * m * m)
    else:
        e = 2 / m**2 - 2
        D = (e + 2) / (2 * math.pi) * cb**e
    G = _vcavity(wi, wo, h)
    c = _dot(wi, h)
    return [kd[j] / math.pi + ks * D * G * fresnel_born_wolf(c, eta[j], k[j]) / (4 * wi[2] * wo[2])
            for j in range(len(eta))]


def _pairs(rng, n=200):
    wi = rng.normal(size=(n, 3))
    wo = rng.normal(size=(n, 3))
    wi[: n - 20, 2] = np.abs(wi[: n - 20, 2])  # a few below the horizon
    wo[: n - 10, 2] = np.abs(wo[: n - 10, 2])
    # pairs near the specular peak
    wi[:50] = wo[:50] * np.array([-1, -1, 1]) + 0.05 * rng.normal(size=(50, 3))
    return wi, wo


MICROFACET_SPECS = [
    ("ggx", dict(alpha=0.3)), ("ggx", dict(alpha_u=0.05, alpha_v=0.6)), ("ggx", dict(alpha=0.01)),
    ("beckmann", dict(alpha=0.3)), ("beckmann", dict(alpha_u=0.6, alpha_v=0.08)), ("beckmann", dict(alpha=1.0)),
]


@pytest.mark.parametrize("dist,rough", MICROFACET_SPECS)
def test_microfacet_eval_matches_reference(dist, rough, rng):
    b = models.from_spec({"model": "microfacet", "distribution": dist, **rough, **CU})
    ax = rough.get("alpha", rough.get("alpha_u"))
    ay = rough.get("alpha", rough.get("alpha_v"))
    wi, wo = _pairs(rng)
    ref = np.array([ref_microfacet(a, o, dist, ax, ay, CU["eta"], CU["k"]) for a, o in zip(wi, wo)])
    np.testing.assert_allclose(b.eval(wi, wo), ref, rtol=1e-10, atol=1e-300)


@pytest.mark.parametrize("ior", [dict(CU), dict(eta=1.5, k=0.0), dict(eta=[0.2, 0.9, 1.1], k=[3.9, 2.4, 2.2])])
@pytest.mark.parametrize("params", [dict(ks=1.0, ka=0.0, rho=0.0, m=[0.2], weights=[1.0]),
                                    dict(ks=0.6, ka=0.1, rho=[0.2, 0.5, 0.8], m=[0.1, 0.4], weights=[0.3, 0.7])])
def test_cook_torrance_eval_matches_reference(ior, params, rng):
    b = models.from_spec({"model": "cook-torrance", **params, **ior})
    eta = np.broadcast_to(ior["eta"], 3)
    k = np.broadcast_to(ior["k"], 3)
    rho = np.broadcast_to(params["rho"], 3)
    wi, wo = _pairs(rng)
    ref = np.array([ref_cook_torrance(a, o, params["ks"], params["ka"], rho, params["m"], params["weights"], eta, k)
                    for a, o in zip(wi, wo)])
    np.testing.assert_allclose(b.eval(wi, wo), ref, rtol=1e-10, atol=1e-300)


def test_cook_torrance_specular_is_normalised_beckmann_over_four(rng):
    """ks D_CT G F / (pi (n.l)(n.v)) == ks D_Beckmann G F / (4 (n.l)(n.v)), D_B normalised."""
    mf = ref
    m = 0.25
    b = models.from_spec({"model": "cook-torrance", "ks": 1.0, "ka": 0.0, "rho": 0.0, "m": [m], "weights": [1.0], **CU})
    wi, wo = _pairs(rng)
    wi = wi[wi[:, 2] > 0]
    wo = wo[: wi.shape[0]]
    wo[:, 2] = np.abs(wo[:, 2]) + 1e-3
    wi /= np.linalg.norm(wi, axis=1)[:, None]
    wo /= np.linalg.norm(wo, axis=1)[:, None]
    h = wi + wo
    h /= np.linalg.norm(h, axis=1)[:, None]
    vh = np.einsum("ij,ij->i", wo, h)
    G = np.minimum(1, np.minimum(2 * h[:, 2] * wo[:, 2] / vh, 2 * h[:, 2] * wi[:, 2] / vh))
    F = np.array([[fresnel_born_wolf(c, CU["eta"][j], CU["k"][j]) for j in range(3)] for c in vh])
    walter = F * (mf.D("beckmann", h, m, m) * G / (4 * wi[:, 2] * wo[:, 2]))[:, None]
    np.testing.assert_allclose(b.eval(wi, wo), walter, rtol=1e-10, atol=1e-300)


@pytest.mark.parametrize("dist", ["gaussian", "trowbridge-reitz", "phong"])
@pytest.mark.parametrize("m", [0.05, 0.3, 1.0])
def test_blinn_eval_matches_reference(dist, m, rng):
    spec = {"model": "blinn-torrance-sparrow", "distribution": dist, "m": m, "ks": 0.7,
            "kd": [0.1, 0.2, 0.3], **CU}
    b = models.from_spec(spec)
    wi, wo = _pairs(rng)
    ref = np.array([ref_blinn(a, o, dist, m, 0.7, [0.1, 0.2, 0.3], CU["eta"], CU["k"]) for a, o in zip(wi, wo)])
    np.testing.assert_allclose(b.eval(wi, wo), ref, rtol=1e-9, atol=1e-300)


# -- sampling consistency --------------------------------------------------------------------
SAMPLE_SPECS = [
    {"model": "microfacet", "distribution": "ggx", "alpha": 0.2, **CU},
    {"model": "microfacet", "distribution": "ggx", "alpha_u": 0.02, "alpha_v": 0.7, "ior": "Cu"},
    {"model": "microfacet", "distribution": "beckmann", "alpha": 0.5, "eta": 1.5},
    {"model": "microfacet", "distribution": "beckmann", "alpha_u": 0.6, "alpha_v": 0.08, **CU},
    {"model": "cook-torrance", "ks": 0.7, "ka": 0.1, "rho": 0.5, "m": [0.1, 0.5], "weights": [0.5, 0.5], **CU},
    {"model": "cook-torrance", "eta": 1.5},
    {"model": "blinn-torrance-sparrow", "distribution": "gaussian", "m": 0.3, "ks": 0.5, "kd": 0.4, "eta": 1.5},
    {"model": "blinn-torrance-sparrow", "distribution": "trowbridge-reitz", "m": 0.2, "ks": 1.0, "kd": 0.0, **CU},
    {"model": "blinn-torrance-sparrow", "distribution": "phong", "m": 0.1, "ks": 0.8, "kd": 0.2, "ior": "Au"},
]


@pytest.mark.parametrize("spec", SAMPLE_SPECS, ids=lambda s: f"{s['model']}-{s.get('distribution', '')}")
def test_sample_weight_and_pdf_are_consistent(spec, rng):
    b = models.from_spec(spec)
    n = 4000
    wo = rng.normal(size=(n, 3))
    wo[:, 2] = np.abs(wo[:, 2])
    u = rng.random((n, 3))
    s = b.sample(wo, u)
    ok = s.pdf > 0
    assert ok.mean() > 0.5
    assert np.all(s.weight[~ok] == 0) and np.all(np.isfinite(s.weight)) and np.all(s.wi[ok, 2] > 0)
    f = b.eval(s.wi[ok], wo[ok])
    cos_i = s.wi[ok, 2] / np.linalg.norm(s.wi[ok], axis=1)
    np.testing.assert_allclose(s.weight[ok], f * (cos_i / s.pdf[ok])[:, None], rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(b.pdf(s.wi[ok], wo[ok]), s.pdf[ok], rtol=1e-8)


# -- compiled kernels == numpy references ------------------------------------------------------
def _adversarial_dirs(rng):
    special = np.array([
        [0, 0, 0], [np.nan, 0, 1], [0, np.inf, 1], [0, 0, -np.inf], [1e300, 1e300, 1e300],
        [1e-300, 2e-300, 3e-300], [5e-324, 0, 5e-324], [1, 0, 0], [0, 1, 1e-17], [0, 0, 1], [0, 0, -1],
        [1e-9, 0, 1], [0.6, 0.8, 1e-12], [-1, 2, 3], [1e308, -1e308, 1e308],
    ], dtype=float)
    return np.concatenate([special, rng.normal(size=(400, 3)) * np.array([1, 1, 1])])


def _close(a, b, tol=1e-12):
    """|a - b| <= tol (|b| + max |b|): relative to each value and to the array's scale."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    assert np.array_equal(a == 0, b == 0)
    scale = np.max(np.abs(b)) if b.size else 0.0
    assert np.all(np.abs(a - b) <= tol * (np.abs(b) + scale)), np.max(np.abs(a - b) / (np.abs(b) + scale + 1e-300))


def _same_directions(x, y):
    """Sampled wi agree where the sample succeeded (a failed wi is only a placeholder: at the
    rim of the GGX disk, u = 1 - 2^-53, it is the square root of a cancellation)."""
    ok = y[1] > 0
    np.testing.assert_allclose(x.wi[ok], y[0][ok], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(x.wi[ok], axis=1), 1.0, atol=1e-12)


def _against_reference(b, wi, wo, u, tol):
    """eval, pdf, eval_pdf and sample of ``b`` against the numpy reference on the same rows."""
    r = ref.of_brdf(b)
    f, p = harness.brdf_pair(r, np.broadcast_to(wi, np.broadcast_shapes(wi.shape, wo.shape)),
                             np.broadcast_to(wo, np.broadcast_shapes(wi.shape, wo.shape)))
    _close(b.eval(wi, wo), f, tol)
    _close(b.pdf(wi, wo), p, tol)
    ef, ep = b.eval_pdf(wi, wo)
    np.testing.assert_array_equal(ef, b.eval(wi, wo))
    np.testing.assert_array_equal(ep, b.pdf(wi, wo))
    if u is None:
        return
    shape = np.broadcast_shapes(wo.shape, u.shape)
    s = b.sample(wo, u)
    y = harness.brdf_sample(r, np.broadcast_to(wo, shape), np.broadcast_to(u, shape))
    keep = _conditioned(b, np.broadcast_to(u, shape))
    s = type(s)(s.wi[keep], s.pdf[keep], s.weight[keep])
    y = tuple(a[keep] for a in y)
    _same_directions(s, y)
    _close(s.pdf, y[1], tol)
    _close(s.weight, y[2], tol)


def _conditioned(b, u):
    """Rows whose sampled direction is a well-conditioned function of u. The Gaussian lobe's
    inverse CDF (runtime: Chebyshev series; reference: Gauss-Legendre and Newton) has the
    condition number 1 / p(theta_h), beyond 1e6 where u[:, 1] is within 1e-6 of 0 or 1:
    there two inversions exact to 1e-16 in u differ visibly in theta_h (those rows are
    checked against scipy's CDF by test_gaussian_quantile_inverts_the_cdf)."""
    if b.name != "blinn-torrance-sparrow" or b.components[0].name != "gaussian":
        return np.ones(u.shape[0], bool)
    u1 = np.clip(np.nan_to_num(u[:, 1], nan=0.5), 0.0, 1.0)
    return (u1 >= 1e-6) & (u1 <= 1.0 - 1e-6)


KERNEL_SPECS = [
    dict(model="microfacet", distribution="ggx", alpha=0.3, **CU),
    dict(model="microfacet", distribution="ggx", alpha_u=1e-4, alpha_v=1.0, eta=1.5),
    dict(model="microfacet", distribution="ggx", alpha=1e-4, eta=1.0001, k=0.0),
    dict(model="microfacet", distribution="ggx", alpha=1.0, eta=1.5, k=100.0),
    dict(model="microfacet", distribution="beckmann", alpha=0.3, **CU),
    dict(model="microfacet", distribution="beckmann", alpha_u=0.6, alpha_v=0.08, eta=0.5),
    dict(model="microfacet", distribution="beckmann", alpha=1e-4, ior="Cu"),
    dict(model="microfacet", distribution="ggx", alpha=0.2, ior="Au"),
    dict(model="microfacet", distribution="ggx", alpha=0.2, ior="Cu", wavelengths=[450.0, 550.0, 650.0, 700.0]),
    dict(model="cook-torrance", ks=0.7, ka=0.1, rho=[0.2, 0.5, 0.8], m=[0.1, 0.5], weights=[0.5, 0.5], **CU),
    dict(model="cook-torrance", ks=1.0, ka=0.0, rho=0.0, m=[1e-4, 1.0], weights=[0.3, 0.7], eta=1.5),
    dict(model="cook-torrance", ior="Au"),
    dict(model="blinn-torrance-sparrow", distribution="gaussian", m=0.3, ks=0.5, kd=0.4, eta=1.5),
    dict(model="blinn-torrance-sparrow", distribution="gaussian", m=1e-3, ks=1.0, kd=0.0, ior="Cu"),
    dict(model="blinn-torrance-sparrow", distribution="trowbridge-reitz", m=0.2, ks=1.0, kd=0.0, **CU),
    dict(model="blinn-torrance-sparrow", distribution="phong", m=0.1, ks=0.8, kd=[0.1, 0.2, 0.3], ior="Au"),
    dict(model="blinn-torrance-sparrow", distribution="phong", m=1.0, ks=1.0, kd=1.0, eta=1.0, k=0.0),
]


def _tolerance(b):
    # Near the peak of an alpha = 1e-4 lobe, a 1-ulp change of wi or wo changes D by ~1e-12
    # (h_x / alpha is a difference of nearly equal numbers): allow for that conditioning.
    m = min(b.ax, b.ay) if b.name == "microfacet" else float(np.min(b.m))
    return 1e-11 if m <= 1e-3 else 1e-12


@pytest.mark.parametrize("spec", KERNEL_SPECS, ids=str)
def test_kernels_equal_numpy_references(spec, rng):
    b = models.from_spec(spec)
    tol = _tolerance(b)
    d = _adversarial_dirs(rng)
    wi = d
    wo = np.roll(d, 7, axis=0)
    wo[20:200, 2] = np.abs(wo[20:200, 2])
    wi[30:250, 2] = np.abs(wi[30:250, 2])
    # some near-specular pairs
    wi[300:350] = wo[300:350] * np.array([-1, -1, 1]) + 1e-3 * rng.normal(size=(50, 3))
    u = rng.random((wo.shape[0], 3))
    u[:12] = [[0, 0, 0], [1, 1, 1], [0.5, 1 - 2**-53, 1 - 2**-53], [0.5, 0.0, 0.5], [np.nan, 0.5, 0.5],
              [0.5, np.inf, 0.5], [-3, 0.2, 0.3], [2, 0.9, 0.1], [0.1, 1e-300, 0.7], [0.9, 0.999999, 0.25],
              [0.2, 0.5, -np.inf], [0.3, 0.5, 2.0]]
    _against_reference(b, wi, wo, u, tol)
    # broadcasting a single row, non-contiguous input
    _against_reference(b, wi, np.array([[0.3, -0.2, 0.9]]), None, tol)
    _against_reference(b, np.asfortranarray(wi[::2]), wo[::2], None, tol)
    _against_reference(b, wi, wo, u[3:4], tol)
    _against_reference(b, wo[5:6], wo, None, tol)
    _against_reference(b, wi, wo[5:6], u, tol)
    # float32 rows are read as their float64 copy
    with np.errstate(over="ignore"):  # huge rows overflow to Inf: invalid either way
        w32, o32 = wi.astype(np.float32), wo[::-1].astype(np.float32)
    np.testing.assert_array_equal(b.eval(w32, o32), b.eval(w32.astype(np.float64), o32.astype(np.float64)))
    w64, o64 = w32.astype(np.float64), o32.astype(np.float64)
    np.testing.assert_array_equal(b.pdf(w32[::2], o32[::2]), b.pdf(w64[::2], o64[::2]))
    f, p = b.eval_pdf(w32[:1], o32)
    np.testing.assert_array_equal(f, b.eval(w64[:1], o64))
    np.testing.assert_array_equal(p, b.pdf(w64[:1], o64))


@pytest.mark.parametrize("spec", KERNEL_SPECS[::3], ids=str)
def test_empty_and_single_row_input(spec):
    b = models.from_spec(spec)
    c = b.channels
    assert b.eval(np.zeros((0, 3)), [0, 0, 1]).shape == (0, c)
    assert b.pdf([0, 0, 1], np.zeros((0, 3))).shape == (0,)
    f, p = b.eval_pdf(np.zeros((0, 3)), [0, 0, 1])
    assert f.shape == (0, c) and p.shape == (0,)
    s = b.sample(np.zeros((0, 3)), np.zeros((1, 3)))
    assert s.wi.shape == (0, 3) and s.pdf.shape == (0,) and s.weight.shape == (0, c)
    assert b.eval([0, 0, 1], [0, 0, 1]).shape == (1, c)
    with pytest.raises(ValueError):
        b.eval(np.ones((2, 3)), np.ones((3, 3)))
    with pytest.raises(ValueError):
        b.eval_pdf(np.ones((2, 3)), np.ones((3, 3)))
    with pytest.raises(ValueError):
        b.sample(np.ones((2, 3)), np.ones((3, 3)))


@pytest.mark.parametrize("spec", KERNEL_SPECS[::2], ids=str)
def test_kernels_on_random_input(spec, rng):
    """Large batches (the parallel path) against the references."""
    b = models.from_spec(spec)
    wi = rng.normal(size=(20000, 3))
    wo = rng.normal(size=(20000, 3))
    wi[:, 2] = np.abs(wi[:, 2])
    wo[:, 2] = np.abs(wo[:, 2])
    _against_reference(b, wi, wo, rng.random((20000, 3)), _tolerance(b))


# -- parameter handling ------------------------------------------------------------------------
@pytest.mark.parametrize("spec,field", [
    ({"model": "microfacet", "alpha": 0.2, "alpha_u": 0.2, "eta": 1.5}, "alpha"),
    ({"model": "microfacet", "alpha_u": 0.2, "eta": 1.5}, "alpha_v"),
    ({"model": "microfacet", "eta": 1.5}, "alpha"),
    ({"model": "microfacet", "alpha": 2.0, "eta": 1.5}, "alpha"),
    ({"model": "microfacet", "alpha": 0.1, "distribution": "phong", "eta": 1.5}, "distribution"),
    ({"model": "cook-torrance", "ks": 0.8, "ka": 0.3}, "ks"),
    ({"model": "cook-torrance", "m": [0.1, 0.2], "weights": [1.0]}, "weights"),
    ({"model": "cook-torrance", "m": [0.1, 0.2], "weights": [0.6, 0.6]}, "weights"),
    ({"model": "blinn-torrance-sparrow", "distribution": "beckmann"}, "distribution"),
    ({"model": "blinn-torrance-sparrow", "m": 0.0}, "m"),
])
def test_invalid_specs_name_the_field(spec, field):
    with pytest.raises(ValueError, match=rf"\.{field}\b"):
        models.from_spec(spec)


def test_defaults_and_named_materials():
    b = models.from_spec({"model": "microfacet", "alpha": 0.2})  # default ior: Cu
    assert b.fresnel.mode == optics.TABLE
    wo = np.array([[0.0, 0.0, 1.0]])
    f0 = b.fresnel(np.ones(1))[0]
    assert np.all((f0 > 0.4) & (f0 < 1.0)) and f0[0] > f0[2]  # copper: red > blue
    ct = models.from_spec({"model": "cook-torrance"})
    assert ct.ks == 1.0 and ct.ka == 0.0 and np.all(ct.diffuse == 0)
    assert np.all(ct.eval(wo, wo) > 0)
    bts = models.from_spec({"model": "blinn-torrance-sparrow", "kd": 0.8, "ks": 0.5})
    assert not bts.energy_conserving
    assert models.from_spec({"model": "blinn-torrance-sparrow", "kd": 0.5, "ks": 0.5}).energy_conserving
