"""Conductor microfacet reflection (GGX / Beckmann, Smith masking, exact Fresnel).

f(wi, wo) = F(wo.wm) D(wm) G1(wi) G1(wo) / (4 cos theta_i cos theta_o),  wm = normalize(wi + wo)

(Walter et al. 2007, eq. 20, with the separable Smith G of Heitz 2014.)
Sampled through visible normals: wm ~ D_wo (Heitz 2018 for GGX; an exact slope-CDF
inversion for Beckmann, Heitz & d'Eon 2014 / Jakob 2014), wi = reflect(wo, wm), so

pdf(wi) = D_wo(wm) / (4 |wo.wm|) = G1(wo) D(wm) / (4 cos theta_o),  weight = F(wo.wm) G1(wi).

Parameters
----------
============  ==========================================  =====  ===========  =========
name          meaning                                     unit   range        default
============  ==========================================  =====  ===========  =========
distribution  microfacet normal distribution              --     ggx|beckmann ggx
alpha         isotropic roughness (slope std. dev. scale) --     [1e-4, 1]    (*)
alpha_u       roughness along the tangent x               --     [1e-4, 1]    (*)
alpha_v       roughness along the bitangent y             --     [1e-4, 1]    (*)
ior           named optical constants                     --     see optics   "Cu"
eta, k        complex index n + i k per channel           --     see params   --
============  ==========================================  =====  ===========  =========

(*) give either ``alpha`` or both ``alpha_u`` and ``alpha_v`` (required).

Known limits: single scattering only (energy is lost at high roughness, as with every
Smith model); no transmission. Evaluation and sampling run in compiled kernels
(``backend = "numba"``, default); ``backend = "numpy"`` runs the readable reference path.
"""

from __future__ import annotations

import numpy as np

from .. import frame, microfacet as mf, optics
from ..base import BRDF, Sample
from ..kernels import microfacet as kern
from ..kernels.special import slope_table
from ..params import INDEX_PARAMS, Param
from ..registry import register

ROUGHNESS_RANGE = (1e-4, 1.0)
_NO_TABLE = np.zeros((2, 2))


@register
class Microfacet(BRDF):
    """Conductor microfacet BRDF: GGX or Beckmann D, separable Smith G, exact Fresnel."""

    name = "microfacet"
    params = (
        Param("distribution", "choice", "microfacet normal distribution", "", default="ggx",
              choices=mf.DISTRIBUTIONS),
        Param("alpha", "float", "isotropic roughness (give this or alpha_u and alpha_v)", "",
              *ROUGHNESS_RANGE, optional=True),
        Param("alpha_u", "float", "roughness along the tangent x", "", *ROUGHNESS_RANGE, optional=True),
        Param("alpha_v", "float", "roughness along the bitangent y", "", *ROUGHNESS_RANGE, optional=True),
        *INDEX_PARAMS,
    )
    #: "numba" (compiled kernels) or "numpy" (reference path)
    backend = "numba"

    def __init__(self, distribution="ggx", alpha=None, alpha_u=None, alpha_v=None,
                 ior=None, eta=None, k=None, wavelengths=None):
        mf._check(distribution)
        if alpha is not None and (alpha_u is not None or alpha_v is not None):
            raise ValueError("microfacet.alpha: give either 'alpha' or 'alpha_u'/'alpha_v', not both")
        if alpha is None:
            if alpha_u is None or alpha_v is None:
                missing = "alpha_v" if alpha_u is not None else "alpha_u" if alpha_v is not None else "alpha"
                raise ValueError(f"microfacet.{missing}: missing (give 'alpha', or both 'alpha_u' and 'alpha_v')")
            ax, ay = float(alpha_u), float(alpha_v)
        else:
            ax = ay = float(alpha)
        for nm, v in (("alpha_u", ax), ("alpha_v", ay)):
            if not ROUGHNESS_RANGE[0] <= v <= ROUGHNESS_RANGE[1]:
                raise ValueError(f"microfacet.{nm}: {v} is outside the accepted range {list(ROUGHNESS_RANGE)}")
        self.distribution = distribution
        self.ax, self.ay = ax, ay
        channels = 3 if wavelengths is None else len(wavelengths)
        if eta is not None:
            eta = np.broadcast_to(np.asarray(eta, dtype=np.float64), (channels,)).copy()
        if k is not None:
            k = np.broadcast_to(np.asarray(k, dtype=np.float64), (channels,)).copy()
        self.fresnel = optics.fresnel_from_params(self.name, ior, eta, k, wavelengths, channels,
                                                  default_ior="Cu")
        self.channels = self.fresnel.channels
        self._kdata = kern.fresnel_kernel_data(self.fresnel)
        self._dist_id = kern.DIST_ID[distribution]

    # -- reference (numpy) path ------------------------------------------------------
    def _eval(self, wi, wo):
        h, _ = frame.half_vector(wi, wo)
        d = mf.D(self.distribution, h, self.ax, self.ay)
        g = mf.G_separable(self.distribution, wi, wo, self.ax, self.ay, h)
        f = self.fresnel(frame.dot(wo, h))
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            s = d * g / (4.0 * wi[:, 2] * wo[:, 2])
        s = np.where(np.isfinite(s), s, 0.0)  # cos_i cos_o underflows at grazing angles
        return f * s[:, None]

    def _pdf(self, wi, wo):
        h, _ = frame.half_vector(wi, wo)
        c = frame.dot(wo, h)
        dv = mf.D_visible(self.distribution, wo, h, self.ax, self.ay)
        return np.where(c > 0, dv / (4.0 * np.where(c > 0, c, 1.0)), 0.0)

    def _sample(self, wo, u):
        wm = mf.sample_visible(self.distribution, wo, u[:, 1:], self.ax, self.ay)
        wi = mf.reflect(wo, wm)
        c = frame.dot(wo, wm)
        pos = c > 0
        dv = mf.D_visible(self.distribution, wo, wm, self.ax, self.ay)
        pdf = np.where(pos, dv / (4.0 * np.where(pos, c, 1.0)), 0.0)
        # f cos(theta_i) / pdf = F(wo.wm) G1(wi)
        weight = self.fresnel(c) * mf.G1(self.distribution, wi, self.ax, self.ay, wm)[:, None]
        weight = np.where((pdf > 0)[:, None], weight, 0.0)
        return wi, pdf, weight

    # -- public interface: compiled kernels unless backend == "numpy" -------------------
    def eval(self, wi, wo) -> np.ndarray:
        if self.backend == "numpy":
            return super().eval(wi, wo)
        wi, wo = kern.pair_arrays(wi, wo)
        out = np.empty((kern.rows(wi, wo), self.channels))
        kern.microfacet_eval(wi, wo, self._dist_id, self.ax, self.ay, *self._kdata, out)
        return out

    def pdf(self, wi, wo) -> np.ndarray:
        if self.backend == "numpy":
            return super().pdf(wi, wo)
        wi, wo = kern.pair_arrays(wi, wo)
        out = np.empty(kern.rows(wi, wo))
        kern.microfacet_pdf(wi, wo, self._dist_id, self.ax, self.ay, out)
        return out

    def sample(self, wo, u) -> Sample:
        if self.backend == "numpy":
            return super().sample(wo, u)
        wo, u = kern.sample_arrays(wo, u)
        n = kern.rows(wo, u)
        wi = np.empty((n, 3))
        pdf = np.empty(n)
        weight = np.empty((n, self.channels))
        slopes = slope_table() if self.distribution == "beckmann" else _NO_TABLE
        kern.microfacet_sample(wo, u, self._dist_id, self.ax, self.ay, *self._kdata, slopes, wi, pdf, weight)
        return Sample(wi, pdf, weight)
