"""Compiled sample warps, each beside its pdf (pbrt-v4 ``sampling.h`` style), per row.

Scalar functions for the model kernels: they take uniforms in [0, 1) and return the
components of a unit vector in the local frame (normal +z).
"""

from __future__ import annotations

import math

from numba import njit

_jit = dict(cache=True, nogil=True, error_model="numpy")


@njit(inline="always", **_jit)
def sample_concentric_disk(u0, u1):
    """Shirley & Chiu (1997) concentric map of [0, 1)^2 to the unit disk: (x, y)."""
    a = 2.0 * u0 - 1.0
    b = 2.0 * u1 - 1.0
    if a == 0.0 and b == 0.0:
        return 0.0, 0.0
    if abs(a) > abs(b):
        r = a
        phi = (math.pi / 4.0) * (b / a)
    else:
        r = b
        phi = (math.pi / 2.0) - (math.pi / 4.0) * (a / b)
    return r * math.cos(phi), r * math.sin(phi)


@njit(inline="always", **_jit)
def sample_cosine_hemisphere(u0, u1):
    """Cosine-weighted hemisphere by Malley's method: (x, y, z), density z / pi."""
    x, y = sample_concentric_disk(u0, u1)
    z = math.sqrt(max(0.0, 1.0 - x * x - y * y))
    return x, y, z


@njit(inline="always", **_jit)
def cosine_hemisphere_pdf(z):
    """Density of :func:`sample_cosine_hemisphere` at a unit direction with cos theta = z."""
    return z / math.pi if z > 0.0 else 0.0


@njit(inline="always", **_jit)
def reflect(x, y, z, hx, hy, hz):
    """Mirror image 2 (w.h) h - w of w = (x, y, z) about the unit vector h."""
    c = 2.0 * (x * hx + y * hy + z * hz)
    return c * hx - x, c * hy - y, c * hz - z
