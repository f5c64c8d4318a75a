"""numpy references of the sample warps the runtime computes in compiled kernels
(:mod:`brdf.models.kernels.warps`), each sampler beside its pdf.

All take uniforms ``u`` of shape (N, 2) in [0, 1) and return (N, 3) unit vectors in the
local frame (normal +z). Written apart from the kernels (array form, masks), so that a
test comparing both compares two implementations of the papers' formulas.
"""

from __future__ import annotations

import numpy as np


def sample_concentric_disk(u):
    """Shirley-Chiu concentric map of [0,1)^2 to the unit disk, (N, 2)."""
    a = 2.0 * u[:, 0] - 1.0
    b = 2.0 * u[:, 1] - 1.0
    use_a = np.abs(a) > np.abs(b)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(use_a, a, b)
        phi = np.where(
            use_a,
            (np.pi / 4) * (b / np.where(a == 0, 1.0, a)),
            (np.pi / 2) - (np.pi / 4) * (a / np.where(b == 0, 1.0, b)),
        )
    zero = (a == 0) & (b == 0)
    r = np.where(zero, 0.0, r)
    return np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1)


def sample_cosine_hemisphere(u):
    """Cosine-weighted hemisphere (Malley's method); pdf = cos(theta) / pi."""
    d = sample_concentric_disk(u)
    z = np.sqrt(np.maximum(0.0, 1.0 - d[:, 0] ** 2 - d[:, 1] ** 2))
    return np.stack([d[:, 0], d[:, 1], z], axis=1)


def cosine_hemisphere_pdf(w):
    return np.where(w[:, 2] > 0, w[:, 2] / np.pi, 0.0)


def sample_uniform_hemisphere(u):
    z = u[:, 0]
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = 2 * np.pi * u[:, 1]
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def uniform_hemisphere_pdf(w):
    return np.where(w[:, 2] > 0, 1.0 / (2 * np.pi), 0.0)


def sample_power_cosine(u, n):
    """Directions about +z with density (n+1)/(2 pi) cos^n(alpha); ``n`` scalar or (N,)."""
    cos_a = np.power(1.0 - u[:, 0], 1.0 / (np.asarray(n) + 1.0))
    sin_a = np.sqrt(np.maximum(0.0, 1.0 - cos_a * cos_a))
    phi = 2 * np.pi * u[:, 1]
    return np.stack([sin_a * np.cos(phi), sin_a * np.sin(phi), cos_a], axis=1)


def power_cosine_pdf(cos_a, n):
    """Density of :func:`sample_power_cosine` at angle alpha from its axis."""
    c = np.maximum(cos_a, 0.0)
    return (n + 1.0) / (2 * np.pi) * np.power(c, n)


def frame_from_z(z):
    """Orthonormal tangents (t, b) for unit vectors ``z`` (Duff et al. 2017), (N, 3) each."""
    sign = np.where(z[:, 2] >= 0, 1.0, -1.0)
    a = -1.0 / (sign + z[:, 2])
    b = z[:, 0] * z[:, 1] * a
    t = np.stack([1.0 + sign * z[:, 0] ** 2 * a, sign * b, -sign * z[:, 0]], axis=1)
    bt = np.stack([b, sign + z[:, 1] ** 2 * a, -z[:, 1]], axis=1)
    return t, bt


def to_world(local, z):
    """Rotate ``local`` directions (about +z) into the frame whose normal is ``z``."""
    t, b = frame_from_z(z)
    return local[:, :1] * t + local[:, 1:2] * b + local[:, 2:3] * z


# -- lobes about an arbitrary axis and half-vector lobes -------------------------------

def sample_power_cosine_about(u, n, axis):
    """Directions with density (n+1)/(2 pi) max(0, axis.w)^n about unit ``axis`` (N, 3).

    The lobe of the Phong models (Lafortune & Willems 1994), centred on the mirror
    direction; it may reach below the surface (those samples are the caller's to drop).
    """
    return to_world(sample_power_cosine(u, n), axis)


def power_cosine_about_pdf(w, axis, n):
    """Density of :func:`sample_power_cosine_about` at unit ``w``; 0 where axis.w <= 0."""
    c = np.einsum("ij,ij->i", w, axis)
    pos = c > 0
    return np.where(pos, (n + 1.0) / (2 * np.pi) * np.power(np.where(pos, c, 1.0), n), 0.0)


def reflect_about(w, h):
    """Mirror image 2 (w.h) h - w of ``w`` about the unit vectors ``h``."""
    return 2.0 * np.einsum("ij,ij->i", w, h)[:, None] * h - w


def half_to_incident_pdf(pdf_h, wo_dot_h):
    """Solid-angle density of wi = reflect_about(wo, h) given the density of h.

    p(wi) = p(h) / (4 |wo.h|) (the reflection Jacobian of Torrance & Sparrow 1967 / Walter et al. 2007).
    ``|wo.h|`` is floored at 1e-300 so the result stays finite.
    """
    return pdf_h / (4.0 * np.maximum(np.abs(wo_dot_h), 1e-300))


#: tan(theta) of a direction is evaluated with cos(theta) floored at this value
_MIN_COS = 1e-140


def _slopes(h):
    """tan(theta) cos(phi), tan(theta) sin(phi) of unit ``h`` (hz > 0, finite always)."""
    hz = np.maximum(h[:, 2], _MIN_COS)
    return h[:, 0] / hz, h[:, 1] / hz


def sample_ward_half(u, alpha_x, alpha_y):
    """Half vectors for the anisotropic Ward lobe (Walter 2005, "Notes on the Ward BRDF").

    phi_h = atan(alpha_y/alpha_x tan(2 pi u1)) (kept in the quadrant of 2 pi u1),
    tan^2 theta_h = -log(1 - u0) / (cos^2 phi_h/alpha_x^2 + sin^2 phi_h/alpha_y^2).
    Density: :func:`ward_half_pdf`.
    """
    a = 2 * np.pi * u[:, 1]
    phi = np.arctan2(alpha_y * np.sin(a), alpha_x * np.cos(a))
    cp, sp = np.cos(phi), np.sin(phi)
    t2 = -np.log1p(-u[:, 0]) / (cp * cp / alpha_x**2 + sp * sp / alpha_y**2)
    cos_t = 1.0 / np.sqrt(1.0 + t2)
    sin_t = np.sqrt(t2) * cos_t
    return np.stack([sin_t * cp, sin_t * sp, cos_t], axis=1)


def ward_half_pdf(h, alpha_x, alpha_y):
    """Solid-angle density of :func:`sample_ward_half` at unit ``h``:

    p(h) = exp(-tan^2 theta_h (cos^2 phi_h/alpha_x^2 + sin^2 phi_h/alpha_y^2))
           / (pi alpha_x alpha_y cos^3 theta_h),   0 for h_z <= 0.
    """
    tx, ty = _slopes(h)
    tx = np.clip(tx, -1e100, 1e100)
    ty = np.clip(ty, -1e100, 1e100)
    q = (tx / alpha_x) ** 2 + (ty / alpha_y) ** 2
    p = np.exp(1.5 * np.log1p(tx * tx + ty * ty) - q) / (np.pi * alpha_x * alpha_y)
    return np.where(h[:, 2] > 0, p, 0.0)


def sample_anisotropic_power_cosine(u, nu, nv):
    """Half vectors of the Ashikhmin & Shirley (2000) lobe (their sampling section).

    phi = atan(sqrt((nu+1)/(nv+1)) tan(2 pi u1)) (kept in the quadrant of 2 pi u1),
    cos theta = (1 - u0)^(1/(nu cos^2 phi + nv sin^2 phi + 1)).
    Density: :func:`anisotropic_power_cosine_pdf`.
    """
    a = 2 * np.pi * u[:, 1]
    phi = np.arctan2(np.sqrt(nu + 1.0) * np.sin(a), np.sqrt(nv + 1.0) * np.cos(a))
    cp, sp = np.cos(phi), np.sin(phi)
    e = nu * cp * cp + nv * sp * sp
    cos_t = np.power(1.0 - u[:, 0], 1.0 / (e + 1.0))
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t * cos_t))
    return np.stack([sin_t * cp, sin_t * sp, cos_t], axis=1)


def anisotropic_power_exponent(h, nu, nv):
    """e(h) = (nu h_x^2 + nv h_y^2) / (1 - h_z^2) of unit ``h``; nu where h = +z."""
    s2 = h[:, 0] ** 2 + h[:, 1] ** 2
    pos = s2 > 0
    return np.where(pos, (nu * h[:, 0] ** 2 + nv * h[:, 1] ** 2) / np.where(pos, s2, 1.0), nu)


def anisotropic_power_cosine_pdf(h, nu, nv):
    """Solid-angle density of :func:`sample_anisotropic_power_cosine` at unit ``h``:

    p(h) = sqrt((nu+1)(nv+1)) / (2 pi) (h_z)^(nu cos^2 phi + nv sin^2 phi)   (Ashikhmin & Shirley 2000),
    0 for h_z <= 0.
    """
    pos = h[:, 2] > 0
    e = anisotropic_power_exponent(h, nu, nv)
    c = np.power(np.where(pos, h[:, 2], 1.0), e)
    return np.where(pos, np.sqrt((nu + 1.0) * (nv + 1.0)) / (2 * np.pi) * c, 0.0)
