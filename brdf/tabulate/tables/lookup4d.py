"""Compiled lookup kernels of the anisotropic (4D) half-angle table (numba, parallel over
queries).

One kernel per hot path: :class:`brdf.tabulate.tables.table4d.AnisotropicTable`'s ``eval``
(both interpolations) runs here for the service, the benchmark, the tests and the command
line alike. Conventions (bin centres, folds, weights) are those documented in
:mod:`brdf.tabulate.tables.table4d`; the scalar helpers are shared with the isotropic
table (:mod:`brdf.tabulate.tables.lookup`: ``_unit``, ``_clamped``, ``_index_coords``) and
the angles come from :func:`brdf.models.kernels.halfdiff.to_halfdiff` (the one source of
phi_h).

The packed array of the linear lookup is float32 (nh, nph, nd, np, C + 1) or (..., 2C):
c f per channel, then the bin weight c, exactly as the isotropic table's
(:meth:`brdf.tabulate.tables.table.HalfAngleTable.interpolation_values`), so that
f = sum w c f / sum w c over the 16 neighbours with multilinear weights w. The linear
lookup runs in blocks of queries, as the isotropic table's: first the folded coordinates of
a block, then the blends, with the 8 table rows of a query a few further on prefetched
(:mod:`brdf.tabulate.tables.prefetch`) so that cache misses overlap.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from brdf.models.kernels.halfdiff import to_halfdiff

from .lookup import HALF_PI, _clamped, _index_coords, _unit
from .prefetch import prefetch

TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always")
def fold(phi_h, phi_d, orthotropic):
    """(phi_h, phi_d) of unfolded angles in (-pi, pi] folded into the table's domain.

    phi_h into [0, 2 pi); for an orthotropic table, by the rotation by pi about z
    (phi_h -> phi_h - pi, both mirrors together) and the mirror in x
    ((phi_h, phi_d) -> (pi - phi_h, -phi_d)), into [0, pi/2]. Then phi_d by reciprocity
    (phi_d -> phi_d + pi) into [0, pi)."""
    if phi_h < 0.0:
        phi_h += TWO_PI
    if phi_h >= TWO_PI:
        phi_h -= TWO_PI
    if orthotropic:
        if phi_h >= math.pi:
            phi_h -= math.pi
        if phi_h > HALF_PI:
            phi_h = math.pi - phi_h
            phi_d = -phi_d
    if phi_d < 0.0:
        phi_d += math.pi
    if phi_d >= math.pi:
        phi_d -= math.pi
    return phi_h, phi_d


@njit(cache=True, inline="always")
def _periodic(u, n):
    """Lower and upper bin of periodic index coordinate ``u`` (period ``n``) and the fraction."""
    kf = math.floor(u)
    t = u - kf
    k0 = int(kf) % n
    k1 = k0 + 1
    if k1 >= n:
        k1 -= n
    return k0, k1, t


@njit(cache=True, inline="always")
def _phi_h_pair(uph, nph, orthotropic):
    """The two phi_h bins around index coordinate ``uph``, the fraction, and for each
    whether it is reached across a mirror edge of the orthotropic domain (phi_h = 0: the
    mirror in y; phi_h = pi/2: the mirror in x), where the bin holds f at phi_d -> -phi_d."""
    if not orthotropic:
        k0, k1, t = _periodic(uph, nph)
        return k0, k1, t, False, False
    kf = math.floor(uph)
    t = uph - kf
    k0 = int(kf)  # in [-1, nph - 1] for phi_h in [0, pi/2]
    k1 = k0 + 1
    m0 = k0 < 0
    m1 = k1 >= nph
    if m0:
        k0 = 0
    if m1:
        k1 = nph - 1
    return k0, k1, t, m0, m1


@njit(cache=True, inline="always")
def _blend4(uh, uph, ud, up, packed, orthotropic, out, row, missing):
    """Weighted multilinear value at index coordinates (uh, uph, ud, up) into ``out[row]``
    over the 16 neighbours; clamped in theta_h and theta_d, periodic in phi_d, in phi_h
    periodic (general) or mirrored at the edges (orthotropic: the neighbour across an edge
    is the edge bin read at the mirrored phi_d, index coordinate np - 1 - up). A channel
    with no weighted valid neighbour gets ``missing``."""
    nh, nph, nd, npd, n2 = packed.shape
    nc = out.shape[1]
    h0, h1, th = _clamped(uh, nh)
    d0, d1, td = _clamped(ud, nd)
    g0, g1, tg, m0, m1 = _phi_h_pair(uph, nph, orthotropic)
    p0, p1, tp = _periodic(up, npd)
    q0, q1, tq = _periodic(npd - 1.0 - up, npd)
    if n2 != 2 * nc:  # one weight for all channels
        _accumulate(h0, h1, th, d0, d1, td, g0, g1, tg, m0, m1, p0, p1, tp, q0, q1, tq,
                    packed, out, row, 0, nc, nc, missing)
    else:  # a weight per channel (measured in different bins)
        for c in range(nc):
            _accumulate(h0, h1, th, d0, d1, td, g0, g1, tg, m0, m1, p0, p1, tp, q0, q1, tq,
                        packed, out, row, c, 1, nc + c, missing)


@njit(cache=True, inline="always")
def _accumulate(h0, h1, th, d0, d1, td, g0, g1, tg, m0, m1, p0, p1, tp, q0, q1, tq,
                packed, out, row, c0, nch, wcol, missing):
    """sum w c f / sum w c over the 16 neighbours for channels c0 .. c0 + nch - 1 of
    ``out[row]``, the bin weight c read from column ``wcol`` of ``packed``."""
    # channels and weight sum in local accumulators (RGB unrolled: the common layout)
    a0 = a1 = a2 = wsum = 0.0
    rgb = nch == 3
    if not rgb:
        for c in range(c0, c0 + nch):
            out[row, c] = 0.0
    for a in range(2):
        ih = h1 if a else h0
        wa = th if a else 1.0 - th
        for b in range(2):
            ig = g1 if b else g0
            mir = m1 if b else m0  # across a mirror edge: read at the mirrored phi_d
            k0 = q0 if mir else p0
            k1 = q1 if mir else p1
            t = tq if mir else tp
            wab = wa * (tg if b else 1.0 - tg)
            for e in range(2):
                w = wab * (td if e else 1.0 - td)
                r0 = packed[ih, ig, d1 if e else d0, k0]
                r1 = packed[ih, ig, d1 if e else d0, k1]
                w0 = w * (1.0 - t)
                w1 = w * t
                if rgb:
                    a0 += w0 * r0[c0] + w1 * r1[c0]
                    a1 += w0 * r0[c0 + 1] + w1 * r1[c0 + 1]
                    a2 += w0 * r0[c0 + 2] + w1 * r1[c0 + 2]
                else:
                    for c in range(c0, c0 + nch):
                        out[row, c] += w0 * r0[c] + w1 * r1[c]
                wsum += w0 * r0[wcol] + w1 * r1[wcol]
    if rgb:
        out[row, c0] = a0
        out[row, c0 + 1] = a1
        out[row, c0 + 2] = a2
    for c in range(c0, c0 + nch):
        out[row, c] = out[row, c] / wsum if wsum > 0.0 else missing


@njit(cache=True, inline="always")
def _nearest4(theta_h, phi_h, theta_d, phi_d, values, sqrt_map, period, out, row):
    """The bin holding the folded angles (floor of the mapped coordinate, clamped, as the
    isotropic table's nearest lookup); a not-measured bin gives 0."""
    nh, nph, nd, npd, nc = values.shape
    if sqrt_map:
        ih = int(math.sqrt(max(theta_h, 0.0) / HALF_PI * nh * nh))
    else:
        ih = int(theta_h / HALF_PI * nh)
    ih = min(max(ih, 0), nh - 1)
    ig = min(max(int(phi_h / period * nph), 0), nph - 1)
    jd = min(max(int(theta_d / HALF_PI * nd), 0), nd - 1)
    kp = min(max(int(phi_d / math.pi * npd), 0), npd - 1)
    for c in range(nc):
        v = values[ih, ig, jd, kp, c]
        out[row, c] = v if v > 0.0 else 0.0


@njit(cache=True, inline="always")
def _one(theta_h, phi_h, theta_d, phi_d, values, packed, sqrt_map, orthotropic, nearest, out, row, missing):
    """The lookup of one query given its unfolded angles."""
    nh, nph, nd, npd, _ = values.shape
    period = HALF_PI if orthotropic else TWO_PI
    phi_h, phi_d = fold(phi_h, phi_d, orthotropic)
    if nearest:
        _nearest4(theta_h, phi_h, theta_d, phi_d, values, sqrt_map, period, out, row)
        return
    uh, ud, up = _index_coords(theta_h, theta_d, phi_d, nh, nd, npd, sqrt_map)
    _blend4(uh, phi_h / period * nph - 0.5, ud, up, packed, orthotropic, out, row, missing)


def eval_directions(wi, wo, values, packed, sqrt_map, orthotropic, nearest):
    """f for each pair of (raw, unnormalised) directions; (N, C).

    ``wi`` and ``wo`` are (Ni, 3) and (No, 3) with Ni = No or one of them 1 (broadcast).
    Invalid or below-horizon pairs give 0. ``nearest`` reads ``values`` (nh, nph, nd, np,
    C), else the weighted multilinear lookup reads ``packed`` (:func:`_eval_linear`)."""
    if nearest:
        return _eval_nearest(wi, wo, values, sqrt_map, orthotropic)
    n = wo.shape[0] if wi.shape[0] == 1 else wi.shape[0]
    if wi.shape[0] != n:  # the blocked pass reads both sides row by row
        wi = np.repeat(wi, n, axis=0)
    if wo.shape[0] != n:
        wo = np.repeat(wo, n, axis=0)
    return _eval_linear(wi, wo, packed, sqrt_map, orthotropic, values.shape[4])


@njit(parallel=True, cache=True, nogil=True)
def _eval_nearest(wi, wo, values, sqrt_map, orthotropic):
    n = wo.shape[0] if wi.shape[0] == 1 else wi.shape[0]
    out = np.zeros((n, values.shape[4]))
    step_i = 1 if wi.shape[0] > 1 else 0  # a one-row side broadcasts
    step_o = 1 if wo.shape[0] > 1 else 0
    for q in prange(n):
        ix, iy, iz, oki = _unit(wi[q * step_i, 0], wi[q * step_i, 1], wi[q * step_i, 2])
        ox, oy, oz, oko = _unit(wo[q * step_o, 0], wo[q * step_o, 1], wo[q * step_o, 2])
        if oki and oko:
            theta_h, phi_h, theta_d, phi_d = to_halfdiff(ix, iy, iz, ox, oy, oz)
            _one(theta_h, phi_h, theta_d, phi_d, values, values, sqrt_map, orthotropic, True, out, q, 0.0)
    return out


#: queries per block of the linear lookup, and how many queries ahead the blend pass
#: prefetches a query's table rows (as the isotropic table's lookup)
BLOCK = 256
PREFETCH_AHEAD = 8


@njit(cache=True, inline="always")
def _prefetch_query(c, j, flat, nph, npd):
    """Prefetch the 8 (theta_h, phi_h, theta_d) rows that query j of a block blends from
    (at its lower phi_d bin, mirrored for a slab across a mirror edge; ``flat`` is the
    packed array with theta_h and phi_h merged into one axis)."""
    h0, h1, _t = _clamped(c[0, j], flat.shape[0] // nph)
    g0, g1, _tg, m0, m1 = _phi_h_pair(c[1, j], nph, c[5, j] != 0.0)
    d0, d1, _td = _clamped(c[2, j], flat.shape[1])
    k = min(max(int(c[3, j]), 0), npd - 1)
    km = min(max(int(npd - 1.0 - c[3, j]), 0), npd - 1)
    for a in range(2):
        ih = h1 if a else h0
        for b in range(2):
            row = ih * nph + (g1 if b else g0)
            kk = km if (m1 if b else m0) else k
            prefetch(flat, row, d0, kk)
            prefetch(flat, row, d1, kk)


@njit(parallel=True, cache=True, nogil=True)
def _eval_linear(wi, wo, packed, sqrt_map, orthotropic, channels):
    """Blocks of queries in parallel, each in two passes: the folded index coordinates of
    every query, then the blends (:func:`_blend4`), with the table rows of the query
    ``PREFETCH_AHEAD`` further on prefetched so that cache misses overlap. ``wi`` and
    ``wo`` have the same rows."""
    n = wi.shape[0]
    nh, nph, nd, npd, n2 = packed.shape
    flat = packed.reshape((nh * nph, nd, npd, n2))
    period = HALF_PI if orthotropic else TWO_PI
    out = np.zeros((n, channels))
    for blk in prange((n + BLOCK - 1) // BLOCK):
        start = blk * BLOCK
        m = min(n, start + BLOCK) - start
        c = np.zeros((6, BLOCK))
        for j in range(m):
            q = start + j
            ix, iy, iz, oki = _unit(wi[q, 0], wi[q, 1], wi[q, 2])
            ox, oy, oz, oko = _unit(wo[q, 0], wo[q, 1], wo[q, 2])
            if oki and oko:
                theta_h, phi_h, theta_d, phi_d = to_halfdiff(ix, iy, iz, ox, oy, oz)
                phi_h, phi_d = fold(phi_h, phi_d, orthotropic)
                c[0, j], c[2, j], c[3, j] = _index_coords(theta_h, theta_d, phi_d, nh, nd, npd, sqrt_map)
                c[1, j] = phi_h / period * nph - 0.5
                c[4, j] = 1.0
            c[5, j] = 1.0 if orthotropic else 0.0
        for j in range(min(PREFETCH_AHEAD, m)):
            _prefetch_query(c, j, flat, nph, npd)
        for j in range(m):
            if j + PREFETCH_AHEAD < m:
                _prefetch_query(c, j + PREFETCH_AHEAD, flat, nph, npd)
            if c[4, j] != 0.0:
                _blend4(c[0, j], c[1, j], c[2, j], c[3, j], packed, orthotropic, out, start + j, 0.0)
    return out


@njit(parallel=True, cache=True, nogil=True)
def interp_angles(theta_h, phi_h, theta_d, phi_d, packed, sqrt_map, orthotropic, channels):
    """Linear-lookup values at given (unfolded) angles, (N, C); -1 where no valid neighbour."""
    n = theta_h.shape[0]
    out = np.zeros((n, channels))
    for q in prange(n):
        _one(theta_h[q], phi_h[q], theta_d[q], phi_d[q], packed, packed, sqrt_map, orthotropic, False,
             out, q, -1.0)
    return out
