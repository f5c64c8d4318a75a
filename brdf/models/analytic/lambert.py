"""Lambertian diffuse reflection: f = albedo / pi (Lambert 1760, "Photometria").

Parameters
----------
======  ==========================  ======  ======  ===========
name    meaning                     unit    range   default
======  ==========================  ======  ======  ===========
albedo  hemispherical reflectance   --      [0, 1]  0.8 (color)
======  ==========================  ======  ======  ===========

Sampled by cosine-weighted hemisphere sampling (exact: weight = albedo). Evaluation,
pdf and sampling run in :mod:`brdf.models.kernels.empirical`.
"""

from __future__ import annotations

import numpy as np

from ..kernels import empirical
from ..params import Param
from ..registry import register
from .empirical import EmpiricalModel


@register
class Lambert(EmpiricalModel):
    """Lambertian diffuse reflector, f = albedo / pi."""

    name = "lambert"
    params = (Param("albedo", "color", "hemispherical reflectance", "", 0.0, 1.0, 0.8),)

    def __init__(self, albedo, wavelengths=None):
        self.albedo_ = np.asarray(albedo, dtype=np.float64)
        self.kernel = empirical.model(empirical.LAMBERT, (), [self.albedo_ / np.pi])
