"""Shading-frame helpers: input validation, normalisation, spherical coordinates.

Local frame: normal +z, tangent +x (see :mod:`brdf.models.base`). All functions are
vectorised over the leading axis of ``(N, 3)`` arrays.
"""

from __future__ import annotations

import numpy as np


def as_directions(w) -> np.ndarray:
    """Return ``w`` as a float64 array of shape (N, 3) (a (3,) input becomes (1, 3))."""
    return _directions(w, keep_float32=False)


def _directions(w, keep_float32: bool) -> np.ndarray:
    """As :func:`as_directions`; with ``keep_float32`` a float32 array stays float32."""
    w = np.asarray(w)
    if w.ndim == 1:
        w = w[None, :]
    if w.ndim != 2 or w.shape[1] != 3:
        raise ValueError(f"directions must have shape (N, 3) or (3,), got {w.shape}")
    if w.dtype == np.float32:
        if keep_float32:
            return w
        from .kernels import directions

        return directions.widen(w)
    return np.asarray(w, dtype=np.float64)


#: |w.w - 1| up to which a vector counts as unit already and is kept unchanged
UNIT_TOLERANCE = 4 * np.finfo(np.float64).eps


def _norm2(w: np.ndarray) -> np.ndarray:
    """x^2 + y^2 + z^2 summed in that order (as the compiled kernels do, so that both
    round alike; einsum's order depends on its SIMD lanes)."""
    with np.errstate(over="ignore", under="ignore"):
        return (w[:, 0] * w[:, 0] + w[:, 1] * w[:, 1]) + w[:, 2] * w[:, 2]


def normalize(w: np.ndarray):
    """Unit vectors and a validity mask (finite and non-zero length).

    Invalid rows come back as +z with ``valid`` False; no warning is emitted. Rows that
    are unit to rounding already (|w.w - 1| <= 4 eps) come back unchanged (idempotence).
    """
    finite = np.all(np.isfinite(w), axis=1)
    w = np.where(finite[:, None], w, 0.0)
    # scale first so that huge (but finite) components cannot overflow the norm
    scale = np.max(np.abs(w), axis=1)
    ok = finite & (scale > 0)
    safe_scale = np.where(ok, scale, 1.0)
    ws = w / safe_scale[:, None]
    length = np.sqrt(_norm2(ws))
    out = ws / np.where(ok, length, 1.0)[:, None]
    # Vectors that are already unit to rounding are passed through bit for bit, so that
    # normalising twice (a sampled wi handed back to eval) never moves a direction.
    unit = ok & (np.abs(_norm2(w) - 1.0) <= UNIT_TOLERANCE)
    out[unit] = w[unit]
    out[~ok] = (0.0, 0.0, 1.0)
    return out, ok


def prepare_pair(wi, wo):
    """Broadcast, normalise and validate a (wi, wo) pair.

    Returns unit float64 ``wi``, ``wo`` (N, 3) and a mask of pairs that are valid *and*
    above the horizon on both sides (one compiled pass, :mod:`brdf.models.kernels.directions`;
    the same arithmetic as :func:`normalize`). float32 input is read as it is, without a
    float64 copy first, and gives the same result as that copy.
    """
    from .kernels import directions

    wi = _directions(wi, keep_float32=True)
    wo = _directions(wo, keep_float32=True)
    if wi.shape[0] != wo.shape[0] and 1 not in (wi.shape[0], wo.shape[0]):
        raise ValueError(
            f"wi and wo must have the same number of rows, got {wi.shape[0]} and {wo.shape[0]}"
        )
    return directions.prepare_pair(wi, wo)


def prepare_sample_args(wo, u):
    """Broadcast and validate ``wo`` (N, 3) and uniforms ``u`` (N, 3).

    Uniforms are clamped into [0, 1); rows with non-finite ``u`` are invalid.
    """
    from .kernels import directions

    wo = as_directions(wo)
    u = np.asarray(u, dtype=np.float64)
    if u.ndim == 1:
        u = u[None, :]
    if u.ndim != 2 or u.shape[1] != 3:
        raise ValueError(f"u must have shape (N, 3) or (3,), got {u.shape}")
    if wo.shape[0] != u.shape[0] and 1 not in (wo.shape[0], u.shape[0]):
        raise ValueError(
            f"wo and u must have the same number of rows, got {wo.shape[0]} and {u.shape[0]}"
        )
    return directions.prepare_sample_args(wo, u)


def cos_theta(w):
    return w[:, 2]


def cos_theta_clamped(w) -> np.ndarray:
    """cos theta of (unnormalised) directions, (N,): 0 for invalid or below-horizon rows."""
    unit, ok = normalize(as_directions(w))
    return np.where(ok, np.maximum(unit[:, 2], 0.0), 0.0)


def sin2_theta(w):
    return np.maximum(0.0, w[:, 0] ** 2 + w[:, 1] ** 2)


def tan2_theta(w):
    """tan^2 theta; +inf at the horizon (no warning)."""
    c2 = w[:, 2] ** 2
    s2 = sin2_theta(w)
    with np.errstate(divide="ignore", invalid="ignore"):
        t2 = np.where(c2 > 0, s2 / np.where(c2 > 0, c2, 1.0), np.inf)
    return t2


def spherical_direction(theta, phi):
    """Unit vectors from polar angle ``theta`` and azimuth ``phi`` (radians)."""
    theta = np.asarray(theta, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def reflect(w):
    """Mirror of ``w`` about the normal +z."""
    return w * np.array([-1.0, -1.0, 1.0])


def half_vector(wi, wo):
    """Normalised half vector wi + wo, and a mask where it is defined (wi != -wo)."""
    h = wi + wo
    n2 = np.einsum("ij,ij->i", h, h)
    ok = n2 > 1e-300
    h = h / np.sqrt(np.where(ok, n2, 1.0))[:, None]
    h[~ok] = (0.0, 0.0, 1.0)
    return h, ok


def dot(a, b):
    return np.einsum("ij,ij->i", a, b)
