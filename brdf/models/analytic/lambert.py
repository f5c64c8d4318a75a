"""Lambertian diffuse reflection: f = albedo / pi.

Parameters
----------
albedo : color, [0, 1], default 0.8 -- hemispherical reflectance (scalar or per channel).

Sampled by cosine-weighted hemisphere sampling (exact: weight = albedo).
"""

from __future__ import annotations

import numpy as np

from ..base import BRDF
from ..params import Param
from ..registry import register


@register
class Lambert(BRDF):
    """Lambertian diffuse reflector, f = albedo / pi."""

    name = "lambert"
    params = (Param("albedo", "color", "hemispherical reflectance", "", 0.0, 1.0, 0.8),)

    def __init__(self, albedo, wavelengths=None):
        self.albedo_ = albedo

    def _eval(self, wi, wo):
        # one row, broadcast: BRDF.eval fills its result with it, eval_float32 reads it as is
        return np.broadcast_to(self.albedo_ / np.pi, (wi.shape[0], self.albedo_.size))
