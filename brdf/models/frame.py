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


def normalize(w):
    """Unit vectors and a validity mask (finite and non-zero length) of (N, 3) ``w``.

    Invalid rows come back as +z with ``valid`` False; no warning is emitted. Rows that
    are unit to rounding already (|w.w - 1| <= 4 eps) come back unchanged (idempotence).
    The compiled :func:`brdf.models.kernels.directions._normalize` of every row.
    """
    from .kernels import directions

    return directions.normalize_rows(_directions(w, keep_float32=True))


def check_pair(wi, wo):
    """``wi``, ``wo`` as (N, 3) / (1, 3) float64 or float32 arrays (float64 contiguous,
    float32 as given, strided or not) with matching row counts (a one-row side
    broadcasts): what the compiled kernels read. Raises ``ValueError`` otherwise."""
    wi = _directions(wi, keep_float32=True)
    wo = _directions(wo, keep_float32=True)
    if wi.shape[0] != wo.shape[0] and 1 not in (wi.shape[0], wo.shape[0]):
        raise ValueError(
            f"wi and wo must have the same number of rows, got {wi.shape[0]} and {wo.shape[0]}"
        )
    return _contiguous64(wi), _contiguous64(wo)


def check_sample_args(wo, u):
    """``wo`` (N, 3) and uniforms ``u`` (N, 3) as C-contiguous float64 with matching row
    counts (a one-row side broadcasts). Raises ``ValueError`` otherwise."""
    wo = np.ascontiguousarray(as_directions(wo))
    u = np.asarray(u, dtype=np.float64)
    if u.ndim == 1:
        u = u[None, :]
    if u.ndim != 2 or u.shape[1] != 3:
        raise ValueError(f"u must have shape (N, 3) or (3,), got {u.shape}")
    if wo.shape[0] != u.shape[0] and 1 not in (wo.shape[0], u.shape[0]):
        raise ValueError(
            f"wo and u must have the same number of rows, got {wo.shape[0]} and {u.shape[0]}"
        )
    return wo, np.ascontiguousarray(u)


def _contiguous64(w: np.ndarray) -> np.ndarray:
    return w if w.dtype == np.float32 else np.ascontiguousarray(w)


def prepare_pair(wi, wo):
    """Broadcast, normalise and validate a (wi, wo) pair.

    Returns unit float64 ``wi``, ``wo`` (N, 3) and a mask of pairs that are valid *and*
    above the horizon on both sides (one compiled pass, :mod:`brdf.models.kernels.directions`).
    float32 input is read as it is, without a float64 copy first, and gives the same
    result as that copy.
    """
    from .kernels import directions

    return directions.prepare_pair(*check_pair(wi, wo))


def prepare_sample_args(wo, u):
    """Broadcast and validate ``wo`` (N, 3) and uniforms ``u`` (N, 3).

    Uniforms are clamped into [0, 1); rows with non-finite ``u`` are invalid.
    """
    from .kernels import directions

    return directions.prepare_sample_args(*check_sample_args(wo, u))


def cos_theta_clamped(w) -> np.ndarray:
    """cos theta of (unnormalised) directions, (N,): 0 for invalid or below-horizon rows."""
    unit, ok = normalize(as_directions(w))
    return np.where(ok, np.maximum(unit[:, 2], 0.0), 0.0)


def spherical_direction(theta, phi):
    """Unit vectors from polar angle ``theta`` and azimuth ``phi`` (radians)."""
    theta = np.asarray(theta, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)
