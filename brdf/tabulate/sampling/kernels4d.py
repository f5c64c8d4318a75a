"""Compiled kernels of the anisotropic sampler (numba, parallel over queries).

The math is stated in :mod:`brdf.tabulate.sampling.anisotropic`; this module holds the
``sample`` (wo, u -> wi, pdf) and ``pdf`` (wi, wo -> pdf) passes. The per-node sampling of
the half vector, the cell arithmetic and the guide tables are the 3D sampler's
(:mod:`brdf.tabulate.sampling.kernels`), applied to a node index instead of a slice index.

Array layout of a structure with S theta_o rows, P phi_o columns (node n = s P + k), a v
grid of ``n_v`` cells and a phi_h grid of ``n_phi`` cells over [0, 2 pi]:

* ``SN`` (S, 2), ``SG`` (K,): the theta_o rows as the 3D sampler's slices
  (:func:`brdf.tabulate.sampling.sampler.slice_table`);
* ``VN`` (n_v + 1, 2): v nodes and inverse cell widths, as in the 3D sampler;
* ``FC`` (S P, n_v + 1, n_phi + 1, 2), ``T``, ``M`` (S P, n_v + 1), ``GV`` (S P, n_v),
  ``GP`` (S P, n_v + 1, n_phi): per node the running integrals and densities of the
  normalised bilinear density over (v, phi_h), its rows' totals, the running integral over
  v and the index tables, in the 3D sampler's layout;
* ``CS`` (n_phi + 1, 2): cos, sin of the phi_h nodes.

``ortho`` selects the orthotropic fold: wo is mirrored into the quadrant phi_o in
[0, pi/2] (x -> |x|, y -> |y|), whose P columns are the nodes phi_o = pi/2 k / (P - 1);
otherwise the P columns are phi_o = 2 pi k / P, periodic.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..tables.lookup import _atan2_fast, _unit
from .kernels import (HALF_PI, INV_PI, _bilinear, _cosine_direction, _sample_half, _sincos_cell,
                      _slice)

TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always")
def _column(ox, oy, n_po, ortho):
    """Neighbouring phi_o columns (k0, k1) and the weight of k1 for the (folded) view."""
    phi = _atan2_fast(oy, ox)
    if ortho:
        b = phi / HALF_PI * (n_po - 1)
        k0 = min(max(int(b), 0), n_po - 2)
        return k0, k0 + 1, min(max(b - k0, 0.0), 1.0)
    if phi < 0.0:
        phi += TWO_PI
    b = phi / TWO_PI * n_po
    k0 = min(max(int(b), 0), n_po - 1)
    return k0, (k0 + 1) % n_po, min(max(b - k0, 0.0), 1.0)


@njit(cache=True, inline="always")
def _fold(x, y, ortho):
    """Signs (sx, sy) of the orthotropic mirror taking (x, y) into the first quadrant
    (1, 1 without the fold); the mirror is its own inverse."""
    if not ortho:
        return 1.0, 1.0
    return (-1.0 if x < 0.0 else 1.0), (-1.0 if y < 0.0 else 1.0)


@njit(cache=True, inline="always")
def _node_density(FC, s0, s1, t, k0, k1, tq, n_po, i, j, tv, tp):
    """The view's blend of the four nodes' bilinear densities at cell (i, j), (tv, tp)."""
    a = s0 * n_po
    g = (1.0 - tq) * _bilinear(FC, a + k0, i, j, tv, tp)
    if tq > 0.0:
        g += tq * _bilinear(FC, a + k1, i, j, tv, tp)
    if t > 0.0:
        b = s1 * n_po
        g1 = (1.0 - tq) * _bilinear(FC, b + k0, i, j, tv, tp)
        if tq > 0.0:
            g1 += tq * _bilinear(FC, b + k1, i, j, tv, tp)
        g = (1.0 - t) * g + t * g1
    return g


@njit(cache=True, inline="always")
def _mixture_pdf(ix, iy, iz, ox, oy, oz, s0, s1, t, k0, k1, tq, n_po, VN, FC, eps):
    """Solid-angle density of unit wi above the horizon for unit wo (both folded):
    (1 - eps) F(v, phi_h) / (2 |wi + wo|) + eps cos theta_i / pi, F the view's blend."""
    n_v = FC.shape[1] - 1
    n_phi = FC.shape[2] - 1
    hx = ix + ox
    hy = iy + oy
    hz = iz + oz
    rho = math.sqrt(hx * hx + hy * hy)
    length = math.sqrt(rho * rho + hz * hz)
    theta_h = _atan2_fast(rho, hz)
    v = rho * rho / (length * (length + hz))  # 1 - cos theta_h without cancellation
    phi = _atan2_fast(hy, hx)
    if phi < 0.0:
        phi += TWO_PI
    a = math.sqrt(theta_h / HALF_PI) * n_v
    i = min(int(a), n_v - 1)
    tv = min(max((v - VN[i, 0]) * VN[i, 1], 0.0), 1.0)
    b = phi / TWO_PI * n_phi
    j = min(int(b), n_phi - 1)
    tp = min(max(b - j, 0.0), 1.0)
    g = _node_density(FC, s0, s1, t, k0, k1, tq, n_po, i, j, tv, tp)
    # F is a density over (v, phi_h) = over h; dwi = 4 (wo.h) dwh, wo.h = |wi + wo| / 2
    return (1.0 - eps) * 0.5 * g / length + eps * iz * INV_PI


@njit(cache=True, inline="always")
def _mirror(ox, oy, oz, v, sphi, cphi):
    """wi = 2 (wo.h) h - wo for the half vector at v = 1 - cos theta_h and phi_h (its sin, cos)."""
    r = math.sqrt(max(v * (2.0 - v), 0.0))  # sin theta_h
    hx = r * cphi
    hy = r * sphi
    hz = 1.0 - v
    two_d = 2.0 * (ox * hx + oy * hy + oz * hz)
    return two_d * hx - ox, two_d * hy - oy, two_d * hz - oz


@njit(cache=True, inline="always")
def _query(wo, u, b, a):
    """Unit wo of row b, the uniforms of row a clamped into [0, 1), and whether both are
    valid (wo finite, non-zero and above the horizon; u finite)."""
    ox, oy, oz, ok = _unit(wo[b, 0], wo[b, 1], wo[b, 2])
    top = 1.0 - 2.0 ** -53
    u0 = u[a, 0]
    u1 = u[a, 1]
    u2 = u[a, 2]
    ok = ok and math.isfinite(u0) and math.isfinite(u1) and math.isfinite(u2)
    return (ox, oy, oz, min(max(u0, 0.0), top), min(max(u1, 0.0), top), min(max(u2, 0.0), top), ok)


@njit(parallel=True, cache=True, nogil=True)
def sample_directions(wo, u, SN, SG, VN, FC, T, M, GV, GP, CS, n_po, ortho, eps):
    """wi, pdf for (raw) ``wo`` (No, 3) and ``u`` (Nu, 3); No = Nu or one of them is 1.

    u[:, 0] below eps takes the cosine lobe; above it, rescaled, it chooses the theta_o
    row (s1 with probability t), then the phi_o column (k1 with probability tq). The pdf
    is the mixture's at the sampled point of the grid (what :func:`pdf_directions` gives at
    the returned direction, to rounding), or from the direction for a cosine sample.
    Invalid ``wo`` (not finite, zero, at or below the horizon) or ``u`` (not finite) and
    failed samples (wi at or below the horizon) give wi = +z, pdf 0.
    """
    n = u.shape[0] if wo.shape[0] == 1 else wo.shape[0]
    n_phi = FC.shape[2] - 1
    dphi = TWO_PI / n_phi
    inv_dphi = n_phi / TWO_PI
    inv_grid = 1.0 / (1.0 - eps)
    wi = np.zeros((n, 3))
    pdf = np.zeros(n)
    so = 0 if wo.shape[0] == 1 else 1
    su = 0 if u.shape[0] == 1 else 1
    for q in prange(n):
        wi[q, 2] = 1.0
        ox, oy, oz, u0, u1, u2, ok = _query(wo, u, q * so, q * su)
        if not ok:
            continue
        sx, sy = _fold(ox, oy, ortho)
        ox *= sx
        oy *= sy
        s0, s1, t = _slice(oz, SN, SG)
        k0, k1, tq = _column(ox, oy, n_po, ortho)
        grid = u0 >= eps
        if not grid:
            ix, iy, iz = _cosine_direction(u1, u2)
            i = j = 0
            tv = tp = 0.0
        else:
            x = (u0 - eps) * inv_grid
            if x < t:
                s = s1
                x = x / t
            else:
                s = s0
                x = (x - t) / (1.0 - t)
            node = s * n_po + (k1 if x < tq else k0)
            v, i, tv, j, tp = _sample_half(node, u1, u2, VN, FC, T, M, GV, GP, inv_dphi)
            sphi, cphi = _sincos_cell(j, tp, dphi, CS)
            ix, iy, iz = _mirror(ox, oy, oz, v, sphi, cphi)
        ix, iy, iz, up = _unit(ix, iy, iz)
        if not up:
            continue
        if grid:
            # the density at the sampled point of the grid, as _mixture_pdf computes it
            # from wi (equal to rounding: the bilinear density is continuous)
            g = _node_density(FC, s0, s1, t, k0, k1, tq, n_po, i, j, tv, tp)
            hx = ix + ox
            hy = iy + oy
            hz = iz + oz
            p = (1.0 - eps) * 0.5 * g / math.sqrt(hx * hx + hy * hy + hz * hz) + eps * iz * INV_PI
        else:
            p = _mixture_pdf(ix, iy, iz, ox, oy, oz, s0, s1, t, k0, k1, tq, n_po, VN, FC, eps)
        if not (p > 0.0 and math.isfinite(p)):
            continue
        wi[q, 0] = ix * sx
        wi[q, 1] = iy * sy
        wi[q, 2] = iz
        pdf[q] = p
    return wi, pdf


@njit(parallel=True, cache=True, nogil=True)
def pdf_directions(wi, wo, SN, SG, VN, FC, n_po, ortho, eps):
    """The density of :func:`sample_directions` at each (raw) pair; (N,), 0 where either
    direction is invalid or at or below the horizon."""
    n = wo.shape[0] if wi.shape[0] == 1 else wi.shape[0]
    out = np.zeros(n)
    step_i = 0 if wi.shape[0] == 1 else 1  # a one-row side broadcasts
    step_o = 0 if wo.shape[0] == 1 else 1
    for q in prange(n):
        ix, iy, iz, ok_i = _unit(wi[q * step_i, 0], wi[q * step_i, 1], wi[q * step_i, 2])
        ox, oy, oz, ok_o = _unit(wo[q * step_o, 0], wo[q * step_o, 1], wo[q * step_o, 2])
        if not (ok_i and ok_o):
            continue
        sx, sy = _fold(ox, oy, ortho)
        s0, s1, t = _slice(oz, SN, SG)
        k0, k1, tq = _column(ox * sx, oy * sy, n_po, ortho)
        p = _mixture_pdf(ix * sx, iy * sy, iz, ox * sx, oy * sy, oz, s0, s1, t, k0, k1, tq, n_po,
                         VN, FC, eps)
        if p > 0.0 and math.isfinite(p):
            out[q] = p
    return out
