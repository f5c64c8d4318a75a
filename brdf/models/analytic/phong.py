"""Phong-family models: empirical Phong, normalised Phong, normalised Blinn-Phong.

Parameters of ``phong`` and ``phong-normalized``
-----------------------------------------------
======  ====================================  ======  =========  ===========
name    meaning                               unit    range      default
======  ====================================  ======  =========  ===========
kd      diffuse reflectance                   --      [0, 1]     0.5 (color)
ks      specular coefficient                  --      [0, 1]     0.5 (color)
n       specular exponent                     --      [0, 1e6]   20
======  ====================================  ======  =========  ===========

Parameters of ``blinn-phong``
-----------------------------
======  ====================================  ======  =========  ===========
name    meaning                               unit    range      default
======  ====================================  ======  =========  ===========
kd      diffuse reflectance                   --      [0, 1]     0.4 (color)
ks      specular coefficient                  --      [0, 1]     0.5 (color)
n       specular exponent                     --      [0, 1e6]   80
======  ====================================  ======  =========  ===========

Models (r = mirror of wi about the normal, h = (wi + wo)/|wi + wo|)
---------------------------------------------------------------
* ``phong``: f = kd/pi + ks max(0, r.wo)^n (Phong 1975, as a BRDF). **Not normalised and
  not energy conserving**: its specular albedo at normal incidence is ks 2 pi/(n+2), which
  exceeds 1 for ks = 1 and n < 2 pi - 2 (e.g. 2.09 at n = 1). Kept as the baseline that
  motivates the physically based models.
* ``phong-normalized``: f = kd/pi + ks (n+2)/(2 pi) max(0, r.wo)^n (Lewis 1994, "Making
  shaders more physically plausible"). Its specular albedo is exactly ks at normal
  incidence and smaller elsewhere, so the albedo is <= kd + ks; it conserves energy when
  kd + ks <= 1 in every channel (not enforced: the instance attribute
  ``energy_conserving`` says whether the given parameters do).
* ``blinn-phong``: f = kd/pi + ks (n+8)/(8 pi) (n.h)^n (the approximate
  normalisation popularised by Akenine-Moeller, Haines & Hoffman, "Real-Time Rendering").
  At normal incidence the specular albedo per unit ks is, in closed form,
  A(n) = (n+8) (2/(n+4) - 1/(n+2) + 2^(-n/2)/((n+2)(n+4))), which is 1 at n = 0 and
  above 1 for every n > 0: 1.0243 at n = 1, at most 1.0752 (n ~ 8.8), 1 + ~2/n for large
  n. So ``energy_conserving`` is False for the model; an instance reports True when
  kd + A(n) ks <= 1 in every channel (normal incidence is the worst case: the horizon
  clips the lobe elsewhere).

Importance sampling
-------------------
``u[:, 0]`` picks the diffuse lobe (cosine-weighted) with probability w_d/(w_d + w_s) and
the specular lobe otherwise, w_d = mean(kd), w_s = mean(ks) times the specular albedo per
unit ks at normal incidence (2 pi/(n+2) for ``phong``, 1 for the normalised models);
1/2 each when both vanish. The pdf is the weighted mixture of both lobes' densities.

* Phong lobes: wi from (n+1)/(2 pi) (r(wo).wi)^n about the mirror of wo.
* Blinn-Phong: h from (n+1)/(2 pi) cos^n theta_h about the normal, wi = mirror of wo
  about h, pdf(wi) = pdf(h) / (4 wo.h).

Samples that land below the surface fail (pdf 0, weight 0). Evaluation, pdf and
sampling run in :mod:`brdf.models.kernels.empirical`.

Known limits: none of these models has a Fresnel term or shadowing; for large n and
grazing wo most specular samples fall below the horizon (they are lost, not biased).
"""

from __future__ import annotations

import numpy as np

from ..kernels import empirical
from ..params import Param
from ..registry import register
from .empirical import EmpiricalModel


def _params(n_default, kd_default=0.5):
    return (
        Param("kd", "color", "diffuse reflectance", "", 0.0, 1.0, kd_default),
        Param("ks", "color", "specular coefficient", "", 0.0, 1.0, 0.5),
        Param("n", "float", "specular exponent", "", 0.0, 1e6, n_default),
    )


def blinn_phong_normal_albedo(n):
    """Specular albedo per unit ks of ``blinn-phong`` at normal incidence (closed form).

    int (n+8)/(8 pi) cos^n(theta/2) cos(theta) dw over the hemisphere, with c = cos(theta/2).
    """
    n = float(n)
    return (n + 8.0) * (2.0 / (n + 4.0) - 1.0 / (n + 2.0) + 2.0 ** (-n / 2) / ((n + 2.0) * (n + 4.0)))


class _PhongFamily(EmpiricalModel):
    """f = kd/pi + ks * scale * lobe^n, sampled as the mixture of a cosine-weighted lobe
    and the specular lobe's own sampler."""

    #: kernel kind of the specular lobe
    _kind = empirical.PHONG

    def _scale(self) -> float:
        """Normalisation of the lobe (1 for empirical Phong)."""
        return 1.0

    def _spec_albedo_normal(self) -> float:
        """Specular albedo per unit ks at normal incidence (sets the lobe weight)."""
        return 1.0

    def __init__(self, kd, ks, n, wavelengths=None):
        self.kd = np.asarray(kd, dtype=np.float64)
        self.ks = np.asarray(ks, dtype=np.float64)
        self.n = float(n)
        w_d = float(np.mean(self.kd))
        w_s = float(np.mean(self.ks)) * self._spec_albedo_normal()
        self._p_spec = w_s / (w_d + w_s) if w_d + w_s > 0 else 0.5
        # the lobe's sampler has density (n+1)/(2 pi) cos^n about its axis
        self.kernel = empirical.model(self._kind, (self._scale(), self.n, self._p_spec,
                                                   (self.n + 1.0) / (2 * np.pi)),
                                      [self.kd / np.pi, self.ks])


@register
class Phong(_PhongFamily):
    """Empirical Phong (1975): f = kd/pi + ks max(0, r.wo)^n; not normalised, not energy conserving."""

    name = "phong"
    params = _params(20.0)
    energy_conserving = False

    def _spec_albedo_normal(self):
        return 2 * np.pi / (self.n + 2.0)


@register
class PhongNormalized(_PhongFamily):
    """Normalised Phong (Lewis 1994): f = kd/pi + ks (n+2)/(2 pi) max(0, r.wo)^n."""

    name = "phong-normalized"
    params = _params(20.0)
    energy_conserving = True

    def _scale(self):
        return (self.n + 2.0) / (2 * np.pi)

    def __init__(self, kd, ks, n, wavelengths=None):
        super().__init__(kd, ks, n, wavelengths)
        #: albedo <= kd + ks, so these parameters conserve energy iff kd + ks <= 1
        self.energy_conserving = bool(np.all(self.kd + self.ks <= 1.0))


@register
class BlinnPhong(_PhongFamily):
    """Normalised Blinn-Phong: f = kd/pi + ks (n+8)/(8 pi) (n.h)^n (specular albedo up to 1.075 ks)."""

    name = "blinn-phong"
    params = _params(80.0, kd_default=0.4)
    energy_conserving = False
    _kind = empirical.BLINN_PHONG

    def _scale(self):
        return (self.n + 8.0) / (8 * np.pi)

    def __init__(self, kd, ks, n, wavelengths=None):
        super().__init__(kd, ks, n, wavelengths)
        self.energy_conserving = bool(np.all(self.kd + blinn_phong_normal_albedo(self.n) * self.ks <= 1.0))
