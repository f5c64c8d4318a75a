"""Oren & Nayar (1994), "Generalization of Lambert's reflectance model" (SIGGRAPH 94).

Parameters
----------
======  ==================================================  ======  ===========  =======
name    meaning                                             unit    range        default
======  ==================================================  ======  ===========  =======
albedo  reflectance rho of the Lambertian facets            --      [0, 1]       0.8 (color)
sigma   standard deviation of the facet slope angle         rad     [0, pi/2]    0.3
======  ==================================================  ======  ===========  =======

Model: the paper's full functional approximation (direct term with C1, C2, C3, and the
interreflection term), theta_i, theta_r the polar angles, dphi = phi_r - phi_i,
alpha = max(theta_i, theta_r), beta = min(theta_i, theta_r), s = sigma^2:

f = rho/pi [C1 + cos(dphi) C2 tan(beta) + (1 - |cos dphi|) C3 tan((alpha + beta)/2)]
    + 0.17 rho^2/pi s/(s + 0.13) (1 - cos(dphi) (2 beta/pi)^2),
C1 = 1 - 0.5 s/(s + 0.33),
C2 = 0.45 s/(s + 0.09) sin(alpha)                      if cos dphi >= 0,
     0.45 s/(s + 0.09) (sin(alpha) - (2 beta/pi)^3)    otherwise,
C3 = 0.125 s/(s + 0.09) (4 alpha beta/pi^2)^2.

The expression is symmetric in (theta_i, theta_r), hence reciprocal. For rough surfaces
(sigma >~ 0.8) at grazing forward scattering (both directions near the horizon, opposite
azimuths) the negative C2 term can exceed the others; f is clamped at 0 there (documented
approximation, the clamp keeps reciprocity). sigma = 0 is Lambert's law.

Energy: the interreflection term is a fit, and the white-furnace albedo exceeds 1 for
rho near 1: with rho = 1 it peaks at 1.050 (sigma ~ 0.3, theta_o -> 90 deg; 1.029 at
85 deg). It stays <= 1 for rho <= 0.95 over the whole sigma range (quadrature), so an
instance's ``energy_conserving`` is True only when albedo <= 0.95 in every channel.

Sampling: cosine-weighted hemisphere (its only lobe is diffuse; inherited default).

Known limits: the fit is for a Gaussian slope distribution and isotropic roughness; the
polar dependence diverges like tan(beta) at grazing retro-reflection (f cos theta stays
bounded).
"""

from __future__ import annotations

import numpy as np

from ..base import BRDF
from ..params import Param
from ..registry import register

#: albedo below which the model's white-furnace albedo stays <= 1 for every sigma
ENERGY_SAFE_ALBEDO = 0.95


@register
class OrenNayar(BRDF):
    """Oren-Nayar rough diffuse BRDF (full 1994 model with interreflections)."""

    name = "oren-nayar"
    params = (
        Param("albedo", "color", "reflectance of the Lambertian facets", "", 0.0, 1.0, 0.8),
        Param("sigma", "float", "standard deviation of the facet slope angle", "rad", 0.0, np.pi / 2, 0.3),
    )
    #: False: the albedo exceeds 1 for facet albedo > 0.95 (instances say per parameters)
    energy_conserving = False

    def __init__(self, albedo, sigma, wavelengths=None):
        self.rho = np.asarray(albedo, dtype=np.float64)
        self.sigma = float(sigma)
        s = self.sigma**2
        self._c1 = 1.0 - 0.5 * s / (s + 0.33)
        self._b = 0.45 * s / (s + 0.09)
        self._c3 = 0.125 * s / (s + 0.09)
        self._k2 = 0.17 * s / (s + 0.13)
        self.energy_conserving = bool(np.all(self.rho <= ENERGY_SAFE_ALBEDO))

    def _eval(self, wi, wo):
        si = np.hypot(wi[:, 0], wi[:, 1])
        so = np.hypot(wo[:, 0], wo[:, 1])
        th_i = np.arctan2(si, wi[:, 2])
        th_o = np.arctan2(so, wo[:, 2])
        alpha = np.maximum(th_i, th_o)
        beta = np.minimum(th_i, th_o)
        ss = si * so
        pos = ss > 1e-300
        cphi = np.where(pos, (wi[:, 0] * wo[:, 0] + wi[:, 1] * wo[:, 1]) / np.where(pos, ss, 1.0), 0.0)
        cphi = np.clip(cphi, -1.0, 1.0)
        # tan(beta) from the direction nearer the normal, cos floored so it stays finite
        near_i = th_i <= th_o
        sb = np.where(near_i, si, so)
        cb = np.maximum(np.where(near_i, wi[:, 2], wo[:, 2]), 1e-150)
        tan_b = sb / cb
        b2 = 2.0 * beta / np.pi
        c2 = self._b * np.where(cphi >= 0, np.sin(alpha), np.sin(alpha) - b2**3)
        c3 = self._c3 * (4.0 * alpha * beta / np.pi**2) ** 2
        direct = self._c1 + cphi * c2 * tan_b + (1.0 - np.abs(cphi)) * c3 * np.tan(0.5 * (alpha + beta))
        inter = self._k2 * (1.0 - cphi * b2**2)
        f = (self.rho / np.pi) * direct[:, None] + (self.rho**2 / np.pi) * inter[:, None]
        return np.maximum(f, 0.0)
