"""numpy Fresnel formulas: independent references for the compiled ones.

Written with numpy's complex arithmetic (the compiled kernels use real arithmetic and a
different arrangement), vectorised over (N,) cosines and (C,) channels.
"""

from __future__ import annotations

import numpy as np


def dielectric_cook_torrance(cos_theta, eta):
    """Unpolarised Fresnel for a real index (Cook & Torrance 1982, sec. 4):

    F = 1/2 (g - c)^2/(g + c)^2 (1 + (c (g + c) - 1)^2 / (c (g - c) + 1)^2),
    g = sqrt(eta^2 + c^2 - 1); total internal reflection (g^2 < 0) gives 1, eta = 1 gives 0.
    """
    c = np.clip(np.asarray(cos_theta, dtype=np.float64), 0.0, 1.0)[:, None]
    c = np.where(np.isnan(c), 0.0, c)
    eta = np.asarray(eta, dtype=np.float64)[None, :]
    g2 = (eta - 1.0) * (eta + 1.0) + c * c
    g = np.sqrt(np.maximum(g2, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (g - c) / (g + c)
        b = (c * (g + c) - 1.0) / (c * (g - c) + 1.0)
        f = 0.5 * a * a * (1.0 + b * b)
    f = np.where(g2 > 0, f, 1.0)
    f = np.where(eta == 1.0, 0.0, f)
    return np.clip(f, 0.0, 1.0)


def conductor(cos_theta, eta, k):
    """Exact unpolarised reflectance for n = eta + i k: r_s = (c - g)/(c + g),
    r_p = (n^2 c - g)/(n^2 c + g), g = sqrt((n - 1)(n + 1) + c^2) (principal root)."""
    c = np.clip(np.asarray(cos_theta, dtype=np.float64), 0.0, 1.0)[:, None]
    c = np.where(np.isnan(c), 0.0, c)
    n = np.asarray(eta, dtype=np.float64)[None, :] + 1j * np.asarray(k, dtype=np.float64)[None, :]
    n2 = n * n
    g = np.sqrt((n - 1.0) * (n + 1.0) + c * c)
    num_s, den_s = c - g, c + g
    num_p, den_p = n2 * c - g, n2 * c + g
    live = (den_s != 0) & (den_p != 0) & (n != 1.0)
    r_s = np.where(live, num_s / np.where(live, den_s, 1.0), 0.0)
    r_p = np.where(live, num_p / np.where(live, den_p, 1.0), 0.0)
    f = 0.5 * (np.abs(r_s) ** 2 + np.abs(r_p) ** 2)
    return np.clip(f, 0.0, 1.0)


def exact(cos_theta, eta, k):
    """The rule of :func:`brdf.models.kernels.fresnel.reflectance` (mode EXACT): the real-index
    form where k = 0, the complex one elsewhere."""
    eta = np.atleast_1d(np.asarray(eta, dtype=np.float64))
    k = np.broadcast_to(np.asarray(k, dtype=np.float64), eta.shape)
    return np.where(k[None, :] == 0, dielectric_cook_torrance(cos_theta, eta), conductor(cos_theta, eta, k))


def table(cos_theta, tab):
    """Linear interpolation in ``tab`` (M, C) over cos theta = linspace(0, 1, M)."""
    c = np.clip(np.asarray(cos_theta, dtype=np.float64), 0.0, 1.0)
    c = np.where(np.isnan(c), 0.0, c)
    cos = np.linspace(0.0, 1.0, tab.shape[0])
    return np.stack([np.interp(c, cos, tab[:, j]) for j in range(tab.shape[1])], axis=1)


def schlick(cos_theta, f0):
    """Schlick's approximation F0 + (1 - F0)(1 - c)^5."""
    c = np.clip(np.asarray(cos_theta, dtype=np.float64), 0.0, 1.0)[:, None]
    f0 = np.asarray(f0, dtype=np.float64)[None, :]
    return f0 + (1 - f0) * (1 - c) ** 5
