"""Compiled Rusinkiewicz half/difference coordinates (Rusinkiewicz 1998, "A New Change of
Variables for Efficient BRDF Representation"): the one runtime source of the transform.

Scalar functions (inlined by the table lookups and the model layer's array kernels) and
the parallel array kernels behind :mod:`brdf.models.halfdiff`. See that module for the
definition; here the arithmetic: every angle is ``atan2`` of unnormalised components
(never ``acos``, which loses all resolution near theta_h = 0, where MERL's first bin spans
0.011 degrees), and the rotation into the half vector's frame uses cos/sin of theta_h and
phi_h taken from the components of h, by one reciprocal each. Where h vanishes
(wi = -wo) it is the normal +z, so theta_h = 0 and d = wi; atan2(0, 0) = 0 makes phi_h = 0
at theta_h = 0 and phi_d = 0 at theta_d = 0.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

_jit = dict(cache=True, nogil=True, error_model="numpy")


@njit(inline="always", **_jit)
def to_halfdiff(ix, iy, iz, ox, oy, oz):
    """(theta_h, phi_h, theta_d, phi_d) of unit wi, wo; phi_h, phi_d in (-pi, pi] (unfolded)."""
    hx = ix + ox
    hy = iy + oy
    hz = iz + oz
    if not hx * hx + hy * hy + hz * hz > 1e-300:  # wi = -wo: h is the normal
        hx, hy, hz = 0.0, 0.0, 1.0
    rho = math.hypot(hx, hy)
    length = math.sqrt(rho * rho + hz * hz)
    if rho > 0.0:
        cp = hx / rho
        sp = hy / rho
    else:
        cp = 1.0
        sp = 0.0
    ct = hz / length
    st = rho / length
    # d = R_y(-theta_h) R_z(-phi_h) wi
    x = cp * ix + sp * iy
    y = -sp * ix + cp * iy
    dx = ct * x - st * iz
    dz = st * x + ct * iz
    return math.atan2(rho, hz), math.atan2(hy, hx), math.atan2(math.hypot(dx, y), dz), math.atan2(y, dx)


@njit(inline="always", **_jit)
def fold_phi_d(phi_d):
    """phi_d folded into [0, pi) by reciprocity (phi_d -> phi_d + pi), as MERL does."""
    p = phi_d + math.pi if phi_d < 0.0 else phi_d
    return p - math.pi if p >= math.pi else p


@njit(inline="always", **_jit)
def from_halfdiff(theta_h, phi_h, theta_d, phi_d):
    """Unit (wi, wo) as six components: wi = R_z(phi_h) R_y(theta_h) d, wo its mirror about h."""
    sd = math.sin(theta_d)
    dx = sd * math.cos(phi_d)
    dy = sd * math.sin(phi_d)
    dz = math.cos(theta_d)
    ct = math.cos(theta_h)
    st = math.sin(theta_h)
    cp = math.cos(phi_h)
    sp = math.sin(phi_h)
    x = ct * dx + st * dz  # R_y(theta_h)
    z = -st * dx + ct * dz
    ix = cp * x - sp * dy  # R_z(phi_h)
    iy = sp * x + cp * dy
    hx = st * cp
    hy = st * sp
    c = 2.0 * (ix * hx + iy * hy + z * ct)
    return ix, iy, z, c * hx - ix, c * hy - iy, c * ct - z


# -- array kernels (flattened rows) ---------------------------------------------------------
@njit(parallel=True, **_jit)
def to_halfdiff_rows(wi, wo, out):
    """out[q] = (theta_h, phi_h, theta_d, phi_d) of rows q of float64 (N, 3) wi, wo."""
    for q in prange(out.shape[0]):
        out[q, 0], out[q, 1], out[q, 2], out[q, 3] = to_halfdiff(
            wi[q, 0], wi[q, 1], wi[q, 2], wo[q, 0], wo[q, 1], wo[q, 2])


@njit(parallel=True, **_jit)
def fold_phi_d_rows(phi_d, out):
    for q in prange(out.shape[0]):
        out[q] = fold_phi_d(phi_d[q])


@njit(parallel=True, **_jit)
def from_halfdiff_rows(angles, wi, wo):
    """Rows q of (N, 4) angles (theta_h, phi_h, theta_d, phi_d) to unit wi[q], wo[q]."""
    for q in prange(angles.shape[0]):
        wi[q, 0], wi[q, 1], wi[q, 2], wo[q, 0], wo[q, 1], wo[q, 2] = from_halfdiff(
            angles[q, 0], angles[q, 1], angles[q, 2], angles[q, 3])


@njit(parallel=True, **_jit)
def half_diff_vectors_rows(angles, h, d):
    """h (phi_h = 0) and d of rows of (N, 3) angles (theta_h, theta_d, phi_d)."""
    for q in prange(angles.shape[0]):
        th = angles[q, 0]
        sd = math.sin(angles[q, 1])
        h[q, 0] = math.sin(th)
        h[q, 1] = 0.0
        h[q, 2] = math.cos(th)
        d[q, 0] = sd * math.cos(angles[q, 2])
        d[q, 1] = sd * math.sin(angles[q, 2])
        d[q, 2] = math.cos(angles[q, 1])


def rows(shape) -> int:
    return int(np.prod(shape, dtype=np.int64))
