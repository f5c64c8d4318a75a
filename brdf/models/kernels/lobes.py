"""The two-lobe mixture of the diffuse-plus-specular models, compiled (scalar, per row).

A model with a cosine-weighted diffuse lobe and a specular lobe samples the specular
lobe with probability p and the diffuse lobe otherwise, ``u[:, 0]`` deciding; the density
of the mixture -- the pdf every such model reports -- is (1 - p) p_d + p p_s
(Veach 1997, ch. 9, the "one-sample model"). ``u[:, 1:]`` then draw the direction within
the chosen lobe; a lobe that needs a further discrete choice (a slope of several) reuses
``u[:, 0]`` rescaled into [0, 1) (:func:`lobe_uniform`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

_jit = dict(cache=True, nogil=True, error_model="numpy")
_ONE_MINUS = float(np.nextafter(1.0, 0.0))


@njit(inline="always", **_jit)
def specular_probability(w_d, w_s, fallback):
    """p = w_s / (w_d + w_s) for lobe weights w_d, w_s >= 0; ``fallback`` when both vanish."""
    tot = w_d + w_s
    return w_s / tot if tot > 0.0 else fallback


@njit(inline="always", **_jit)
def picks_specular(u0, p):
    """Whether the uniform ``u0`` in [0, 1) chooses the specular lobe (probability p)."""
    return u0 < p


@njit(inline="always", **_jit)
def lobe_uniform(u0, p):
    """``u0`` rescaled into [0, 1) within the chosen specular lobe (u0 < p): u0 / p."""
    return min(u0 / p, _ONE_MINUS) if p > 0.0 else u0


@njit(inline="always", **_jit)
def mixture_pdf(p, pdf_diffuse, pdf_specular):
    """Density (1 - p) p_d + p p_s of the one-sample mixture (the specular term is skipped
    when p = 0, so that a diffuse-only model never reads it)."""
    out = (1.0 - p) * pdf_diffuse
    if p > 0.0:
        out += p * pdf_specular
    return out
