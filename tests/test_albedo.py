"""``BRDF.albedo(wo)``: the Monte Carlo directional albedo with the model's own sampler.

Checked against closed forms (Lambert: exact; normalised Blinn-Phong at normal view:
``blinn_phong_normal_albedo``), against its own definition (block j of the seeded draws
for direction j, chunking invisible), and its standard error against the spread over
seeds. Tables are covered in test_table_sampling.py (against quadrature of eval).
"""

from __future__ import annotations

import numpy as np
import pytest

from brdf import models
from brdf import tabulate
from brdf.models.analytic.phong import blinn_phong_normal_albedo
from brdf.models.base import BRDF


def direction(theta_deg, phi_deg=0.0):
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


WOS = np.stack([direction(t, 30.0) for t in (0.0, 30.0, 60.0, 85.0)])


def test_lambert_is_exact():
    brdf = models.from_spec({"model": "lambert", "albedo": [0.2, 0.5, 0.9]})
    a, err = brdf.albedo(WOS, n=1000, return_error=True)
    assert a.shape == (4, 3) and err.shape == (4, 3)
    np.testing.assert_allclose(a, np.broadcast_to([0.2, 0.5, 0.9], (4, 3)), rtol=1e-12)
    assert np.all(err < 1e-12)


def test_blinn_phong_closed_form_at_normal_view():
    n_exp = 80.0
    brdf = models.from_spec({"model": "blinn-phong", "kd": 0.0, "ks": 1.0, "n": n_exp})
    a, err = brdf.albedo(direction(0.0), n=1 << 17, seed=1, return_error=True)
    exact = blinn_phong_normal_albedo(n_exp)
    assert np.all(np.abs(a[0] - exact) <= 5 * err[0] + 1e-12), (a, err, exact)


def test_blocks_of_the_seeded_stream_and_chunking(monkeypatch):
    brdf = models.from_spec({"model": "microfacet", "alpha": 0.2, "eta": 1.5, "k": 0.0})
    n = 500
    a = brdf.albedo(WOS, n=n, seed=7)
    u = np.random.default_rng(7).random((4 * n, 3))
    ref = np.stack([brdf.sample(np.broadcast_to(w, (n, 3)), u[j * n:(j + 1) * n]).weight.mean(axis=0)
                    for j, w in enumerate(WOS)])
    np.testing.assert_allclose(a, ref, rtol=1e-12)
    monkeypatch.setattr(BRDF, "_ALBEDO_ROWS", 2 * n - 1)  # one direction per call
    np.testing.assert_allclose(brdf.albedo(WOS, n=n, seed=7), a, rtol=1e-12)
    assert np.array_equal(brdf.albedo(WOS, n=n, seed=7), brdf.albedo(WOS, n=n, seed=7))
    assert not np.array_equal(brdf.albedo(WOS, n=n, seed=8), a)


def test_standard_error_matches_spread_over_seeds():
    brdf = models.from_spec({"model": "microfacet", "alpha": 0.3, "eta": 1.5, "k": 0.0})
    wo = direction(50.0)
    runs = [brdf.albedo(wo, n=2000, seed=s, return_error=True) for s in range(40)]
    est = np.array([r[0][0, 0] for r in runs])
    err = np.mean([r[1][0, 0] for r in runs])
    assert 0.7 < est.std(ddof=1) / err < 1.4


def test_invalid_directions_and_arguments():
    brdf = models.from_spec({"model": "lambert", "albedo": 0.5})
    a = brdf.albedo(np.array([[np.nan, 0, 1], [0, 0, 0], [0, 0, -1], [1, 0, 0], [0, 0, 1]]), n=64)
    assert np.all(a[:4] == 0) and np.allclose(a[4], 0.5)
    assert brdf.albedo([0, 0, 1], n=8).shape == (1, 3)
    with pytest.raises(ValueError):
        brdf.albedo([0, 0, 1], n=0)
    with pytest.raises(ValueError):
        brdf.albedo(np.zeros((2, 2)))


def test_table_albedo_uses_its_sampler():
    """A Lambert table reproduces f = 0.8 / pi exactly, so its albedo is 0.8 within the
    estimate's error (the table sampler is not exactly cosine-shaped, so not to rounding)."""
    t = tabulate.bake({"model": "lambert"}, shape=(32, 32, 64), error_pairs=0)
    a, err = t.albedo(WOS[:3], n=1 << 15, seed=2, return_error=True)
    assert np.all(err > 0)
    assert np.all(np.abs(a - 0.8) <= 5 * err + 1e-12), (a, err)
