"""Fresnel reflectance (brdf.models.fresnel, compiled) against independent references.

* a slow scalar reference written from the Fresnel equations with ``cmath``: s- and
  p-polarised amplitudes from Snell's law, the root of cos(theta_t) picked so that the
  transmitted wave decays;
* the closed form at normal incidence;
* the real-arithmetic form for absorbing media in terms of a^2, b^2 (as in Born & Wolf,
  Principles of Optics, ch. 14), written separately;
* Cook & Torrance's real-index form for k = 0;
* the numpy formulas of ``tests/reference_fresnel.py`` over whole arrays.
"""

import cmath
import math
import warnings

import numpy as np
import pytest

import reference_fresnel as ref
from brdf.models import fresnel as fr
from brdf.models import optics


def reflectance_ref(cos_i: float, n: complex) -> float:
    """Unpolarised reflectance from vacuum onto index n (scalar, cmath)."""
    sin_i = math.sqrt(max(0.0, 1.0 - cos_i * cos_i))
    sin_t = sin_i / n  # Snell's law
    cos_t = cmath.sqrt(1.0 - sin_t * sin_t)
    # physical branch: the transmitted wave exp(i n k0 cos_t z) decays into the medium
    nc = n * cos_t
    if nc.imag < 0 or (nc.imag == 0 and nc.real < 0):
        cos_t = -cos_t
    r_s = (cos_i - n * cos_t) / (cos_i + n * cos_t)
    r_p = (n * cos_i - cos_t) / (n * cos_i + cos_t)
    return 0.5 * (abs(r_s) ** 2 + abs(r_p) ** 2)


def reflectance_born_wolf(cos_i: float, n: float, k: float) -> float:
    """Born & Wolf's real form for n + i k (cos_i in (0, 1])."""
    s2 = 1.0 - cos_i * cos_i
    u = n * n - k * k - s2
    root = math.sqrt(u * u + 4.0 * n * n * k * k)
    a = math.sqrt(0.5 * (root + u))  # a^2 + b^2 = root
    rs = (root - 2 * a * cos_i + cos_i**2) / (root + 2 * a * cos_i + cos_i**2)
    st = s2 / cos_i  # sin theta tan theta
    rp = rs * (root - 2 * a * st + st * st) / (root + 2 * a * st + st * st)
    return 0.5 * (rs + rp)


# copper (Johnson & Christy, 650 nm and 450 nm), silver, gold, aluminium, tungsten, a
# dielectric, dielectrics below 1, extreme absorption, and indices next to 1
INDICES = [
    (0.238, 3.626), (1.240, 2.393), (0.05, 4.483), (0.43, 2.455), (1.2, 7.26), (3.5, 2.7),
    (1.5, 0.0), (2.4, 0.0), (0.75, 0.0), (1 / 1.5, 0.0), (0.2, 0.0), (0.5, 0.1),
    (0.5, 100.0), (1.0, 100.0), (5.0, 100.0), (100.0, 0.0), (100.0, 100.0), (0.001, 0.0),
    (1.0 + 1e-6, 0.0), (1.0 - 1e-6, 0.0), (1.0 + 1e-6, 1e-6), (1.0, 1e-3),
]
COS = np.r_[np.linspace(1e-3, 1.0, 200), [1e-3, 0.01, 0.1, 0.5, 0.999999, 1.0]]


@pytest.mark.parametrize("n,k", INDICES)
def test_conductor_matches_scalar_reference(n, k):
    got = fr.conductor(COS, [n], [k])[:, 0]
    ref = np.array([reflectance_ref(c, complex(n, k)) for c in COS])
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-13)


@pytest.mark.parametrize("n,k", [(0.238, 3.626), (1.240, 2.393), (0.05, 4.483), (1.2, 7.26), (3.5, 2.7),
                                 (0.5, 100.0), (1.5, 0.0), (1.5, 0.5)])
def test_conductor_matches_born_wolf_real_form(n, k):
    got = fr.conductor(COS, [n], [k])[:, 0]
    ref = np.array([reflectance_born_wolf(c, n, k) for c in COS])
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12)


def test_normal_incidence_closed_form(rng):
    n = np.r_[rng.uniform(1e-3, 10.0, 200), [0.238, 1.0, 1.5]]
    k = np.r_[rng.uniform(0.0, 100.0, 200), [3.626, 0.0, 0.0]]
    expect = ((n - 1) ** 2 + k**2) / ((n + 1) ** 2 + k**2)
    np.testing.assert_allclose(fr.conductor(np.ones(1), n, k)[0], expect, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(fr.normal_incidence(n, k), expect, rtol=1e-14)


@pytest.mark.parametrize("eta", [1.0 + 1e-9, 1.0001, 1.33, 1.5, 2.42, 4.0, 10.0, 100.0])
def test_exact_equals_cook_torrance_for_real_index(eta):
    c = np.linspace(0.0, 1.0, 1001)
    np.testing.assert_allclose(fr.conductor(c, [eta], [0.0]), fr.dielectric(c, [eta]),
                               rtol=1e-10, atol=1e-14)


def test_range_and_grazing_incidence(rng):
    n = rng.uniform(1e-3, 100.0, 300)
    k = np.where(rng.random(300) < 0.3, 0.0, rng.uniform(0.0, 100.0, 300))
    c = np.r_[0.0, rng.random(500), 1.0]
    f = fr.conductor(c, n, k)
    assert np.all(np.isfinite(f)) and f.min() >= 0.0 and f.max() <= 1.0
    np.testing.assert_allclose(f[0], 1.0, atol=1e-12)  # F(grazing) = 1
    # next to grazing F tends to 1 continuously
    assert np.all(fr.conductor(np.array([1e-9]), n, k) > 1.0 - 1e-6)


def test_no_interface_reflects_nothing():
    c = np.r_[0.0, 1e-12, np.linspace(0, 1, 11)]
    np.testing.assert_array_equal(fr.conductor(c, [1.0], [0.0]), 0.0)


@pytest.mark.parametrize("eta", [1 / 1.5, 1 / 1.33, 0.2])
def test_total_internal_reflection(eta):
    c = np.linspace(0.0, 1.0, 2001)
    f = fr.conductor(c, [eta], [0.0])[:, 0]
    c_crit = math.sqrt(1.0 - eta * eta)  # sin theta_c = eta
    tir = c < c_crit - 1e-9
    np.testing.assert_allclose(f[tir], 1.0, atol=1e-12)
    assert np.all(f[c > c_crit + 1e-3] < 1.0)
    np.testing.assert_allclose(f, fr.dielectric(c, [eta])[:, 0], atol=1e-12)


def test_no_floating_point_warnings(rng):
    n = np.r_[1.0, 1.0 + 1e-15, 1e-3, 0.5, 100.0, rng.uniform(1e-3, 100.0, 50)]
    k = np.r_[0.0, 0.0, 0.0, 100.0, 100.0, rng.uniform(0.0, 100.0, 50)]
    c = np.r_[0.0, 1e-300, 1e-12, 1.0, -1.0, 2.0, rng.random(100)]
    with warnings.catch_warnings(), np.errstate(divide="raise", invalid="raise", over="raise"):
        warnings.simplefilter("error")
        for f in (fr.conductor(c, n, k), fr.dielectric(c, n), fr.schlick(c, fr.normal_incidence(n, k))):
            assert np.all(np.isfinite(f))


def test_schlick_end_points():
    f0 = np.array([0.04, 0.5, 0.95])
    s = fr.schlick(np.array([0.0, 1.0]), f0)
    np.testing.assert_allclose(s[0], 1.0)
    np.testing.assert_allclose(s[1], f0)


# -- the compiled formulas against the numpy references -------------------------------------
COS_EDGES = np.r_[0.0, 5e-324, 1e-300, 1e-12, 1e-6, 0.5, 1 - 1e-16, 1.0, -1.0, 2.0, np.nan, np.inf, -np.inf]


def test_compiled_formulas_equal_the_numpy_references(rng):
    eta = np.r_[[n for n, _ in INDICES], rng.uniform(1e-3, 100.0, 40)]
    k = np.r_[[kk for _, kk in INDICES], np.where(rng.random(40) < 0.3, 0.0, rng.uniform(0.0, 100.0, 40))]
    c = np.r_[COS_EDGES, rng.random(500)]
    np.testing.assert_allclose(fr.conductor(c, eta, k), ref.conductor(c, eta, k), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(fr.dielectric(c, eta), ref.dielectric_cook_torrance(c, eta), rtol=1e-12, atol=1e-15)
    f0 = fr.normal_incidence(eta, k)
    np.testing.assert_allclose(fr.schlick(c, f0), ref.schlick(np.nan_to_num(c, nan=0.0), f0), rtol=1e-13, atol=1e-15)
    f = optics.Fresnel(eta=eta, k=k)
    np.testing.assert_allclose(f(c), ref.exact(c, eta, k), rtol=1e-12, atol=1e-15)


def test_table_mode_interpolates_linearly(rng):
    tab = rng.random((17, 3))
    c = np.r_[COS_EDGES, rng.random(300), np.linspace(0, 1, 17)]
    np.testing.assert_allclose(optics.Fresnel(table=tab)(c), ref.table(c, tab), rtol=1e-14, atol=1e-15)


def test_block_form_equals_the_row_form(rng):
    """The model kernels' block form (one channel over many cosines, the loop they vectorise)
    gives the row form bit for bit, in both modes, and says which channels repeat an index."""
    from brdf.models.kernels import fresnel as kf

    eta = np.r_[[n for n, _ in INDICES], 1.5, 1.5, 0.2]
    k = np.r_[[kk for _, kk in INDICES], 0.0, 0.0, 3.9]
    c = np.r_[COS_EDGES, rng.random(300), np.linspace(0, 1, 17)]
    tab = rng.random((17, eta.size))
    for mode, table in ((kf.EXACT, kf.no_table(eta.size)), (kf.TABLE, tab)):
        rows = np.empty((c.size, eta.size))
        kf.reflectance_rows(c, mode, eta, k, table, rows)
        block = np.empty(c.size)
        for j in range(eta.size):
            kf.reflectance_block(c, c.size, mode, eta, k, table, j, block)
            assert np.array_equal(block, rows[:, j]), (mode, eta[j], k[j])
    repeats = [kf.repeats_channel(kf.EXACT, eta, k, j) for j in range(eta.size)]
    assert [j for j, r in enumerate(repeats) if r] == [eta.size - 2]
    assert not any(kf.repeats_channel(kf.TABLE, eta, k, j) for j in range(eta.size))
