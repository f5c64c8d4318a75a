"""Every model's ``isotropic`` claim, checked against its own f.

A BRDF is isotropic when f(R wi, R wo) = f(wi, wo) for every rotation R about the normal.
For each model case (:mod:`model_cases`, plus the anisotropic specs below) random pairs on
the upper hemisphere are rotated together about z by a random angle per pair: a model
that says isotropic must give the same f to rounding (relative ``ROUNDING`` of the larger
value, looser for float32 representations), one that says anisotropic must differ by far
more than rounding (``ANISOTROPY``) on some pair.
"""

from __future__ import annotations

import numpy as np
import pytest

from brdf import models
from model_cases import all_cases, build

PAIRS = 1 << 14
#: f agrees to this relative difference under a common rotation (float64 models: a few
#: ulps of the rotated components reach f through exp and powers of up to 1e6)
ROUNDING = 1e-7
#: float32 representations: an ONNX graph in float32 (inputs differ by rounding, as for
#: reciprocity, see model_cases.RECIPROCITY_RTOL), and table lookups that read float32 bins
ROUNDING_BY_MODEL = {"neural": 2e-3, "table": 1e-5}
#: an anisotropic model changes f by at least this (relative) on some pair of ``PAIRS``
ANISOTROPY = 1e-2

EXTRA_SPECS = {
    "microfacet:aniso-0.1-0.4": {"model": "microfacet", "alpha_u": 0.1, "alpha_v": 0.4, "ior": "Cu"},
    "microfacet:iso-by-parts": {"model": "microfacet", "alpha_u": 0.3, "alpha_v": 0.3, "ior": "Au"},
    "ward:brushed": {"model": "ward", "rho_d": 0.1, "rho_s": 0.3, "alpha_x": 0.05, "alpha_y": 0.3},
    "ashikhmin-shirley:satin": {"model": "ashikhmin-shirley", "rd": 0.3, "rs": 0.1, "nu": 20.0, "nv": 400.0},
    "sum:iso-terms": {"model": "sum", "terms": [{"model": "lambert", "albedo": 0.5},
                                                {"model": "ward", "rho_d": 0.0, "rho_s": 0.3,
                                                 "alpha_x": 0.2, "alpha_y": 0.2}]},
    "sum:silent-aniso-term": {"model": "sum", "terms": [{"model": "lambert", "albedo": 0.5},
                                                        {"model": "ward", "rho_d": 0.0, "rho_s": 0.3,
                                                         "alpha_x": 0.05, "alpha_y": 0.3}],
                              "scales": [1.0, 0.0]},
    "table:4d-ggx-aniso": {"model": "table", "shape": [16, 8, 8, 16], "symmetry": "orthotropic",
                           "source": {"model": "microfacet", "alpha_u": 0.1, "alpha_v": 0.4, "ior": "Cu"}},
    "table:4d-lambert": {"model": "table", "shape": [4, 8, 4, 8], "symmetry": "general",
                         "source": {"model": "lambert", "albedo": 0.6}},
}

CASES = [pytest.param(c.spec, id=c.id) for c in all_cases()]
CASES += [pytest.param(spec, id=label) for label, spec in EXTRA_SPECS.items()]


def _rotate_z(w, angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * w[:, 0] - s * w[:, 1], s * w[:, 0] + c * w[:, 1], w[:, 2]], axis=1)


def _pairs(seed):
    """Uniform pairs on the upper hemisphere, and the same pairs turned together about z."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(0.02, 1.0, (2, PAIRS))
    phi = rng.uniform(0.0, 2 * np.pi, (2, PAIRS))
    r = np.sqrt(1.0 - z * z)
    wi, wo = (np.stack([r[k] * np.cos(phi[k]), r[k] * np.sin(phi[k]), z[k]], axis=1) for k in range(2))
    angle = rng.uniform(0.0, 2 * np.pi, PAIRS)
    return wi, wo, _rotate_z(wi, angle), _rotate_z(wo, angle)


def _relative_change(brdf, seed=3):
    wi, wo, ri, ro = _pairs(seed)
    f = brdf.eval(wi, wo)
    g = brdf.eval(ri, ro)
    scale = np.maximum(np.abs(f), np.abs(g))
    # pairs where f is 0 on both sides (a dark channel) change by nothing
    return np.where(scale > 0, np.abs(f - g) / np.where(scale > 0, scale, 1.0), 0.0)


@pytest.mark.parametrize("spec", CASES)
def test_isotropic_claim_matches_f(spec):
    brdf = build(spec)
    assert isinstance(brdf.isotropic, bool)
    change = _relative_change(brdf)
    if brdf.isotropic:
        tol = ROUNDING_BY_MODEL.get(spec["model"], ROUNDING)
        assert change.max() <= tol, f"says isotropic, but f changes by {change.max():.3g} under rotation"
    else:
        assert change.max() > ANISOTROPY, f"says anisotropic, but f changes by at most {change.max():.3g}"


@pytest.mark.parametrize("spec, expected", [
    ({"model": "microfacet", "alpha_u": 0.2, "alpha_v": 0.2001, "ior": "Cu"}, False),
    ({"model": "microfacet", "alpha": 0.2, "ior": "Cu"}, True),
    ({"model": "ward", "rho_d": 0.1, "rho_s": 0.2, "alpha_x": 0.1, "alpha_y": 0.1}, True),
    ({"model": "ashikhmin-shirley", "rd": 0.1, "rs": 0.2, "nu": 100.0, "nv": 101.0}, False),
    ({"model": "sum", "terms": [{"model": "lambert", "albedo": 0.5},
                                {"model": "microfacet", "alpha_u": 0.1, "alpha_v": 0.3, "ior": "Cu"}]}, False),
])
def test_isotropic_follows_parameters(spec, expected):
    assert models.from_spec(spec).isotropic is expected
