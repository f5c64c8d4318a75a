"""numpy references of the shading-frame math the runtime computes in compiled kernels
(:mod:`brdf.models.kernels.directions`): normalisation, half vector, mirror, dot."""

from __future__ import annotations

import numpy as np

#: |w.w - 1| up to which a vector counts as unit already and is kept unchanged
UNIT_TOLERANCE = 4 * np.finfo(np.float64).eps


def _norm2(w: np.ndarray) -> np.ndarray:
    """x^2 + y^2 + z^2 summed in that order (as the compiled kernels do, so that both
    round alike; einsum's order depends on its SIMD lanes)."""
    with np.errstate(over="ignore", under="ignore"):
        return (w[:, 0] * w[:, 0] + w[:, 1] * w[:, 1]) + w[:, 2] * w[:, 2]


def normalize(w: np.ndarray):
    """Unit vectors and a validity mask (finite and non-zero length); +z where invalid;
    rows unit to rounding (|w.w - 1| <= 4 eps) unchanged."""
    w = np.asarray(w, dtype=np.float64)
    finite = np.all(np.isfinite(w), axis=1)
    w = np.where(finite[:, None], w, 0.0)
    # scale first so that huge (but finite) components cannot overflow the norm
    scale = np.max(np.abs(w), axis=1)
    ok = finite & (scale > 0)
    safe_scale = np.where(ok, scale, 1.0)
    ws = w / safe_scale[:, None]
    length = np.sqrt(_norm2(ws))
    out = ws / np.where(ok, length, 1.0)[:, None]
    unit = ok & (np.abs(_norm2(w) - 1.0) <= UNIT_TOLERANCE)
    out[unit] = w[unit]
    out[~ok] = (0.0, 0.0, 1.0)
    return out, ok


def prepare_pair(wi, wo):
    """Unit (wi, wo) broadcast to one row count, and the mask of valid above-horizon pairs."""
    wi, wo = np.broadcast_arrays(np.asarray(wi, dtype=np.float64), np.asarray(wo, dtype=np.float64))
    ui, oki = normalize(wi)
    uo, oko = normalize(wo)
    return ui, uo, oki & oko & (ui[:, 2] > 0) & (uo[:, 2] > 0)


def dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def reflect(w):
    """Mirror of ``w`` about the normal +z."""
    return w * np.array([-1.0, -1.0, 1.0])


def sin2_theta(w):
    return np.maximum(0.0, w[:, 0] ** 2 + w[:, 1] ** 2)


def tan2_theta(w):
    """tan^2 theta; +inf at the horizon (no warning)."""
    c2 = w[:, 2] ** 2
    s2 = sin2_theta(w)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(c2 > 0, s2 / np.where(c2 > 0, c2, 1.0), np.inf)


def half_vector(wi, wo):
    """Normalised half vector wi + wo, and a mask where it is defined (wi != -wo)."""
    h = wi + wo
    n2 = np.einsum("ij,ij->i", h, h)
    ok = n2 > 1e-300
    h = h / np.sqrt(np.where(ok, n2, 1.0))[:, None]
    h[~ok] = (0.0, 0.0, 1.0)
    return h, ok
