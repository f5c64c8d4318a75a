"""The neural fits of real MERL materials: the data description's formula (written out here
one pair at a time), its float32 evaluation within the bound of float32 arithmetic, values
that do not depend on the batch, magnitudes quoted with the data, reciprocity and the spec."""

from __future__ import annotations

import numpy as np
import pytest

from brdf import models
from brdf.models.halfdiff import to_halfdiff
from brdf.tabulate.neural.nbrdf import MATERIALS, load_weights
from network_reference import float32_error_bound, network_lipschitz, reference_eval


def ref_eval(material, theta_h, theta_d, phi_d):
    return reference_eval(load_weights(material), theta_h, theta_d, phi_d)


def _dirs(th, td, pd):
    """wi, wo with phi_h = 0 from Rusinkiewicz angles."""
    d = np.stack([np.sin(td) * np.cos(pd), np.sin(td) * np.sin(pd), np.cos(td)], 1)
    wi = np.stack([np.cos(th) * d[:, 0] + np.sin(th) * d[:, 2], d[:, 1],
                   -np.sin(th) * d[:, 0] + np.cos(th) * d[:, 2]], 1)
    h = np.stack([np.sin(th), 0 * th, np.cos(th)], 1)
    wo = 2 * np.sum(wi * h, 1)[:, None] * h - wi
    return wi, wo


@pytest.mark.parametrize("material", ["chrome", "pink-felt", "two-layer-gold"])
def test_formula(material):
    rng = np.random.default_rng(0)
    th = rng.random(200) * 0.6
    td = rng.random(200) * 0.6
    pd = rng.random(200) * np.pi  # already folded
    wi, wo = _dirs(th, td, pd)
    got = models.from_spec({"model": "nbrdf", "material": material}).eval(wi, wo)
    # float64 on both sides; eval's inputs come through directions and back to angles, an
    # error below 1e-14 rad (cos 0.6 > 0.8: no pole), which the net's Lipschitz bound L
    # (z changes by at most L |dx|) makes a relative change of at most e^(L 1e-14) - 1
    ref = ref_eval(material, th, td, pd)
    rtol = np.expm1(network_lipschitz(load_weights(material)) * 1e-14) + 1e-13
    assert rtol < 1e-9
    np.testing.assert_allclose(got, ref, rtol=rtol, atol=1e-300)


@pytest.mark.parametrize("material", ["chrome", "red-fabric"])
def test_a_value_does_not_depend_on_the_batch(material):
    """One pair's value is the same alone, in batches of 7 and 1000, and in one of 100,000."""
    brdf = models.from_spec({"model": "nbrdf", "material": material})
    rng = np.random.default_rng(5)
    wi, wo = rng.normal(size=(2, 100_000, 3))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]), np.abs(wo[:, 2])
    whole = brdf.eval(wi, wo)
    for n, m in ((1, 200), (7, 3003), (1000, 3000)):
        parts = np.concatenate([brdf.eval(wi[s:s + n], wo[s:s + n]) for s in range(0, m, n)])
        np.testing.assert_array_equal(parts, whole[:m])


@pytest.mark.parametrize("material", MATERIALS)
def test_the_float32_formula_agrees_within_float32_rounding(material):
    """The data description evaluates in float32: that differs from the runtime's float64
    value by no more than float32 arithmetic may (tests/network_reference.py), input
    rounding included; on every CPU, whatever the BLAS kernel."""
    weights = load_weights(material)
    rng = np.random.default_rng(2)
    th, td, pd = rng.random((3, 20_000)) * np.array([[np.pi / 2], [np.pi / 2], [np.pi]])
    brdf = models.from_spec({"model": "nbrdf", "material": material})
    x64 = np.stack([np.sin(th), 0 * th, np.cos(th), np.sin(td) * np.cos(pd), np.sin(td) * np.sin(pd),
                    np.cos(td)], 1)
    x32 = x64.astype(np.float32)
    h = np.maximum(x32 @ weights[0] + weights[1], np.float32(0))
    h = np.maximum(h @ weights[2] + weights[3], np.float32(0))
    f32 = np.maximum(np.exp(h @ weights[4] + weights[5]) - np.float32(1), np.float32(0))
    f64 = brdf.eval_angles(th, td, pd)
    x_error = np.abs(x32 - x64).max(axis=1, keepdims=True)
    bound = float32_error_bound(weights, x64, x_error)
    assert np.all(np.abs(f32 - f64) <= bound)
    assert np.median(bound / (1 + f64)) < 1e-3  # not vacuous: an error of 0.1 % would exceed it


def test_quoted_magnitudes_fix_the_units():
    # outputs are already in 1/sr: MERL's RGB scales must not be applied again
    white = models.from_spec({"model": "nbrdf", "material": "white-diffuse-bball"})
    n = np.array([[0.0, 0.0, 1.0]])
    f = white.eval(np.array([[np.sin(0.3), 0, np.cos(0.3)]]), n)[0]
    y = 0.2126 * f[0] + 0.7152 * f[1] + 0.0722 * f[2]
    assert 0.09 < y < 0.16 and 0.1 < f[0] < 0.15  # about 0.1-0.15 /sr (scaled again: ~1e-4)
    chrome = models.from_spec({"model": "nbrdf", "material": "chrome"})
    td = np.linspace(0.0, 1.2, 50)
    peak = ref_eval("chrome", np.zeros(50), td, np.zeros(50)).max()
    assert peak > 500
    wi, wo = _dirs(np.zeros(50), td, np.zeros(50))
    assert chrome.eval(wi, wo).max() > 500


def test_all_materials_reciprocal_and_finite():
    rng = np.random.default_rng(1)
    v = rng.normal(size=(2, 400, 3))
    v[..., 2] = np.abs(v[..., 2])
    for m in MATERIALS:
        b = models.from_spec({"model": "nbrdf", "material": m})
        f = b.eval(v[0], v[1])
        assert np.all(np.isfinite(f)) and np.all(f >= 0) and f.max() > 0
        # float64: the swapped pair reaches the net with inputs that differ by rounding, a
        # few ulps / sin theta_h (the azimuth of h), which the net's Lipschitz bound scales
        theta_h = to_halfdiff(v[0], v[1])[0][:, None]
        rtol = np.expm1(network_lipschitz(load_weights(m)) * 64 * 2.0 ** -53 * (1 + 1 / np.sin(theta_h)))
        assert np.all(np.abs(f - b.eval(v[1], v[0])) <= rtol * f)


@pytest.mark.parametrize("spec,match", [
    ({"model": "nbrdf"}, "nbrdf.material"),
    ({"model": "nbrdf", "material": "unobtainium"}, "nbrdf.material"),
    ({"model": "nbrdf", "material": 3}, "nbrdf.material"),
    ({"model": "nbrdf", "material": "chrome", "alpha": 1}, "nbrdf.alpha"),
])
def test_spec_errors(spec, match):
    with pytest.raises(ValueError, match=match):
        models.from_spec(spec)
