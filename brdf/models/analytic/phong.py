"""Phong-family models: empirical Phong, normalised Phong, normalised Blinn-Phong.

Parameters (all three models)
-----------------------------
======  ====================================  ======  =========  ==========================
name    meaning                               unit    range      default
======  ====================================  ======  =========  ==========================
kd      diffuse reflectance                   --      [0, 1]     0.5 (color; 0.4 Blinn-Phong)
ks      specular coefficient                  --      [0, 1]     0.5 (color)
n       specular exponent                     --      [0, 1e6]   20 (Phong), 80 (Blinn-Phong)
======  ====================================  ======  =========  ==========================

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

Samples that land below the surface fail (pdf 0, weight 0).

Known limits: none of these models has a Fresnel term or shadowing; for large n and
grazing wo most specular samples fall below the horizon (they are lost, not biased).
"""

from __future__ import annotations

import numpy as np

from .. import frame, warps
from ..base import BRDF
from ..params import Param
from ..registry import register
from .lobes import sample_diffuse_or_specular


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


class _PhongFamily(BRDF):
    """Shared mixture sampling of a Lambertian lobe and one specular lobe."""

    #: specular albedo per unit ks at normal incidence (sets the lobe weight)
    def _spec_albedo_normal(self) -> float:
        return 1.0

    def __init__(self, kd, ks, n, wavelengths=None):
        self.kd = np.asarray(kd, dtype=np.float64)
        self.ks = np.asarray(ks, dtype=np.float64)
        self.n = float(n)
        w_d = float(np.mean(self.kd))
        w_s = float(np.mean(self.ks)) * self._spec_albedo_normal()
        self._p_spec = w_s / (w_d + w_s) if w_d + w_s > 0 else 0.5

    # specular lobe shape (per unit ks) and its sampler/pdf ------------------------------
    def _lobe(self, wi, wo):  # pragma: no cover - abstract
        raise NotImplementedError

    def _spec_sample(self, wo, u2):  # pragma: no cover - abstract
        raise NotImplementedError

    def _spec_pdf(self, wi, wo):  # pragma: no cover - abstract
        raise NotImplementedError

    # BRDF interface ---------------------------------------------------------------------
    def _eval(self, wi, wo):
        return self.kd / np.pi + self._lobe(wi, wo)[:, None] * self.ks

    def _pdf(self, wi, wo):
        p = self._p_spec
        out = (1.0 - p) * warps.cosine_hemisphere_pdf(wi)
        if p > 0:
            out = out + p * self._spec_pdf(wi, wo)
        return out

    def _sample(self, wo, u):
        return sample_diffuse_or_specular(self, wo, u, self._p_spec, self._spec_sample)


class _MirrorLobe(_PhongFamily):
    """max(0, r.wo)^n lobe about the mirror direction, sampled about the mirror of wo."""

    def _cos_mirror(self, wi, wo):
        return frame.dot(frame.reflect(wi), wo)

    def _power(self, wi, wo):
        c = self._cos_mirror(wi, wo)
        pos = c > 0
        return np.where(pos, np.power(np.where(pos, c, 1.0), self.n), 0.0)

    def _spec_sample(self, wo, u2):
        return warps.sample_power_cosine_about(u2, self.n, frame.reflect(wo))

    def _spec_pdf(self, wi, wo):
        return warps.power_cosine_about_pdf(wi, frame.reflect(wo), self.n)


@register
class Phong(_MirrorLobe):
    """Empirical Phong (1975): f = kd/pi + ks max(0, r.wo)^n; not normalised, not energy conserving."""

    name = "phong"
    params = _params(20.0)
    energy_conserving = False

    def _spec_albedo_normal(self):
        return 2 * np.pi / (self.n + 2.0)

    def _lobe(self, wi, wo):
        return self._power(wi, wo)


@register
class PhongNormalized(_MirrorLobe):
    """Normalised Phong (Lewis 1994): f = kd/pi + ks (n+2)/(2 pi) max(0, r.wo)^n."""

    name = "phong-normalized"
    params = _params(20.0)
    energy_conserving = True

    def __init__(self, kd, ks, n, wavelengths=None):
        super().__init__(kd, ks, n, wavelengths)
        #: albedo <= kd + ks, so these parameters conserve energy iff kd + ks <= 1
        self.energy_conserving = bool(np.all(self.kd + self.ks <= 1.0))

    def _lobe(self, wi, wo):
        return (self.n + 2.0) / (2 * np.pi) * self._power(wi, wo)


@register
class BlinnPhong(_PhongFamily):
    """Normalised Blinn-Phong: f = kd/pi + ks (n+8)/(8 pi) (n.h)^n (specular albedo up to 1.075 ks)."""

    name = "blinn-phong"
    params = _params(80.0, kd_default=0.4)
    energy_conserving = False

    def __init__(self, kd, ks, n, wavelengths=None):
        super().__init__(kd, ks, n, wavelengths)
        self.energy_conserving = bool(np.all(self.kd + blinn_phong_normal_albedo(self.n) * self.ks <= 1.0))

    def _lobe(self, wi, wo):
        h, _ = frame.half_vector(wi, wo)
        return (self.n + 8.0) / (8 * np.pi) * np.power(h[:, 2], self.n)

    def _spec_sample(self, wo, u2):
        h = warps.sample_power_cosine(u2, self.n)
        return warps.reflect_about(wo, h)

    def _spec_pdf(self, wi, wo):
        h, _ = frame.half_vector(wi, wo)
        return warps.half_to_incident_pdf(warps.power_cosine_pdf(h[:, 2], self.n), frame.dot(wo, h))
