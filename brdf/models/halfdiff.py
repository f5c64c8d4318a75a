"""Rusinkiewicz half/difference coordinates (Rusinkiewicz 1998, "A New Change of
Variables for Efficient BRDF Representation"), both ways, vectorised.

The half vector h = (wi + wo) / |wi + wo| has polar angles (theta_h, phi_h); the
difference vector d is ``wi`` seen from a frame in which h is the pole:
d = R_y(-theta_h) R_z(-phi_h) wi, with polar angles (theta_d, phi_d). ``wo`` is then the
mirror of ``wi`` about h, i.e. d rotated by pi about h: swapping wi and wo maps
phi_d -> phi_d + pi, which is why reciprocal (isotropic) tables fold phi_d into [0, pi).

The transform is computed by the compiled kernels of :mod:`brdf.models.kernels.halfdiff`
(the one source: the table lookups inline the same scalar functions); these are their
array forms, over any leading shape (..., 3).
"""

from __future__ import annotations

import numpy as np

from .kernels import halfdiff as _kernels


def _rows3(w, shape):
    return np.ascontiguousarray(np.broadcast_to(np.asarray(w, dtype=np.float64), shape)).reshape(-1, 3)


def to_halfdiff(wi, wo):
    """(theta_h, phi_h, theta_d, phi_d) of unit directions ``wi``, ``wo`` (..., 3).

    Returns four arrays of shape (...): theta_h in [0, pi], phi_h in (-pi, pi],
    theta_d in [0, pi], phi_d in (-pi, pi] (not folded; see :func:`fold_phi_d`).
    """
    wi = np.asarray(wi, dtype=np.float64)
    wo = np.asarray(wo, dtype=np.float64)
    shape = np.broadcast_shapes(wi.shape, wo.shape)
    if shape[-1:] != (3,):
        raise ValueError(f"directions must have shape (..., 3), got {wi.shape} and {wo.shape}")
    out = np.empty((_kernels.rows(shape[:-1]), 4))
    _kernels.to_halfdiff_rows(_rows3(wi, shape), _rows3(wo, shape), out)
    return tuple(out[:, k].reshape(shape[:-1]) for k in range(4))


def fold_phi_d(phi_d):
    """phi_d folded into [0, pi) by reciprocity (phi_d -> phi_d + pi), as MERL does."""
    phi_d = np.asarray(phi_d, dtype=np.float64)
    out = np.empty(phi_d.size)
    _kernels.fold_phi_d_rows(np.ascontiguousarray(phi_d).reshape(-1), out)
    return out.reshape(phi_d.shape)


def _angle_rows(*angles):
    arrays = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in angles))
    return np.ascontiguousarray(np.stack([a.reshape(-1) for a in arrays], axis=1)), arrays[0].shape


def half_diff_vectors(theta_h, theta_d, phi_d):
    """Cartesian h (phi_h = 0) and d of given angles, each (..., 3)."""
    rows, shape = _angle_rows(theta_h, theta_d, phi_d)
    h = np.empty((rows.shape[0], 3))
    d = np.empty((rows.shape[0], 3))
    _kernels.half_diff_vectors_rows(rows, h, d)
    return h.reshape(shape + (3,)), d.reshape(shape + (3,))


def from_halfdiff(theta_h, phi_h, theta_d, phi_d):
    """Unit (wi, wo), each (..., 3), of the given half/difference angles.

    wi = R_z(phi_h) R_y(theta_h) d and wo = 2 (wi . h) h - wi (the mirror of wi about h).
    """
    rows, shape = _angle_rows(theta_h, phi_h, theta_d, phi_d)
    wi = np.empty((rows.shape[0], 3))
    wo = np.empty((rows.shape[0], 3))
    _kernels.from_halfdiff_rows(rows, wi, wo)
    return wi.reshape(shape + (3,)), wo.reshape(shape + (3,))
