"""Fresnel reflectance: real-index (Cook & Torrance 1982) and exact complex-index forms.

Both take ``cos_theta`` (N,) -- the cosine between the incident direction and the
(micro)normal -- and per-channel indices broadcast as (C,), returning (N, C) in [0, 1].
"""

from __future__ import annotations

import numpy as np


def dielectric_cook_torrance(cos_theta, eta):
    """Unpolarised Fresnel for a real index ``eta >= 1`` (Cook & Torrance 1982, eq. in sec. 4):

    F = 1/2 (g - c)^2/(g + c)^2 (1 + (c (g + c) - 1)^2 / (c (g - c) + 1)^2),
    g = sqrt(eta^2 + c^2 - 1).
    """
    c = np.clip(np.asarray(cos_theta, dtype=np.float64), 0.0, 1.0)[:, None]
    eta = np.asarray(eta, dtype=np.float64)[None, :]
    g = np.sqrt(np.maximum((eta - 1.0) * (eta + 1.0) + c * c, 0.0))  # (eta-1)(eta+1): exact near 1
    a = (g - c) / np.maximum(g + c, 1e-300)
    num = c * (g + c) - 1.0
    den = c * (g - c) + 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        b = np.where(den != 0, num / den, 1.0)
    f = 0.5 * a * a * (1.0 + b * b)
    f = np.where(g + c > 0, f, 1.0)
    return np.clip(f, 0.0, 1.0)


def conductor(cos_theta, eta, k):
    """Exact unpolarised Fresnel reflectance for a complex relative index n = eta + i k.

    F = (|r_s|^2 + |r_p|^2) / 2 with the Fresnel amplitudes (Born & Wolf, Principles of
    Optics, 7th ed., sec. 1.5.2, and ch. 14 for absorbing media) written through
    g = n cos(theta_t) = sqrt(n^2 - 1 + c^2) (Snell's law; the principal root has Im g >= 0,
    the decaying transmitted wave):

        r_s = (c - g) / (c + g),    r_p = (n^2 c - g) / (n^2 c + g),

    the same quantities as pbrt-v4's ``FrComplex``. Forming (n - 1)(n + 1) + c^2 instead
    of 1 - sin^2(theta_t) keeps full precision near grazing incidence and for eta -> 1.

    Valid for any eta > 0, k >= 0 (dielectrics with eta < 1 included: total internal
    reflection gives 1). At grazing incidence F = 1 unless eta = 1 and k = 0 (then F = 0
    at every angle).
    """
    c = np.clip(np.asarray(cos_theta, dtype=np.float64), 0.0, 1.0)[:, None]
    n = np.asarray(eta, dtype=np.float64)[None, :] + 1j * np.asarray(k, dtype=np.float64)[None, :]
    n2 = n * n
    g = np.sqrt((n - 1.0) * (n + 1.0) + c * c)
    num_s, den_s = c - g, c + g
    num_p, den_p = n2 * c - g, n2 * c + g
    # n = 1 is no interface (r = 0); it is also the only index for which g -> 0 as c -> 0,
    # so excluding it keeps every denominator >= sqrt|n^2 - 1| away from 0 (no overflow
    # in the complex division at denormal c)
    live = (den_s != 0) & (den_p != 0) & (n != 1.0)
    r_s = np.where(live, num_s / np.where(live, den_s, 1.0), 0.0)
    r_p = np.where(live, num_p / np.where(live, den_p, 1.0), 0.0)
    f = 0.5 * (np.abs(r_s) ** 2 + np.abs(r_p) ** 2)
    return np.clip(f, 0.0, 1.0)


def normal_incidence(eta, k):
    """F0 = ((n - 1)^2 + k^2) / ((n + 1)^2 + k^2)."""
    eta = np.asarray(eta, dtype=np.float64)
    k = np.asarray(k, dtype=np.float64)
    return ((eta - 1) ** 2 + k * k) / ((eta + 1) ** 2 + k * k)


def schlick(cos_theta, f0):
    """Schlick's approximation F0 + (1 - F0)(1 - c)^5 (used only for comparisons)."""
    c = np.clip(np.asarray(cos_theta, dtype=np.float64), 0.0, 1.0)[:, None]
    f0 = np.asarray(f0, dtype=np.float64)[None, :]
    return f0 + (1 - f0) * (1 - c) ** 5
