"""Compiled lookup kernels of the half-angle table (numba, parallel over queries).

One kernel per hot path: the table's ``eval`` (both interpolations) runs here for the
service, the benchmark, the tests and the command line alike.

The conversion to half/difference angles runs inside the kernel so that a query costs
one pass over memory: for MERL's nearest lookup by
:func:`brdf.models.kernels.halfdiff.to_halfdiff`, for the linear lookup by shorter forms of
the same angles (:func:`_halfdiff`), written without branches so that LLVM vectorises them over a block of queries whose
coordinates then stay in L1 for the gathers (:func:`_eval_linear`). The linear lookup
reads one packed float32 array holding c f per channel and the bin weight
c (0 where not valid; one weight for all channels when they are measured in the same
bins, 16 bytes per RGB bin), so the 8 neighbours are gathered without branches and
mostly from one cache line per (theta_h, theta_d) pair. Index conventions are those of
:mod:`brdf.tabulate.tables.table` (bin centres at (i + 1/2) / n in the mapped coordinate).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from brdf.models.kernels.halfdiff import to_halfdiff

from .prefetch import prefetch

HALF_PI = 0.5 * math.pi


#: as models.frame.UNIT_TOLERANCE: unit vectors pass through unchanged
_UNIT_TOLERANCE = 4 * np.finfo(np.float64).eps


@njit(cache=True, inline="always")
def _unit(x, y, z):
    """Normalised (x, y, z) and whether it is a valid direction above the horizon."""
    if abs(x * x + y * y + z * z - 1.0) <= _UNIT_TOLERANCE:  # unit already: unchanged
        return x, y, z, z > 0.0
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        return 0.0, 0.0, 1.0, False
    s = max(abs(x), abs(y), abs(z))
    if s == 0.0:
        return 0.0, 0.0, 1.0, False
    if s < 1e-150 or s > 1e150:  # rescale first where the squares would under/overflow
        x /= s  # a division: 1 / s overflows for subnormal s
        y /= s
        z /= s
    inv = 1.0 / math.sqrt(x * x + y * y + z * z)
    z *= inv
    return x * inv, y * inv, z, z > 0.0


@njit(cache=True, inline="always", error_model="numpy")
def _unit_lane(x, y, z):
    """:func:`_unit` without branches (both paths computed, the result selected), with
    the same arithmetic and so the same results, for loops that LLVM vectorises."""
    unit = abs(x * x + y * y + z * z - 1.0) <= _UNIT_TOLERANCE
    finite = math.isfinite(x) and math.isfinite(y) and math.isfinite(z)
    s = max(abs(x), max(abs(y), abs(z)))
    sc = s if (s < 1e-150 or s > 1e150) else 1.0  # x / 1.0 is x: unscaled as in _unit
    x1 = x / sc
    y1 = y / sc
    z1 = z / sc
    inv = 1.0 / math.sqrt(x1 * x1 + y1 * y1 + z1 * z1)
    zn = z1 * inv
    ok = (z > 0.0) if unit else (finite and s > 0.0 and zn > 0.0)
    return (x if unit else x1 * inv), (y if unit else y1 * inv), (z if unit else zn), ok


# atan(x) = x + x^3 p(x^2) on [0, 1]: least-squares fit of degree 12 in x^2, fitted for
# this module (max relative error 2e-12)
_ATAN_P = (-0.3333333328536255, 0.19999996192799668, -0.14285607071853584, 0.11109570028550872,
           -0.09077648470080446, 0.07617611427232933, -0.06375170340097203, 0.050625640330073066,
           -0.03548860449890287, 0.02013259756438784, -0.008353796156471386, 0.0022003379770341876,
           -0.0002721966316020935)
(_A0, _A1, _A2, _A3, _A4, _A5, _A6, _A7, _A8, _A9, _A10, _A11, _A12) = _ATAN_P


@njit(cache=True, inline="always")
def _atan01(x):
    """atan(x) for x in [0, 1]; the polynomial by Estrin's scheme (pairs, then powers of
    z^2), so that its terms are computed side by side instead of in one chain."""
    z = x * x
    z2 = z * z
    z4 = z2 * z2
    z8 = z4 * z4
    b0 = _A0 + _A1 * z
    b1 = _A2 + _A3 * z
    b2 = _A4 + _A5 * z
    b3 = _A6 + _A7 * z
    b4 = _A8 + _A9 * z
    b5 = _A10 + _A11 * z
    c0 = b0 + b1 * z2
    c1 = b2 + b3 * z2
    c2 = b4 + b5 * z2 + _A12 * z4
    p = c0 + c1 * z4 + c2 * z8
    return x + x * z * p


@njit(cache=True, inline="always")
def _atan2_fast(y, x):
    """atan2(y, x) to ~2e-12 relative, for finite y, x (a polynomial, not libm).

    Used only for the coordinates of the linear lookup, where this precision is far
    below anything that shows; the nearest lookup keeps libm's atan2 so that it
    reproduces MERL's reader bin for bin. atan2(0, 0) = 0."""
    ay = abs(y)
    ax = abs(x)
    big = max(ay, ax)
    # selects, not branches, so that loops over it vectorise
    a = _atan01(min(ay, ax) / big if big > 0.0 else 0.0)
    a = 0.5 * math.pi - a if ay > ax else a
    a = math.pi - a if x < 0.0 else a
    return -a if y < 0.0 else a


@njit(cache=True, inline="always")
def _halfdiff(ix, iy, iz, ox, oy, oz, exact):
    """(theta_h, theta_d, phi_d) of unit wi, wo above the horizon (phi_d unfolded).

    ``exact``: :func:`brdf.models.kernels.halfdiff.to_halfdiff` (wi rotated into the
    half vector's frame, libm's atan2), for MERL's bin-for-bin lookup. Otherwise the
    same angles from shorter chains, for the linear lookup: theta_d = atan2(|wi x wo|,
    1 + wi.wo) (as wi.h = (1 + wi.wo) / |h|, |wi x h| = |wi x wo| / |h|), and phi_d from
    wi's components in that frame scaled by rho |h| > 0 (atan2 needs only their ratio),
    with the polynomial atan2, without branches (it vectorises)."""
    if exact:
        theta_h, _, theta_d, phi_d = to_halfdiff(ix, iy, iz, ox, oy, oz)
        return theta_h, theta_d, phi_d
    hx = ix + ox
    hy = iy + oy
    hz = iz + oz
    rho2 = hx * hx + hy * hy
    rho = math.sqrt(rho2)
    cx = iy * oz - iz * oy
    cy = iz * ox - ix * oz
    cz = ix * oy - iy * ox
    theta_d = _atan2_fast(math.sqrt(cx * cx + cy * cy + cz * cz), 1.0 + (ix * ox + iy * oy + iz * oz))
    tilted = rho > 0.0  # else h = n: the frame is the surface's own (phi_h = 0)
    y = (hx * iy - hy * ix) * math.sqrt(rho2 + hz * hz) if tilted else iy
    dx = hz * (hx * ix + hy * iy) - rho2 * iz if tilted else ix
    return _atan2_fast(rho, hz), theta_d, _atan2_fast(y, dx)


@njit(cache=True, inline="always")
def _clamped(u, n):
    """Lower index and fraction of index-space coordinate ``u`` clamped to [0, n-1]."""
    if n == 1:
        return 0, 0, 0.0
    if u <= 0.0:
        return 0, 1, 0.0
    if u >= n - 1:
        return n - 2, n - 1, 1.0
    i = int(u)
    return i, i + 1, u - i


@njit(cache=True, inline="always")
def _index_coords(theta_h, theta_d, phi_d, nh, nd, npd, sqrt_map):
    """(theta_h, theta_d, phi_d) in the table's index space (bin centres at integers;
    phi_d < 0 folded by reciprocity), with no branch that depends on the query."""
    if sqrt_map:
        uh = math.sqrt(max(theta_h, 0.0) / HALF_PI) * nh - 0.5
    else:
        uh = theta_h / HALF_PI * nh - 0.5
    ud = theta_d / HALF_PI * nd - 0.5
    phi_d = phi_d + math.pi if phi_d < 0.0 else phi_d
    return uh, ud, phi_d / math.pi * npd - 0.5


@njit(cache=True, inline="always")
def _interp(theta_h, theta_d, phi_d, packed, sqrt_map, out, row, missing):
    """Weighted multilinear value at (theta_h, theta_d, phi_d) into ``out[row]`` (C columns)
    (:func:`_blend` at the angles' index coordinates)."""
    nh, nd, npd, n2 = packed.shape
    uh, ud, up = _index_coords(theta_h, theta_d, phi_d, nh, nd, npd, sqrt_map)
    _blend(uh, ud, up, packed, out, row, missing)


@njit(cache=True, inline="always")
def _blend(uh, ud, up, packed, out, row, missing):
    """Weighted multilinear value at index coordinates (uh, ud, up) into ``out[row]``.

    ``packed`` holds c f in channels 0..C-1 and the bin weight c (0 for a bin that is not
    measured or lies below the horizon) after them: one shared weight (C + 1 channels,
    when every channel is measured in the same bins) or one per channel (2C), so that
    f = sum w c f / sum w c over the 8 neighbours with multilinear weights w, without a
    branch. A channel with no weighted valid neighbour gets ``missing``."""
    nh, nd, npd, n2 = packed.shape
    nc = out.shape[1]
    h0, h1, th = _clamped(uh, nh)
    d0, d1, td = _clamped(ud, nd)
    kf = math.floor(up)
    tp = up - kf
    k0 = int(kf)  # in [-1, npd - 1] for phi_d in [0, pi]
    if k0 < 0:
        k0 += npd
    elif k0 >= npd:
        k0 -= npd
    k1 = k0 + 1
    if k1 >= npd:
        k1 -= npd
    shared = n2 != 2 * nc
    # nested linear blends (phi_d, then theta_d, then theta_h): the sums are a tree of
    # depth 3 rather than a chain of 8
    up_ = 1.0 - tp
    ud_ = 1.0 - td
    uh_ = 1.0 - th
    if nc == 3 and shared:  # RGB unrolled, one weight sum: 16 bytes per bin
        a0 = a1 = a2 = s0 = 0.0
        for a in range(2):
            ih = h1 if a else h0
            r0 = packed[ih, d0, k0]
            r1 = packed[ih, d0, k1]
            q0 = packed[ih, d1, k0]
            q1 = packed[ih, d1, k1]
            x0 = ud_ * (up_ * r0[0] + tp * r1[0]) + td * (up_ * q0[0] + tp * q1[0])
            x1 = ud_ * (up_ * r0[1] + tp * r1[1]) + td * (up_ * q0[1] + tp * q1[1])
            x2 = ud_ * (up_ * r0[2] + tp * r1[2]) + td * (up_ * q0[2] + tp * q1[2])
            x3 = ud_ * (up_ * r0[3] + tp * r1[3]) + td * (up_ * q0[3] + tp * q1[3])
            wa = th if a else uh_
            a0 += wa * x0
            a1 += wa * x1
            a2 += wa * x2
            s0 += wa * x3
        if s0 > 0.0:
            out[row, 0] = a0 / s0
            out[row, 1] = a1 / s0
            out[row, 2] = a2 / s0
        else:
            out[row, 0] = out[row, 1] = out[row, 2] = missing
        return
    for c in range(nc):  # any other layout: the same blends, channel by channel
        wc = nc if shared else nc + c
        acc = 0.0
        wsum = 0.0
        for a in range(2):
            ih = h1 if a else h0
            wa = th if a else uh_
            r0 = packed[ih, d0, k0]
            r1 = packed[ih, d0, k1]
            q0 = packed[ih, d1, k0]
            q1 = packed[ih, d1, k1]
            acc += wa * (ud_ * (up_ * r0[c] + tp * r1[c]) + td * (up_ * q0[c] + tp * q1[c]))
            wsum += wa * (ud_ * (up_ * r0[wc] + tp * r1[wc]) + td * (up_ * q0[wc] + tp * q1[wc]))
        out[row, c] = acc / wsum if wsum > 0.0 else missing


@njit(cache=True, inline="always")
def _nearest(theta_h, theta_d, phi_d, values, out, row):
    """MERL's reference lookup (floor indexing, clamped); not-measured bins give 0."""
    nh, nd, npd, nc = values.shape
    if theta_h <= 0.0:
        ih = 0
    else:
        ih = int(math.sqrt(theta_h / HALF_PI * nh * nh))
        ih = min(max(ih, 0), nh - 1)
    jd = int(theta_d / HALF_PI * nd)
    jd = min(max(jd, 0), nd - 1)
    if phi_d < 0.0:
        phi_d += math.pi
    kp = int(phi_d / math.pi * npd)
    kp = min(max(kp, 0), npd - 1)
    for c in range(nc):
        v = values[ih, jd, kp, c]
        out[row, c] = v if v > 0.0 else 0.0


def eval_directions(wi, wo, values, packed, sqrt_map, nearest):
    """f for each pair of (raw, unnormalised) directions; (N, C).

    ``wi`` and ``wo`` are (Ni, 3) and (No, 3) with Ni = No or one of them 1 (broadcast).
    Invalid or below-horizon pairs give 0. ``sqrt_map`` selects MERL's theta_h mapping;
    ``nearest`` selects MERL's floor lookup on ``values``, else the weighted multilinear
    lookup on ``packed`` (see :func:`_interp`).
    """
    if nearest:
        return _eval_nearest(wi, wo, values, sqrt_map)
    n = wo.shape[0] if wi.shape[0] == 1 else wi.shape[0]
    # the linear lookup's vectorised pass reads both sides row by row: a one-row side is
    # repeated (24 bytes a query, against ~100 ns of work)
    if wi.shape[0] != n:
        wi = np.repeat(wi, n, axis=0)
    if wo.shape[0] != n:
        wo = np.repeat(wo, n, axis=0)
    return _eval_linear(wi, wo, packed, sqrt_map, values.shape[3])


#: queries per block of the linear lookup: its coordinates (8 KB) stay in L1 between the
#: two passes
BLOCK = 256
#: how many queries ahead the gather pass prefetches a query's table rows (8 and 16
#: measured alike, 32 slower)
PREFETCH_AHEAD = 8


# no fastmath: contracting hx = ix + ox into an FMA leaves rho ~ 1e-17 instead of 0 at
# theta_h = 0 and turns phi_d by an arbitrary phi_h, unlike models.halfdiff
@njit(cache=True, nogil=True, error_model="numpy")
def _block_coords(wi, wo, c, nh, nd, npd, sqrt_map):
    """First pass over a block: index coordinates (uh, ud, up) of each pair in c[0:3] and
    1 in c[3] for a valid pair above the horizon (0 and zeros otherwise).

    Written without branches (``_unit_lane``, the linear form of ``_halfdiff``, selects)
    and with the numpy error model (no zero-division checks) so that LLVM vectorises it:
    the arithmetic of a query is done for 4 at once, with the same results."""
    for j in range(wi.shape[0]):
        ix, iy, iz, oki = _unit_lane(wi[j, 0], wi[j, 1], wi[j, 2])
        ox, oy, oz, oko = _unit_lane(wo[j, 0], wo[j, 1], wo[j, 2])
        theta_h, theta_d, phi_d = _halfdiff(ix, iy, iz, ox, oy, oz, False)
        uh, ud, up = _index_coords(theta_h, theta_d, phi_d, nh, nd, npd, sqrt_map)
        ok = oki and oko
        c[0, j] = uh if ok else 0.0
        c[1, j] = ud if ok else 0.0
        c[2, j] = up if ok else 0.0
        c[3, j] = 1.0 if ok else 0.0


@njit(cache=True, inline="always")
def _prefetch_query(c, j, packed):
    """Prefetch the four (theta_h, theta_d) rows that query j of a block blends from (at
    its lower phi_d bin, not wrapped: a prefetch only needs to be close)."""
    nh, nd, npd, _ = packed.shape
    h0, h1, _th = _clamped(c[0, j], nh)
    d0, d1, _td = _clamped(c[1, j], nd)
    k = min(max(int(c[2, j]), 0), npd - 1)
    prefetch(packed, h0, d0, k)
    prefetch(packed, h0, d1, k)
    prefetch(packed, h1, d0, k)
    prefetch(packed, h1, d1, k)


@njit(parallel=True, cache=True, nogil=True)
def _eval_linear(wi, wo, packed, sqrt_map, channels):
    """Blocks of queries in parallel, each in two passes: the vectorised coordinates
    (:func:`_block_coords`), then the gathers and blends, with the table rows of the
    query ``PREFETCH_AHEAD`` further on prefetched so that cache misses overlap.
    ``wi`` and ``wo`` have the same rows."""
    n = wi.shape[0]
    nh, nd, npd, _ = packed.shape
    out = np.zeros((n, channels))
    for b in prange((n + BLOCK - 1) // BLOCK):
        start = b * BLOCK
        m = min(n, start + BLOCK) - start
        c = np.empty((4, BLOCK))
        _block_coords(wi[start:start + m], wo[start:start + m], c, nh, nd, npd, sqrt_map)
        _blend_block(c, m, start, packed, out, 0.0)
    return out


@njit(cache=True, inline="always")
def _blend_block(c, m, start, packed, out, missing):
    """Second pass over a block of ``m`` queries with coordinates ``c``: the blend of each
    valid one (c[3, j] != 0) into ``out[start + j]`` (``missing`` where nothing is
    measured), with the table rows of the query ``PREFETCH_AHEAD`` further on prefetched."""
    for j in range(min(PREFETCH_AHEAD, m)):
        _prefetch_query(c, j, packed)
    for j in range(m):
        if j + PREFETCH_AHEAD < m:
            _prefetch_query(c, j + PREFETCH_AHEAD, packed)
        if c[3, j] != 0.0:
            _blend(c[0, j], c[1, j], c[2, j], packed, out, start + j, missing)


@njit(parallel=True, cache=True, nogil=True)
def _eval_nearest(wi, wo, values, sqrt_map):
    n = wo.shape[0] if wi.shape[0] == 1 else wi.shape[0]  # a one-row side broadcasts
    out = np.zeros((n, values.shape[3]))
    si = 0 if wi.shape[0] == 1 else 1
    so = 0 if wo.shape[0] == 1 else 1
    for q in prange(n):
        a = q * si
        b = q * so
        ix, iy, iz, oki = _unit(wi[a, 0], wi[a, 1], wi[a, 2])
        ox, oy, oz, oko = _unit(wo[b, 0], wo[b, 1], wo[b, 2])
        if oki and oko:
            theta_h, theta_d, phi_d = _halfdiff(ix, iy, iz, ox, oy, oz, True)
            if sqrt_map:
                _nearest(theta_h, theta_d, phi_d, values, out, q)
            else:
                _nearest_linear_map(theta_h, theta_d, phi_d, values, out, q)
    return out


@njit(cache=True, inline="always")
def _nearest_linear_map(theta_h, theta_d, phi_d, values, out, row):
    nh, nd, npd, nc = values.shape
    ih = min(max(int(theta_h / HALF_PI * nh), 0), nh - 1)
    jd = min(max(int(theta_d / HALF_PI * nd), 0), nd - 1)
    if phi_d < 0.0:
        phi_d += math.pi
    kp = min(max(int(phi_d / math.pi * npd), 0), npd - 1)
    for c in range(nc):
        v = values[ih, jd, kp, c]
        out[row, c] = v if v > 0.0 else 0.0


@njit(parallel=True, cache=True, nogil=True)
def interp_angles(theta_h, theta_d, phi_d, packed, sqrt_map, channels):
    """Linear-lookup values at given angles, (N, C); -1 where no valid neighbour."""
    n = theta_h.shape[0]
    out = np.zeros((n, channels))
    for q in prange(n):
        _interp(theta_h[q], theta_d[q], phi_d[q], packed, sqrt_map, out, q, -1.0)
    return out
