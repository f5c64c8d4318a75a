"""A weighted sum of BRDFs: a diffuse term plus several specular lobes as one spec.

f(wi, wo) = sum_j s_j f_j(wi, wo),   s_j >= 0 a scale per term (one value or one per channel)

The form in which fitted analytic models are stored (Ngan, Durand & Matusik 2005,
"Experimental Analysis of BRDF Models", fit a Lambertian term plus one or two lobes of each
model; Cook & Torrance 1982 sum several Beckmann slopes): every term is an ordinary spec,
so a sum of a ``lambert`` and two ``microfacet`` lobes, each with its own colour, is

    {"model": "sum",
     "terms": [{"model": "lambert", "albedo": [0.3, 0.2, 0.1]},
               {"model": "microfacet", "alpha": 0.05, "eta": 1.5, "k": 0},
               {"model": "microfacet", "alpha": 0.4, "eta": 1.5, "k": 0}],
     "scales": [1, [0.9, 0.8, 0.7], 0.2]}

Parameters
----------
======  ===========================================  =====  ===========  ===========
name    meaning                                      unit   range        default
======  ===========================================  =====  ===========  ===========
terms   the summed BRDFs, each a spec (1 to 8)       --     --           (required)
scales  scale of each term in [0, 1e6]: a            --     --           -- (all 1)
        number or a colour
======  ===========================================  =====  ===========  ===========

A ``wavelengths`` list given to the sum is passed to every term that has none; all terms
must have the same number of channels.

Sampling: one-sample mixture (Veach 1997, sec. 9.2.2). ``u[:, 0]`` picks term j with
probability p_j proportional to mean(s_j) times term j's directional albedo at normal
incidence (a fixed 1024-sample estimate made once, floored at 1e-3 of the mean so that
every term with a non-zero scale keeps p_j > 0), is rescaled to [0, 1) within its
interval and handed with ``u[:, 1:]`` to term j's own sampler; the pdf is the mixture
sum_j p_j pdf_j(wi | wo) whichever term drew wi, and weight = f cos theta_i / pdf.

Known limits: ``energy_conserving`` is claimed only when every term conserves energy and
sum_j max(s_j) <= 1 (a sufficient bound); terms are evaluated one after another.
"""

from __future__ import annotations

import numpy as np

from ..base import BRDF
from ..params import Param
from ..registry import from_spec, register

MAX_TERMS = 8
SCALE_RANGE = (0.0, 1e6)
#: rows of the albedo estimate that sets the mixture probabilities
_ALBEDO_SAMPLES = 1024


@register
class Sum(BRDF):
    """A weighted sum of BRDFs (diffuse plus several lobes), sampled as a mixture."""

    name = "sum"
    params = (
        Param("terms", "list", f"the summed BRDFs, each a model spec (1 to {MAX_TERMS})"),
        Param("scales", "list", "scale of each term in [0, 1e6]: a number or one per channel (default 1)",
              optional=True),
    )

    def __init__(self, terms, scales=None, wavelengths=None):
        if not 1 <= len(terms) <= MAX_TERMS:
            raise ValueError(f"sum.terms: expected 1 to {MAX_TERMS} terms, got {len(terms)}")
        self.terms = []
        for j, term in enumerate(terms):
            if not isinstance(term, dict):
                raise ValueError(f"sum.terms[{j}]: expected a model spec (a JSON object), got {type(term).__name__}")
            if wavelengths is not None and "wavelengths" not in term:
                term = {**term, "wavelengths": [float(x) for x in wavelengths]}
            try:
                self.terms.append(from_spec(term))
            except ValueError as e:
                raise ValueError(f"sum.terms[{j}]: {e}") from None
        self.channels = self.terms[0].channels
        for j, t in enumerate(self.terms):
            if t.channels != self.channels:
                raise ValueError(f"sum.terms[{j}]: has {t.channels} channels, terms[0] has {self.channels}")
        if scales is None:
            scales = [1.0] * len(terms)
        if len(scales) != len(terms):
            raise ValueError(f"sum.scales: expected {len(terms)} scales (one per term), got {len(scales)}")
        self.scales = np.array([self._check_scale(j, s) for j, s in enumerate(scales)])  # (J, C)
        self.energy_conserving = bool(all(t.energy_conserving for t in self.terms)
                                      and self.scales.max(axis=1).sum() <= 1.0)
        self.probabilities = self._mixture()
        self._cum = np.cumsum(self.probabilities)
        self._cum[-1] = 1.0

    @property
    def isotropic(self) -> bool:
        """Every term that contributes (a scale not all zero) is isotropic."""
        return all(t.isotropic for t, s in zip(self.terms, self.scales) if s.any())

    def _check_scale(self, j: int, s) -> np.ndarray:
        vals = s if isinstance(s, (list, tuple)) else [s]
        if len(vals) not in (1, self.channels):
            raise ValueError(f"sum.scales[{j}]: expected one value or {self.channels} (one per channel), got {len(vals)}")
        out = []
        for c, x in enumerate(vals):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not np.isfinite(x) \
                    or not SCALE_RANGE[0] <= x <= SCALE_RANGE[1]:
                raise ValueError(f"sum.scales[{j}][{c}]: expected a number in {list(SCALE_RANGE)}, got {x!r}")
            out.append(float(x))
        return np.broadcast_to(np.array(out), (self.channels,)).copy()

    def _mixture(self) -> np.ndarray:
        """p_j: mean scale times albedo at normal incidence, floored; 0 for a zero scale."""
        scale = self.scales.mean(axis=1)
        est = np.array([float(np.mean(t.albedo(np.array([[0.0, 0.0, 1.0]]), n=_ALBEDO_SAMPLES)))
                        for t in self.terms]) * scale
        est = np.where(np.isfinite(est), np.maximum(est, 0.0), 0.0)
        live = scale > 0
        if not live.any():
            return np.full(len(self.terms), 1.0 / len(self.terms))
        floor = 1e-3 * (est[live].mean() if est[live].sum() > 0 else 1.0)
        p = np.where(live, np.maximum(est, floor), 0.0)
        return p / p.sum()

    def _eval(self, wi, wo):
        f = np.zeros((wi.shape[0], self.channels))
        for t, s in zip(self.terms, self.scales):
            if s.any():
                f += s * t.eval(wi, wo)
        return f

    def _pdf(self, wi, wo):
        p = np.zeros(wi.shape[0])
        for t, pj in zip(self.terms, self.probabilities):
            if pj > 0:
                p += pj * t.pdf(wi, wo)
        return p

    def _sample(self, wo, u):
        j = np.minimum(np.searchsorted(self._cum, u[:, 0], side="right"), len(self.terms) - 1)
        lo = np.concatenate(([0.0], self._cum[:-1]))[j]
        width = self.probabilities[j]
        u = u.copy()
        u[:, 0] = np.clip((u[:, 0] - lo) / np.where(width > 0, width, 1.0), 0.0, np.nextafter(1.0, 0.0))
        wi = np.zeros((wo.shape[0], 3))
        wi[:, 2] = 1.0
        drawn = np.zeros(wo.shape[0], dtype=bool)  # False where the term's sampler failed
        for k, t in enumerate(self.terms):
            rows = np.flatnonzero(j == k)
            if len(rows):
                s = t.sample(wo[rows], u[rows])
                wi[rows] = s.wi
                drawn[rows] = s.pdf > 0
        pdf = np.where(drawn & (wi[:, 2] > 0), self._pdf(wi, wo), 0.0)
        return wi, pdf, self._weight(wi, wo, pdf)
