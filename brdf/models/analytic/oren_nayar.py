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

Sampling: cosine-weighted hemisphere (its only lobe is diffuse). Evaluation, pdf and
sampling run in :mod:`brdf.models.kernels.empirical`.

Known limits: the fit is for a Gaussian slope distribution and isotropic roughness; the
polar dependence diverges like tan(beta) at grazing retro-reflection (f cos theta stays
bounded).
"""

from __future__ import annotations

import numpy as np

from ..kernels import empirical
from ..params import Param
from ..registry import register
from .empirical import EmpiricalModel

#: albedo below which the model's white-furnace albedo stays <= 1 for every sigma
ENERGY_SAFE_ALBEDO = 0.95


@register
class OrenNayar(EmpiricalModel):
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
        c1 = 1.0 - 0.5 * s / (s + 0.33)
        b = 0.45 * s / (s + 0.09)
        c3 = 0.125 * s / (s + 0.09)
        k2 = 0.17 * s / (s + 0.13)
        self.energy_conserving = bool(np.all(self.rho <= ENERGY_SAFE_ALBEDO))
        self.kernel = empirical.model(empirical.OREN_NAYAR, (c1, b, c3, k2),
                                      [self.rho / np.pi, self.rho**2 / np.pi])
