"""BRDF models behind one vectorised interface (see :mod:`brdf.models.base` for conventions).

>>> from brdf import models
>>> brdf = models.from_spec({"model": "microfacet", "distribution": "ggx", "alpha": 0.2, "ior": "Cu"})
>>> f = brdf.eval(wi, wo)            # (N, C) 1/sr, no cosine
>>> wi, pdf, weight = brdf.sample(wo, u)
"""

from .base import BRDF, Sample
from .registry import from_spec, list_models, register, register_factory

# model families register themselves on import
from . import analytic  # noqa: E402,F401

__all__ = ["BRDF", "Sample", "from_spec", "list_models", "register", "register_factory"]
