"""``eval_pdf(wi, wo) -> (f, pdf)`` against separate ``eval`` and ``pdf``, for every model
case (all registered models, tests/model_cases.py), as Mitsuba 3's tests check its
``eval_pdf``: the same pairs, invalid and below-horizon rows and one-row broadcasts
included. One pass computes each formula once, with the same arithmetic as the separate
calls, so the answers are equal bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from model_cases import all_cases, build
from test_directions import adversarial

CASE_PARAMS = [pytest.param(case, id=case.id) for case in all_cases()]


def _pairs(rng, n):
    wi = rng.normal(size=(n, 3))
    wo = rng.normal(size=(n, 3))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]), np.abs(wo[:, 2])
    wi[::5] = adversarial(rng, len(wi[::5]))
    wo[2::7] = adversarial(rng, len(wo[2::7]))
    return wi, wo


@pytest.mark.parametrize("case", CASE_PARAMS)
def test_eval_pdf_is_eval_and_pdf(case, rng):
    b = build(case)
    wi, wo = _pairs(rng, 3000)
    for x, y in ((wi, wo), (wi[:1], wo), (wi, wo[-1:]), (wi[:9], wo[:9]), (wi[:0], wo[:0])):
        f, p = b.eval_pdf(x, y)
        want_f, want_p = b.eval(x, y), b.pdf(x, y)
        assert f.shape == want_f.shape and p.shape == want_p.shape
        assert f.dtype == np.float64 and p.dtype == np.float64
        assert np.array_equal(f, want_f) and np.array_equal(p, want_p)
