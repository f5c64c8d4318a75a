"""Importance sampling of anisotropic BRDFs (tabulate.sampling.anisotropic), guided by eval.

Materials: anisotropic GGX on copper (alpha_u 0.1, alpha_v 0.4), Ward brushed steel and
Ashikhmin-Shirley satin (the catalog's ``steel-brushed-ward`` and ``satin-ashikhmin-shirley``
specs), each guiding its own sampler. What is proven:

* the chi-square test (tests/chi2.py) passes at theta_o 0, 30, 60, 80 deg and three phi_o
  each (20, 135, 260 deg: three quadrants, none on a node), at the default resolution, and
  with the orthotropic fold in all four quadrants;
* sampling efficiency eta = E[w]^2 / E[w^2] of the weight's luminance over those views:
  median >= 0.95 and minimum >= 0.85 per material (the issue's targets);
* the guided sampler's albedo agrees with an adaptive quadrature of f cos over the hemisphere;
* the orthotropic fold: its pdf equals the unfolded sampler's (same nodes) on random pairs
  in every quadrant, an asymmetric BRDF is refused, and the asymmetry measure finds it;
* ``pdf(sample.wi) == sample.pdf`` (1e-9 relative), ``weight == eval cos / pdf``, failed samples
  wi = +z, pdf 0 and weight 0, nothing NaN on adversarial input, no numpy warnings.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from brdf import models
from brdf.models.base import BRDF
from brdf.tabulate import metrics
from brdf.tabulate.sampling import anisotropic as an

from chi2 import chi2_test, equator_domain, integrate_pdf, sidak

SPECS = {
    "ggx-aniso-cu": {"model": "microfacet", "distribution": "ggx", "alpha_u": 0.1, "alpha_v": 0.4, "ior": "Cu"},
    "steel-brushed-ward": {"model": "ward", "rho_d": 0.05, "rho_s": 0.3, "alpha_x": 0.05, "alpha_y": 0.25},
    "satin-ashikhmin-shirley": {"model": "ashikhmin-shirley", "rd": [0.4, 0.1, 0.2], "rs": 0.1,
                                "nu": 10.0, "nv": 200.0},
}
THETAS = (0.0, 30.0, 60.0, 80.0)
PHIS = (20.0, 135.0, 260.0)
VIEWS = [(t, p) for t in THETAS for p in PHIS]
ORTHO_VIEWS = ((45.0, 30.0), (70.0, 120.0), (30.0, 200.0), (80.0, 290.0))
#: the orthotropic tests' resolution: 22.5 deg phi_o columns, as the unfolded (S, 16, ...)
ORTHO_RES = (8, 5, 64, 64)
GENERAL_RES = (8, 16, 64, 64)

CHI2_PARAMS = [pytest.param(m, t, p, id=f"{m}-th{t:g}-ph{p:g}") for m in SPECS for t, p in VIEWS]
LEVEL = sidak(0.01, len(CHI2_PARAMS) + len(ORTHO_VIEWS) + 1)
_cache: dict = {}


def direction(theta_deg, phi_deg=0.0):
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


def guided(name, resolution=None, symmetry="general"):
    """GuidedBRDF of a material at a resolution, built once per session."""
    key = (name, resolution, symmetry)
    if key not in _cache:
        src = models.from_spec(SPECS[name])
        _cache[key] = an.GuidedBRDF(src, an.build(src, resolution, symmetry=symmetry))
    return _cache[key]


class Skewed(BRDF):
    """A positive BRDF that is not even in x: f = (1 + 0.9 wi_x wo_y) / pi (pdf exactness does
    not need symmetry or reciprocity)."""

    name = "test-skewed"
    channels = 1

    def _eval(self, wi, wo):
        return ((1.0 + 0.9 * wi[:, 0] * wo[:, 1]) / np.pi)[:, None]


class Black(BRDF):
    name = "test-black"
    channels = 3

    def _eval(self, wi, wo):
        return np.zeros((wi.shape[0], 3))


def _eta(y):
    m2 = float(np.mean(y * y))
    return float(np.mean(y)) ** 2 / m2 if m2 > 0 else 0.0


# -- the chi-square test -------------------------------------------------------------------
@pytest.mark.parametrize("name, theta, phi", CHI2_PARAMS)
def test_chi2(name, theta, phi):
    g = guided(name)
    r = chi2_test(g, direction(theta, phi), 200_000, seed=int(10 * theta + phi) + 1, order=7, max_sub=256)
    assert r.passed(LEVEL), f"{name} at theta_o={theta}, phi_o={phi}:\n" + r.report(LEVEL)


@pytest.mark.parametrize("theta, phi", ORTHO_VIEWS)
def test_chi2_orthotropic_fold(theta, phi):
    g = guided("ggx-aniso-cu", ORTHO_RES, "orthotropic")
    r = chi2_test(g, direction(theta, phi), 200_000, seed=int(theta + phi), order=7, max_sub=256)
    assert r.passed(LEVEL), f"orthotropic at theta_o={theta}, phi_o={phi}:\n" + r.report(LEVEL)


def test_chi2_asymmetric_brdf():
    """An exact pdf needs no symmetry: a BRDF odd in x under the general sampler."""
    s = Skewed()
    g = an.GuidedBRDF(s, an.build(s, (4, 6, 16, 16)))
    r = chi2_test(g, direction(50.0, 100.0), 200_000, seed=5)
    assert r.passed(LEVEL), r.report(LEVEL)


# -- efficiency ----------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(SPECS))
def test_sampling_efficiency(name, record_property):
    g = guided(name)
    rng = np.random.default_rng(7)
    n = 1 << 16
    eta = []
    for theta, phi in VIEWS:
        s = g.sample(np.broadcast_to(direction(theta, phi), (n, 3)), rng.random((n, 3)))
        eta.append(_eta(metrics.luminance(s.weight)))
    record_property("eta", eta)
    print(f"{name} {g.structure.resolution}: eta {np.round(eta, 3).tolist()}")
    assert np.median(eta) >= 0.95 and min(eta) >= 0.85, f"{name}: eta {eta}"


@pytest.mark.parametrize("name", list(SPECS))
def test_albedo_matches_quadrature(name):
    """The mean weight (luminance) against the adaptive cell quadrature of Y(f) cos theta_i
    over the hemisphere (the chi-square harness's integrator, binned about the mirror
    direction): independent of every sampler."""
    g = guided(name)
    for theta, phi in ((0.0, 0.0), (45.0, 70.0), (80.0, 200.0)):
        wo = direction(theta, phi)
        s = g.sample(np.broadcast_to(wo, (1 << 17, 3)), np.random.default_rng(3).random((1 << 17, 3)))
        y = metrics.luminance(s.weight)
        a, err = float(np.mean(y)), float(np.std(y)) / np.sqrt(len(y))

        def density(w):
            return metrics.luminance(g.brdf.eval(w, wo)) * np.maximum(w[:, 2], 0.0)

        cells, qerr, unconverged = integrate_pdf(density, equator_domain(wo), (40, 40), 1 << 20, order=7,
                                                 max_sub=256)
        q = float(cells.sum())
        assert unconverged == 0 and abs(a - q) <= 5 * err + float(qerr.sum()) + 1e-12, (
            f"{name} at theta_o={theta}: sampler {a} +- {err}, quadrature {q}")


# -- the orthotropic fold ------------------------------------------------------------------
def _random_pairs(rng, n):
    wi = rng.normal(size=(n, 3))
    wo = rng.normal(size=(n, 3))
    wi[:, 2] = np.abs(wi[:, 2])
    wo[:, 2] = np.abs(wo[:, 2])
    return wi, wo


@pytest.mark.parametrize("name", ["ggx-aniso-cu", "steel-brushed-ward"])
def test_orthotropic_fold_equals_the_unfolded_sampler(name):
    """The folded columns phi_o = 0, 22.5 .. 90 deg are 5 of the unfolded 16 (0, 22.5 ..
    337.5 deg), whose other columns are their mirror images for an orthotropic material: the
    two samplers are the same density, in every quadrant."""
    folded = guided(name, ORTHO_RES, "orthotropic").structure
    full = guided(name, GENERAL_RES).structure
    assert folded.nbytes < 0.35 * full.nbytes
    rng = np.random.default_rng(17)
    wi, wo = _random_pairs(rng, 20_000)
    np.testing.assert_allclose(folded.pdf(wi, wo), full.pdf(wi, wo), rtol=1e-8, atol=1e-12)
    # and the fold's own mirror relation, exactly
    for m in (np.array([-1.0, 1.0, 1.0]), np.array([1.0, -1.0, 1.0])):
        np.testing.assert_array_equal(folded.pdf(wi * m, wo * m), folded.pdf(wi, wo))


def test_orthotropic_fold_refuses_an_asymmetric_brdf():
    assert an.asymmetry(Skewed()) > 0.1
    for name in SPECS:
        assert an.asymmetry(models.from_spec(SPECS[name])) < 1e-12
    with pytest.raises(ValueError, match="not even in x and y"):
        an.build(Skewed(), (4, 3, 8, 8), symmetry="orthotropic")


# -- interface contract --------------------------------------------------------------------
def _random_views(rng, n):
    theta = np.concatenate([[0.0, 0.0, 89.0, 89.9, 89.999], rng.uniform(0, 90, n - 5)])
    phi = np.concatenate([[0.0, 90.0, 180.0, 270.0, 45.0], rng.uniform(-180, 180, n - 5)])
    return np.stack([direction(t, p) for t, p in zip(theta, phi)])


@pytest.mark.parametrize("symmetry", ["general", "orthotropic"])
@pytest.mark.parametrize("name", list(SPECS))
def test_sample_pdf_weight_consistency(name, symmetry):
    g = guided(name, ORTHO_RES if symmetry == "orthotropic" else GENERAL_RES, symmetry)
    rng = np.random.default_rng(11)
    n = 100_000
    wo = _random_views(rng, n)
    s = g.sample(wo, rng.random((n, 3)))
    assert np.all(np.isfinite(s.wi)) and np.all(np.isfinite(s.pdf)) and np.all(np.isfinite(s.weight))
    ok = s.pdf > 0
    assert ok.mean() > 0.97
    assert np.all(s.weight[~ok] == 0) and np.all(s.wi[~ok] == [0.0, 0.0, 1.0])
    assert np.all(s.wi[ok, 2] > 0) and np.all(s.weight >= 0)
    np.testing.assert_allclose(np.linalg.norm(s.wi, axis=1), 1.0, rtol=1e-14)
    np.testing.assert_allclose(g.pdf(s.wi[ok], wo[ok]), s.pdf[ok], rtol=1e-9)
    f = g.brdf.eval(s.wi[ok], wo[ok])
    np.testing.assert_allclose(s.weight[ok], f * (s.wi[ok, 2] / s.pdf[ok])[:, None], rtol=1e-12, atol=1e-300)


def test_adversarial_input_never_nan():
    g = guided("ggx-aniso-cu", GENERAL_RES)
    bad_wo = np.array([[np.nan, 0, 1], [np.inf, 0, 1], [0, 0, 0], [1, 0, 0], [0, 0, -1],
                       [1e300, 1e300, 1e300], [1e-300, 0, 1e-300], [0, 0, 1], [0, 0, 1]])
    u = np.array([[0.5] * 3] * 7 + [[np.nan, 0.5, 0.5], [1.0, 0.2, 1.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = g.sample(bad_wo, u)
        assert np.all(np.isfinite(s.pdf)) and np.all(np.isfinite(s.weight)) and np.all(np.isfinite(s.wi))
        assert np.all(s.pdf[:5] == 0) and np.all(s.weight[:5] == 0) and s.pdf[7] == 0
        assert np.all(s.wi[:5] == [0.0, 0.0, 1.0]) and np.all(s.wi[7] == [0.0, 0.0, 1.0])
        assert s.pdf[8] > 0  # u = 1 is clamped into [0, 1)
        u = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.999999, 0.0, 1.0], [0.5, 1 - 1e-17, 1e-300]])
        s = g.sample(direction(30.0, 200.0), u)
        assert s.pdf.shape == (4,) and np.all(np.isfinite(s.weight)) and np.all(np.isfinite(s.wi))
        s = g.sample(np.stack([direction(10.0), direction(70.0)]), [0.3, 0.6, 0.9])
        assert s.wi.shape == (2, 3)
        wi = np.array([[0, 0, 1.0], [1, 0, 0], [0.3, 0.2, -0.5], [np.nan, 0, 1], [0, 0, 0], [np.inf, 1, 1]])
        p = g.pdf(wi, direction(45.0, 300.0))
        assert p[0] > 0 and np.all(p[1:] == 0)
        assert np.all(g.pdf(direction(0.0), bad_wo[:5]) == 0)
    with pytest.raises(ValueError):
        g.sample(np.zeros((3, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError):
        g.pdf(np.zeros((3, 2)), np.zeros((3, 3)))


def test_black_brdf_falls_back_to_cosine():
    s = an.build(Black(), (16, 4, 64, 96))
    assert s.empty_nodes == 64
    g = an.GuidedBRDF(Black(), s)
    r = g.sample(direction(40.0, 10.0), np.random.default_rng(2).random((10_000, 3)))
    # (samples a neighbouring row sends below this view's horizon fail: about 2 % here)
    assert (r.pdf > 0).mean() > 0.95 and np.all(r.weight == 0)
    r = chi2_test(g, direction(40.0, 10.0), 100_000, seed=9)
    assert r.passed(LEVEL), r.report(LEVEL)


def test_build_arguments_and_structure():
    src = models.from_spec(SPECS["satin-ashikhmin-shirley"])
    for bad in ((4, 4, 8), (1, 4, 8, 8), (4, 4, 8, 2), "x", (4, None, 8, 8)):
        with pytest.raises(ValueError, match="resolution"):
            an.build(src, bad)
    with pytest.raises(ValueError, match="symmetry"):
        an.build(src, (4, 4, 8, 8), symmetry="isotropic")
    with pytest.raises(ValueError, match="defensive"):
        an.build(src, (4, 4, 8, 8), defensive=1.0)
    s = an.build(src, (4, 6, 8, 12))
    assert s.resolution == (4, 6, 8, 12) and s.build_seconds > 0
    assert s.FC.shape == (24, 9, 13, 2)
    assert s.nbytes == sum(a.nbytes for a in (s.theta_o, s.phi_o, s.SN, s.SG, s.VN, s.FC, s.T, s.M,
                                                 s.GV, s.GP, s.CS))
    assert an.build(src).resolution == an.DEFAULT_RESOLUTION
    assert an.build(src, symmetry="orthotropic").resolution == an.DEFAULT_RESOLUTION_ORTHOTROPIC
    np.testing.assert_allclose(an.phi_o_nodes(5, "orthotropic"), np.radians([0, 22.5, 45, 67.5, 90]))
    # each node's density is normalised over (v, phi_h): its running integral ends at 1
    np.testing.assert_allclose(s.M[:, -1], 1.0)
