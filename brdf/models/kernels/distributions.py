"""Microfacet normal distributions, compiled: D, Smith Lambda and G1, and their samplers.

The one runtime source of these formulas (scalar functions for the model kernels, dispatched
by a distribution id ``kind``; :class:`brdf.models.microfacet.MicrofacetDistribution` holds
the parameters and runs them over arrays). Directions are unit vectors in the local frame
(normal +z); ``ax``, ``ay`` are the roughnesses along the tangent x and the bitangent y;
``table`` is the distribution's auxiliary table (Beckmann: start values of the visible-slope
quantile, :func:`brdf.models.kernels.special.slope_table`; Gaussian: its CDF series,
:func:`gaussian_table`; a dummy otherwise).

Smith distributions (anisotropic), after pbrt-v4's ``TrowbridgeReitzDistribution``:

* ``GGX`` (Trowbridge-Reitz): D = 1 / (pi ax ay cos^4 theta_m (1 + (mx^2/ax^2 + my^2/ay^2) /
  mz^2)^2) (Walter et al. 2007, eq. 33; Heitz 2014, eq. 85), Lambda = (sqrt(1 + alpha_o^2
  tan^2 theta) - 1) / 2 (Heitz 2014, eq. 86), alpha_o^2 = cos^2 phi ax^2 + sin^2 phi ay^2.
* ``BECKMANN``: D = exp(-(mx^2/ax^2 + my^2/ay^2) / mz^2) / (pi ax ay mz^4) (Walter et al.
  2007, eq. 25), Lambda = (exp(-a^2) / (a sqrt(pi)) - erfc(a)) / 2, a = 1 / (alpha_o tan
  theta) (Heitz 2014, eq. 80).
* :func:`wz_lambda` is cos theta Lambda, written so that it neither cancels nor overflows at
  grazing angles; G1 = cos / (cos + cos Lambda) (Smith: G1 = 1 / (1 + Lambda)).
* Visible normals D_w(wm) = G1(w) max(0, w.wm) D(wm) / cos theta (Heitz 2014, eq. 2), sampled
  by Heitz 2018 ("Sampling the GGX distribution of visible normals", JCGT 7(4), listing 1)
  for GGX and, for Beckmann, by stretching to alpha = 1 (Heitz & d'Eon 2014, sec. 4) and
  inverting the visible-slope CDF (Jakob 2014; :mod:`brdf.models.kernels.special`).

Half-vector distributions of the classic models (isotropic, ``ax`` the roughness m), each
normalised so that int D(h) cos theta_h dh = 1 and sampled from D(h) cos theta_h (Walter et
al. 2007, sec. 5): ``GGX`` (Blinn's Trowbridge-Reitz with c = m: tan^2 = m^2 u / (1 - u)),
``BECKMANN`` (tan^2 = -m^2 ln(1 - u)), ``PHONG`` (Blinn's cos^e, normalised (e + 2) / (2 pi)
cos^e, e = 2 / m^2 - 2 (Walter et al. 2007, sec. 5.2); cos = (1 - u)^(1 / (e + 2))) and
``GAUSSIAN`` (Torrance-Sparrow's C exp(-(theta_h / m)^2); no closed form for C or the CDF:
:func:`gaussian_table` integrates it once per m, see there).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .directions import _normalize
from .special import beckmann_slope_quantile_fast

GGX, BECKMANN, PHONG, GAUSSIAN = 0, 1, 2, 3
#: ids of the distribution names
KIND = {"ggx": GGX, "trowbridge-reitz": GGX, "beckmann": BECKMANN, "phong": PHONG, "gaussian": GAUSSIAN}

_PI = math.pi
_SQRT_PI = math.sqrt(math.pi)
_jit = dict(cache=True, nogil=True, error_model="numpy")


@njit(inline="always", **_jit)
def unit(x, y, z):
    """(x, y, z) / |(x, y, z)| of a finite non-zero vector (the project's normalisation)."""
    _, ux, uy, uz = _normalize(x, y, z)
    return ux, uy, uz


# -- D -----------------------------------------------------------------------------------------
@njit(**_jit)
def D(kind, mx, my, mz, ax, ay, table):
    """Normal distribution D(wm) (1/sr) of a unit wm; 0 for mz <= 0 (and where it underflows)."""
    if not mz > 0.0:
        return 0.0
    if kind == GGX:
        x = mx / ax
        y = my / ay
        q = x * x + y * y + mz * mz
        d = 1.0 / (_PI * ax * ay * q * q)
    elif kind == BECKMANN:
        x = mx / ax
        y = my / ay
        z2 = mz * mz
        d = math.exp(-(x * x + y * y) / z2) / (_PI * ax * ay * z2 * z2)
    elif kind == PHONG:
        e = 2.0 / (ax * ax) - 2.0
        d = (e + 2.0) / (2.0 * _PI) * min(mz, 1.0) ** e
    else:
        b = math.atan(math.sqrt(mx * mx + my * my) / mz) / ax  # theta_h / m (mz > 0; atan2 costs more)
        d = table[table.shape[0] - 1, 2] * math.exp(-b * b)
    if not math.isfinite(d):
        return 0.0
    return d


# -- Smith Lambda and G1 (GGX, Beckmann) -------------------------------------------------------
@njit(**_jit)
def wz_lambda(kind, wx, wy, wz, ax, ay):
    """cos theta Lambda(w) for wz > 0 (finite at grazing angles)."""
    x = ax * wx
    y = ay * wy
    r2 = x * x + y * y  # (alpha_o sin theta)^2
    if kind == GGX:
        return 0.5 * r2 / (wz + math.sqrt(wz * wz + r2))
    if not r2 > 0.0:
        return 0.0
    r = math.sqrt(r2)
    a = wz / r  # 1 / (alpha_o tan theta)
    if a > 5.6:  # Lambda < exp(-a^2) / (4 a^3 sqrt(pi)) < 2e-17: 1 + Lambda rounds to 1
        return 0.0
    v = 0.5 * (r * math.exp(-a * a) / _SQRT_PI - wz * math.erfc(a))
    return max(v, 0.0)


@njit(**_jit)
def Lambda(kind, wx, wy, wz, ax, ay):
    """Smith Lambda(w); +inf at or below the horizon."""
    if not wz > 0.0:
        return math.inf
    return wz_lambda(kind, wx, wy, wz, ax, ay) / wz


@njit(**_jit)
def g1_over_cos(kind, wx, wy, wz, ax, ay):
    """G1(w) / cos theta = 1 / (cos theta (1 + Lambda)); 0 at or below the horizon."""
    if not wz > 0.0:
        return 0.0
    return 1.0 / (wz + wz_lambda(kind, wx, wy, wz, ax, ay))


@njit(**_jit)
def G1(kind, wx, wy, wz, ax, ay):
    """Smith masking G1(w) = 1 / (1 + Lambda(w)); 0 at or below the horizon."""
    return wz * g1_over_cos(kind, wx, wy, wz, ax, ay)


# -- visible normals ---------------------------------------------------------------------------
@njit(**_jit)
def visible_pdf(kind, wx, wy, wz, mx, my, mz, ax, ay, table):
    """D_w(wm) = G1(w) max(0, w.wm) D(wm) / cos theta of unit w, wm (density in wm, 1/sr)."""
    c = wx * mx + wy * my + wz * mz
    if not (c > 0.0 and wz > 0.0):
        return 0.0
    return g1_over_cos(kind, wx, wy, wz, ax, ay) * c * D(kind, mx, my, mz, ax, ay, table)


@njit(**_jit)
def sample_visible(kind, wx, wy, wz, u1, u2, ax, ay, table):
    """A visible normal wm ~ D_w for unit w (wz > 0) and uniforms u1, u2 in [0, 1)."""
    if kind == GGX:
        # stretch w into the hemisphere configuration (Heitz 2018, listing 1)
        vx, vy, vz = unit(ax * wx, ay * wy, wz)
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
        # a uniform point on the disk, warped onto the projected hemisphere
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
        return unit(ax * nx, ay * ny, max(0.0, nz))  # unstretch
    # Beckmann: slopes of the stretched (alpha = 1) configuration, rotated back and unstretched
    sx, sy, sz = unit(ax * wx, ay * wy, wz)
    sin_t = math.sqrt(sx * sx + sy * sy)
    if sin_t > 0.0:
        cos_p = sx / sin_t
        sin_p = sy / sin_t
    else:
        cos_p = 1.0
        sin_p = 0.0
    x = beckmann_slope_quantile_fast(u1, sin_t / (sin_t + sz), table)
    y = beckmann_slope_quantile_fast(u2, 0.0, table)
    xr = (cos_p * x - sin_p * y) * ax
    yr = (sin_p * x + cos_p * y) * ay
    return unit(-xr, -yr, 1.0)


# -- sampling D(h) cos theta_h (isotropic) ----------------------------------------------------
@njit(inline="always", **_jit)
def _from_tan2(t2, u2):
    c = 1.0 / math.sqrt(1.0 + t2)
    s = math.sqrt(t2) * c if t2 > 1.0 else math.sqrt(max(0.0, 1.0 - c * c))  # sin from tan keeps precision
    phi = 2.0 * _PI * u2
    return s * math.cos(phi), s * math.sin(phi), c


@njit(**_jit)
def sample_normal(kind, u1, u2, m, table):
    """wm with density D(wm) cos theta_m of the isotropic distribution of roughness ``m``."""
    if kind == GGX:
        return _from_tan2(m * m * u1 / (1.0 - u1), u2)
    if kind == BECKMANN:
        return _from_tan2(-(m * m) * math.log1p(-u1), u2)
    phi = 2.0 * _PI * u2
    if kind == PHONG:
        c = (1.0 - u1) ** (0.5 * m * m)  # 1 / (e + 2) = m^2 / 2
        s = math.sqrt(max(0.0, 1.0 - c * c))
        return s * math.cos(phi), s * math.sin(phi), c
    b = gaussian_quantile(u1, table)
    s = math.sin(b)
    return s * math.cos(phi), s * math.sin(phi), math.cos(b)


# -- the Gaussian of Torrance and Sparrow ------------------------------------------------------
#: intervals of [0, b_max] and degree of the Chebyshev series of the density on each
GAUSS_INTERVALS = 256
GAUSS_DEGREE = 11
_N = GAUSS_DEGREE + 1  # coefficients of the density's series
_A0 = 1  # column of the first antiderivative coefficient (column 0: mass before the interval)
_G0 = _A0 + _N + 1  # column of the first density coefficient


@njit(inline="always", **_jit)
def gaussian_unnormalised(b, m):
    """exp(-(b/m)^2) cos b sin b: D(h) cos theta_h sin theta_h / C in the angle b = theta_h."""
    t = b / m
    return math.exp(-t * t) * math.cos(b) * math.sin(b)


@njit(**_jit)
def gaussian_table(m):
    """The CDF of the angle b of the Gaussian lobe of width ``m``, as series (built once per m).

    [0, b_max], b_max = min(pi/2, 9 m) (the mass beyond 9 m is below e^-81), is cut into
    ``GAUSS_INTERVALS`` intervals; on interval k, b = mid + half x, x in [-1, 1], the density
    g(b) half = exp(-(b/m)^2) cos b sin b half is interpolated by a Chebyshev series of degree
    ``GAUSS_DEGREE`` at the Chebyshev points (its error, like the width of the interval
    against m, is negligible: below 1e-15 of the mass) and integrated exactly to the series
    A_k(x) of the mass from the start of the interval. Row k holds [mass before interval k,
    A_k coefficients, g half coefficients]; the last row holds [b_max, total mass,
    C = 1 / (2 pi total)], C the normalisation of D = C exp(-(b/m)^2).
    """
    k_n = GAUSS_INTERVALS
    t = np.zeros((k_n + 1, _G0 + _N))
    b_max = min(0.5 * _PI, 9.0 * m)
    half = 0.5 * b_max / k_n
    a = np.zeros(_N + 2)
    cum = 0.0
    for k in range(k_n):
        mid = (2 * k + 1) * half
        for j in range(_N + 2):
            a[j] = 0.0
        for i in range(_N):
            th = _PI * (i + 0.5) / _N
            v = half * gaussian_unnormalised(mid + half * math.cos(th), m)
            for j in range(_N):
                a[j] += v * math.cos(j * th)
        for j in range(_N):
            a[j] *= 2.0 / _N
        a[0] *= 0.5
        # antiderivative: int T_0 = T_1, int T_1 = T_2 / 4, int T_j = T_{j+1} / (2 (j+1)) - T_{j-1} / (2 (j-1))
        t[k, 0] = cum
        t[k, _A0 + 1] = a[0] - 0.5 * a[2]
        for j in range(2, _N + 1):
            t[k, _A0 + j] = (a[j - 1] - a[j + 1]) / (2.0 * j)
        s = 0.0
        for j in range(1, _N + 1):
            s += t[k, _A0 + j] * (-1.0 if j % 2 else 1.0)
        t[k, _A0] = -s  # A_k(-1) = 0
        mass = 0.0
        for j in range(_N + 1):
            mass += t[k, _A0 + j]  # A_k(1): T_j(1) = 1
            if j < _N:
                t[k, _G0 + j] = a[j]
        cum += mass
    t[k_n, 0] = b_max
    t[k_n, 1] = cum
    t[k_n, 2] = 1.0 / (2.0 * _PI * cum)
    return t


@njit(inline="always", **_jit)
def _chebyshev(x, table, row, col, n):
    """sum_j table[row, col + j] T_j(x), j < n (Clenshaw)."""
    b1 = 0.0
    b2 = 0.0
    for j in range(n - 1, 0, -1):
        b0 = table[row, col + j] + 2.0 * x * b1 - b2
        b2 = b1
        b1 = b0
    return table[row, col] + x * b1 - b2


@njit(**_jit)
def gaussian_quantile(u, table):
    """The angle b with CDF(b) = u of the Gaussian lobe of :func:`gaussian_table` (Newton
    on the interval's series, safeguarded by bisection, to a step below 4e-16 of the interval)."""
    k_n = table.shape[0] - 1
    total = table[k_n, 1]
    target = u * total
    lo_k = 0
    hi_k = k_n - 1
    while lo_k < hi_k:  # the last interval whose mass before it is <= target
        mid_k = (lo_k + hi_k + 1) // 2
        if table[mid_k, 0] <= target:
            lo_k = mid_k
        else:
            hi_k = mid_k - 1
    k = lo_k
    y = target - table[k, 0]
    mass = _chebyshev(1.0, table, k, _A0, _N + 1)
    half = 0.5 * table[k_n, 0] / k_n
    if not (y > 0.0 and mass > 0.0):
        return 2 * k * half  # the start of the interval (b = 0 at u = 0)
    lo = -1.0
    hi = 1.0
    x = min(max(-1.0 + 2.0 * y / mass, lo), hi)
    for _ in range(60):
        f = _chebyshev(x, table, k, _A0, _N + 1) - y
        if f > 0.0:
            hi = x
        elif f < 0.0:
            lo = x
        else:
            break
        d = _chebyshev(x, table, k, _G0, _N)
        xn = x - f / d if d > 0.0 else 0.5 * (lo + hi)
        if not (lo < xn < hi):
            xn = 0.5 * (lo + hi)
        done = abs(xn - x) <= 4e-16
        x = xn
        if done or hi - lo <= 4e-16:
            break
    return (2 * k + 1) * half + half * x


# -- array forms (for MicrofacetDistribution) --------------------------------------------------
@njit(parallel=True, **_jit)
def D_rows(kind, m, ax, ay, table, out):
    for r in prange(m.shape[0]):
        out[r] = D(kind, m[r, 0], m[r, 1], m[r, 2], ax, ay, table)


@njit(parallel=True, **_jit)
def lambda_rows(kind, w, ax, ay, out):
    for r in prange(w.shape[0]):
        out[r] = Lambda(kind, w[r, 0], w[r, 1], w[r, 2], ax, ay)


@njit(parallel=True, **_jit)
def g1_rows(kind, w, ax, ay, out):
    for r in prange(w.shape[0]):
        out[r] = G1(kind, w[r, 0], w[r, 1], w[r, 2], ax, ay)


@njit(parallel=True, **_jit)
def visible_pdf_rows(kind, w, m, ax, ay, table, out):
    sw = 0 if w.shape[0] == 1 else 1
    for r in prange(m.shape[0]):
        q = r * sw
        out[r] = visible_pdf(kind, w[q, 0], w[q, 1], w[q, 2], m[r, 0], m[r, 1], m[r, 2], ax, ay, table)


@njit(parallel=True, **_jit)
def sample_visible_rows(kind, w, u, ax, ay, table, out):
    sw = 0 if w.shape[0] == 1 else 1
    for r in prange(u.shape[0]):
        q = r * sw
        x, y, z = sample_visible(kind, w[q, 0], w[q, 1], w[q, 2], u[r, 0], u[r, 1], ax, ay, table)
        out[r, 0] = x
        out[r, 1] = y
        out[r, 2] = z


@njit(parallel=True, **_jit)
def sample_normal_rows(kind, u, m, table, out):
    for r in prange(u.shape[0]):
        x, y, z = sample_normal(kind, u[r, 0], u[r, 1], m, table)
        out[r, 0] = x
        out[r, 1] = y
        out[r, 2] = z


@njit(parallel=True, **_jit)
def gaussian_quantile_rows(u, table, out):
    for r in prange(u.shape[0]):
        out[r] = gaussian_quantile(u[r], table)
