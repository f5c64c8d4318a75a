"""Numba kernels of the ``microfacet`` model (and the scalar microfacet math they use).

The scalar functions implement the formulas of :mod:`brdf.models.microfacet`, rearranged
to need few divisions and square roots (so they agree with the numpy path to rounding,
not bit for bit); the kernels reproduce the semantics of :meth:`brdf.models.base.BRDF.eval`
/ ``pdf`` / ``sample`` (see :mod:`brdf.models.base`): directions are normalised, invalid or
below-horizon rows give 0, the uniforms are clamped into [0, 1).

Fresnel: ``mode`` 0 is the exact complex-index formula (``eta``, ``k`` per channel),
mode 1 linear interpolation in a table sampled at cos theta = linspace(0, 1, M)
(see :class:`brdf.models.optics.Fresnel`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .. import frame
from .special import beckmann_slope_quantile_fast

DIST_ID = {"ggx": 0, "beckmann": 1}
_PI = math.pi
_SQRT_PI = math.sqrt(math.pi)
_ONE_MINUS = float(np.nextafter(1.0, 0.0))

# error_model="numpy": float division follows IEEE (no ZeroDivisionError checks); every
# division below is guarded where it matters.
_jit = dict(cache=True, nogil=True, error_model="numpy")


# -- argument handling (Python side) ---------------------------------------------------
def pair_arrays(wi, wo):
    """(wi, wo) as C-contiguous float64 (N, 3) / (1, 3) arrays, shape-checked as base.BRDF does."""
    wi = np.ascontiguousarray(frame.as_directions(wi))
    wo = np.ascontiguousarray(frame.as_directions(wo))
    if wi.shape[0] != wo.shape[0] and wi.shape[0] != 1 and wo.shape[0] != 1:
        raise ValueError(
            f"wi and wo must have the same number of rows, got {wi.shape[0]} and {wo.shape[0]}"
        )
    return wi, wo


def rows(a, b):
    """Rows of the broadcast of two checked arrays (a one-row array takes the other's count)."""
    return b.shape[0] if a.shape[0] == 1 else a.shape[0]


def sample_arrays(wo, u):
    """(wo, u) as C-contiguous float64 arrays, shape-checked as base.BRDF.sample does."""
    wo = np.ascontiguousarray(frame.as_directions(wo))
    u = np.asarray(u, dtype=np.float64)
    if u.ndim == 1:
        u = u[None, :]
    if u.ndim != 2 or u.shape[1] != 3:
        raise ValueError(f"u must have shape (N, 3) or (3,), got {u.shape}")
    if wo.shape[0] != u.shape[0] and wo.shape[0] != 1 and u.shape[0] != 1:
        raise ValueError(
            f"wo and u must have the same number of rows, got {wo.shape[0]} and {u.shape[0]}"
        )
    return wo, np.ascontiguousarray(u)


def fresnel_kernel_data(fresnel):
    """(mode, eta, k, table) of a :class:`brdf.models.optics.Fresnel`, as the kernels take them."""
    if hasattr(fresnel, "kernel_data"):
        mode, eta, k, table = fresnel.kernel_data()
    elif getattr(fresnel, "table", None) is not None:
        mode, eta, k, table = 1, None, None, fresnel.table
    else:
        mode, eta, k, table = 0, fresnel.eta, fresnel.k, None
    c = fresnel.channels
    eta = np.zeros(c) if eta is None else np.ascontiguousarray(np.broadcast_to(eta, (c,)), dtype=np.float64)
    k = np.zeros(c) if k is None else np.ascontiguousarray(np.broadcast_to(k, (c,)), dtype=np.float64)
    table = np.zeros((2, c)) if table is None else np.ascontiguousarray(table, dtype=np.float64)
    return int(mode), eta, k, table


_UNIT_TOLERANCE = 4 * np.finfo(np.float64).eps


# -- scalar math -------------------------------------------------------------------------
@njit(**_jit)
def normalize3(x, y, z):
    """(ok, x, y, z): unit vector, False for zero length or any NaN/Inf component."""
    n2 = x * x + y * y + z * z
    if abs(n2 - 1.0) <= _UNIT_TOLERANCE:  # unit already: unchanged (as models.frame.normalize)
        return True, x, y, z
    if 1e-280 < n2 < 1e280:  # fast path (also False for NaN / Inf)
        inv = 1.0 / math.sqrt(n2)
        return True, x * inv, y * inv, z * inv
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        return False, 0.0, 0.0, 1.0
    s = max(abs(x), abs(y), abs(z))
    if not s > 0.0:
        return False, 0.0, 0.0, 1.0
    x = x / s
    y = y / s
    z = z / s
    inv = 1.0 / math.sqrt(x * x + y * y + z * z)
    return True, x * inv, y * inv, z * inv


@njit(**_jit)
def unit(x, y, z):
    n2 = x * x + y * y + z * z
    inv = 1.0 / math.sqrt(n2) if n2 > 0.0 else 1.0
    return x * inv, y * inv, z * inv


@njit(**_jit)
def D(dist, mx, my, mz, ax, ay):
    """Normalised GGX (dist 0) or Beckmann (dist 1) D(m) of a unit m; 0 for mz <= 0."""
    if not mz > 0.0:
        return 0.0
    x = mx / ax
    y = my / ay
    s2 = x * x + y * y
    z2 = mz * mz
    if dist == 0:
        q = s2 + z2
        d = 1.0 / (_PI * ax * ay * q * q)
    else:
        d = math.exp(-s2 / z2) / (_PI * ax * ay * z2 * z2)
    if not math.isfinite(d):
        return 0.0
    return d


@njit(**_jit)
def ggx_g1_den(wx, wy, wz, ax, ay):
    """wz + sqrt(wz^2 + (ax wx)^2 + (ay wy)^2): GGX G1 = 2 wz / this (wz > 0)."""
    x = ax * wx
    y = ay * wy
    return wz + math.sqrt(wz * wz + x * x + y * y)


@njit(**_jit)
def G1(dist, wx, wy, wz, ax, ay):
    """Smith G1(w) = 1 / (1 + Lambda(w)); 0 at or below the horizon."""
    if not wz > 0.0:
        return 0.0
    if dist == 0:
        return 2.0 * wz / ggx_g1_den(wx, wy, wz, ax, ay)
    x = ax * wx
    y = ay * wy
    r2 = x * x + y * y
    if not r2 > 0.0:
        return 1.0
    a = wz / math.sqrt(r2)  # 1 / (alpha_o tan theta)
    if a > 5.6:  # Lambda < exp(-a^2) / (4 a^3 sqrt(pi)) < 2e-17: 1 + Lambda rounds to 1
        return 1.0
    lam = 0.5 * (math.exp(-a * a) / (a * _SQRT_PI) - math.erfc(a))
    if lam < 0.0:
        lam = 0.0
    return 1.0 / (1.0 + lam)


@njit(**_jit)
def fresnel_prepare(mode, eta, k):
    """Per-channel constants of the exact formula: rows (Re, Im of (n-1)(n+1), Re, Im of n^2)."""
    nc = eta.shape[0]
    coef = np.zeros((nc, 4))
    if mode == 0:
        for j in range(nc):
            e = eta[j]
            kk = k[j]
            coef[j, 0] = (e - 1.0) * (e + 1.0) - kk * kk
            coef[j, 1] = 2.0 * e * kk
            coef[j, 2] = e * e - kk * kk
            coef[j, 3] = 2.0 * e * kk
    return coef


@njit(**_jit)
def fresnel(mode, c, coef, table, j):
    """Fresnel reflectance of channel ``j`` at cosine ``c`` (clamped into [0, 1]).

    Mode 0: exact unpolarised reflectance for n = eta + i k, the formula of
    :func:`brdf.models.fresnel.conductor` in real arithmetic: g = sqrt((n-1)(n+1) + c^2)
    (principal root), r_s = (c - g)/(c + g), r_p = (n^2 c - g)/(n^2 c + g),
    F = (|r_s|^2 + |r_p|^2) / 2 (a vanishing denominator means r = 0).
    Mode 1: linear interpolation in ``table`` (M, C) over cos theta = linspace(0, 1, M).
    """
    if not c > 0.0:  # also NaN -> grazing
        c = 0.0
    elif c > 1.0:
        c = 1.0
    if mode == 1:
        m = table.shape[0] - 1
        x = c * m
        i = min(int(x), m - 1)
        t = x - i
        return table[i, j] * (1.0 - t) + table[i + 1, j] * t
    zx = coef[j, 0] + c * c
    zy = coef[j, 1]
    mz = math.sqrt(zx * zx + zy * zy)
    if zx >= 0.0:
        gr = math.sqrt(0.5 * (mz + zx))
        gi = zy / (2.0 * gr) if gr > 0.0 else 0.0
    else:
        gi = math.copysign(math.sqrt(0.5 * (mz - zx)), zy)
        gr = abs(zy) / (2.0 * abs(gi))
    ss_num = (c - gr) * (c - gr) + gi * gi
    ss_den = (c + gr) * (c + gr) + gi * gi
    pr = coef[j, 2] * c
    pi_ = coef[j, 3] * c
    pp_num = (pr - gr) * (pr - gr) + (pi_ - gi) * (pi_ - gi)
    pp_den = (pr + gr) * (pr + gr) + (pi_ + gi) * (pi_ + gi)
    if ss_den > 0.0 and pp_den > 0.0:
        f = 0.5 * (ss_num * pp_den + pp_num * ss_den) / (ss_den * pp_den)
    elif ss_den > 0.0:
        f = 0.5 * ss_num / ss_den
    elif pp_den > 0.0:
        f = 0.5 * pp_num / pp_den
    else:
        f = 0.0
    if f < 0.0:
        return 0.0
    if f > 1.0:
        return 1.0
    return f


@njit(**_jit)
def sample_visible(dist, ox, oy, oz, u1, u2, ax, ay, slopes):
    """Visible normal wm ~ D_wo (Heitz 2018 for GGX; slope-CDF inversion for Beckmann)."""
    if dist == 0:
        vx, vy, vz = unit(ax * ox, ay * oy, oz)
        lensq = vx * vx + vy * vy
        if lensq > 0.0:
            inv = 1.0 / math.sqrt(lensq)
            t1x = -vy * inv
            t1y = vx * inv
        else:
            t1x = 1.0
            t1y = 0.0
        t2x = -vz * t1y
        t2y = vz * t1x
        t2z = vx * t1y - vy * t1x
        r = math.sqrt(u1)
        phi = 2.0 * _PI * u2
        p1 = r * math.cos(phi)
        p2 = r * math.sin(phi)
        s = 0.5 * (1.0 + vz)
        p2 = (1.0 - s) * math.sqrt(max(0.0, 1.0 - p1 * p1)) + s * p2
        p3 = math.sqrt(max(0.0, 1.0 - p1 * p1 - p2 * p2))
        nx = p1 * t1x + p2 * t2x + p3 * vx
        ny = p1 * t1y + p2 * t2y + p3 * vy
        nz = p2 * t2z + p3 * vz
        return unit(ax * nx, ay * ny, max(0.0, nz))
    sx, sy, sz = unit(ax * ox, ay * oy, oz)
    sin_t = math.sqrt(sx * sx + sy * sy)
    if sin_t > 0.0:
        inv = 1.0 / sin_t
        cos_p = sx * inv
        sin_p = sy * inv
    else:
        cos_p = 1.0
        sin_p = 0.0
    x = beckmann_slope_quantile_fast(u1, sin_t / (sin_t + sz), slopes)
    y = beckmann_slope_quantile_fast(u2, 0.0, slopes)
    xr = (cos_p * x - sin_p * y) * ax
    yr = (sin_p * x + cos_p * y) * ay
    return unit(-xr, -yr, 1.0)


@njit(**_jit)
def clamp_u(x):
    if x < 0.0:
        return 0.0
    if x > _ONE_MINUS:
        return _ONE_MINUS
    return x


@njit(**_jit)
def microfacet_common(dist, ix, iy, iz, ox, oy, oz, ax, ay):
    """(D G1(wi) G1(wo) / (4 cos_i cos_o), wo.wh) for unit wi, wo above the horizon."""
    hx, hy, hz = unit(ix + ox, iy + oy, iz + oz)
    c = ox * hx + oy * hy + oz * hz
    if not c > 0.0:
        return 0.0, c
    if dist == 0:
        # D G1 G1 / (4 zi zo) with G1 = 2 z / (z + sqrt(z^2 + ...)): a single division
        x = hx / ax
        y = hy / ay
        q = x * x + y * y + hz * hz
        den = _PI * ax * ay * q * q * ggx_g1_den(ix, iy, iz, ax, ay) * ggx_g1_den(ox, oy, oz, ax, ay)
        v = 1.0 / den
        if not math.isfinite(v):
            v = 0.0
        return v, c
    g = G1(dist, ix, iy, iz, ax, ay) * G1(dist, ox, oy, oz, ax, ay)
    v = D(dist, hx, hy, hz, ax, ay) * g / (4.0 * iz * oz)
    if not math.isfinite(v):  # cos_i cos_o underflows at grazing angles
        v = 0.0
    return v, c


# -- kernels -----------------------------------------------------------------------------
@njit(parallel=True, **_jit)
def microfacet_eval(wi, wo, dist, ax, ay, mode, eta, k, table, out):
    """out[r] = f(wi[r], wo[r]) (a one-row input broadcasts)."""
    n = out.shape[0]
    nc = out.shape[1]
    coef = fresnel_prepare(mode, eta, k)
    si = 0 if wi.shape[0] == 1 else 1
    so = 0 if wo.shape[0] == 1 else 1
    for r in prange(n):
        oki, ix, iy, iz = normalize3(wi[r * si, 0], wi[r * si, 1], wi[r * si, 2])
        oko, ox, oy, oz = normalize3(wo[r * so, 0], wo[r * so, 1], wo[r * so, 2])
        v = 0.0
        c = 1.0
        if oki and oko and iz > 0.0 and oz > 0.0:
            v, c = microfacet_common(dist, ix, iy, iz, ox, oy, oz, ax, ay)
        if v > 0.0:
            for j in range(nc):
                out[r, j] = fresnel(mode, c, coef, table, j) * v
        else:
            for j in range(nc):
                out[r, j] = 0.0


@njit(parallel=True, **_jit)
def microfacet_pdf(wi, wo, dist, ax, ay, out):
    """out[r] = G1(wo) D(wh) / (4 cos theta_o) = D_wo(wh) / (4 wo.wh)."""
    n = out.shape[0]
    si = 0 if wi.shape[0] == 1 else 1
    so = 0 if wo.shape[0] == 1 else 1
    for r in prange(n):
        oki, ix, iy, iz = normalize3(wi[r * si, 0], wi[r * si, 1], wi[r * si, 2])
        oko, ox, oy, oz = normalize3(wo[r * so, 0], wo[r * so, 1], wo[r * so, 2])
        p = 0.0
        if oki and oko and iz > 0.0 and oz > 0.0:
            hx, hy, hz = unit(ix + ox, iy + oy, iz + oz)
            if ox * hx + oy * hy + oz * hz > 0.0:
                p = G1(dist, ox, oy, oz, ax, ay) * D(dist, hx, hy, hz, ax, ay) / (4.0 * oz)
        out[r] = p


@njit(parallel=True, **_jit)
def microfacet_sample(wo, u, dist, ax, ay, mode, eta, k, table, slopes, wi, pdf, weight):
    """Visible-normal sampling: wi = reflect(wo, wm), pdf, weight = F(wo.wm) G1(wi)."""
    n = pdf.shape[0]
    nc = weight.shape[1]
    coef = fresnel_prepare(mode, eta, k)
    so = 0 if wo.shape[0] == 1 else 1
    su = 0 if u.shape[0] == 1 else 1
    for r in prange(n):
        ok, ox, oy, oz = normalize3(wo[r * so, 0], wo[r * so, 1], wo[r * so, 2])
        u1 = u[r * su, 1]
        u2 = u[r * su, 2]
        if not (math.isfinite(u[r * su, 0]) and math.isfinite(u1) and math.isfinite(u2)):
            ok = False
        wx = 0.0
        wy = 0.0
        wz = 1.0
        p = 0.0
        good = False
        if ok and oz > 0.0:
            mx, my, mz = sample_visible(dist, ox, oy, oz, clamp_u(u1), clamp_u(u2), ax, ay, slopes)
            c = ox * mx + oy * my + oz * mz
            wx = 2.0 * c * mx - ox
            wy = 2.0 * c * my - oy
            wz = 2.0 * c * mz - oz
            if c > 0.0 and wz > 0.0:
                p = G1(dist, ox, oy, oz, ax, ay) * D(dist, mx, my, mz, ax, ay) / (4.0 * oz)
            good = p > 0.0 and math.isfinite(p)
            if good:
                g = G1(dist, wx, wy, wz, ax, ay)
                for j in range(nc):
                    weight[r, j] = fresnel(mode, c, coef, table, j) * g
        wi[r, 0] = wx
        wi[r, 1] = wy
        wi[r, 2] = wz
        if good:
            pdf[r] = p
        else:
            pdf[r] = 0.0
            for j in range(nc):
                weight[r, j] = 0.0
