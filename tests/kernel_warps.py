"""Array forms of the runtime's compiled scalar warps (brdf.models.kernels.warps), for the
tests that integrate or histogram them: a plain loop over rows, so that what is tested is
the compiled function itself."""

from __future__ import annotations

import numpy as np

from brdf.models.kernels import warps as kw


def _vectors(fn, u, *args):
    return np.array([fn(a, b, *args) for a, b in u[:, :2]], dtype=np.float64).reshape(-1, 3)


def sample_power_cosine(u, n):
    return _vectors(kw.sample_power_cosine, u, float(n))


def power_cosine_pdf(cos_a, n):
    return np.array([kw.power_cosine_pdf(float(c), float(n)) for c in np.atleast_1d(cos_a)])


def sample_power_cosine_about(u, n, axis):
    axis = np.broadcast_to(axis, (len(u), 3))
    return np.array([kw.sample_power_cosine_about(a, b, float(n), *x) for (a, b), x in zip(u[:, :2], axis)]).reshape(-1, 3)


def power_cosine_about_pdf(w, axis, n):
    axis = np.broadcast_to(axis, w.shape)
    return np.array([kw.power_cosine_about_pdf(float(d @ a), float(n)) for d, a in zip(w, axis)])


def sample_ward_half(u, ax, ay):
    return _vectors(kw.sample_ward_half, u, float(ax), float(ay))


def ward_half_pdf(h, ax, ay):
    return np.array([kw.ward_half_pdf(*x, float(ax), float(ay)) for x in h])


def sample_anisotropic_power_cosine(u, nu, nv):
    return _vectors(kw.sample_anisotropic_power_cosine, u, float(nu), float(nv))


def anisotropic_power_cosine_pdf(h, nu, nv):
    return np.array([kw.anisotropic_power_cosine_pdf(*x, float(nu), float(nv)) for x in h])


def half_to_incident_pdf(pdf_h, wo_dot_h):
    return np.array([kw.half_to_incident_pdf(float(p), float(c)) for p, c in zip(pdf_h, wo_dot_h)])


def to_world(local, z):
    z = np.broadcast_to(z, local.shape)
    return np.array([kw.to_world(*a, *b) for a, b in zip(local, z)]).reshape(-1, 3)
