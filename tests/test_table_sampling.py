"""Importance sampling of half-angle tables (tabulate.sampling).

Materials: 90x90x180 tables baked from Lambert, GGX alpha 0.03 and 0.3 (copper), Cook-Torrance
copper, and MERL files made from the 12 real materials (tests/merl_data.py). What is proven:

* the chi-square test (tests/chi2.py: samples against the adaptive quadrature of ``pdf``)
  passes; the analytic tables at theta_o = 0, 0.5, 30, 60, 80 deg; each MERL material at one
  of those angles, rotating so every angle is covered by two or more materials, and chrome
  at all five (``BRDF_FULL_SAMPLING_TESTS=1`` runs all 12 x 5);
* sampling efficiency eta = E[w]^2 / E[w^2] of the weight's luminance over theta_o in
  {0, 30, 60, 80}: median >= 0.9 and minimum >= 0.7 for every material (recorded beside
  cosine sampling's eta, which is below 0.05 for chrome);
* the sampler's albedo agrees with an independent quadrature of ``eval``;
* ``pdf(sample.wi) == sample.pdf``, ``weight == eval cos / pdf``, failed samples pdf 0 and
  weight 0, nothing NaN on adversarial input, zero probability where nothing is measured.

The quadrature of the chi-square test uses up to 256 panels of order 7 per cell (with the
harness's defaults, 64 panels of order 5, the quadrature under-resolves chrome's and
blue-acrylic's peaks: unconverged cells, or a pdf integral 1e-4 short of the success rate).
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from brdf import tabulate
from brdf.models import frame, warps
from brdf.models.halfdiff import to_halfdiff
from brdf.tabulate import metrics
from brdf.tabulate.sampling import sampler as sampling
from brdf.tabulate.neural.nbrdf import MATERIALS

from chi2 import chi2_test, sidak
from merl_data import merl_file

CU = {"eta": [0.27, 0.68, 1.22], "k": [3.6, 2.6, 2.3]}
ANALYTIC = {
    "lambert": {"model": "lambert"},
    "ggx-0.03": {"model": "microfacet", "distribution": "ggx", "alpha": 0.03, **CU},
    "ggx-0.3": {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, **CU},
    "cook-torrance-cu": {"model": "cook-torrance", "m": 0.2, "ior": "Cu", "rho": [0, 0, 0], "ks": 1},
}
MATERIAL_NAMES = tuple(ANALYTIC) + tuple(MATERIALS)
THETAS = (0.0, 0.5, 30.0, 60.0, 80.0)
FULL = os.environ.get("BRDF_FULL_SAMPLING_TESTS") == "1"


def _chi2_angles(name):
    if name in ANALYTIC or name == "chrome" or FULL:
        return THETAS
    return (THETAS[MATERIALS.index(name) % 5],)


CHI2_PARAMS = [pytest.param(m, t, id=f"{m}-th{t:g}") for m in MATERIAL_NAMES for t in _chi2_angles(m)]
LEVEL = sidak(0.01, len(CHI2_PARAMS) + 1)
_tables: dict = {}


def direction(theta_deg, phi_deg=0.0):
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


@pytest.fixture(scope="session")
def table_of(tmp_path_factory):
    """name -> 90x90x180 table (baked analytic source or a MERL file), made once per session."""

    def get(name):
        if name not in _tables:
            if name in ANALYTIC:
                _tables[name] = tabulate.bake(ANALYTIC[name], shape=(90, 90, 180), error_pairs=0)
            else:
                _tables[name] = tabulate.load(merl_file(tmp_path_factory, name))
        return _tables[name]

    return get


# -- the chi-square test -------------------------------------------------------------------
@pytest.mark.parametrize("name, theta", CHI2_PARAMS)
def test_chi2(table_of, name, theta):
    r = chi2_test(table_of(name), direction(theta, 25.0), 200_000, seed=int(10 * theta) + 1,
                  order=7, max_sub=256)
    assert r.passed(LEVEL), f"{name} at theta_o={theta}:\n" + r.report(LEVEL)


def test_chi2_small_linear_map_single_channel():
    """Another grid: 16x24x32, linear theta_h mapping, one channel."""
    t = tabulate.bake({"model": "microfacet", "alpha": 0.2, "eta": 1.5, "k": 0.0, "wavelengths": [550.0]},
                      shape=(16, 24, 32), theta_h="linear", error_pairs=0)
    assert sampling.structure_for(t).nbytes <= t.values.nbytes
    r = chi2_test(t, direction(45.0, 10.0), 200_000, seed=6, order=7, max_sub=256)
    assert r.passed(LEVEL), r.report(LEVEL)


# -- efficiency ----------------------------------------------------------------------------
def _eta(y):
    m2 = float(np.mean(y * y))
    return float(np.mean(y)) ** 2 / m2 if m2 > 0 else 0.0


@pytest.mark.parametrize("name", MATERIAL_NAMES)
def test_sampling_efficiency(table_of, name, record_property):
    t = table_of(name)
    rng = np.random.default_rng(7)
    n = 1 << 16
    eta, eta_cos = [], []
    for theta in (0.0, 30.0, 60.0, 80.0):
        wo = np.broadcast_to(direction(theta, 40.0), (n, 3))
        u = rng.random((n, 3))
        eta.append(_eta(metrics.luminance(t.sample(wo, u).weight)))
        wi = warps.sample_cosine_hemisphere(u[:, 1:])
        eta_cos.append(_eta(metrics.luminance(t.eval(wi, wo)) * np.pi))  # cosine sampling
    record_property("eta", eta)
    record_property("eta_cosine", eta_cos)
    print(f"{name}: eta {np.round(eta, 3).tolist()}, cosine sampling {np.round(eta_cos, 4).tolist()}")
    assert np.median(eta) >= 0.9 and min(eta) >= 0.7, f"{name}: eta {eta} (cosine {eta_cos})"
    if name == "chrome":
        assert max(eta_cos) < 0.05, f"chrome under cosine sampling: eta {eta_cos}"


# -- albedo against quadrature of eval -----------------------------------------------------
def quadrature_albedo(brdf, wo, nh=90, panels_per_bin=2, order=4, n_phi=256):
    """int f cos(theta_i) dwi by Gauss-Legendre in s = sqrt(theta_h / (pi/2)) on panels whose
    edges include the table's theta_h bin centres (where its lookup has kinks), periodic
    trapezoid in phi_h; wi = 2 (wo.h) h - wo, dwi = 4 (wo.h) dwh."""
    x, w = np.polynomial.legendre.leggauss(order)
    centres = (np.arange(nh) + 0.5) / nh
    edges = np.unique(np.concatenate([[0.0, 1.0], centres]))
    fine = np.concatenate([np.linspace(a, b, panels_per_bin + 1)[:-1] for a, b in zip(edges[:-1], edges[1:])]
                          + [[1.0]])
    a, b = fine[:-1, None], fine[1:, None]
    s = (a + (b - a) * 0.5 * (x + 1.0)).ravel()
    ws = ((b - a) * 0.5 * w).ravel()
    theta = 0.5 * np.pi * s * s
    wt = ws * np.pi * s * np.sin(theta)
    phi = (np.arange(n_phi) + 0.5) * (2 * np.pi / n_phi)
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    h = frame.spherical_direction(tt.ravel(), pp.ravel())
    wh = np.repeat(wt, n_phi) * (2 * np.pi / n_phi)
    woh = h @ wo
    wi = 2.0 * woh[:, None] * h - wo
    keep = (woh > 0) & (wi[:, 2] > 0)
    f = brdf.eval(wi[keep], wo)
    return (f * (wi[keep, 2] * wh[keep] * 4.0 * woh[keep])[:, None]).sum(axis=0)


@pytest.mark.parametrize("name", MATERIAL_NAMES)
def test_albedo_matches_quadrature(table_of, name):
    t = table_of(name)
    wo = np.stack([direction(th, 15.0) for th in (0.0, 60.0, 80.0)])
    a, err = t.albedo(wo, n=1 << 16, seed=3, return_error=True)
    for j in range(wo.shape[0]):
        q = quadrature_albedo(t, wo[j])
        q2 = quadrature_albedo(t, wo[j], panels_per_bin=3, order=5, n_phi=384)
        qerr = np.abs(q - q2) + 1e-4 * np.abs(q2)
        assert np.all(np.abs(a[j] - q2) <= 5 * err[j] + 2 * qerr), (
            f"{name} wo={wo[j]}: sampler {a[j]} +- {err[j]}, quadrature {q2} (+- {qerr})")


# -- interface contract --------------------------------------------------------------------
def _random_views(rng, n):
    theta = np.concatenate([[0.0, 0.0, 89.9, 89.999], rng.uniform(0, 90, n - 4)])
    phi = rng.uniform(-180, 180, n)
    return np.stack([direction(t, p) for t, p in zip(theta, phi)])


@pytest.mark.parametrize("name", ["chrome", "ggx-0.03", "lambert"])
@pytest.mark.parametrize("interpolation", ["linear", "nearest"])
def test_sample_pdf_weight_consistency(table_of, name, interpolation):
    t = table_of(name).with_interpolation(interpolation)
    rng = np.random.default_rng(11)
    n = 200_000
    wo = _random_views(rng, n)
    s = t.sample(wo, rng.random((n, 3)))
    assert np.all(np.isfinite(s.wi)) and np.all(np.isfinite(s.pdf)) and np.all(np.isfinite(s.weight))
    ok = s.pdf > 0
    assert ok.mean() > 0.99
    assert np.all(s.weight[~ok] == 0) and np.all(s.wi[~ok] == [0.0, 0.0, 1.0])
    assert np.all(s.wi[ok, 2] > 0) and np.all(s.weight >= 0)
    np.testing.assert_allclose(np.linalg.norm(s.wi, axis=1), 1.0, rtol=1e-14)
    np.testing.assert_allclose(t.pdf(s.wi[ok], wo[ok]), s.pdf[ok], rtol=1e-9)
    f = t.eval(s.wi[ok], wo[ok])
    np.testing.assert_allclose(s.weight[ok], f * (s.wi[ok, 2] / s.pdf[ok])[:, None], rtol=1e-9, atol=1e-300)


@pytest.mark.parametrize("interpolation", ["linear", "nearest"])
def test_weights_across_blocks_of_samples_are_the_lookup(table_of, interpolation):
    """The weight pass (blocks of 256 samples in its linear form) gives each sample
    eval(wi, wo) cos(theta_i) / pdf, bit for bit, at batch sizes around the block's,
    with invalid rows among them and a broadcast wo."""
    t = table_of("chrome").with_interpolation(interpolation)
    rng = np.random.default_rng(13)
    for n in (1, 7, 255, 256, 257, 600):
        wo = _random_views(rng, max(n, 4))[:n]
        u = rng.random((n, 3))
        wo[5::11] = np.nan
        for view, uni in ((wo, u), (wo[:1], u)):
            s = t.sample(view, uni)
            ok = s.pdf > 0
            assert np.all(s.weight[~ok] == 0)
            v = np.broadcast_to(view, (n, 3))[ok]
            want = t.eval(s.wi[ok], v) * (s.wi[ok, 2] / s.pdf[ok])[:, None]
            assert s.weight[ok].tobytes() == want.tobytes()


def test_adversarial_input_never_nan(table_of):
    t = table_of("chrome")
    bad_wo = np.array([[np.nan, 0, 1], [np.inf, 0, 1], [0, 0, 0], [1, 0, 0], [0, 0, -1],
                       [1e300, 1e300, 1e300], [1e-300, 0, 1e-300], [0, 0, 1], [0, 0, 1]])
    u = np.array([[0.5] * 3] * 7 + [[np.nan, 0.5, 0.5], [1.0, 0.2, 1.0]])
    s = t.sample(bad_wo, u)
    assert np.all(np.isfinite(s.pdf)) and np.all(np.isfinite(s.weight)) and np.all(np.isfinite(s.wi))
    assert np.all(s.pdf[:5] == 0) and np.all(s.weight[:5] == 0) and s.pdf[7] == 0
    assert s.pdf[8] > 0  # u = 1 is clamped into [0, 1)
    # extreme uniforms and both broadcasts
    u = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.999999, 0.0, 1.0], [0.5, 1 - 1e-17, 1e-300]])
    s = t.sample(direction(30.0), u)
    assert s.pdf.shape == (4,) and np.all(np.isfinite(s.weight))
    s = t.sample(np.stack([direction(10.0), direction(70.0)]), [0.3, 0.6, 0.9])
    assert s.wi.shape == (2, 3)
    wi = np.array([[0, 0, 1.0], [1, 0, 0], [0.3, 0.2, -0.5], [np.nan, 0, 1], [0, 0, 0]])
    p = t.pdf(wi, direction(45.0))
    assert p[0] > 0 and np.all(p[1:] == 0)
    with pytest.raises(ValueError):
        t.sample(np.zeros((3, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError):
        t.pdf(np.zeros((3, 3)), np.zeros((2, 3)))


@pytest.mark.parametrize("interpolation", ["linear", "nearest"])
def test_not_measured_gets_zero_probability(interpolation):
    """Bins with theta_d >= 45 deg marked not measured: no sample lands where the lookup has
    no measured neighbour, and pdf is 0 there (theta_d from models.halfdiff, independently)."""
    base = tabulate.bake({"model": "lambert"}, shape=(16, 16, 32), error_pairs=0)
    v = np.array(base.values)
    v[:, 8:] = -1.0
    t = tabulate.HalfAngleTable(v, interpolation=interpolation)
    margin = 0.0 if interpolation == "nearest" else 0.5 * 90.0 / 16  # half a bin of support
    rng = np.random.default_rng(2)
    n = 100_000
    for theta in (0.0, 40.0, 75.0):
        wo = np.broadcast_to(direction(theta, 20.0), (n, 3))
        s = t.sample(wo, rng.random((n, 3)))
        ok = s.pdf > 0
        td = np.degrees(to_halfdiff(s.wi[ok], wo[ok])[2])
        assert td.max() <= 45.0 + margin + 1e-9
        wi = frame.spherical_direction(np.radians(rng.uniform(0, 90, n)), rng.uniform(0, 2 * np.pi, n))
        far = np.degrees(to_halfdiff(wi, wo)[2]) > 45.0 + margin + 1e-6
        assert far.any() or theta == 0.0  # at normal view theta_d = theta_h <= 45 deg
        assert np.all(t.pdf(wi[far], wo[far]) == 0)
        assert np.all(t.pdf(wi[~far & (np.degrees(to_halfdiff(wi, wo)[2]) < 44.0)],
                            wo[~far & (np.degrees(to_halfdiff(wi, wo)[2]) < 44.0)]) > 0)


def test_black_table_falls_back_to_cosine():
    t = tabulate.HalfAngleTable(np.zeros((8, 8, 16, 3)))
    st = sampling.structure_for(t)
    assert st.empty_slices == st.resolution[0]
    n = 10_000
    s = t.sample(np.broadcast_to(direction(50.0), (n, 3)), np.random.default_rng(0).random((n, 3)))
    assert np.all(s.weight == 0) and np.all(np.isfinite(s.pdf)) and (s.pdf > 0).mean() > 0.95
    assert np.all(t.albedo(direction(50.0), n=1000) == 0)


def test_structure_is_lazy_cached_and_small(table_of):
    t = tabulate.bake({"model": "lambert"}, shape=(90, 90, 180), error_pairs=0)
    assert "_sampling" not in t.__dict__
    t.pdf(direction(10.0), direction(20.0))
    st = sampling.structure_for(t)
    assert st is sampling.structure_for(t) and st.interpolation == "linear"
    assert st.resolution == (sampling.DEFAULT_SLICES, sampling.DEFAULT_N_V, sampling.DEFAULT_N_PHI)
    assert st.nbytes <= 2 * t.values.nbytes
    assert st.nbytes == sampling.structure_bytes(*st.resolution)  # the sizing rule's count
    near = t.with_interpolation("nearest")
    assert sampling.structure_for(near) is not st and sampling.structure_for(near).interpolation == "nearest"
    small = tabulate.bake({"model": "lambert"}, shape=(8, 8, 16), error_pairs=0)
    assert sampling.structure_for(small).nbytes <= small.values.nbytes


def test_normal_view_is_radially_symmetric(table_of):
    """At theta_o = 0 phi_o is undefined: the slice there must not prefer any azimuth."""
    t = table_of("ggx-0.3")
    n = 400_000
    s = t.sample(np.broadcast_to([0.0, 0.0, 1.0], (n, 3)), np.random.default_rng(4).random((n, 3)))
    phi = np.arctan2(s.wi[:, 1], s.wi[:, 0])
    counts, _ = np.histogram(phi, bins=16, range=(-np.pi, np.pi))
    expected = n / 16
    assert np.sum((counts - expected) ** 2 / expected) < 45  # chi2, 15 dof, p ~ 1e-4


@pytest.mark.parametrize("slices", [2, 4, 32, 100])
def test_slice_index_table_finds_the_neighbouring_slices(slices):
    """The kernels' slice choice (index table over cos theta_o, then a forward walk)
    against a search written from its definition: s0 the last slice whose cosine is
    >= cos theta_o, t linear in the cosine, the last slice alone beyond it."""
    from brdf.tabulate.sampling import kernels as sk

    nodes = sampling.slice_angles(slices)
    SN, SG = sampling.slice_table(nodes)
    c = np.cos(nodes)
    oz = np.concatenate([np.linspace(0.0, 1.0, 20001), c, np.nextafter(c, 2.0), np.nextafter(c, -1.0),
                         [1e-300, 5e-324, 1.0]])
    for z in oz[(oz >= 0) & (oz <= 1)]:
        s0, s1, t = sk._slice(z, SN, SG)
        if z <= c[-1]:
            assert (s0, s1, t) == (slices - 1, slices - 1, 0.0)
            continue
        lo = min(int(np.nonzero(c >= z)[0].max()), slices - 2)
        assert (s0, s1) == (lo, lo + 1), z
        assert t == pytest.approx(np.clip((c[lo] - z) / (c[lo] - c[lo + 1]), 0, 1), abs=1e-12)
    assert sk._slice(1.0, SN, SG) == (0, 1, 0.0)  # normal view: the first slice alone
    assert sk._slice(np.nan, SN, SG)[:2] == (slices - 1, slices - 1)
