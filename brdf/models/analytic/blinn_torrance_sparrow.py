"""Blinn (1977), "Models of light reflection for computer synthesized pictures".

f = kd / pi + ks D G F / (4 (n.l)(n.v))

with the Torrance-Sparrow V-cavity G = min(1, 2 (n.h)(n.v)/(v.h), 2 (n.h)(n.l)/(v.h))
(as Blinn gives it), F the Fresnel reflectance at l.h (exact complex index, or the named
material's table), and one of Blinn's three distributions of the half-vector angle b,
each normalised here so that int D(h) cos b dh = 1 over the hemisphere:

============== ================================== =========================== ==========
distribution   Blinn's form                       normalised D                m mapping
============== ================================== =========================== ==========
gaussian       exp(-(b / m)^2)  (Torrance-        C(m) exp(-(b/m)^2), C by    as is
               Sparrow)                           series, cached per m
trowbridge-    (c^2 / (cos^2 b (c^2-1) + 1))^2    m^2 / (pi cos^4 b            c = m
reitz                                             (m^2 + tan^2 b)^2)  (= GGX)
phong          cos^e b                            (e + 2)/(2 pi) cos^e b       e = 2/m^2 - 2
============== ================================== =========================== ==========

Parameters
----------
============  ====================================  =====  =============  ==========
name          meaning                               unit   range          default
============  ====================================  =====  =============  ==========
distribution  D of the half-vector angle            --     see above      gaussian
m             roughness (mapped as above)           --     [1e-4, 1]      0.2
ks            specular scale                        --     [0, 1]         1.0
kd            diffuse reflectance (color)           --     [0, 1]         0.0
ior           named optical constants               --     see optics     -- (Cu)
eta           index n per channel                   --     [1e-3, 100]    --
k             extinction k per channel              --     [0, 100]       --
============  ====================================  =====  =============  ==========

Without ``ior`` and ``eta`` the index is copper's (``"ior": "Cu"``).

Sampling: lobe by u[:, 0] (see :mod:`brdf.models.analytic.diffuse_specular`), h from
D(h) cos b (exact inversion for Trowbridge-Reitz and Phong; for the Gaussian, Newton's
method on a Chebyshev series of its CDF, see
:func:`brdf.models.kernels.distributions.gaussian_table`).

Known limits: kd and ks are independent, so kd + ks > 1 can reflect more than it
receives (``energy_conserving`` is set per instance); V-cavity G; single scattering.
"""

from __future__ import annotations

import numpy as np

from .. import optics
from ..params import INDEX_PARAMS, Param
from ..registry import register
from .diffuse_specular import DiffuseSpecularLobes

DISTRIBUTIONS = ("gaussian", "trowbridge-reitz", "phong")
M_RANGE = (1e-4, 1.0)


@register
class BlinnTorranceSparrow(DiffuseSpecularLobes):
    """Blinn 1977: Lambert plus a normalised Gaussian / Trowbridge-Reitz / Phong microfacet lobe."""

    name = "blinn-torrance-sparrow"
    params = (
        Param("distribution", "choice", "distribution of the half-vector angle", "", default="gaussian",
              choices=DISTRIBUTIONS),
        Param("m", "float", "roughness (gaussian width in radians, TR c, phong e = 2/m^2 - 2)", "",
              *M_RANGE, 0.2),
        Param("ks", "float", "specular scale", "", 0.0, 1.0, 1.0),
        Param("kd", "color", "diffuse reflectance", "", 0.0, 1.0, 0.0),
        *INDEX_PARAMS,
    )
    #: kd + ks may exceed 1; each instance says whether it conserves energy
    energy_conserving = False

    def __init__(self, distribution="gaussian", m=0.2, ks=1.0, kd=0.0, ior=None, eta=None, k=None,
                 wavelengths=None):
        if distribution not in DISTRIBUTIONS:
            raise ValueError(f"blinn-torrance-sparrow.distribution: {distribution!r} is not one of {list(DISTRIBUTIONS)}")
        m = float(m)
        if not M_RANGE[0] <= m <= M_RANGE[1]:
            raise ValueError(f"blinn-torrance-sparrow.m: {m} is outside the accepted range {list(M_RANGE)}")
        channels = 3 if wavelengths is None else len(wavelengths)
        self.m = m
        kd = np.broadcast_to(np.asarray(kd, dtype=np.float64), (channels,)).copy()
        self.energy_conserving = bool(kd.max() + float(ks) <= 1.0)
        if eta is not None:
            eta = np.broadcast_to(np.asarray(eta, dtype=np.float64), (channels,)).copy()
        if k is not None:
            k = np.broadcast_to(np.asarray(k, dtype=np.float64), (channels,)).copy()
        fresnel = optics.fresnel_from_params(self.name, ior, eta, k, wavelengths, channels, default_ior="Cu")
        self._set_lobes(kd, ks, distribution, [m], [1.0], fresnel)
