"""Ashikhmin & Shirley (2000), "An anisotropic Phong BRDF model" (J. Graphics Tools 5(2)).

Parameters
----------
====  ===================================================  ======  =========  =======
name  meaning                                              unit    range      default
====  ===================================================  ======  =========  =======
rd    diffuse reflectance of the substrate                 --      [0, 1]     0.5 (color)
rs    specular reflectance at normal incidence (F0)        --      [0, 1]     0.05 (color)
nu    Phong exponent along the tangent (+x)                --      [0, 1e6]   100
nv    Phong exponent along the bitangent (+y)              --      [0, 1e6]   100
====  ===================================================  ======  =========  =======

Model (the paper's specular and diffuse terms; k1 = wi, k2 = wo, h the half vector)
-----------------------------------------------------------------------------------
f_s = sqrt((nu+1)(nv+1)) / (8 pi) (n.h)^((nu (h.u)^2 + nv (h.v)^2)/(1 - (n.h)^2))
      / ((h.k) max(n.k1, n.k2)) F(k.h),      F(c) = rs + (1 - rs)(1 - c)^5   (Schlick),
f_d = 28 rd / (23 pi) (1 - rs) (1 - (1 - n.k1/2)^5) (1 - (1 - n.k2/2)^5),
f = f_s + f_d.

Reciprocal and non-negative. The paper designs it to conserve energy (the coupled diffuse
term uses what the specular layer does not reflect); the tests check numerically that
the albedo stays <= 1 (at most 0.969 over the settings tried, rd, rs in [0, 1]).

Importance sampling (as in the paper)
------------------------------------
``u[:, 0]`` picks the diffuse lobe (cosine-weighted) with probability w_d/(w_d + w_s),
w_d = mean(rd (1 - rs)), w_s = mean(F(cos theta_o)) (the specular reflectance seen from wo;
1/2 each when both vanish), else the specular lobe: h from
p(h) = sqrt((nu+1)(nv+1))/(2 pi) (n.h)^(nu cos^2 phi_h + nv sin^2 phi_h),
wi = mirror of wo about h, p(wi) = p(h)/(4 wo.h). The pdf is the mixture of both lobes.

Known limits: exponents near 0 give a lobe that does not vanish at grazing half vectors;
the 1/max(cos) factor makes f large for grazing opposite directions (floored
denominators keep it finite). Evaluation, pdf and sampling run in
:mod:`brdf.models.kernels.empirical`.
"""

from __future__ import annotations

import numpy as np

from ..kernels import empirical
from ..params import Param
from ..registry import register
from .empirical import EmpiricalModel


@register
class AshikhminShirley(EmpiricalModel):
    """Anisotropic Phong BRDF of Ashikhmin & Shirley (2000) with coupled diffuse term."""

    name = "ashikhmin-shirley"
    params = (
        Param("rd", "color", "diffuse reflectance of the substrate", "", 0.0, 1.0, 0.5),
        Param("rs", "color", "specular reflectance at normal incidence (Schlick F0)", "", 0.0, 1.0, 0.05),
        Param("nu", "float", "Phong exponent along the tangent (+x)", "", 0.0, 1e6, 100.0),
        Param("nv", "float", "Phong exponent along the bitangent (+y)", "", 0.0, 1e6, 100.0),
    )
    energy_conserving = True

    def __init__(self, rd, rs, nu, nv, wavelengths=None):
        self.rd = np.asarray(rd, dtype=np.float64)
        self.rs = np.asarray(rs, dtype=np.float64)
        self.nu = float(nu)
        self.nv = float(nv)
        norm_h = np.sqrt((self.nu + 1.0) * (self.nv + 1.0)) / (2 * np.pi)  # of p(h)
        norm_s = np.sqrt((self.nu + 1.0) * (self.nv + 1.0)) / (8 * np.pi)  # of f_s
        # lobe weights: the diffuse w_d = mean(rd (1 - rs)); the specular one, Schlick's
        # F(cos theta_o) of mean(rs), is computed per row in the kernel
        w_d = float(np.mean(self.rd * (1.0 - self.rs)))
        self.kernel = empirical.model(
            empirical.ASHIKHMIN_SHIRLEY, (self.nu, self.nv, norm_s, w_d, float(np.mean(self.rs)), norm_h),
            [self.rs, 1.0 - self.rs, (28.0 / (23.0 * np.pi)) * self.rd * (1.0 - self.rs)])

    @property
    def isotropic(self) -> bool:
        """nu == nv: the exponent nu (h.u)^2 + nv (h.v)^2 is then nu (1 - (n.h)^2)."""
        return self.nu == self.nv
