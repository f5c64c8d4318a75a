"""Physical and interface invariants of every model case.

* reciprocity f(wi, wo) = f(wo, wi) (1e-9 relative; float32 representations looser, see
  ``model_cases.RECIPROCITY_RTOL``) and f >= 0, pdf >= 0 on random pairs;
* sampling consistency: ``weight = f cos(theta_i) / pdf`` and ``pdf(sample.wi) = sample.pdf``;
  failed samples carry weight 0;
* white furnace by quadrature: the directional albedo a(wo) = int f cos(theta_i) dwi is
  <= 1 for energy-conserving instances; models that declare ``energy_conserving = False``
  must show (and record) an albedo above 1 for one of their cases;
* int pdf dwi over the hemisphere <= 1, and equals the sampler's success fraction;
* ``brdf.albedo(wo)`` (the base-class Monte Carlo estimate) agrees with the quadrature within
  its own Monte Carlo error.

The quadrature integrates in half-vector coordinates: wi = 2 (wo.h) h - wo, dwi = 4 (wo.h) dwh,
with Gauss-Legendre nodes in s, theta_h = pi/2 s^2 (dense near the normal, where every
specular lobe's half vectors gather), and the periodic trapezoid rule in phi_h. It is checked
on Lambert (albedo exactly the reflectance) and on a Phong lobe with a closed-form albedo.
"""

from __future__ import annotations

import copy
import functools

import numpy as np
import pytest

import reference_frame as rf
from brdf import models
from brdf.models import frame

from model_cases import CASES, MEASURED, RECIPROCITY_RTOL, all_cases, build, direction, registered, viewing_angles

N_THETA_H, N_PHI_H = 256, 384
QUAD_TOL = 2e-4  # absolute tolerance on albedos computed by the quadrature

PARAMS = [
    pytest.param(case, theta, phi, id=f"{case.id}-th{theta:g}-ph{phi:g}")
    for case in all_cases()
    for theta, phi in viewing_angles(case)
]
CASE_PARAMS = [pytest.param(case, id=case.id) for case in all_cases()]


# -- half-vector quadrature ----------------------------------------------------------------
@functools.lru_cache(maxsize=4)
def _half_vector_nodes(n_theta, n_phi):
    x, w = np.polynomial.legendre.leggauss(n_theta)
    s, ws = 0.5 * (x + 1.0), 0.5 * w
    theta = 0.5 * np.pi * s * s
    w_theta = ws * np.pi * s * np.sin(theta)  # d theta = pi s ds, dwh = sin theta dtheta dphi
    phi = (np.arange(n_phi) + 0.5) * (2 * np.pi / n_phi)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    h = frame.spherical_direction(t.ravel(), p.ravel())
    wh = np.repeat(w_theta, n_phi) * (2 * np.pi / n_phi)
    return h, wh


def hemisphere_integrals(brdf, wo, n_theta=N_THETA_H, n_phi=N_PHI_H):
    """(int f cos(theta_i) dwi per channel (C,), int pdf dwi) over the upper hemisphere."""
    h, wh = _half_vector_nodes(n_theta, n_phi)
    wo = np.asarray(wo, dtype=np.float64)
    woh = h @ wo
    wi = 2.0 * woh[:, None] * h - wo
    keep = (woh > 0) & (wi[:, 2] > 0)
    wi, w = wi[keep], (wh * 4.0 * woh)[keep]
    f = brdf.eval(wi, wo)
    p = brdf.pdf(wi, wo)
    return (f * (wi[:, 2] * w)[:, None]).sum(axis=0), float((p * w).sum())


@functools.lru_cache(maxsize=None)
def _integrals(case_id, theta, phi):
    case = next(c for c in all_cases() if c.id == case_id)
    return hemisphere_integrals(build(case), direction(theta, phi))


# -- the quadrature itself -----------------------------------------------------------------
@pytest.mark.parametrize("theta", [0.0, 60.0, 85.0, 89.0])
def test_quadrature_lambert_albedo_is_exact(theta):
    brdf = models.from_spec({"model": "lambert", "albedo": [0.2, 0.5, 1.0]})
    a, p = hemisphere_integrals(brdf, direction(theta, 30.0))
    np.testing.assert_allclose(a, [0.2, 0.5, 1.0], atol=QUAD_TOL / 2)
    assert abs(p - 1.0) < QUAD_TOL / 2


def test_quadrature_phong_lobe_closed_form():
    """Empirical Phong lobe ks (r.wo)^n at normal view: albedo ks 2 pi / (n + 2) (closed form)."""
    if "phong" not in registered():
        pytest.skip("model 'phong' is not registered")
    for n in (1.0, 50.0, 2000.0):
        brdf = models.from_spec({"model": "phong", "kd": 0.0, "ks": 1.0, "n": n})
        a, _ = hemisphere_integrals(brdf, direction(0.0))
        np.testing.assert_allclose(a, 2 * np.pi / (n + 2), rtol=1e-5)


# -- pointwise invariants ------------------------------------------------------------------
def _random_pairs(rng, n):
    """Uniform pairs over the hemisphere, plus wi near the mirror of wo (inside the lobes)."""
    def uniform(k):
        z = rng.random(k)
        phi = 2 * np.pi * rng.random(k)
        r = np.sqrt(1 - z * z)
        return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)

    wo = uniform(2 * n)
    wi = uniform(2 * n)
    near = rf.reflect(wo[n:]) + 0.05 * rng.standard_normal((n, 3))
    near[:, 2] = np.abs(near[:, 2]) + 1e-3
    wi[n:] = near / np.linalg.norm(near, axis=1, keepdims=True)
    return wi, wo


@pytest.mark.parametrize("case", CASE_PARAMS)
def test_reciprocity_and_non_negativity(case):
    brdf = build(case)
    rng = np.random.default_rng(7)
    wi, wo = _random_pairs(rng, 4000)
    f_io, f_oi = brdf.eval(wi, wo), brdf.eval(wo, wi)
    assert f_io.shape == (wi.shape[0], brdf.channels)
    assert np.all(np.isfinite(f_io)) and np.all(f_io >= 0)
    scale = max(float(np.max(f_io)), 1e-300)
    rtol = RECIPROCITY_RTOL.get(case.model, 1e-9)
    np.testing.assert_allclose(f_io, f_oi, rtol=rtol, atol=rtol * 1e-4 * scale)
    p = brdf.pdf(wi, wo)
    assert p.shape == (wi.shape[0],) and np.all(np.isfinite(p)) and np.all(p >= 0)


@pytest.mark.parametrize("case, theta, phi", PARAMS)
def test_sample_weight_and_pdf_consistency(case, theta, phi):
    brdf = build(case)
    wo = direction(theta, phi)
    rng = np.random.default_rng(11)
    n = 20_000
    s = brdf.sample(np.broadcast_to(wo, (n, 3)), rng.random((n, 3)))
    assert np.all(np.isfinite(s.weight)) and np.all(s.weight >= 0)
    assert np.all(np.isfinite(s.pdf)) and np.all(s.pdf >= 0)
    ok = s.pdf > 0
    assert np.all(s.weight[~ok] == 0), "failed samples must have weight 0"
    assert np.all(s.wi[ok, 2] > 0)
    if not ok.any():
        return
    wi = s.wi[ok]
    np.testing.assert_allclose(brdf.pdf(wi, wo), s.pdf[ok], rtol=1e-7, err_msg="pdf(sample.wi) != sample.pdf")
    expect = brdf.eval(wi, wo) * (wi[:, 2] / s.pdf[ok])[:, None]
    np.testing.assert_allclose(s.weight[ok], expect, rtol=1e-7, atol=1e-12 * max(1.0, float(expect.max())),
                               err_msg="weight != f cos(theta_i) / pdf")


# -- white furnace and pdf normalisation ---------------------------------------------------
@pytest.mark.parametrize("case, theta, phi", PARAMS)
def test_albedo_bounded_for_energy_conserving(case, theta, phi, record_property):
    brdf = build(case)
    a, _ = _integrals(case.id, theta, phi)
    record_property("albedo", a.tolist())
    assert np.all(a >= -QUAD_TOL)
    if not getattr(brdf, "energy_conserving", True):
        pytest.skip(f"declares energy_conserving=False; albedo {np.round(a, 4).tolist()}")
    assert np.all(a <= 1.0 + QUAD_TOL), f"albedo {a} > 1 at theta_o={theta}, phi_o={phi}"


@pytest.mark.parametrize("model", sorted(CASES))
def test_non_conserving_models_exceed_one(model, record_property):
    """A model class that declares energy_conserving = False must show it for some case."""
    if model not in registered():
        pytest.skip(f"model {model!r} is not registered")
    if model in MEASURED:
        pytest.skip("data-driven model: energy conservation is not claimed either way")
    cls_flag = next(m for m in models.list_models() if m["model"] == model).get("energy_conserving", True)
    if cls_flag:
        pytest.skip("declares energy conservation (checked by the furnace test)")
    worst = max(
        (float(np.max(_integrals(c.id, t, p)[0])), c.id, t, p)
        for c in CASES[model] for t, p in viewing_angles(c)
    )
    record_property("max_albedo", worst[0])
    print(f"{model}: max albedo {worst[0]:.4f} ({worst[1]}, theta_o={worst[2]}, phi_o={worst[3]})")
    assert worst[0] > 1.0 + QUAD_TOL, (
        f"{model} declares energy_conserving=False but no case exceeds albedo 1 (max {worst})")


def test_empirical_phong_gains_energy():
    """Recorded: phong ks=1, n=1 at normal view has albedo 2 pi / 3 = 2.094 (> 1)."""
    if "phong" not in registered():
        pytest.skip("model 'phong' is not registered")
    a, _ = _integrals("phong:ks1-n1", 0.0, 0.0)
    np.testing.assert_allclose(a, 2 * np.pi / 3, rtol=1e-5)


@pytest.mark.parametrize("case, theta, phi", PARAMS)
def test_pdf_integral_is_success_fraction(case, theta, phi):
    brdf = build(case)
    _, p_int = _integrals(case.id, theta, phi)
    assert p_int <= 1.0 + QUAD_TOL
    n = 50_000
    rng = np.random.default_rng(3)
    s = brdf.sample(np.broadcast_to(direction(theta, phi), (n, 3)), rng.random((n, 3)))
    frac = np.count_nonzero(s.pdf > 0) / n
    sigma = np.sqrt(max(p_int * (1 - p_int), 1.0 / n) / n)
    assert abs(frac - p_int) <= 5 * sigma + QUAD_TOL, f"success fraction {frac} vs int pdf {p_int}"


@pytest.mark.parametrize("case, theta, phi", PARAMS)
def test_monte_carlo_albedo_matches_quadrature(case, theta, phi):
    brdf = build(case)
    wo = direction(theta, phi)
    n, seed = 1 << 16, 0
    a_mc = brdf.albedo(wo, n=n, seed=seed)[0]
    # the same draws as BRDF.albedo, for the estimator's standard error
    s = brdf.sample(np.broadcast_to(wo, (n, 3)), np.random.default_rng(seed).random((n, 3)))
    np.testing.assert_allclose(a_mc, s.weight.mean(axis=0), rtol=1e-12)
    err = s.weight.std(axis=0) / np.sqrt(n)
    a_q, _ = _integrals(case.id, theta, phi)
    assert np.all(np.abs(a_mc - a_q) <= 5 * err + QUAD_TOL), f"MC {a_mc} +- {err} vs quadrature {a_q}"


# -- compiled kernels against the reference path -------------------------------------------
@pytest.mark.parametrize("case", CASE_PARAMS)
def test_backends_agree(case):
    """A model with compiled kernels gives what its numpy path gives (same draws), so the
    chi-square and invariant tests of one cover both."""
    brdf = build(case)
    if getattr(brdf, "backend", "numpy") == "numpy":
        pytest.skip("one implementation only")
    ref = copy.copy(brdf)
    ref.backend = "numpy"
    rng = np.random.default_rng(5)
    wi, wo = _random_pairs(rng, 2000)
    u = rng.random((wo.shape[0], 3))
    np.testing.assert_allclose(brdf.eval(wi, wo), ref.eval(wi, wo), rtol=1e-9, atol=1e-300)
    np.testing.assert_allclose(brdf.pdf(wi, wo), ref.pdf(wi, wo), rtol=1e-9, atol=1e-300)
    s, r = brdf.sample(wo, u), ref.sample(wo, u)
    np.testing.assert_array_equal(s.pdf > 0, r.pdf > 0)
    ok = r.pdf > 0
    np.testing.assert_allclose(s.wi[ok], r.wi[ok], rtol=0, atol=1e-9)
    np.testing.assert_allclose(s.pdf, r.pdf, rtol=1e-8, atol=1e-300)
    np.testing.assert_allclose(s.weight, r.weight, rtol=1e-8, atol=1e-300)


@pytest.mark.parametrize("case", CASE_PARAMS)
def test_float32_rows_give_what_their_float64_copy_gives(case):
    """eval and pdf read float32 directions in place (the two strided halves of binary
    request rows, as the service passes them) with the result of the float64 copy, bit
    for bit: one-row broadcasts and invalid rows included."""
    brdf = build(case)
    rng = np.random.default_rng(8)
    wi, wo = _random_pairs(rng, 1500)
    rows = np.concatenate([wi, wo], axis=1).astype("<f4")
    rows[::17, 2] *= -1.0  # below the horizon
    rows[::23, 4] = np.nan
    rows[::29, :3] = 0.0
    a, b = rows[:, :3], rows[:, 3:]  # strided float32 views
    a64, b64 = a.astype(np.float64), b.astype(np.float64)
    for x, y, x64, y64 in ((a, b, a64, b64), (a[:1], b, a64[:1], b64), (a, b[:1], a64, b64[:1])):
        np.testing.assert_array_equal(brdf.eval(x, y), brdf.eval(x64, y64))
        np.testing.assert_array_equal(brdf.pdf(x, y), brdf.pdf(x64, y64))


@pytest.mark.parametrize("case", CASE_PARAMS)
def test_empty_batches_broadcast_against_one_row(case):
    """A one-row side broadcasts to the other's row count, zero rows included."""
    b = build(case)
    c = b.channels
    none, one = np.zeros((0, 3)), np.array([[0.1, 0.2, 0.9]])
    assert b.eval(none, one).shape == (0, c) and b.eval(one, none).shape == (0, c)
    assert b.pdf(none, one).shape == (0,) and b.pdf(one, none).shape == (0,)
    for s in (b.sample(none, [[0.5, 0.5, 0.5]]), b.sample(one, np.zeros((0, 3)))):
        assert s.wi.shape == (0, 3) and s.pdf.shape == (0,) and s.weight.shape == (0, c)
    assert b.eval(one, np.repeat(one, 4, axis=0)).shape == (4, c)
