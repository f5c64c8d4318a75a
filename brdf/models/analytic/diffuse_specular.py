"""Lambert plus a half-vector microfacet lobe: the frame of the classic models (no model of
its own).

Cook & Torrance (1982) and Blinn (1977) differ only in D, G's constant and F; both are

    f = diffuse / pi + ks D(h) G F(wo.h) / (4 cos theta_i cos theta_o),

with the Torrance-Sparrow V-cavity G = min(1, 2 (n.h)(n.o) / (o.h), 2 (n.h)(n.i) / (o.h))
and D a mixture sum_j w_j D_j(h) of isotropic half-vector distributions of one kind
(:class:`brdf.models.microfacet.MicrofacetDistribution`, normalised: int D cos theta_h dh = 1).

Sampling (Walter et al. 2007, sec. 5.3): u[:, 0] picks the specular lobe with probability
p = s / (s + d), s = ks mean(F(cos theta_o)), d = mean(diffuse) (p = 1 when both vanish);
u[:, 0] / p then picks component j by weight, h is drawn from D_j(h) cos theta_h and wo is
reflected about it, so that pdf_s = D(h) cos theta_h / (4 wo.h) (Walter et al. 2007, eq. 14);
otherwise wi is cosine-weighted. The pdf is the mixture p pdf_s + (1 - p) cos theta_i / pi.
eval, pdf, eval_pdf and sample run in :mod:`brdf.models.kernels.microfacet`.
"""

from __future__ import annotations

import numpy as np

from ..kernels import microfacet as kern
from ..microfacet import MicrofacetDistribution
from .compiled import KernelBRDF


class DiffuseSpecularLobes(KernelBRDF):
    """A Lambertian lobe plus a half-vector microfacet lobe.

    A subclass calls :meth:`_set_lobes` with the diffuse reflectance (C,), the specular scale
    ``ks``, the distribution name, the roughnesses and weights of its components and the
    :class:`brdf.models.optics.Fresnel` term.
    """

    def _set_lobes(self, diffuse, ks, distribution, alphas, weights, fresnel):
        self.diffuse = np.ascontiguousarray(diffuse, dtype=np.float64)
        self.ks = float(ks)
        self.fresnel = fresnel
        self.channels = fresnel.channels
        self.components = tuple(MicrofacetDistribution(distribution, a) for a in alphas)
        if distribution == "gaussian" and len(alphas) > 1:
            raise ValueError("a mixture of gaussian components would need one table each")
        alphas = np.ascontiguousarray(alphas, dtype=np.float64)
        weights = np.ascontiguousarray(weights, dtype=np.float64)
        self._lobe = (self.components[0].kind, alphas, weights)
        self._cum = np.cumsum(weights)
        self._table = self.components[0].table  # the one table of a single-component kind
        self._tail = (self._table, self.ks, self.diffuse, *fresnel.kernel_data())

    def _rows(self, wi, wo, f, p, want_f, want_p, par):
        kern.lobes_rows(wi, wo, *self._lobe, *self._tail, f, p, want_f, want_p, par)

    def _sample_rows(self, wo, u, wi, pdf, weight, par):
        kern.lobes_sample(wo, u, *self._lobe, self._cum, *self._tail, wi, pdf, weight, par)
