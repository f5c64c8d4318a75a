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
ior           named optical constants                     --     see optics   -- (Cu)
eta           index n per channel                         --     [1e-3, 100]  --
k             extinction k per channel                    --     [0, 100]     --
============  ==========================================  =====  ===========  =========

(*) give either ``alpha`` or both ``alpha_u`` and ``alpha_v`` (required).
Without ``ior`` and ``eta`` the index is copper's (``"ior": "Cu"``).

Known limits: single scattering only (energy is lost at high roughness, as with every
Smith model); no transmission. D, G1 and the visible-normal samplers are those of
:class:`brdf.models.microfacet.MicrofacetDistribution`; eval, pdf, eval_pdf and sample run in
the compiled kernels of :mod:`brdf.models.kernels.microfacet`.
"""

from __future__ import annotations

import numpy as np

from .. import optics
from ..kernels import microfacet as kern
from ..microfacet import SMITH, MicrofacetDistribution
from ..params import INDEX_PARAMS, Param
from ..registry import register
from .compiled import KernelBRDF

ROUGHNESS_RANGE = (1e-4, 1.0)


@register
class Microfacet(KernelBRDF):
    """Conductor microfacet BRDF: GGX or Beckmann D, separable Smith G, exact Fresnel."""

    name = "microfacet"
    params = (
        Param("distribution", "choice", "microfacet normal distribution", "", default="ggx",
              choices=SMITH),
        Param("alpha", "float", "isotropic roughness (give this or alpha_u and alpha_v)", "",
              *ROUGHNESS_RANGE, optional=True),
        Param("alpha_u", "float", "roughness along the tangent x", "", *ROUGHNESS_RANGE, optional=True),
        Param("alpha_v", "float", "roughness along the bitangent y", "", *ROUGHNESS_RANGE, optional=True),
        *INDEX_PARAMS,
    )

    def __init__(self, distribution="ggx", alpha=None, alpha_u=None, alpha_v=None,
                 ior=None, eta=None, k=None, wavelengths=None):
        if distribution not in SMITH:
            raise ValueError(f"microfacet.distribution: {distribution!r} is not one of {list(SMITH)}")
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
        self.distribution = MicrofacetDistribution(distribution, ax, ay)
        self.ax, self.ay = ax, ay
        channels = 3 if wavelengths is None else len(wavelengths)
        if eta is not None:
            eta = np.broadcast_to(np.asarray(eta, dtype=np.float64), (channels,)).copy()
        if k is not None:
            k = np.broadcast_to(np.asarray(k, dtype=np.float64), (channels,)).copy()
        self.fresnel = optics.fresnel_from_params(self.name, ior, eta, k, wavelengths, channels,
                                                  default_ior="Cu")
        self.channels = self.fresnel.channels
        self._args = (*self.distribution.args, *self.fresnel.kernel_data())

    @property
    def isotropic(self) -> bool:
        """alpha_u == alpha_v: D and G1 then depend on the half vector's and the directions'
        elevations only."""
        return self.ax == self.ay

    def _rows(self, wi, wo, f, p, want_f, want_p, par):
        kern.smith_rows(wi, wo, *self._args, f, p, want_f, want_p, par)

    def _sample_rows(self, wo, u, wi, pdf, weight, par):
        kern.smith_sample(wo, u, *self._args, wi, pdf, weight, par)
