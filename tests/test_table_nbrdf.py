"""The neural fits of real MERL materials: the README's formula (written out here in
float32), magnitudes quoted with the data, reciprocity and the spec."""

from __future__ import annotations

import numpy as np
import pytest

from brdf import models
from brdf.tabulate.neural.nbrdf import MATERIALS, load_weights


def ref_eval(material, theta_h, theta_d, phi_d):
    W1, b1, W2, b2, W3, b3 = load_weights(material)
    out = []
    for th, td, pd in zip(theta_h, theta_d, phi_d):
        x = np.array([np.sin(th), 0.0, np.cos(th), np.sin(td) * np.cos(pd), np.sin(td) * np.sin(pd),
                      np.cos(td)], dtype=np.float32)
        h1 = np.maximum(x @ W1 + b1, 0)
        h2 = np.maximum(h1 @ W2 + b2, 0)
        out.append(np.maximum(np.exp(h2 @ W3 + b3) - 1, 0))
    return np.array(out, dtype=np.float64)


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
    assert np.allclose(got, ref_eval(material, th, td, pd), rtol=2e-5, atol=1e-7)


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
        assert np.allclose(f, b.eval(v[1], v[0]), rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("spec,match", [
    ({"model": "nbrdf"}, "nbrdf.material"),
    ({"model": "nbrdf", "material": "unobtainium"}, "nbrdf.material"),
    ({"model": "nbrdf", "material": 3}, "nbrdf.material"),
    ({"model": "nbrdf", "material": "chrome", "alpha": 1}, "nbrdf.alpha"),
])
def test_spec_errors(spec, match):
    with pytest.raises(ValueError, match=match):
        models.from_spec(spec)
