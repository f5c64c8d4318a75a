"""Cook & Torrance (1982), "A reflectance model for computer graphics".

f = (1 - ka - ks) rho / pi + ks D G F / (pi (n.l)(n.v))

* D = sum_j w_j exp(-(tan b / m_j)^2) / (4 m_j^2 cos^4 b): the paper's Beckmann
  distribution (and their weighted sum over several slopes m_j), b the angle between
  n and the half vector h. Since this D equals pi/4 times the normalised Beckmann D, the
  specular term is the normalised Beckmann microfacet BRDF D_B G F / (4 (n.l)(n.v)).
* G = min(1, 2 (n.h)(n.v)/(v.h), 2 (n.h)(n.l)/(v.h)) (the V-cavity geometrical attenuation).
* F at c = l.h: for a real index (k = 0) the paper's formula
  F = 1/2 (g-c)^2/(g+c)^2 (1 + (c(g+c)-1)^2/(c(g-c)+1)^2), g = sqrt(eta^2 + c^2 - 1);
  otherwise (metals: k > 0) the exact complex-index Fresnel
  (:func:`brdf.models.kernels.fresnel.reflectance`). Named materials use the Fresnel of
  :mod:`brdf.models.optics`.

Parameters
----------
=======  ===============================================  =====  ===========  =======
name     meaning                                          unit   range        default
=======  ===============================================  =====  ===========  =======
ks       specular fraction                                --     [0, 1]       1.0
ka       ambient fraction (removed from the diffuse term) --     [0, 1]       0.0
rho      diffuse reflectance (color)                      --     [0, 1]       0.5
m        rms slope(s) of the facets                       --     [1e-4, 1]    [0.2]
weights  weights of the slopes (same length, sum to 1)    --     [0, 1]       [1]
ior      named optical constants                          --     see optics   -- (Cu)
eta      index n per channel                              --     [1e-3, 100]  --
k        extinction k per channel                         --     [0, 100]     --
=======  ===============================================  =====  ===========  =======

Without ``ior`` and ``eta`` the index is copper's (``"ior": "Cu"``).

Requires 1 - ka - ks >= 0. With ks = 1 (the default) the surface is pure specular; the
diffuse term (1 - ka - ks) rho / pi only appears when ks + ka < 1.

Sampling: lobe chosen by u[:, 0] (see
:mod:`brdf.models.analytic.diffuse_specular`), then a slope m_j by weight,
then h from the normalised Beckmann D(h) cos b of that slope (exact inversion); the pdf
is the full mixture sum_j w_j D_B,j(h) cos b / (4 v.h) (plus the cosine lobe).

Known limits: the V-cavity G and Beckmann D are the paper's, not a physically
consistent Smith pair; single scattering only.
"""

from __future__ import annotations

import numpy as np

from .. import optics
from ..params import INDEX_PARAMS, Param
from ..registry import register
from .diffuse_specular import DiffuseSpecularLobes

M_RANGE = (1e-4, 1.0)


@register
class CookTorrance(DiffuseSpecularLobes):
    """Cook-Torrance 1982: Lambert plus Beckmann/V-cavity/Fresnel specular."""

    name = "cook-torrance"
    params = (
        Param("ks", "float", "specular fraction", "", 0.0, 1.0, 1.0),
        Param("ka", "float", "ambient fraction (not rendered; reduces the diffuse term)", "", 0.0, 1.0, 0.0),
        Param("rho", "color", "diffuse reflectance", "", 0.0, 1.0, 0.5),
        Param("m", "floats", "rms facet slope(s), one per Beckmann component", "", *M_RANGE, [0.2]),
        Param("weights", "floats", "weight of each slope (same length as m, sum 1)", "", 0.0, 1.0, [1.0]),
        *INDEX_PARAMS,
    )

    def __init__(self, ks=1.0, ka=0.0, rho=0.5, m=(0.2,), weights=(1.0,), ior=None, eta=None, k=None,
                 wavelengths=None):
        channels = 3 if wavelengths is None else len(wavelengths)
        ks, ka = float(ks), float(ka)
        if not (0.0 <= ks <= 1.0 and 0.0 <= ka <= 1.0):
            raise ValueError(f"cook-torrance.ks: ks={ks} and ka={ka} must lie in [0, 1]")
        if 1.0 - ka - ks < -1e-12:
            raise ValueError(f"cook-torrance.ks: 1 - ka - ks must be >= 0 (ks={ks}, ka={ka})")
        m = np.atleast_1d(np.asarray(m, dtype=np.float64))
        weights = np.atleast_1d(np.asarray(weights, dtype=np.float64))
        if weights.shape != m.shape:
            raise ValueError(
                f"cook-torrance.weights: expected {m.size} weights (one per slope in m), got {weights.size}"
            )
        if np.any(m < M_RANGE[0]) or np.any(m > M_RANGE[1]):
            raise ValueError(f"cook-torrance.m: slopes must lie in {list(M_RANGE)}, got {m.tolist()}")
        if np.any(weights < 0) or abs(weights.sum() - 1.0) > 1e-9:
            raise ValueError(f"cook-torrance.weights: must be >= 0 and sum to 1, got {weights.tolist()}")
        self.ka = ka
        self.rho = np.broadcast_to(np.asarray(rho, dtype=np.float64), (channels,)).copy()
        self.m, self.weights = m, weights / weights.sum()
        if eta is not None:
            eta = np.broadcast_to(np.asarray(eta, dtype=np.float64), (channels,)).copy()
        if k is not None:
            k = np.broadcast_to(np.asarray(k, dtype=np.float64), (channels,)).copy()
        fresnel = optics.fresnel_from_params(self.name, ior, eta, k, wavelengths, channels, default_ior="Cu")
        # the paper's D_CT = pi/4 D_Beckmann: ks D_CT G F / (pi (n.l)(n.v)) = ks D_B G F / (4 (n.l)(n.v))
        self._set_lobes(max(0.0, 1.0 - ka - ks) * self.rho, ks, "beckmann", self.m, self.weights, fresnel)
