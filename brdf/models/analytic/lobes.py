"""Diffuse + specular lobe machinery shared by the two-lobe models (no model of its own).

* :func:`sample_diffuse_or_specular`: u[:, 0] picks a cosine-weighted diffuse lobe or the
  model's own specular sampler; the pdf is the model's mixture pdf (Phong, Ward,
  Ashikhmin-Shirley).
* :class:`DiffuseSpecularLobes`: a Lambertian lobe plus a half-vector specular lobe, the
  frame of the classic microfacet models (Cook-Torrance 1982, Blinn 1977), which differ
  only in D, G and F. The specular lobe draws h from D(h) cos b and reflects wo about it,
  pdf = D(h) cos b / (4 wo.h) (Walter et al. 2007, eq. 14).
"""

from __future__ import annotations

import numpy as np

from .. import frame, warps
from .. import microfacet as mf
from ..base import BRDF


def sample_diffuse_or_specular(brdf, wo, u, p_spec, sample_specular):
    """Mixture sampling of a cosine-weighted diffuse lobe and a specular lobe.

    ``u[:, 0] < p_spec`` (a number or (N,)) picks the specular lobe, drawn by
    ``sample_specular(wo_rows, u_rows[:, 1:]) -> wi``. The pdf is ``brdf._pdf`` at the
    drawn direction -- the full mixture -- so it is the density this sampler produces.
    Returns ``(wi, pdf, weight)`` for :meth:`brdf.models.base.BRDF._sample`.
    """
    spec = u[:, 0] < p_spec
    wi = np.empty_like(wo)
    wi[~spec] = warps.sample_cosine_hemisphere(u[~spec, 1:])
    if spec.any():
        wi[spec] = sample_specular(wo[spec], u[spec, 1:])
    pdf = np.zeros(wo.shape[0])
    up = wi[:, 2] > 0
    if up.any():
        pdf[up] = brdf._pdf(wi[up], wo[up])
    return wi, pdf, brdf._weight(wi, wo, pdf)


class DiffuseSpecularLobes(BRDF):
    """Shared machinery of the classic models: a Lambertian lobe plus a half-vector lobe.

    A subclass defines ``diffuse`` (C,) (f_d = diffuse / pi), ``ks``, ``fresnel_fn(c)``,
    ``_specular(wi, wo, h)`` (the specular f, (N, C)), ``_pdf_h(h)`` (the density
    D(h) cos b of its h sampler) and ``_sample_h(u_lobe, u2)``.

    Lobe choice with u[:, 0]: specular with probability p = s / (s + d), s = ks mean(F(cos
    theta_o)), d = mean(diffuse) (p = 1 when both vanish); u[:, 0] / p is passed on to the
    specular sampler (used to pick a slope in mixtures). The specular lobe reflects wo
    about h: pdf = D(h) cos b / (4 wo.h) (Walter et al. 2007, eq. 14); the diffuse lobe is
    cosine-weighted. pdf is the mixture of both.
    """

    def _p_spec(self, wo):
        s = self.ks * np.mean(self.fresnel_fn(wo[:, 2]), axis=1)
        d = float(np.mean(self.diffuse))
        tot = s + d
        return np.where(tot > 0, s / np.where(tot > 0, tot, 1.0), 1.0)

    def _eval(self, wi, wo):
        h, _ = frame.half_vector(wi, wo)
        return self.diffuse[None, :] / np.pi + self._specular(wi, wo, h)

    def _pdf(self, wi, wo):
        h, _ = frame.half_vector(wi, wo)
        c = frame.dot(wo, h)
        pos = c > 0
        with np.errstate(over="ignore"):
            ps = np.where(pos, self._pdf_h(h) / (4.0 * np.where(pos, c, 1.0)), 0.0)
        ps = np.where(np.isfinite(ps), ps, 0.0)
        p = self._p_spec(wo)
        return p * ps + (1.0 - p) * wi[:, 2] / np.pi

    def _sample(self, wo, u):
        p = self._p_spec(wo)
        spec = u[:, 0] < p
        u_lobe = np.minimum(u[:, 0] / np.where(p > 0, p, 1.0), np.nextafter(1.0, 0.0))
        h = self._sample_h(u_lobe, u[:, 1:])
        wi_s = mf.reflect(wo, h)
        wi_d = warps.sample_cosine_hemisphere(u[:, 1:])
        wi = np.where(spec[:, None], wi_s, wi_d)
        up = wi[:, 2] > 0
        pdf = np.zeros(wo.shape[0])
        if up.any():
            pdf[up] = self._pdf(wi[up], wo[up])
        return wi, pdf, self._weight(wi, wo, pdf)
