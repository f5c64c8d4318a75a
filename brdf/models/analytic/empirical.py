"""The public interface of the empirical models, answered by :mod:`brdf.models.kernels.empirical`.

A subclass (Lambert, the Phong family, Ward, Ashikhmin-Shirley, Oren-Nayar) sets
``self.kernel`` (a :class:`brdf.models.kernels.empirical.Model`: kind, scalar parameters,
channel coefficients) in its constructor; the kernels then give
:class:`brdf.models.base.BRDF`'s semantics in one pass per call (the arguments checked
here, normalisation, masks and the two-lobe mixture inside the kernel).
"""

from __future__ import annotations

import numpy as np

from .. import frame
from ..base import BRDF, Sample
from ..kernels import empirical


class EmpiricalModel(BRDF):
    """A BRDF answered by the compiled kernels of :mod:`brdf.models.kernels.empirical`."""

    kernel: empirical.Model

    def eval(self, wi, wo) -> np.ndarray:
        return empirical.eval(self.kernel, *frame.check_pair(wi, wo))

    def pdf(self, wi, wo) -> np.ndarray:
        return empirical.pdf(self.kernel, *frame.check_pair(wi, wo))

    def eval_pdf(self, wi, wo) -> tuple[np.ndarray, np.ndarray]:
        return empirical.eval_pdf(self.kernel, *frame.check_pair(wi, wo))

    def sample(self, wo, u) -> Sample:
        return Sample(*empirical.sample(self.kernel, *frame.check_sample_args(wo, u)))
