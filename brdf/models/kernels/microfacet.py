"""Compiled kernels of the microfacet family: ``microfacet``, ``cook-torrance`` and
``blinn-torrance-sparrow`` (eval, pdf, eval_pdf and sample over whole batches).

The models combine the formulas of :mod:`brdf.models.kernels.distributions` (D, G1, the
samplers) and :mod:`brdf.models.kernels.fresnel` (F); the equations are in the model modules
(:mod:`brdf.models.analytic.microfacet`, :mod:`brdf.models.analytic.diffuse_specular`). The kernels
keep the semantics of :class:`brdf.models.base.BRDF`: each row is read by
:func:`brdf.models.kernels.directions.unit_pair` / ``unit_sample_row`` (normalised, a
one-row side broadcasting, float32 widened exactly, uniforms clamped into [0, 1)), invalid
or below-horizon rows give 0, and a failed sample has pdf 0 and weight 0. The two-lobe
mixture is that of :mod:`brdf.models.kernels.lobes`.

Arguments: a distribution is ``kind, ax, ay, table`` (:attr:`brdf.models.microfacet.
MicrofacetDistribution.args`); a Fresnel term is ``mode, eta, k, table``
(:meth:`brdf.models.optics.Fresnel.kernel_data`); the two-lobe models take a mixture of
isotropic half-vector distributions of one kind: roughnesses ``alphas`` (J,), weights
``weights`` (J,) and their running sums ``cum`` (J,).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .directions import PARALLEL_ROWS, half_vector, unit_pair, unit_sample_row
from .distributions import D, g1_over_cos, sample_normal, sample_visible
from .fresnel import TABLE, reflectance, reflectance_block, repeats_channel
from .lobes import lobe_uniform, mixture_pdf, picks_specular, specular_probability
from .warps import cosine_hemisphere_pdf, reflect, sample_cosine_hemisphere

_PI = math.pi
_ONE_MINUS = float(np.nextafter(1.0, 0.0))
_jit = dict(cache=True, nogil=True, error_model="numpy")
#: stand-ins for the output a call does not want
NO_PDF = np.zeros(1)
NO_F = np.zeros((1, 1))


#: rows the exact Fresnel formulas take at a time (see :func:`_times_exact_fresnel`)
BLOCK = 256


def parallel(n: int) -> bool:
    """Whether ``n`` rows are worth the thread pool."""
    return n >= PARALLEL_ROWS


@njit(inline="always", **_jit)
def _finite(x):
    return x if math.isfinite(x) else 0.0


@njit(inline="always", **_jit)
def _blocks(n):
    return (n + BLOCK - 1) // BLOCK


@njit(inline="always", **_jit)
def _times_exact_fresnel(c, v, m, lo, mode, eta, k, ftable, fb, out):
    """out[lo + r, j] = F_j(c[r]) v[r] for r < m and every channel j of an exact Fresnel term.

    A block's rows are done row by row up to the cosines ``c`` and the factors ``v``; the
    exact formulas (a dozen divisions and square roots per channel) then run channel by
    channel over the block, a loop without branches that the compiler vectorises, and a
    channel with the index of the one before is copied. ``fb`` is a buffer of m. (The
    table's interpolation is cheap: the kernels do it row by row.)
    """
    for j in range(out.shape[1]):
        if not repeats_channel(mode, eta, k, j):
            reflectance_block(c, m, mode, eta, k, ftable, j, fb)
        for r in range(m):
            out[lo + r, j] = fb[r] * v[r]


# -- microfacet: Smith conductor ------------------------------------------------------------------
@njit(inline="always", **_jit)
def _smith_at(wi, wo, si, so, q, kind, ax, ay, table, want_f):
    """(c = wo.wm, f / F, pdf) of row q; (0, 0, 0) for an invalid or below-horizon row."""
    ok, ix, iy, iz, ox, oy, oz = unit_pair(wi, wo, si, so, q)
    fv = 0.0
    pv = 0.0
    c = 0.0
    if ok:
        hx, hy, hz = half_vector(ix, iy, iz, ox, oy, oz)
        c = ox * hx + oy * hy + oz * hz
        if c > 0.0:
            d = D(kind, hx, hy, hz, ax, ay, table)
            go = g1_over_cos(kind, ox, oy, oz, ax, ay)
            pv = _finite(0.25 * go * d)  # G1(wo) D / (4 cos theta_o)
            if want_f:  # D G1(wi) G1(wo) / (4 cos theta_i cos theta_o)
                fv = _finite(0.25 * d * go * g1_over_cos(kind, ix, iy, iz, ax, ay))
    return c, fv, pv


@njit(inline="always", **_jit)
def _smith_row(wi, wo, si, so, q, kind, ax, ay, table, mode, eta, k, ftable, f, p, want_f, want_p):
    c, fv, pv = _smith_at(wi, wo, si, so, q, kind, ax, ay, table, want_f)
    if want_f:  # fv = 0 where f = 0 (F is finite)
        for j in range(f.shape[1]):
            f[q, j] = reflectance(c, mode, eta, k, ftable, j) * fv
    if want_p:
        p[q] = pv


@njit(inline="always", **_jit)
def _smith_block(wi, wo, si, so, b, n, kind, ax, ay, table, mode, eta, k, ftable, f, p, want_p):
    lo = b * BLOCK
    m = min(n - lo, BLOCK)
    buf = np.empty((3, m))
    for r in range(m):
        buf[0, r], buf[1, r], pv = _smith_at(wi, wo, si, so, lo + r, kind, ax, ay, table, True)
        if want_p:
            p[lo + r] = pv
    _times_exact_fresnel(buf[0], buf[1], m, lo, mode, eta, k, ftable, buf[2], f)


@njit(parallel=True, **_jit)
def smith_rows(wi, wo, kind, ax, ay, table, mode, eta, k, ftable, f, p, want_f, want_p, par):
    """f[q] and / or p[q] of the microfacet model for every row q of the (broadcast) pairs."""
    n = f.shape[0] if want_f else p.shape[0]
    si = 0 if wi.shape[0] == 1 else 1
    so = 0 if wo.shape[0] == 1 else 1
    if want_f and mode != TABLE:  # the exact formulas of F: by blocks
        if par:
            for b in prange(_blocks(n)):
                _smith_block(wi, wo, si, so, b, n, kind, ax, ay, table, mode, eta, k, ftable, f, p, want_p)
        else:  # no thread pool: it costs more than the work for small batches
            for b in range(_blocks(n)):
                _smith_block(wi, wo, si, so, b, n, kind, ax, ay, table, mode, eta, k, ftable, f, p, want_p)
    elif par:
        for q in prange(n):
            _smith_row(wi, wo, si, so, q, kind, ax, ay, table, mode, eta, k, ftable, f, p, want_f, want_p)
    else:
        for q in range(n):
            _smith_row(wi, wo, si, so, q, kind, ax, ay, table, mode, eta, k, ftable, f, p, want_f, want_p)


@njit(inline="always", **_jit)
def _smith_sample_at(wo, u, so, su, q, kind, ax, ay, table, wi):
    """Row q of the sample: wi[q] written; returns (c = wo.wm, G1(wi), pdf), G1(wi) = 0
    where the pdf is 0 (weight = f cos theta_i / pdf = F(wo.wm) G1(wi))."""
    ok, ox, oy, oz, _, u1, u2 = unit_sample_row(wo, u, so, su, q)
    wx = 0.0
    wy = 0.0
    wz = 1.0
    p = 0.0
    c = 0.0
    g = 0.0
    if ok:
        mx, my, mz = sample_visible(kind, ox, oy, oz, u1, u2, ax, ay, table)
        c = ox * mx + oy * my + oz * mz
        wx, wy, wz = reflect(ox, oy, oz, mx, my, mz)
        if c > 0.0 and wz > 0.0:
            p = _finite(0.25 * g1_over_cos(kind, ox, oy, oz, ax, ay) * D(kind, mx, my, mz, ax, ay, table))
        if p > 0.0:
            g = wz * g1_over_cos(kind, wx, wy, wz, ax, ay)
    wi[q, 0] = wx
    wi[q, 1] = wy
    wi[q, 2] = wz
    return c, g, p


@njit(inline="always", **_jit)
def _smith_sample_row(wo, u, so, su, q, kind, ax, ay, table, mode, eta, k, ftable, wi, pdf, weight):
    c, g, pdf[q] = _smith_sample_at(wo, u, so, su, q, kind, ax, ay, table, wi)
    for j in range(weight.shape[1]):
        weight[q, j] = reflectance(c, mode, eta, k, ftable, j) * g


@njit(inline="always", **_jit)
def _smith_sample_block(wo, u, so, su, b, n, kind, ax, ay, table, mode, eta, k, ftable, wi, pdf, weight):
    lo = b * BLOCK
    m = min(n - lo, BLOCK)
    buf = np.empty((3, m))
    for r in range(m):
        buf[0, r], buf[1, r], pdf[lo + r] = _smith_sample_at(wo, u, so, su, lo + r, kind, ax, ay, table, wi)
    _times_exact_fresnel(buf[0], buf[1], m, lo, mode, eta, k, ftable, buf[2], weight)


@njit(parallel=True, **_jit)
def smith_sample(wo, u, kind, ax, ay, table, mode, eta, k, ftable, wi, pdf, weight, par):
    """Visible-normal sampling of the microfacet model: wi = reflect(wo, wm), wm ~ D_wo."""
    n = pdf.shape[0]
    so = 0 if wo.shape[0] == 1 else 1
    su = 0 if u.shape[0] == 1 else 1
    if mode != TABLE:  # the exact formulas of F: by blocks
        if par:
            for b in prange(_blocks(n)):
                _smith_sample_block(wo, u, so, su, b, n, kind, ax, ay, table, mode, eta, k, ftable, wi, pdf, weight)
        else:
            for b in range(_blocks(n)):
                _smith_sample_block(wo, u, so, su, b, n, kind, ax, ay, table, mode, eta, k, ftable, wi, pdf, weight)
    elif par:
        for q in prange(n):
            _smith_sample_row(wo, u, so, su, q, kind, ax, ay, table, mode, eta, k, ftable, wi, pdf, weight)
    else:
        for q in range(n):
            _smith_sample_row(wo, u, so, su, q, kind, ax, ay, table, mode, eta, k, ftable, wi, pdf, weight)


# -- two lobes: Lambert plus a half-vector microfacet lobe (Cook-Torrance, Blinn) ----------------
@njit(inline="always", **_jit)
def _p_specular(oz, ks, d_mean, mode, eta, k, ftable, nc):
    """Probability of the specular lobe: s / (s + d), s = ks mean F(cos theta_o), d = mean diffuse."""
    s = 0.0
    fj = 0.0
    for j in range(nc):
        if not repeats_channel(mode, eta, k, j):
            fj = reflectance(oz, mode, eta, k, ftable, j)
        s += fj
    s *= ks / nc
    return specular_probability(d_mean, s, 1.0)


@njit(inline="always", **_jit)
def _mixture_D(kind, hx, hy, hz, alphas, weights, table):
    d = 0.0
    for j in range(alphas.shape[0]):
        d += weights[j] * D(kind, hx, hy, hz, alphas[j], alphas[j], table)
    return d


@njit(inline="always", **_jit)
def _lobes_at(ix, iy, iz, ox, oy, oz, kind, alphas, weights, table, ks, diffuse, p_spec,
              mode, eta, k, ftable, f, q, want_f, want_p):
    """f(wi, wo) into f[q] (with ``want_f``) and the mixture pdf (with ``want_p``; ``p_spec``
    the probability of the specular lobe at wo) of unit wi, wo above the horizon."""
    hx, hy, hz = half_vector(ix, iy, iz, ox, oy, oz)
    c = ox * hx + oy * hy + oz * hz
    d = _mixture_D(kind, hx, hy, hz, alphas, weights, table) if c > 0.0 else 0.0
    if want_f:
        s = 0.0
        if d > 0.0:
            # V-cavity G = min(1, 2 (n.h)(n.o) / (o.h), 2 (n.h)(n.i) / (o.h))
            g = min(1.0, 2.0 * hz * min(oz, iz) / c)
            s = _finite(ks * d * g / (4.0 * iz * oz))
        fj = 0.0
        for j in range(f.shape[1]):
            if s > 0.0 and not repeats_channel(mode, eta, k, j):
                fj = reflectance(c, mode, eta, k, ftable, j)
            f[q, j] = diffuse[j] / _PI + (s * fj if s > 0.0 else 0.0)
    p = 0.0
    if want_p:
        ps = _finite(d * hz / (4.0 * c)) if d > 0.0 else 0.0  # D(h) cos theta_h / (4 o.h)
        p = mixture_pdf(p_spec, cosine_hemisphere_pdf(iz), ps)
    return p


@njit(inline="always", **_jit)
def _lobes_row(wi, wo, si, so, q, kind, alphas, weights, table, ks, diffuse, d_mean, mode, eta, k, ftable,
               f, p, want_f, want_p):
    ok, ix, iy, iz, ox, oy, oz = unit_pair(wi, wo, si, so, q)
    if ok:
        w = _p_specular(oz, ks, d_mean, mode, eta, k, ftable, eta.shape[0]) if want_p else 0.0
        pv = _lobes_at(ix, iy, iz, ox, oy, oz, kind, alphas, weights, table, ks, diffuse, w,
                       mode, eta, k, ftable, f, q, want_f, want_p)
    else:
        pv = 0.0
        if want_f:
            for j in range(f.shape[1]):
                f[q, j] = 0.0
    if want_p:
        p[q] = pv


@njit(parallel=True, **_jit)
def lobes_rows(wi, wo, kind, alphas, weights, table, ks, diffuse, mode, eta, k, ftable,
               f, p, want_f, want_p, par):
    """f[q] and / or p[q] of a two-lobe model for every row q of the (broadcast) pairs."""
    n = f.shape[0] if want_f else p.shape[0]
    d_mean = np.mean(diffuse)
    si = 0 if wi.shape[0] == 1 else 1
    so = 0 if wo.shape[0] == 1 else 1
    if par:
        for q in prange(n):
            _lobes_row(wi, wo, si, so, q, kind, alphas, weights, table, ks, diffuse, d_mean, mode, eta, k,
                       ftable, f, p, want_f, want_p)
    else:
        for q in range(n):
            _lobes_row(wi, wo, si, so, q, kind, alphas, weights, table, ks, diffuse, d_mean, mode, eta, k,
                       ftable, f, p, want_f, want_p)


@njit(inline="always", **_jit)
def _lobes_sample_row(wo, u, so, su, q, kind, alphas, weights, cum, table, ks, diffuse, d_mean,
                      mode, eta, k, ftable, wi, pdf, weight):
    ok, ox, oy, oz, u0, u1, u2 = unit_sample_row(wo, u, so, su, q)
    wx = 0.0
    wy = 0.0
    wz = 1.0
    p = 0.0
    if ok:
        w = _p_specular(oz, ks, d_mean, mode, eta, k, ftable, eta.shape[0])
        if picks_specular(u0, w):  # the specular lobe: a component by u0 / w, then h ~ D cos theta_h
            ul = lobe_uniform(u0, w)
            j = 0
            while j < cum.shape[0] - 1 and cum[j] <= ul:
                j += 1
            hx, hy, hz = sample_normal(kind, u1, u2, alphas[j], table)
            wx, wy, wz = reflect(ox, oy, oz, hx, hy, hz)
        else:
            wx, wy, wz = sample_cosine_hemisphere(u1, u2)
        if wz > 0.0:
            p = _lobes_at(wx, wy, wz, ox, oy, oz, kind, alphas, weights, table, ks, diffuse, w,
                          mode, eta, k, ftable, weight, q, True, True)
        if p > 0.0 and math.isfinite(p):  # weight = f cos theta_i / pdf
            s = wz / p
            for j in range(weight.shape[1]):
                weight[q, j] = _finite(weight[q, j] * s)
        else:
            p = 0.0
    wi[q, 0] = wx
    wi[q, 1] = wy
    wi[q, 2] = wz
    pdf[q] = p
    if not p > 0.0:
        for j in range(weight.shape[1]):
            weight[q, j] = 0.0


@njit(parallel=True, **_jit)
def lobes_sample(wo, u, kind, alphas, weights, cum, table, ks, diffuse, mode, eta, k, ftable,
                 wi, pdf, weight, par):
    """Mixture sampling of a two-lobe model: u[:, 0] picks the lobe (and the component)."""
    d_mean = np.mean(diffuse)
    so = 0 if wo.shape[0] == 1 else 1
    su = 0 if u.shape[0] == 1 else 1
    if par:
        for q in prange(pdf.shape[0]):
            _lobes_sample_row(wo, u, so, su, q, kind, alphas, weights, cum, table, ks, diffuse, d_mean,
                              mode, eta, k, ftable, wi, pdf, weight)
    else:
        for q in range(pdf.shape[0]):
            _lobes_sample_row(wo, u, so, su, q, kind, alphas, weights, cum, table, ks, diffuse, d_mean,
                              mode, eta, k, ftable, wi, pdf, weight)
