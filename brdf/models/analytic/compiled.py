"""The public interface of a model that runs in compiled kernels (the microfacet family).

A subclass supplies two hooks over whole batches -- ``_rows(wi, wo, f, p, want_f, want_p,
par)`` writing f (N, C) and / or the pdf (N,) of every (broadcast) pair, and
``_sample_rows(wo, u, wi, pdf, weight, par)`` -- and gets :meth:`eval`, :meth:`pdf`,
:meth:`eval_pdf` (one pass for both) and :meth:`sample` with the argument checks and the
conventions of :class:`brdf.models.base.BRDF` (the kernels normalise, broadcast and reject
invalid rows themselves; see :mod:`brdf.models.kernels.microfacet`).
"""

from __future__ import annotations

import numpy as np

from .. import frame
from ..base import BRDF, Sample
from ..kernels import microfacet as kern


class KernelBRDF(BRDF):
    """A BRDF whose eval, pdf, eval_pdf and sample are compiled kernels over the batch."""

    def eval(self, wi, wo) -> np.ndarray:
        wi, wo = frame.check_pair(wi, wo)
        n = max(wi.shape[0], wo.shape[0]) if min(wi.shape[0], wo.shape[0]) else 0
        f = np.empty((n, self.channels))
        self._rows(wi, wo, f, kern.NO_PDF, True, False, kern.parallel(n))
        return f

    def pdf(self, wi, wo) -> np.ndarray:
        wi, wo = frame.check_pair(wi, wo)
        n = max(wi.shape[0], wo.shape[0]) if min(wi.shape[0], wo.shape[0]) else 0
        p = np.empty(n)
        self._rows(wi, wo, kern.NO_F, p, False, True, kern.parallel(n))
        return p

    def eval_pdf(self, wi, wo) -> tuple[np.ndarray, np.ndarray]:
        wi, wo = frame.check_pair(wi, wo)
        n = max(wi.shape[0], wo.shape[0]) if min(wi.shape[0], wo.shape[0]) else 0
        f = np.empty((n, self.channels))
        p = np.empty(n)
        self._rows(wi, wo, f, p, True, True, kern.parallel(n))
        return f, p

    def sample(self, wo, u) -> Sample:
        wo, u = frame.check_sample_args(wo, u)
        n = max(wo.shape[0], u.shape[0]) if min(wo.shape[0], u.shape[0]) else 0
        wi = np.empty((n, 3))
        pdf = np.empty(n)
        weight = np.empty((n, self.channels))
        self._sample_rows(wo, u, wi, pdf, weight, kern.parallel(n))
        return Sample(wi, pdf, weight)

    def _rows(self, wi, wo, f, p, want_f, want_p, par):  # pragma: no cover - abstract
        raise NotImplementedError

    def _sample_rows(self, wo, u, wi, pdf, weight, par):  # pragma: no cover - abstract
        raise NotImplementedError
