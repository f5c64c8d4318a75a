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
denominators keep it finite).
"""

from __future__ import annotations

import numpy as np

from .. import fresnel, frame, warps
from ..base import BRDF
from ..params import Param
from ..registry import register
from .lobes import sample_diffuse_or_specular


@register
class AshikhminShirley(BRDF):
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
        self._norm_s = np.sqrt((self.nu + 1.0) * (self.nv + 1.0)) / (8 * np.pi)
        self._w_d = float(np.mean(self.rd * (1.0 - self.rs)))
        self._rs_mean = float(np.mean(self.rs))

    def _fresnel(self, c):
        # Schlick with rs as F0; the cosine is clamped to [0, 1] (rounding can put wi.h
        # a few ulp above 1, and (1 - c)^5 must not turn negative)
        return fresnel.schlick(c, self.rs)

    def _eval(self, wi, wo):
        h, _ = frame.half_vector(wi, wo)
        kh = frame.dot(wi, h)
        e = warps.anisotropic_power_exponent(h, self.nu, self.nv)
        den = np.maximum(kh * np.maximum(wi[:, 2], wo[:, 2]), 1e-290)
        spec = self._norm_s * np.power(h[:, 2], e) / den
        f_s = spec[:, None] * self._fresnel(kh)
        g = (1.0 - (1.0 - 0.5 * wi[:, 2]) ** 5) * (1.0 - (1.0 - 0.5 * wo[:, 2]) ** 5)
        f_d = (28.0 / (23.0 * np.pi)) * self.rd * (1.0 - self.rs) * g[:, None]
        return f_s + f_d

    def _p_spec(self, wo):
        w_s = self._rs_mean + (1.0 - self._rs_mean) * np.clip(1.0 - wo[:, 2], 0.0, 1.0) ** 5
        tot = self._w_d + w_s
        return np.where(tot > 0, w_s / np.where(tot > 0, tot, 1.0), 0.5)

    def _pdf(self, wi, wo):
        p = self._p_spec(wo)
        h, _ = frame.half_vector(wi, wo)
        p_h = warps.anisotropic_power_cosine_pdf(h, self.nu, self.nv)
        p_s = warps.half_to_incident_pdf(p_h, frame.dot(wo, h))
        return (1.0 - p) * warps.cosine_hemisphere_pdf(wi) + p * p_s

    def _spec_sample(self, wo, u2):
        """Half vector from the specular lobe's own distribution, reflected: wi."""
        return warps.reflect_about(wo, warps.sample_anisotropic_power_cosine(u2, self.nu, self.nv))

    def _sample(self, wo, u):
        return sample_diffuse_or_specular(self, wo, u, self._p_spec(wo), self._spec_sample)
