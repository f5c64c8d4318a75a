"""Compiled sample warps, each beside its pdf (pbrt-v4 ``sampling.h`` style).

The one runtime source of every warp: scalar functions for the model kernels (uniforms in
[0, 1) in, the components of a unit vector in the local frame -- normal +z -- out) and,
below them, array kernels over (N, 2) uniforms for :mod:`brdf.models.warps`.

* concentric disk (Shirley & Chiu 1997) and the cosine-weighted hemisphere (Malley's
  method), density cos(theta) / pi;
* the uniform hemisphere, density 1 / (2 pi);
* the power-cosine lobe (n+1)/(2 pi) cos^n(alpha) about +z or about any unit axis
  (Lafortune & Willems 1994, the Phong models' lobe);
* Ward's anisotropic half-vector density (Walter 2005, "Notes on the Ward BRDF");
* the anisotropic power cosine of Ashikhmin & Shirley (2000), their sampling section;
* the reflection about a half vector and its Jacobian p(wi) = p(h) / (4 |wo.h|)
  (Torrance & Sparrow 1967; Walter et al. 2007, eq. 14).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

_jit = dict(cache=True, nogil=True, error_model="numpy")
_TWO_PI = 2.0 * math.pi
#: tan(theta) of a half vector is evaluated with cos(theta) floored at this value
MIN_COS = 1e-140
#: |wo.h| is floored at this value in the reflection Jacobian, so that it stays finite
MIN_WO_DOT_H = 1e-300


# -- disk and hemispheres -----------------------------------------------------------------
@njit(inline="always", **_jit)
def sample_concentric_disk(u0, u1):
    """Shirley & Chiu (1997) concentric map of [0, 1)^2 to the unit disk: (x, y)."""
    a = 2.0 * u0 - 1.0
    b = 2.0 * u1 - 1.0
    if a == 0.0 and b == 0.0:
        return 0.0, 0.0
    if abs(a) > abs(b):
        r = a
        phi = (math.pi / 4.0) * (b / a)
    else:
        r = b
        phi = (math.pi / 2.0) - (math.pi / 4.0) * (a / b)
    return r * math.cos(phi), r * math.sin(phi)


@njit(inline="always", **_jit)
def sample_cosine_hemisphere(u0, u1):
    """Cosine-weighted hemisphere by Malley's method: (x, y, z), density z / pi."""
    x, y = sample_concentric_disk(u0, u1)
    z = math.sqrt(max(0.0, 1.0 - x * x - y * y))
    return x, y, z


@njit(inline="always", **_jit)
def cosine_hemisphere_pdf(z):
    """Density of :func:`sample_cosine_hemisphere` at a unit direction with cos theta = z."""
    return z / math.pi if z > 0.0 else 0.0


@njit(inline="always", **_jit)
def sample_uniform_hemisphere(u0, u1):
    """Uniform hemisphere: z = u0, phi = 2 pi u1; density :func:`uniform_hemisphere_pdf`."""
    r = math.sqrt(max(0.0, 1.0 - u0 * u0))
    phi = _TWO_PI * u1
    return r * math.cos(phi), r * math.sin(phi), u0


@njit(inline="always", **_jit)
def uniform_hemisphere_pdf(z):
    """1 / (2 pi) above the horizon (z > 0), 0 below."""
    return 1.0 / _TWO_PI if z > 0.0 else 0.0


# -- power-cosine lobes -------------------------------------------------------------------
@njit(inline="always", **_jit)
def sample_power_cosine(u0, u1, n):
    """Directions about +z with density (n+1)/(2 pi) cos^n(alpha): cos alpha = (1 - u0)^(1/(n+1))."""
    cos_a = math.pow(1.0 - u0, 1.0 / (n + 1.0))
    sin_a = math.sqrt(max(0.0, 1.0 - cos_a * cos_a))
    phi = _TWO_PI * u1
    return sin_a * math.cos(phi), sin_a * math.sin(phi), cos_a


@njit(inline="always", **_jit)
def power_cosine_pdf(cos_a, n):
    """Density of :func:`sample_power_cosine` at angle alpha from its axis; 0 where cos_a <= 0
    (for n > 0; n = 0 is the uniform hemisphere about the axis)."""
    return (n + 1.0) / _TWO_PI * math.pow(max(cos_a, 0.0), n)


@njit(inline="always", **_jit)
def to_world(x, y, z, nx, ny, nz):
    """(x, y, z) given about +z, rotated into the frame whose normal is the unit (nx, ny, nz)
    (tangents of Duff et al. 2017, "Building an orthonormal basis, revisited")."""
    sign = 1.0 if nz >= 0.0 else -1.0
    a = -1.0 / (sign + nz)
    b = nx * ny * a
    tx, ty, tz = 1.0 + sign * nx * nx * a, sign * b, -sign * nx
    bx, by, bz = b, sign + ny * ny * a, -ny
    return (x * tx + y * bx + z * nx, x * ty + y * by + z * ny, x * tz + y * bz + z * nz)


@njit(inline="always", **_jit)
def sample_power_cosine_about(u0, u1, n, ax, ay, az):
    """Density (n+1)/(2 pi) max(0, axis.w)^n about the unit axis: may reach below the surface."""
    x, y, z = sample_power_cosine(u0, u1, n)
    return to_world(x, y, z, ax, ay, az)


@njit(inline="always", **_jit)
def power_cosine_about_pdf(c, n):
    """Density of :func:`sample_power_cosine_about` at a unit w with c = axis.w; 0 where c <= 0."""
    return (n + 1.0) / _TWO_PI * math.pow(c, n) if c > 0.0 else 0.0


# -- half-vector lobes --------------------------------------------------------------------
@njit(inline="always", **_jit)
def sample_ward_half(u0, u1, alpha_x, alpha_y):
    """Half vector of the anisotropic Ward lobe (Walter 2005):

    phi_h = atan(alpha_y/alpha_x tan(2 pi u1)) (in the quadrant of 2 pi u1),
    tan^2 theta_h = -log(1 - u0) / (cos^2 phi_h/alpha_x^2 + sin^2 phi_h/alpha_y^2).
    Density: :func:`ward_half_pdf`.
    """
    a = _TWO_PI * u1
    phi = math.atan2(alpha_y * math.sin(a), alpha_x * math.cos(a))
    cp = math.cos(phi)
    sp = math.sin(phi)
    t2 = -math.log1p(-u0) / (cp * cp / (alpha_x * alpha_x) + sp * sp / (alpha_y * alpha_y))
    cos_t = 1.0 / math.sqrt(1.0 + t2)
    sin_t = math.sqrt(t2) * cos_t
    return sin_t * cp, sin_t * sp, cos_t


@njit(inline="always", **_jit)
def ward_exponential(tx, ty, alpha_x, alpha_y):
    """exp(-(tx^2/alpha_x^2 + ty^2/alpha_y^2)) / (pi alpha_x alpha_y) of the slopes
    (tx, ty) = tan(theta_h) (cos phi_h, sin phi_h): the factor Ward's lobe and its
    half-vector density share."""
    return math.exp(-((tx / alpha_x) ** 2 + (ty / alpha_y) ** 2)) / (math.pi * alpha_x * alpha_y)


@njit(inline="always", **_jit)
def ward_half_density(t2, e):
    """p(h) = (1 + tan^2 theta_h)^(3/2) e of :func:`ward_half_pdf`, t2 = 1 + tan^2 theta_h and
    e = :func:`ward_exponential`: (t2 e) first, which is 0 wherever t2^(3/2) would
    overflow (e <= exp(1 - t2) / (pi alpha_x alpha_y) for alpha <= 1), so it stays finite."""
    return (t2 * e) * math.sqrt(t2)


@njit(inline="always", **_jit)
def ward_half_pdf(hx, hy, hz, alpha_x, alpha_y):
    """Solid-angle density of :func:`sample_ward_half` at the unit h:

    p(h) = exp(-tan^2 theta_h (cos^2 phi_h/alpha_x^2 + sin^2 phi_h/alpha_y^2))
           / (pi alpha_x alpha_y cos^3 theta_h),   0 for h_z <= 0
    (cos theta_h floored at :data:`MIN_COS`, so that it stays finite).
    """
    if not hz > 0.0:
        return 0.0
    c = max(hz, MIN_COS)
    tx = hx / c
    ty = hy / c
    return ward_half_density(1.0 + tx * tx + ty * ty, ward_exponential(tx, ty, alpha_x, alpha_y))


@njit(inline="always", **_jit)
def sample_anisotropic_power_cosine(u0, u1, nu, nv):
    """Half vector of the Ashikhmin & Shirley (2000) lobe:

    phi = atan(sqrt((nu+1)/(nv+1)) tan(2 pi u1)) (in the quadrant of 2 pi u1),
    cos theta = (1 - u0)^(1/(nu cos^2 phi + nv sin^2 phi + 1)).
    Density: :func:`anisotropic_power_cosine_pdf`.
    """
    a = _TWO_PI * u1
    phi = math.atan2(math.sqrt(nu + 1.0) * math.sin(a), math.sqrt(nv + 1.0) * math.cos(a))
    cp = math.cos(phi)
    sp = math.sin(phi)
    e = nu * cp * cp + nv * sp * sp
    cos_t = math.pow(1.0 - u0, 1.0 / (e + 1.0))
    sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
    return sin_t * cp, sin_t * sp, cos_t


@njit(inline="always", **_jit)
def anisotropic_power_exponent(hx, hy, nu, nv):
    """e(h) = (nu h_x^2 + nv h_y^2) / (h_x^2 + h_y^2) of a unit h; nu where h = +z."""
    s2 = hx * hx + hy * hy
    return (nu * hx * hx + nv * hy * hy) / s2 if s2 > 0.0 else nu


@njit(inline="always", **_jit)
def anisotropic_power_cosine_pdf(hx, hy, hz, nu, nv):
    """Solid-angle density of :func:`sample_anisotropic_power_cosine` at the unit h:

    p(h) = sqrt((nu+1)(nv+1)) / (2 pi) h_z^(nu cos^2 phi + nv sin^2 phi),  0 for h_z <= 0.
    """
    if not hz > 0.0:
        return 0.0
    e = anisotropic_power_exponent(hx, hy, nu, nv)
    return math.sqrt((nu + 1.0) * (nv + 1.0)) / _TWO_PI * math.pow(hz, e)


# -- reflection ---------------------------------------------------------------------------
@njit(inline="always", **_jit)
def reflect(x, y, z, hx, hy, hz):
    """Mirror image 2 (w.h) h - w of w = (x, y, z) about the unit vector h."""
    c = 2.0 * (x * hx + y * hy + z * hz)
    return c * hx - x, c * hy - y, c * hz - z


@njit(inline="always", **_jit)
def half_to_incident_pdf(pdf_h, wo_dot_h):
    """Solid-angle density of wi = reflect(wo, h) given the density of h:
    p(wi) = p(h) / (4 |wo.h|), |wo.h| floored at :data:`MIN_WO_DOT_H`."""
    return pdf_h / (4.0 * max(abs(wo_dot_h), MIN_WO_DOT_H))


# -- array kernels ((N, 2) uniforms) --------------------------------------------------------
@njit(parallel=True, **_jit)
def _cosine_rows(u, out):
    for q in prange(u.shape[0]):
        out[q, 0], out[q, 1], out[q, 2] = sample_cosine_hemisphere(u[q, 0], u[q, 1])


@njit(parallel=True, **_jit)
def _uniform_rows(u, out):
    for q in prange(u.shape[0]):
        out[q, 0], out[q, 1], out[q, 2] = sample_uniform_hemisphere(u[q, 0], u[q, 1])


def _warp_rows(kernel, u):
    u = np.ascontiguousarray(u, dtype=np.float64)
    if u.ndim != 2 or u.shape[1] < 2:
        raise ValueError(f"u must have shape (N, 2), got {u.shape}")
    out = np.empty((u.shape[0], 3))
    kernel(u, out)  # the first two columns
    return out


def cosine_hemisphere_rows(u: np.ndarray) -> np.ndarray:
    """:func:`sample_cosine_hemisphere` of each row of (N, 2) uniforms: (N, 3)."""
    return _warp_rows(_cosine_rows, u)


def uniform_hemisphere_rows(u: np.ndarray) -> np.ndarray:
    """:func:`sample_uniform_hemisphere` of each row of (N, 2) uniforms: (N, 3)."""
    return _warp_rows(_uniform_rows, u)


@njit(parallel=True, **_jit)
def _cosine_pdf_rows(w, out):
    for q in prange(w.shape[0]):
        out[q] = cosine_hemisphere_pdf(w[q, 2])


@njit(parallel=True, **_jit)
def _uniform_pdf_rows(w, out):
    for q in prange(w.shape[0]):
        out[q] = uniform_hemisphere_pdf(w[q, 2])


def _pdf_rows(kernel, w):
    w = np.ascontiguousarray(w, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != 3:
        raise ValueError(f"directions must have shape (N, 3), got {w.shape}")
    out = np.empty(w.shape[0])
    kernel(w, out)
    return out


def cosine_hemisphere_pdf_rows(w: np.ndarray) -> np.ndarray:
    """:func:`cosine_hemisphere_pdf` of unit (N, 3) directions: (N,)."""
    return _pdf_rows(_cosine_pdf_rows, w)


def uniform_hemisphere_pdf_rows(w: np.ndarray) -> np.ndarray:
    """:func:`uniform_hemisphere_pdf` of unit (N, 3) directions: (N,)."""
    return _pdf_rows(_uniform_pdf_rows, w)
