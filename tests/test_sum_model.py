"""The ``sum`` model (a weighted sum of specs) and the spec metadata key ``fit``.

Sampling, reciprocity and stress run through tests/model_cases.py; here the sum is checked
against its terms evaluated one by one (an independent reference), and its bad input.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from brdf import models
from brdf.models.registry import METADATA_KEYS

TERMS = [{"model": "lambert", "albedo": [0.3, 0.2, 0.1]},
         {"model": "microfacet", "alpha": 0.1, "eta": 1.5, "k": 0.0},
         {"model": "ward", "rho_d": 0.0, "rho_s": 0.5, "alpha_x": 0.3, "alpha_y": 0.3}]
SCALES = [1.0, [0.9, 0.5, 0.2], 0.25]


def _pairs(n=4096, seed=3):
    rng = np.random.default_rng(seed)
    wi = rng.normal(size=(n, 3))
    wo = rng.normal(size=(n, 3))
    wi[:, 2] = np.abs(wi[:, 2])
    wo[:, 2] = np.abs(wo[:, 2])
    return wi, wo


def test_eval_and_pdf_are_the_weighted_sums_of_the_terms():
    brdf = models.from_spec({"model": "sum", "terms": TERMS, "scales": SCALES})
    wi, wo = _pairs()
    expect = sum(np.asarray(s) * models.from_spec(t).eval(wi, wo) for t, s in zip(TERMS, SCALES))
    assert np.allclose(brdf.eval(wi, wo), expect, rtol=1e-12, atol=0)
    p = brdf.probabilities
    assert p.shape == (3,) and np.all(p > 0) and np.isclose(p.sum(), 1.0)
    pdf = sum(pj * models.from_spec(t).pdf(wi, wo) for pj, t in zip(p, TERMS))
    assert np.allclose(brdf.pdf(wi, wo), pdf, rtol=1e-12, atol=0)


def test_a_zero_scale_term_is_never_sampled():
    brdf = models.from_spec({"model": "sum", "terms": TERMS[:2], "scales": [1.0, 0.0]})
    assert brdf.probabilities[1] == 0.0
    wi, wo = _pairs(64)
    assert np.allclose(brdf.eval(wi, wo), models.from_spec(TERMS[0]).eval(wi, wo))


def test_wavelengths_reach_every_term():
    terms = [{"model": "lambert", "albedo": 0.5}, TERMS[1]]
    brdf = models.from_spec({"model": "sum", "terms": terms, "wavelengths": [450, 550, 650, 750]})
    assert brdf.channels == 4 and all(t.channels == 4 for t in brdf.terms)


@pytest.mark.parametrize("spec, field", [
    ({"model": "sum", "terms": []}, "sum.terms"),
    ({"model": "sum", "terms": [TERMS[0]] * 9}, "sum.terms"),
    ({"model": "sum", "terms": [{"model": "nope"}]}, "sum.terms[0]"),
    ({"model": "sum", "terms": ["lambert"]}, "sum.terms[0]"),
    ({"model": "sum", "terms": TERMS[:2], "scales": [1.0]}, "sum.scales"),
    ({"model": "sum", "terms": TERMS[:2], "scales": [1.0, -1.0]}, "sum.scales[1]"),
    ({"model": "sum", "terms": TERMS[:2], "scales": [1.0, [1.0, 2.0]]}, "sum.scales[1]"),
    ({"model": "sum", "terms": TERMS[:2], "scales": [1.0, float("nan")]}, "sum.scales[1]"),
    ({"model": "sum", "terms": [TERMS[0], {**TERMS[1], "wavelengths": [500.0]}]}, "sum.terms[1]"),
    ({"model": "sum", "terms": TERMS[:1], "weights": [1.0]}, "sum.weights"),
])
def test_bad_sums_name_the_field(spec, field):
    with pytest.raises(ValueError, match="^" + re.escape(field) + "[:[]"):
        models.from_spec(spec)


def test_fit_metadata_is_ignored_when_building_at_every_level():
    assert "fit" in METADATA_KEYS
    meta = {"source": "x", "error": 0.01}
    plain = models.from_spec({"model": "ward", "rho_d": 0.2, "rho_s": 0.1, "alpha_x": 0.1, "alpha_y": 0.1})
    tagged = models.from_spec({"model": "ward", "rho_d": 0.2, "rho_s": 0.1, "alpha_x": 0.1, "alpha_y": 0.1,
                               "fit": meta})
    nested = models.from_spec({"model": "sum", "fit": meta, "terms": [{**TERMS[0], "fit": meta}]})
    wi, wo = _pairs(256)
    assert np.array_equal(plain.eval(wi, wo), tagged.eval(wi, wo))
    assert "fit" not in tagged.spec
    assert np.array_equal(nested.eval(wi, wo), models.from_spec(TERMS[0]).eval(wi, wo))
    # other unknown keys are still refused
    with pytest.raises(ValueError, match="ward.fitted: unknown parameter"):
        models.from_spec({"model": "ward", "fitted": meta})
