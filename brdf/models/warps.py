"""Sample warps on arrays, each beside its pdf: (N, 2) uniforms in [0, 1) to (N, 3) unit
vectors in the local frame (normal +z).

The warps themselves are the compiled scalar functions of :mod:`brdf.models.kernels.warps`
(where the model kernels inline them); these are their row-wise forms for code that works
on whole arrays: the base class's default cosine-weighted sampling, the tabulator's error
metrics and its table samplers.
"""

from __future__ import annotations

import numpy as np

from .kernels import warps as _kernels


def sample_cosine_hemisphere(u: np.ndarray) -> np.ndarray:
    """Cosine-weighted hemisphere (Malley's method on the Shirley-Chiu disk); pdf
    :func:`cosine_hemisphere_pdf`."""
    return _kernels.cosine_hemisphere_rows(u)


def cosine_hemisphere_pdf(w: np.ndarray) -> np.ndarray:
    """cos(theta) / pi above the horizon, 0 below."""
    return _kernels.cosine_hemisphere_pdf_rows(w)


def sample_uniform_hemisphere(u: np.ndarray) -> np.ndarray:
    """Uniform hemisphere (z = u0, phi = 2 pi u1); pdf :func:`uniform_hemisphere_pdf`."""
    return _kernels.uniform_hemisphere_rows(u)


def uniform_hemisphere_pdf(w: np.ndarray) -> np.ndarray:
    """1 / (2 pi) above the horizon, 0 below."""
    return _kernels.uniform_hemisphere_pdf_rows(w)


__all__ = ["sample_cosine_hemisphere", "cosine_hemisphere_pdf", "sample_uniform_hemisphere",
           "uniform_hemisphere_pdf"]
