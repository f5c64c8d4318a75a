"""Compiled kernels of the table sampler (numba, parallel over queries).

The math is stated in :mod:`brdf.tabulate.sampling.sampler`; this module holds its hot loops: the
vertex values of the build, and the fused ``sample`` (wo, u -> wi, pdf, weight) and
``pdf`` (wi, wo -> pdf) passes. The table itself is read through the lookup of
:mod:`brdf.tabulate.tables.lookup` (the same code as the table's ``eval``), so that a sample's
weight is exactly ``eval * cos / pdf``.

Array layout of a structure with S theta_o slices, a v grid of ``n_v`` cells and a phi
grid of ``n_phi`` cells (phi in [0, pi], mirrored):

* ``SN`` (S, 2): per slice cos theta_o and the inverse of the cosine's step to the next
  slice (0 for the last); the slices' theta_o increase from 0;
* ``SG`` (K,): index table of the slices over cos theta_o in [0, 1] (K equal bins);
* ``VN`` (n_v + 1, 2): per v node v = 1 - cos theta_h at theta_h = pi/2 (i / n_v)^2 and
  the inverse of the cell's width (0 after the last node);
* ``FC`` (S, n_v + 1, n_phi + 1, 2): per vertex the running integral C of its row of the
  normalised densities over phi, then the density F itself (side by side, so that the
  search over a row and the density it needs next share cache lines);
* ``T`` (S, n_v + 1): the rows' totals ``C[..., -1]``;
* ``M`` (S, n_v + 1): running integral of the rows' totals over v (``M[:, -1] = 1``);
* ``GV`` (S, n_v), ``GP`` (S, n_v + 1, n_phi): index tables of M and of the rows of C
  (the smallest unsigned type that holds a cell index).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..tables.lookup import BLOCK, _atan2_fast, _blend_block, _halfdiff, _index_coords, _interp, _unit, _unit_lane

HALF_PI = 0.5 * math.pi
INV_PI = 1.0 / math.pi


# -- the table lookup, with its support -----------------------------------------------------
@njit(cache=True, inline="always")
def _nearest_index(theta_h, theta_d, phi_d, nh, nd, npd, sqrt_map):
    """The bin of MERL's floor lookup (the indexing of :func:`brdf.tabulate.tables.lookup._nearest`)."""
    if sqrt_map:
        if theta_h <= 0.0:
            ih = 0
        else:
            ih = int(math.sqrt(theta_h / HALF_PI * nh * nh))
    else:
        ih = int(theta_h / HALF_PI * nh)
    ih = min(max(ih, 0), nh - 1)
    jd = min(max(int(theta_d / HALF_PI * nd), 0), nd - 1)
    if phi_d < 0.0:
        phi_d += math.pi
    kp = min(max(int(phi_d / math.pi * npd), 0), npd - 1)
    return ih, jd, kp


@njit(cache=True, inline="always")
def _lookup(ix, iy, iz, ox, oy, oz, values, packed, sqrt_map, nearest, out, row):
    """f(wi, wo) of the table into ``out[row]`` (0 where not measured); returns whether
    the lookup found a measured value in any channel (the sampler's support)."""
    theta_h, theta_d, phi_d = _halfdiff(ix, iy, iz, ox, oy, oz, nearest)
    nh, nd, npd, nc = values.shape
    found = False
    if nearest:
        ih, jd, kp = _nearest_index(theta_h, theta_d, phi_d, nh, nd, npd, sqrt_map)
        for c in range(nc):
            v = values[ih, jd, kp, c]
            if v >= 0.0:
                found = True
            out[row, c] = v if v > 0.0 else 0.0
    else:
        _interp(theta_h, theta_d, phi_d, packed, sqrt_map, out, row, -1.0)
        found = _measured(out, row)
    return found


@njit(cache=True, inline="always")
def _measured(out, row):
    """Whether the linear lookup's ``out[row]`` holds a measured value in any channel;
    a channel with none (below 0) becomes 0."""
    found = False
    for c in range(out.shape[1]):
        if out[row, c] < 0.0:
            out[row, c] = 0.0
        else:
            found = True
    return found


# -- the build ------------------------------------------------------------------------------
@njit(parallel=True, cache=True, nogil=True)
def vertex_values(nodes, n_v, n_phi, values, packed, sqrt_map, nearest, lum):
    """Target densities g(h) at every vertex of every slice, and Lambert's, (S, n_v+1, n_phi+1).

    g(h) = Y(f(wi, wo)) cos theta_i 4 (wo.h), wi = 2 (wo.h) h - wo, wo = (sin theta_o, 0,
    cos theta_o): the density over half vectors of Y(f) cos theta_i dwi; 0 where wi is
    below the horizon. The second array is the same with Y(f) = 1/pi (cosine sampling).
    """
    ns = nodes.shape[0]
    nc = values.shape[3]
    g = np.zeros((ns, n_v + 1, n_phi + 1))
    lam = np.zeros((ns, n_v + 1, n_phi + 1))
    for q in prange(ns * (n_v + 1)):
        s = q // (n_v + 1)
        i = q % (n_v + 1)
        ox = math.sin(nodes[s])
        oz = math.cos(nodes[s])
        a = i / n_v
        th = HALF_PI * a * a
        st = math.sin(th)
        ct = math.cos(th)
        f = np.zeros((1, nc))
        for j in range(n_phi + 1):
            phi = math.pi * j / n_phi
            hx = st * math.cos(phi)
            hy = st * math.sin(phi)
            hz = ct
            d = ox * hx + oz * hz
            ix = 2.0 * d * hx - ox
            iy = 2.0 * d * hy
            iz = 2.0 * d * hz - oz
            if not (iz > 0.0 and d > 0.0 and oz > 0.0):
                continue
            n = math.sqrt(ix * ix + iy * iy + iz * iz)
            ix /= n
            iy /= n
            iz /= n
            jac = iz * 4.0 * d
            lam[s, i, j] = jac * INV_PI
            _lookup(ix, iy, iz, ox, 0.0, oz, values, packed, sqrt_map, nearest, f, 0)
            y = 0.0
            for c in range(nc):
                y += lum[c] * f[0, c]
            g[s, i, j] = max(y, 0.0) * jac
    return g, lam


@njit(parallel=True, cache=True, nogil=True)
def guide_tables(cdf, n_guide, out):
    """Index tables of the running integrals ``cdf`` (A, B, n + 1) into ``out`` (A, B,
    n_guide): entry g of row (a, b) is the cell holding g / n_guide of the row's total
    (taken a hair lower, so that rounding never puts the entry past the cell a uniform in
    [g, g + 1) / n_guide falls in)."""
    na, nb, n1 = cdf.shape
    n = n1 - 1
    for q in prange(na * nb):
        a = q // nb
        b = q % nb
        total = cdf[a, b, n]
        k = 0
        for g in range(n_guide):
            r = (g / n_guide) * total * (1.0 - 1e-12)
            while k < n - 1 and cdf[a, b, k + 1] <= r:
                k += 1
            out[a, b, g] = k
    return out


# -- shared pieces of sample and pdf --------------------------------------------------------
@njit(cache=True, inline="always")
def _slice(oz, SN, SG):
    """Neighbouring slices (s0, s1) and the weight t of s1 for a view of cos theta_o = oz.

    The cell comes from the index table ``SG`` over oz and a short forward walk; t is
    linear in cos theta_o within the cell (0 at theta_o = 0, the first slice)."""
    ns = SN.shape[0]
    if not oz > SN[ns - 1, 0]:  # (NaN included: no index is ever made from it)
        return ns - 1, ns - 1, 0.0
    k = SG.shape[0]
    lo = np.int64(SG[min(int(oz * k), k - 1)])
    while lo < ns - 2 and SN[lo + 1, 0] >= oz:
        lo += 1
    t = (SN[lo, 0] - oz) * SN[lo, 1]
    return lo, lo + 1, min(max(t, 0.0), 1.0)


@njit(cache=True, inline="always")
def _azimuth(ox, oy):
    """cos, sin of phi_o (phi_o = 0 at normal view, where it is undefined)."""
    r = math.sqrt(ox * ox + oy * oy)
    if r > 0.0:
        inv = 1.0 / r
        return ox * inv, oy * inv
    return 1.0, 0.0


@njit(cache=True, inline="always")
def _bilinear(FC, s, i, j, tv, tp):
    return ((1.0 - tv) * ((1.0 - tp) * FC[s, i, j, 1] + tp * FC[s, i, j + 1, 1])
            + tv * ((1.0 - tp) * FC[s, i + 1, j, 1] + tp * FC[s, i + 1, j + 1, 1]))


@njit(cache=True, inline="always")
def _mixture_pdf(ix, iy, iz, ox, oy, oz, SN, SG, VN, FC, eps):
    """Solid-angle density of wi (unit, above the horizon) for unit wo, before the
    support test: (1 - eps) p_grid + eps cos(theta_i) / pi."""
    n_v = FC.shape[1] - 1
    n_phi = FC.shape[2] - 1
    cp, sp = _azimuth(ox, oy)
    s0, s1, t = _slice(oz, SN, SG)
    hx = ix + ox
    hy = iy + oy
    hz = iz + oz
    lx = cp * hx + sp * hy
    ly = -sp * hx + cp * hy
    rho = math.sqrt(lx * lx + ly * ly)
    length = math.sqrt(rho * rho + hz * hz)
    theta_h = _atan2_fast(rho, hz)
    v = rho * rho / (length * (length + hz))  # 1 - cos theta_h without cancellation
    phi = abs(_atan2_fast(ly, lx))
    a = math.sqrt(theta_h / HALF_PI) * n_v
    i = min(int(a), n_v - 1)
    tv = min(max((v - VN[i, 0]) * VN[i, 1], 0.0), 1.0)
    b = phi * INV_PI * n_phi
    j = min(int(b), n_phi - 1)
    tp = min(max(b - j, 0.0), 1.0)
    g = _bilinear(FC, s0, i, j, tv, tp)
    if t > 0.0:
        g = (1.0 - t) * g + t * _bilinear(FC, s1, i, j, tv, tp)
    # F is a density over (v, phi in [0, pi]): over the half vector it is F / 2, and
    # dwi = 4 (wo.h) dwh with wo.h = |wi + wo| / 2
    p_grid = 0.25 * g / length
    return (1.0 - eps) * p_grid + eps * iz * INV_PI


@njit(cache=True, inline="always")
def _guided_m(M, s, guide, n, r, g):
    """Cell k of the running integral M[s, :n+1] with M[k] <= r < M[k+1], from the guide
    entry g (Chen & Asau's index table: the forward walk is one step on average)."""
    k = np.int64(guide[s, g])
    while k < n - 1 and M[s, k + 1] <= r:
        k += 1
    return k


@njit(cache=True, inline="always")
def _guided_row(FC, s, i, guide, n, r, g):
    """The same over the running integral of row (s, i), ``FC[s, i, :, 0]``."""
    k = np.int64(guide[s, i, g])
    while k < n - 1 and FC[s, i, k + 1, 0] <= r:
        k += 1
    return k


@njit(cache=True, inline="always")
def _linear_inverse(a, b, inv_w, r):
    """Fraction x in [0, 1] of a cell of width w = 1 / inv_w whose density is linear from
    a to b, at which the integral from the cell's start reaches r: w (a x + (b - a) x^2 / 2) = r."""
    q = r * inv_w
    disc = a * a + 2.0 * (b - a) * q
    den = a + math.sqrt(max(disc, 0.0))
    if den <= 0.0:
        return 0.0
    return min(max(2.0 * q / den, 0.0), 1.0)


@njit(cache=True, inline="always")
def _sample_half(s, u1, u2, VN, FC, T, M, GV, GP, inv_dphi):
    """(v, phi) of the half vector from slice s, phi in [0, pi], by the bilinear sampler,
    with the cell (i, j) it lies in and its fractions (tv, tp) there.

    Within cell i of the v grid the density is (1 - tv) F_i(phi) + tv F_{i+1}(phi): a
    mixture of two parts of masses proportional to the rows' integrals m_i and m_{i+1}.
    u1 chooses the cell by inversion of the piecewise-linear marginal (cell mass
    dv (m_i + m_{i+1}) / 2), and what is left of it chooses the part and tv in it
    (density 2 (1 - tv) or 2 tv: tv = 1 - sqrt(1 - xi) or sqrt(xi)); u2 then gives phi by
    inversion of that part's row, piecewise linear. tv and phi do not depend on each
    other, so the two square roots are computed side by side."""
    n_v = FC.shape[1] - 1
    n_phi = FC.shape[2] - 1
    r = u1 * M[s, n_v]
    i = _guided_m(M, s, GV, n_v, r, min(int(u1 * GV.shape[1]), GV.shape[1] - 1))
    ma = T[s, i]
    mb = T[s, i + 1]
    y = 2.0 * (r - M[s, i]) * VN[i, 1]  # in [0, ma + mb): part i below ma, part i + 1 above
    if not ma + mb > 0.0:  # a cell of zero density (probability 0): any point will do
        b = u2 * n_phi
        j = min(int(b), n_phi - 1)
        return VN[i, 0], i, 0.0, j, min(max(b - j, 0.0), 1.0)
    if y < ma:
        row = i
        tv = 1.0 - math.sqrt(max(1.0 - y / ma, 0.0))
    else:
        row = i + 1
        tv = math.sqrt(min(max((y - ma) / mb, 0.0), 1.0))
    v = VN[i, 0] + tv * (VN[i + 1, 0] - VN[i, 0])
    r2 = u2 * T[s, row]
    j = _guided_row(FC, s, row, GP, n_phi, r2, min(int(u2 * GP.shape[2]), GP.shape[2] - 1))
    tp = _linear_inverse(FC[s, row, j, 1], FC[s, row, j + 1, 1], inv_dphi, r2 - FC[s, row, j, 0])
    return v, i, tv, j, tp


@njit(cache=True, inline="always")
def _sincos_small(b):
    """sin b, cos b for |b| <= 0.1 by their Taylor series (truncation below 1e-17)."""
    z = b * b
    c = 1.0 - z * (0.5 - z * (1.0 / 24.0 - z * (1.0 / 720.0 - z * (1.0 / 40320.0 - z * (1.0 / 3628800.0)))))
    s = b * (1.0 - z * (1.0 / 6.0 - z * (1.0 / 120.0 - z * (1.0 / 5040.0 - z * (1.0 / 362880.0 - z * (1.0 / 39916800.0))))))
    return s, c


@njit(cache=True, inline="always")
def _sincos_cell(j, tp, dphi, CS):
    """sin, cos of phi = (j + tp) dphi: the node's from ``CS`` (n_phi + 1, 2), turned by
    the small angle tp dphi (libm where the cells are wider than 0.1 rad)."""
    b = tp * dphi
    if dphi > 0.1:
        phi = j * dphi + b
        return math.sin(phi), math.cos(phi)
    sb, cb = _sincos_small(b)
    return CS[j, 1] * cb + CS[j, 0] * sb, CS[j, 0] * cb - CS[j, 1] * sb


@njit(cache=True, inline="always")
def _cosine_direction(u1, u2):
    """Malley's method on the concentric disk (Shirley & Chiu 1997): pdf cos(theta) / pi."""
    a = 2.0 * u1 - 1.0
    b = 2.0 * u2 - 1.0
    if a == 0.0 and b == 0.0:
        return 0.0, 0.0, 1.0
    if abs(a) > abs(b):
        r = a
        phi = 0.25 * math.pi * (b / a)
    else:
        r = b
        phi = 0.5 * math.pi - 0.25 * math.pi * (a / b)
    x = r * math.cos(phi)
    y = r * math.sin(phi)
    return x, y, math.sqrt(max(0.0, 1.0 - x * x - y * y))


# -- the passes ---------------------------------------------------------------------------
@njit(parallel=True, cache=True, nogil=True)
def sample_directions(wo, u, SN, SG, VN, FC, T, M, GV, GP, CS, eps, values, packed, sqrt_map, nearest):
    """wi, pdf, weight for (raw) ``wo`` (No, 3) and ``u`` (Nu, 3); No = Nu or one is 1.

    Two loops: the first samples wi and its pdf, the second looks up the table for the
    weights. Kept apart, each iteration of the lookup is short, so the processor overlaps
    the table reads of consecutive queries (fused, a sample took about 15 % longer); the
    linear lookup runs as in the table's eval (:func:`brdf.tabulate.tables.lookup._eval_linear`),
    over blocks of coordinates computed first, then blends with the rows prefetched.
    Invalid ``wo`` (not finite, zero, at or below the horizon) or ``u`` (not finite) and
    failed samples give wi = +z, pdf 0, weight 0.
    """
    n = u.shape[0] if wo.shape[0] == 1 else wo.shape[0]  # a one-row side broadcasts
    nc = values.shape[3]
    n_phi = FC.shape[2] - 1
    dphi = math.pi / n_phi
    inv_dphi = n_phi / math.pi
    inv_grid = 1.0 / (1.0 - eps)
    wi = np.zeros((n, 3))
    pdf = np.zeros(n)
    weight = np.zeros((n, nc))
    so = 0 if wo.shape[0] == 1 else 1
    su = 0 if u.shape[0] == 1 else 1
    top = 1.0 - 2.0 ** -53
    for q in prange(n):
        wi[q, 2] = 1.0
        b = q * so
        ox, oy, oz, ok = _unit(wo[b, 0], wo[b, 1], wo[b, 2])
        a = q * su
        u0 = u[a, 0]
        u1 = u[a, 1]
        u2 = u[a, 2]
        if not (ok and math.isfinite(u0) and math.isfinite(u1) and math.isfinite(u2)):
            continue
        u0 = min(max(u0, 0.0), top)
        u1 = min(max(u1, 0.0), top)
        u2 = min(max(u2, 0.0), top)
        grid = u0 >= eps
        if not grid:
            ix, iy, iz = _cosine_direction(u1, u2)
            s0 = s1 = i = j = 0
            t = tv = tp = 0.0
        else:
            # u0 beyond eps chooses the slice (s1 with probability t), then the half of
            # the mirrored phi range [-pi, pi] (the upper half of what is left)
            x = (u0 - eps) * inv_grid
            cp, sp = _azimuth(ox, oy)
            s0, s1, t = _slice(oz, SN, SG)
            if x < t:
                s = s1
                mirror = x >= 0.5 * t
            else:
                s = s0
                mirror = x - t >= 0.5 * (1.0 - t)
            v, i, tv, j, tp = _sample_half(s, u1, u2, VN, FC, T, M, GV, GP, inv_dphi)
            sphi, cphi = _sincos_cell(j, tp, dphi, CS)
            if mirror:
                sphi = -sphi
            ct = 1.0 - v
            st = math.sqrt(max(v * (2.0 - v), 0.0))
            lx = st * cphi
            ly = st * sphi
            hx = cp * lx - sp * ly
            hy = sp * lx + cp * ly
            hz = ct
            d = ox * hx + oy * hy + oz * hz
            ix = 2.0 * d * hx - ox
            iy = 2.0 * d * hy - oy
            iz = 2.0 * d * hz - oz
        ix, iy, iz, up = _unit(ix, iy, iz)
        if not up:
            continue
        if grid:
            # the density at the sampled point of the grid, as _mixture_pdf computes it
            # from wi (equal to rounding: the bilinear density is continuous)
            g = _bilinear(FC, s0, i, j, tv, tp)
            if t > 0.0:
                g = (1.0 - t) * g + t * _bilinear(FC, s1, i, j, tv, tp)
            hx = ix + ox
            hy = iy + oy
            hz = iz + oz
            p = (1.0 - eps) * 0.25 * g / math.sqrt(hx * hx + hy * hy + hz * hz) + eps * iz * INV_PI
        else:
            p = _mixture_pdf(ix, iy, iz, ox, oy, oz, SN, SG, VN, FC, eps)
        if not (p > 0.0 and math.isfinite(p)):
            continue
        wi[q, 0] = ix
        wi[q, 1] = iy
        wi[q, 2] = iz
        pdf[q] = p
    if nearest:
        for q in prange(n):
            if pdf[q] > 0.0:
                b = q * so
                ox, oy, oz, ok = _unit(wo[b, 0], wo[b, 1], wo[b, 2])
                found = _lookup(wi[q, 0], wi[q, 1], wi[q, 2], ox, oy, oz, values, packed, sqrt_map, True, weight, q)
                _weigh(found, wi, pdf, weight, q)
        return wi, pdf, weight
    # the linear lookup as the table's eval runs it: blocks of coordinates, then prefetched blends
    nh, nd, npd, _ = packed.shape
    for blk in prange((n + BLOCK - 1) // BLOCK):
        start = blk * BLOCK
        m = min(n, start + BLOCK) - start
        c = np.empty((4, BLOCK))
        _weight_coords(wi, wo, so, pdf, start, m, c, nh, nd, npd, sqrt_map)
        _blend_block(c, m, start, packed, weight, -1.0)
        for j in range(m):
            if c[3, j] != 0.0:
                q = start + j
                _weigh(_measured(weight, q), wi, pdf, weight, q)
    return wi, pdf, weight


@njit(cache=True, nogil=True, error_model="numpy")
def _weight_coords(wi, wo, so, pdf, start, m, c, nh, nd, npd, sqrt_map):
    """Index coordinates of the sampled pairs ``start .. start + m`` into c[0:3], and 1 in
    c[3] for those with pdf > 0 (zeros otherwise); the sampled ``wi`` is unit already, the
    raw ``wo`` is normalised as the first loop did (``_unit_lane``: ``_unit``'s results)."""
    for j in range(m):
        q = start + j
        b = q * so
        ox, oy, oz, oko = _unit_lane(wo[b, 0], wo[b, 1], wo[b, 2])
        theta_h, theta_d, phi_d = _halfdiff(wi[q, 0], wi[q, 1], wi[q, 2], ox, oy, oz, False)
        uh, ud, up = _index_coords(theta_h, theta_d, phi_d, nh, nd, npd, sqrt_map)
        ok = pdf[q] > 0.0
        c[0, j] = uh if ok else 0.0
        c[1, j] = ud if ok else 0.0
        c[2, j] = up if ok else 0.0
        c[3, j] = 1.0 if ok else 0.0


@njit(cache=True, inline="always")
def _weigh(found, wi, pdf, weight, q):
    """weight = f cos(theta_i) / pdf of sample q whose f the lookup wrote into weight[q];
    a sample where nothing is measured fails (wi = +z, pdf 0, weight 0)."""
    if found:
        k = wi[q, 2] / pdf[q]
        for c in range(weight.shape[1]):
            weight[q, c] *= k
    else:
        for c in range(weight.shape[1]):
            weight[q, c] = 0.0
        wi[q, 0] = 0.0
        wi[q, 1] = 0.0
        wi[q, 2] = 1.0
        pdf[q] = 0.0


@njit(parallel=True, cache=True, nogil=True)
def pdf_directions(wi, wo, SN, SG, VN, FC, eps, values, packed, sqrt_map, nearest):
    """The density of :func:`sample_directions` at each (raw) pair; (N,), 0 where invalid,
    below the horizon, or where the table has no measured value."""
    n = wo.shape[0] if wi.shape[0] == 1 else wi.shape[0]  # a one-row side broadcasts
    out = np.zeros(n)
    si = 0 if wi.shape[0] == 1 else 1
    so = 0 if wo.shape[0] == 1 else 1
    scratch = np.zeros((n, values.shape[3]))
    for q in prange(n):
        a = q * si
        b = q * so
        ix, iy, iz, oki = _unit(wi[a, 0], wi[a, 1], wi[a, 2])
        ox, oy, oz, oko = _unit(wo[b, 0], wo[b, 1], wo[b, 2])
        if not (oki and oko):
            continue
        p = _mixture_pdf(ix, iy, iz, ox, oy, oz, SN, SG, VN, FC, eps)
        if not (p > 0.0 and math.isfinite(p)):
            continue
        if _lookup(ix, iy, iz, ox, oy, oz, values, packed, sqrt_map, nearest, scratch, q):
            out[q] = p
    return out
