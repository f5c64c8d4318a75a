"""Chi-square tests of every model's importance sampler, and self-tests of the harness.

The harness (``tests/chi2.py``) must accept exact samplers -- Lambert, and synthetic lobes
whose pdf is known in closed form -- and reject samplers whose pdf claims a lobe 15% wider
or narrower than the one they sample, or which lose samples their pdf does not account for.
The significance level is Sidak-corrected over every chi-square test in this file, so the
family-wise false-rejection rate is ``ALPHA``.
"""

from __future__ import annotations

import numpy as np
import pytest

import reference_warps as warps  # numpy warps: these synthetic lobes are test code
import reference_frame as rf
from brdf import models
from brdf.models import frame
from brdf.models.base import BRDF

from chi2 import chi2_test, pole_domain, sidak
from model_cases import EXEMPT, all_cases, build, direction, registered, viewing_angles

ALPHA = 0.01
N_SAMPLES = 200_000

MODEL_PARAMS = [
    pytest.param(case, theta, phi, id=f"{case.id}-th{theta:g}-ph{phi:g}")
    for case in all_cases()
    for theta, phi in viewing_angles(case)
]
#: accepting self-tests also count towards the family of tests the level is corrected for
N_ACCEPT_SELFTESTS = 7
LEVEL = sidak(ALPHA, len(MODEL_PARAMS) + N_ACCEPT_SELFTESTS)


# -- synthetic samplers with exact, closed-form pdfs ----------------------------------------
class PowerCosineLobe(BRDF):
    """Lobe (n+1)/(2 pi) cos^n about the mirror direction of wo, sampled exactly.

    ``n_claimed`` is the exponent its pdf reports (= n for an exact sampler); directions below
    the horizon are failed samples. ``drop`` loses that fraction of samples silently.
    """

    name = "test-power-cosine"
    channels = 1

    def __init__(self, n, n_claimed=None, drop=0.0):
        self.n, self.n_claimed, self.drop = n, n if n_claimed is None else n_claimed, drop

    def _lobe_pdf(self, wi, wo, n):
        return warps.power_cosine_pdf(rf.dot(wi, rf.reflect(wo)), n)

    def _eval(self, wi, wo):
        return (self._lobe_pdf(wi, wo, self.n) / wi[:, 2])[:, None]

    def _pdf(self, wi, wo):
        return self._lobe_pdf(wi, wo, self.n_claimed)

    def _sample(self, wo, u):
        wi = warps.to_world(warps.sample_power_cosine(u[:, 1:], self.n), rf.reflect(wo))
        pdf = np.where(wi[:, 2] > 0, self._pdf(wi, wo), 0.0)
        pdf = np.where(u[:, 0] < self.drop, 0.0, pdf)
        return wi, pdf, self._weight(wi, wo, pdf)


class GGXNormalsLobe(BRDF):
    """Reflection about GGX normals drawn from D(h) cos theta_h (Walter et al. 2007, eq. 35).

    pdf(wi) = D(h) cos theta_h / (4 |wo.h|) with D of ``alpha_claimed``; wi below the
    horizon (or h facing away from wo) are failed samples. A sharp lobe at the pole when
    wo is the normal: the case that defeats the naive (pole) binning.
    """

    name = "test-ggx-normals"
    channels = 1

    def __init__(self, alpha, alpha_claimed=None):
        self.alpha, self.alpha_claimed = alpha, alpha if alpha_claimed is None else alpha_claimed

    @staticmethod
    def _d(h, a):
        t2 = rf.tan2_theta(h)
        c4 = h[:, 2] ** 4
        with np.errstate(over="ignore"):
            return np.where(h[:, 2] > 0, 1.0 / (np.pi * a * a * c4 * (1.0 + t2 / (a * a)) ** 2), 0.0)

    def _pdf(self, wi, wo):
        h, ok = rf.half_vector(wi, wo)
        woh = rf.dot(wo, h)
        ok &= woh > 0
        return np.where(ok, self._d(h, self.alpha_claimed) * h[:, 2] / (4 * np.where(ok, woh, 1.0)), 0.0)

    def _eval(self, wi, wo):
        return np.ones((wi.shape[0], 1))

    def _sample(self, wo, u):
        u1 = u[:, 1]
        tan_t = self.alpha * np.sqrt(u1 / (1.0 - u1))
        cos_t = 1.0 / np.sqrt(1.0 + tan_t * tan_t)
        h = frame.spherical_direction(np.arccos(cos_t), 2 * np.pi * u[:, 2])
        woh = rf.dot(wo, h)
        wi = 2 * woh[:, None] * h - wo
        pdf = np.where((woh > 0) & (wi[:, 2] > 0), self._pdf(wi, wo), 0.0)
        return wi, pdf, self._weight(wi, wo, pdf)


WO_0, WO_60, WO_85 = direction(0), direction(60, 20), direction(85, -30)


# -- the harness accepts exact samplers ----------------------------------------------------
@pytest.mark.parametrize("wo", [WO_0, WO_85], ids=["th0", "th85"])
def test_accepts_lambert(wo):
    r = chi2_test(models.from_spec({"model": "lambert"}), wo, N_SAMPLES)
    assert r.passed(LEVEL), r.report(LEVEL)
    assert abs(r.pdf_integral - 1.0) < 1e-4


@pytest.mark.parametrize("n, wo", [(30.0, WO_60), (8.0, WO_85)], ids=["n30-th60", "n8-th85"])
def test_accepts_exact_power_cosine_lobe(n, wo):
    r = chi2_test(PowerCosineLobe(n), wo, N_SAMPLES)
    assert r.passed(LEVEL), r.report(LEVEL)
    if n == 8.0:  # the lobe about a grazing mirror direction is cut by the horizon
        assert r.successes < 0.8 * N_SAMPLES


@pytest.mark.parametrize("alpha, wo", [(0.05, WO_0), (0.05, WO_85), (0.5, WO_60)],
                         ids=["a0.05-th0", "a0.05-th85", "a0.5-th60"])
def test_accepts_exact_sharp_ggx_lobe(alpha, wo):
    r = chi2_test(GGXNormalsLobe(alpha), wo, N_SAMPLES)
    assert r.passed(LEVEL), r.report(LEVEL)


def test_naive_pole_binning_cannot_resolve_a_sharp_lobe():
    """Why the harness rotates the domain: an exact sampler, binned about the normal with one
    4x4 rule per cell (Mitsuba's default), is rejected; the rotated adaptive test accepts it."""
    lobe = GGXNormalsLobe(0.05)
    naive = chi2_test(lobe, WO_0, N_SAMPLES, domain=pole_domain(), res=(40, 40), order=4, adaptive=False)
    assert not naive.passed(LEVEL), naive.report(LEVEL)
    assert chi2_test(lobe, WO_0, N_SAMPLES).passed(LEVEL)


# -- ... and rejects wrong ones (p-values far below any corrected level) -------------------
@pytest.mark.parametrize("factor", [0.85, 1.15])
@pytest.mark.parametrize("n, wo", [(30.0, WO_60), (300.0, WO_0)], ids=["n30-th60", "n300-th0"])
def test_rejects_power_cosine_lobe_with_wrong_exponent(n, wo, factor):
    r = chi2_test(PowerCosineLobe(n, n_claimed=factor * n), wo, N_SAMPLES)
    assert r.p_value < 1e-6, r.report(LEVEL)


@pytest.mark.parametrize("factor", [0.85, 1.15])
@pytest.mark.parametrize("alpha, wo", [(0.05, WO_0), (0.2, WO_85)], ids=["a0.05-th0", "a0.2-th85"])
def test_rejects_ggx_lobe_with_wrong_alpha(alpha, wo, factor):
    r = chi2_test(GGXNormalsLobe(alpha, alpha_claimed=factor * alpha), wo, N_SAMPLES)
    assert r.p_value < 1e-6, r.report(LEVEL)


def test_rejects_silently_lost_samples():
    """Dropping 2% of samples leaves the shape intact: only the failure-fraction test sees it."""
    r = chi2_test(PowerCosineLobe(30.0, drop=0.02), WO_60, N_SAMPLES)
    assert r.p_value >= LEVEL, r.report(LEVEL)
    assert r.p_failures < 1e-6, r.report(LEVEL)


def test_rejects_pdf_that_integrates_above_one():
    lobe = PowerCosineLobe(30.0)
    r = chi2_test(lobe, WO_60, N_SAMPLES, pdf=lambda wi, wo: 1.1 * lobe.pdf(wi, wo))
    assert r.p_failures == 0.0 and r.p_value >= LEVEL, r.report(LEVEL)


def test_sidak_level():
    assert sidak(0.01, 1) == pytest.approx(0.01)
    assert 1 - (1 - sidak(0.01, 150)) ** 150 == pytest.approx(0.01)


# -- every model ---------------------------------------------------------------------------
def test_every_registered_model_has_cases():
    cased = {c.model for c in all_cases()}
    missing = registered() - cased - set(EXEMPT)
    assert not missing, f"registered models without cases in tests/model_cases.py: {sorted(missing)}"


@pytest.mark.parametrize("case, theta, phi", MODEL_PARAMS)
def test_sampler_matches_pdf(case, theta, phi):
    brdf = build(case)
    r = chi2_test(brdf, direction(theta, phi), N_SAMPLES, seed=int(theta * 7 + phi))
    assert r.passed(LEVEL), f"{case.spec} at theta_o={theta}, phi_o={phi}:\n" + r.report(LEVEL)
