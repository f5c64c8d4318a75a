"""Fresnel reflectance, compiled: dielectric, conductor, Schlick, and the table form.

The one runtime source of these formulas; :mod:`brdf.models.fresnel` runs them over arrays
and the model kernels call the scalar functions per row. ``c`` is the cosine between the
incident direction and the (micro)normal, clamped into [0, 1] (NaN counts as grazing).

* :func:`dielectric` -- unpolarised reflectance of a real relative index ``eta`` in Cook &
  Torrance's (1982, sec. 4) form, F = 1/2 (g - c)^2 / (g + c)^2 (1 + (c (g + c) - 1)^2 /
  (c (g - c) + 1)^2), g = sqrt(eta^2 - 1 + c^2) (Walter et al. 2007, eq. 22); total internal
  reflection (eta < 1, g^2 < 0) gives 1, eta = 1 (no interface) gives 0.
* :func:`conductor` -- unpolarised reflectance of a complex index n = eta + i k
  (Born & Wolf, Principles of Optics, 7th ed., sec. 1.5.2 and ch. 14), written through
  g = n cos theta_t = sqrt((n - 1)(n + 1) + c^2) (principal root, Im g >= 0: the decaying
  transmitted wave): r_s = (c - g) / (c + g), r_p = (n^2 c - g) / (n^2 c + g),
  F = (|r_s|^2 + |r_p|^2) / 2 (pbrt-v4's ``FrComplex``), in real arithmetic. Forming
  (n - 1)(n + 1) + c^2 keeps full precision near grazing incidence and for eta -> 1.
* :func:`schlick` -- Schlick's (1994) approximation F0 + (1 - F0)(1 - c)^5.
* :func:`reflectance` -- channel ``j`` of a :class:`brdf.models.optics.Fresnel`: mode
  ``EXACT`` uses :func:`dielectric` where k = 0 and :func:`conductor` otherwise (the two
  agree where both apply), mode ``TABLE`` interpolates linearly in a table (M, C) sampled at
  cos theta = linspace(0, 1, M) (the spectral reduction to RGB of :mod:`brdf.models.optics`).
* :func:`reflectance_block` -- the same over many cosines for one channel, the formula
  chosen once: the formulas are written with selects, not branches, so that this loop
  vectorises (the model kernels use it for the exact formulas); :func:`repeats_channel`
  says when a channel has the index of the one before (grey glass: one formula for three).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

#: modes of :func:`reflectance` (as :data:`brdf.models.optics.EXACT` / ``TABLE``)
EXACT, TABLE = 0, 1

_jit = dict(cache=True, nogil=True, error_model="numpy")


@njit(inline="always", **_jit)
def clamp_cos(c):
    """c clamped into [0, 1]; NaN gives 0 (grazing)."""
    if not c > 0.0:
        return 0.0
    return min(c, 1.0)


@njit(**_jit)
def dielectric(c, eta):
    """Unpolarised reflectance of a real relative index ``eta`` > 0 at cosine ``c``."""
    c = clamp_cos(c)
    g2 = (eta - 1.0) * (eta + 1.0) + c * c  # (eta - 1)(eta + 1): exact near eta = 1
    # selects rather than branches (a loop of these vectorises): where g2 <= 0 the value
    # computed from g = 0 is discarded
    g = math.sqrt(max(g2, 0.0))
    a = (g - c) / (g + c)
    b = (c * (g + c) - 1.0) / (c * (g - c) + 1.0)
    f = min(max(0.5 * a * a * (1.0 + b * b), 0.0), 1.0)
    f = f if g2 > 0.0 else 1.0  # total internal reflection
    return 0.0 if eta == 1.0 else f  # no interface


@njit(**_jit)
def conductor(c, eta, k):
    """Unpolarised reflectance of the complex relative index eta + i k at cosine ``c``."""
    c = clamp_cos(c)
    # z = (n - 1)(n + 1) + c^2 and n^2, n = eta + i k
    zx = (eta - 1.0) * (eta + 1.0) - k * k + c * c
    zy = 2.0 * eta * k
    n2x = eta * eta - k * k
    # g = sqrt(z), principal root (Im g >= 0 since zy >= 0): the larger of |Re g|, Im g from
    # sqrt((|z| + |zx|) / 2), the other as zy / (2 larger) (no cancellation); selects rather
    # than branches, so that a loop of these vectorises
    mz = math.sqrt(zx * zx + zy * zy)
    big = math.sqrt(0.5 * (mz + abs(zx)))
    small = zy / (2.0 * big) if big > 0.0 else 0.0
    gr = big if zx >= 0.0 else small
    gi = small if zx >= 0.0 else big
    s_num = (c - gr) * (c - gr) + gi * gi
    s_den = (c + gr) * (c + gr) + gi * gi
    pr = n2x * c
    pi_ = zy * c
    p_num = (pr - gr) * (pr - gr) + (pi_ - gi) * (pi_ - gi)
    p_den = (pr + gr) * (pr + gr) + (pi_ + gi) * (pi_ + gi)
    # n = 1 is no interface (r = 0); a vanishing denominator means r = 0
    rs = s_num / s_den if s_den > 0.0 else 0.0
    rp = p_num / p_den if p_den > 0.0 else 0.0
    f = min(max(0.5 * (rs + rp), 0.0), 1.0)
    return 0.0 if eta == 1.0 and k == 0.0 else f


@njit(inline="always", **_jit)
def schlick(c, f0):
    """Schlick's approximation F0 + (1 - F0)(1 - c)^5."""
    m = 1.0 - clamp_cos(c)
    m2 = m * m
    return f0 + (1.0 - f0) * (m2 * m2 * m)


@njit(inline="always", **_jit)
def reflectance(c, mode, eta, k, table, j):
    """Channel ``j`` of a Fresnel term given as ``(mode, eta (C,), k (C,), table (M, C))``."""
    if mode == TABLE:
        c = clamp_cos(c)
        m = table.shape[0] - 1
        x = c * m
        i = min(int(x), m - 1)
        t = x - i
        return table[i, j] * (1.0 - t) + table[i + 1, j] * t
    if k[j] == 0.0:
        return dielectric(c, eta[j])
    return conductor(c, eta[j], k[j])


@njit(inline="always", **_jit)
def repeats_channel(mode, eta, k, j):
    """Whether channel ``j`` > 0 has the exact index of channel j - 1 (same reflectance)."""
    return mode != TABLE and j > 0 and eta[j] == eta[j - 1] and k[j] == k[j - 1]


@njit(inline="always", **_jit)
def reflectance_block(c, m, mode, eta, k, table, j, out):
    """out[r] = reflectance(c[r], mode, eta, k, table, j) for r < m.

    The channel's choice of formula is made once for the block, so that the loop over the
    rows is one formula without branches, which the compiler vectorises (the model kernels
    fill ``c`` row by row, then call this per channel).
    """
    if mode == TABLE:
        for r in range(m):
            out[r] = reflectance(c[r], TABLE, eta, k, table, j)
    elif k[j] == 0.0:
        e = eta[j]
        for r in range(m):
            out[r] = dielectric(c[r], e)
    else:
        e = eta[j]
        kj = k[j]
        for r in range(m):
            out[r] = conductor(c[r], e, kj)


@njit(parallel=True, **_jit)
def reflectance_rows(c, mode, eta, k, table, out):
    """out[r, j] = reflectance(c[r], ..., j) for (N,) cosines and (N, C) ``out``."""
    for r in prange(c.shape[0]):
        for j in range(out.shape[1]):
            out[r, j] = reflectance(c[r], mode, eta, k, table, j)


@njit(parallel=True, **_jit)
def formula_rows(c, kind, eta, k, out):
    """out[r, j] = dielectric (kind 0), conductor (1) or Schlick (2, F0 = eta[j]) at c[r]."""
    for r in prange(c.shape[0]):
        for j in range(out.shape[1]):
            if kind == 0:
                out[r, j] = dielectric(c[r], eta[j])
            elif kind == 1:
                out[r, j] = conductor(c[r], eta[j], k[j])
            else:
                out[r, j] = schlick(c[r], eta[j])


def no_table(channels: int) -> np.ndarray:
    """The dummy (2, C) table of the EXACT mode."""
    return np.zeros((2, channels))
