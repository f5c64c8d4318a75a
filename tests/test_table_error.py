"""Interpolation error of 90x90x180 tables against their analytic sources, measured with
the project's metric (tabulate.metrics, >= 1e6 uniform direction pairs), and the metric
itself against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from brdf import models
from brdf import tabulate
from brdf.tabulate import metrics

CU = {"eta": [0.27, 0.68, 1.22], "k": [3.6, 2.6, 2.3]}
PAIRS = 1 << 20  # 1,048,576 >= 1e6


def _source(spec):
    try:
        return models.from_spec(spec)
    except ValueError as e:
        pytest.skip(f"model not available yet: {e}")


@pytest.mark.parametrize("spec,limit", [
    ({"model": "microfacet", "distribution": "ggx", "alpha": 0.05, **CU}, 0.006),
    ({"model": "microfacet", "distribution": "ggx", "alpha": 0.2, **CU}, 0.0015),
    ({"model": "microfacet", "distribution": "ggx", "alpha": 0.5, **CU}, 0.0015),
    ({"model": "cook-torrance", "m": 0.2, "ior": "Cu", "rho": [0, 0, 0], "ks": 1}, 0.01),
])
def test_linear_interpolation_error_at_merl_resolution(spec, limit):
    brdf = _source(spec)
    table = tabulate.bake(brdf, shape=(90, 90, 180), theta_h="sqrt", error_pairs=0)
    e = metrics.projected_rmse(table, brdf, n=PAIRS, seed=1)
    assert e <= limit, f"E = {100 * e:.3f} % > {100 * limit} %"
    assert e > 0


def test_metric_closed_forms():
    lam = models.from_spec({"model": "lambert", "albedo": 0.5})
    brighter = models.from_spec({"model": "lambert", "albedo": 0.505})
    # a uniform 1 % offset is a 1 % error, whatever the weighting
    assert metrics.projected_rmse(brighter, lam, n=1 << 12) == pytest.approx(0.01, rel=1e-9)
    assert metrics.projected_rmse(lam, lam, n=1 << 12) == 0.0
    # luminance: Rec. 709 weights for RGB
    assert np.allclose(metrics.luminance(np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])),
                       [0.2126, 0.7152, 0.0722])


def test_metric_against_direct_formula():
    rng = np.random.default_rng(0)
    wi, wo = metrics.random_pairs(50_000, seed=3)
    assert np.all(wi[:, 2] > 0) and np.all(wo[:, 2] > 0)
    # uniform on the hemisphere: E[cos] = 1/2, E[cos^2] = 1/3
    assert abs(wi[:, 2].mean() - 0.5) < 0.01 and abs((wo[:, 2] ** 2).mean() - 1 / 3) < 0.01
    f = rng.random((50_000, 3))
    g = f * (1 + 0.1 * rng.standard_normal((50_000, 1)))
    c = wi[:, 2] * wo[:, 2]
    yf = (0.2126 * f[:, 0] + 0.7152 * f[:, 1] + 0.0722 * f[:, 2]) * c
    yg = (0.2126 * g[:, 0] + 0.7152 * g[:, 1] + 0.0722 * g[:, 2]) * c
    direct = np.sqrt(np.mean((yg - yf) ** 2) / np.mean(yf ** 2))
    assert metrics.projected_rmse_values(g, f, wi, wo) == pytest.approx(direct, rel=1e-12)


def test_bake_stores_its_error():
    t = tabulate.bake({"model": "nbrdf", "material": "nickel"}, shape=(32, 32, 64), error_pairs=1 << 14)
    assert t.error["pairs"] == 1 << 14 and t.error["interpolation"] == "linear"
    assert 0 < t.error["value"] < 1
    brdf = models.from_spec({"model": "nbrdf", "material": "nickel"})
    assert t.error["value"] == metrics.projected_rmse(t, brdf, n=1 << 14, seed=0)
