"""numpy reference of the Rusinkiewicz half/difference coordinates (Rusinkiewicz 1998,
"A New Change of Variables for Efficient BRDF Representation"), both ways, vectorised;
the runtime computes them in :mod:`brdf.models.kernels.halfdiff`.

The half vector h = (wi + wo) / |wi + wo| has polar angles (theta_h, phi_h); the
difference vector d is ``wi`` seen from a frame in which h is the pole:
d = R_y(-theta_h) R_z(-phi_h) wi, with polar angles (theta_d, phi_d). ``wo`` is then the
mirror of ``wi`` about h, i.e. d rotated by pi about h: swapping wi and wo maps
phi_d -> phi_d + pi, which is why reciprocal (isotropic) tables fold phi_d into [0, pi).

Robustness
----------
Every angle is computed with ``atan2(sin, cos)`` of unnormalised components, never
``acos``: near theta_h = 0 (the first MERL bin spans 0.011 degrees) ``acos`` of a
rounded cosine loses all resolution. The rotations use cos/sin of theta_h and phi_h
taken directly from the components of h (no trig round trip). Where h is undefined
(``wi = -wo``) h is taken as the normal +z, so theta_h = 0 and d = wi. At theta_h = 0
phi_h is 0, at theta_d = 0 phi_d is 0 (``atan2(0, 0) = 0``).
"""

from __future__ import annotations

import numpy as np


def _unit_sum(wi, wo):
    """h = wi + wo (unnormalised) with +z substituted where it vanishes."""
    h = np.asarray(wi, dtype=np.float64) + np.asarray(wo, dtype=np.float64)
    n2 = np.einsum("...i,...i->...", h, h)
    bad = ~(n2 > 1e-300)
    if np.any(bad):
        h = np.where(bad[..., None], np.array([0.0, 0.0, 1.0]), h)
    return h


def to_halfdiff(wi, wo):
    """(theta_h, phi_h, theta_d, phi_d) of unit directions ``wi``, ``wo`` (..., 3).

    Returns four arrays of shape (...): theta_h in [0, pi], phi_h in (-pi, pi],
    theta_d in [0, pi], phi_d in (-pi, pi] (not folded; see :func:`fold_phi_d`).
    """
    wi = np.asarray(wi, dtype=np.float64)
    h = _unit_sum(wi, wo)
    rho = np.hypot(h[..., 0], h[..., 1])
    length = np.sqrt(rho * rho + h[..., 2] ** 2)
    theta_h = np.arctan2(rho, h[..., 2])
    phi_h = np.arctan2(h[..., 1], h[..., 0])
    # cos/sin of phi_h and theta_h straight from the components of h
    pole = rho == 0.0
    safe_rho = np.where(pole, 1.0, rho)
    cp = np.where(pole, 1.0, h[..., 0] / safe_rho)
    sp = np.where(pole, 0.0, h[..., 1] / safe_rho)
    ct = h[..., 2] / length
    st = rho / length
    d = _rotate_to_half_frame(wi, cp, sp, ct, st)
    theta_d = np.arctan2(np.hypot(d[..., 0], d[..., 1]), d[..., 2])
    phi_d = np.arctan2(d[..., 1], d[..., 0])
    return theta_h, phi_h, theta_d, phi_d


def _rotate_to_half_frame(w, cp, sp, ct, st):
    """R_y(-theta_h) R_z(-phi_h) w, given cos/sin of phi_h (cp, sp) and theta_h (ct, st)."""
    x = cp * w[..., 0] + sp * w[..., 1]
    y = -sp * w[..., 0] + cp * w[..., 1]
    z = w[..., 2]
    return np.stack([ct * x - st * z, y, st * x + ct * z], axis=-1)


def fold_phi_d(phi_d):
    """phi_d folded into [0, pi) by reciprocity (phi_d -> phi_d + pi), as MERL does."""
    phi_d = np.asarray(phi_d, dtype=np.float64)
    p = np.where(phi_d < 0.0, phi_d + np.pi, phi_d)
    return np.where(p >= np.pi, p - np.pi, p)


def half_diff_vectors(theta_h, theta_d, phi_d):
    """Cartesian h (phi_h = 0) and d of given angles, each (..., 3)."""
    theta_h = np.asarray(theta_h, dtype=np.float64)
    theta_d = np.asarray(theta_d, dtype=np.float64)
    phi_d = np.asarray(phi_d, dtype=np.float64)
    zero = np.zeros(np.broadcast(theta_h, theta_d, phi_d).shape)
    h = np.stack([np.sin(theta_h) + zero, zero, np.cos(theta_h) + zero], axis=-1)
    sd = np.sin(theta_d)
    d = np.stack([sd * np.cos(phi_d) + zero, sd * np.sin(phi_d) + zero, np.cos(theta_d) + zero], axis=-1)
    return h, d


def from_halfdiff(theta_h, phi_h, theta_d, phi_d):
    """Unit (wi, wo), each (..., 3), of the given half/difference angles.

    wi = R_z(phi_h) R_y(theta_h) d and wo = 2 (wi . h) h - wi (the mirror of wi about h).
    """
    theta_h, phi_h, theta_d, phi_d = np.broadcast_arrays(
        *(np.asarray(a, dtype=np.float64) for a in (theta_h, phi_h, theta_d, phi_d)))
    sd = np.sin(theta_d)
    d = np.stack([sd * np.cos(phi_d), sd * np.sin(phi_d), np.cos(theta_d)], axis=-1)
    ct, st = np.cos(theta_h), np.sin(theta_h)
    cp, sp = np.cos(phi_h), np.sin(phi_h)
    # R_y(theta_h)
    x = ct * d[..., 0] + st * d[..., 2]
    y = d[..., 1]
    z = -st * d[..., 0] + ct * d[..., 2]
    # R_z(phi_h)
    wi = np.stack([cp * x - sp * y, sp * x + cp * y, z], axis=-1)
    h = np.stack([st * cp, st * sp, ct], axis=-1)
    wo = 2.0 * np.einsum("...i,...i->...", wi, h)[..., None] * h - wi
    return wi, wo
