"""Fresnel reflectance over arrays: the compiled formulas of :mod:`brdf.models.kernels.fresnel`.

Each function takes ``cos_theta`` (N,) -- the cosine between the incident direction and the
(micro)normal, clipped to [0, 1], NaN counting as grazing -- and per-channel parameters
broadcast as (C,), and returns (N, C) in [0, 1]. The formulas and their references are in
:mod:`brdf.models.kernels.fresnel`; this module only shapes the arrays.
"""

from __future__ import annotations

import numpy as np

from .kernels import fresnel as _k


def _cos(cos_theta) -> np.ndarray:
    return np.ascontiguousarray(np.atleast_1d(np.asarray(cos_theta, dtype=np.float64)).ravel())


def _per_channel(x) -> np.ndarray:
    return np.ascontiguousarray(np.atleast_1d(np.asarray(x, dtype=np.float64)).ravel())


def _formula(kind, cos_theta, a, b):
    c = _cos(cos_theta)
    a, b = np.broadcast_arrays(_per_channel(a), _per_channel(b))
    out = np.empty((c.size, a.size))
    _k.formula_rows(c, kind, np.ascontiguousarray(a), np.ascontiguousarray(b), out)
    return out


def dielectric(cos_theta, eta):
    """Unpolarised reflectance of real relative indices ``eta`` > 0 (Cook & Torrance's form)."""
    return _formula(0, cos_theta, eta, 0.0)


def conductor(cos_theta, eta, k):
    """Exact unpolarised reflectance of complex relative indices n = eta + i k (eta > 0, k >= 0)."""
    return _formula(1, cos_theta, eta, k)


def schlick(cos_theta, f0):
    """Schlick's approximation F0 + (1 - F0)(1 - c)^5."""
    return _formula(2, cos_theta, f0, 0.0)


def normal_incidence(eta, k):
    """F0 = ((eta - 1)^2 + k^2) / ((eta + 1)^2 + k^2): the closed form of F at c = 1, (C,)."""
    eta = np.asarray(eta, dtype=np.float64)
    k = np.asarray(k, dtype=np.float64)
    return ((eta - 1) ** 2 + k * k) / ((eta + 1) ** 2 + k * k)


def reflectance(cos_theta, mode, eta, k, table):
    """A :class:`brdf.models.optics.Fresnel` given by its ``kernel_data()``, (N, C)."""
    c = _cos(cos_theta)
    out = np.empty((c.size, table.shape[1]))
    _k.reflectance_rows(c, mode, eta, k, table, out)
    return out
