"""Compiled special functions: the error functions and the Beckmann visible-slope quantile.

numpy has no ``erf``/``erfc`` and models must not depend on scipy at run time, so the
error functions are numba-compiled ufuncs (wrapping ``math.erf``/``math.erfc``). The
Beckmann visible-slope quantile is a special function in the same sense as ``erfinv``:
solved exactly here (scalar, safeguarded Newton) to build a table of start values, and
quickly (tabulated start, Halley steps) by the visible-normal sampler of
:mod:`brdf.models.kernels.distributions`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange, vectorize

_SQRT_PI = math.sqrt(math.pi)
#: slopes beyond +-7 carry less probability than the smallest uniform step (2^-53)
_SLOPE_LIMIT = 7.0


@vectorize(["float64(float64)"], cache=True)
def erf(x):
    """Error function (ufunc)."""
    return math.erf(x)


@vectorize(["float64(float64)"], cache=True)
def erfc(x):
    """Complementary error function (ufunc)."""
    return math.erfc(x)


@njit(cache=True, nogil=True)
def _erfinv_guess(y):
    # Winitzki's closed-form approximation (relative error ~2e-3); a start for Newton only.
    if y <= -1.0:
        return -_SLOPE_LIMIT
    if y >= 1.0:
        return _SLOPE_LIMIT
    a = 0.147
    ln = math.log(1.0 - y * y)
    t = 2.0 / (math.pi * a) + 0.5 * ln
    r = math.sqrt(max(0.0, math.sqrt(t * t - ln / a) - t))
    return r if y >= 0 else -r


@njit(cache=True, nogil=True)
def beckmann_slope_quantile_scalar(u, a):
    """x with C(x) = u for the visible-slope marginal of the standard Beckmann surface.

    For incidence at polar angle theta (``a = cot theta``, ``inf`` at normal incidence)
    the slopes (x, y) of visible microfacets of the alpha = 1 Beckmann surface have
    density G1 max(0, 1 - x tan theta) exp(-x^2 - y^2) / pi (Heitz & d'Eon 2014,
    sec. 5; Jakob 2014), whose x-marginal has the CDF

        C(x) = [erfc(-x) + tan(theta) exp(-x^2)/sqrt(pi)] / [erfc(-a) + tan(theta) exp(-a^2)/sqrt(pi)]

    on x <= a (multiplied through by ``a`` when a < 1 so that grazing angles stay finite).
    With ``a = inf`` this is the normal quantile erfinv(2u - 1). Solved by Newton's method
    safeguarded by bisection on [-7, min(a, 7)] to full double precision.
    """
    hi = min(a, _SLOPE_LIMIT)
    lo = -_SLOPE_LIMIT
    if a >= 1.0:
        t = 1.0 / a  # tan theta (0 at normal incidence)
        den = math.erfc(-a) + t * math.exp(-a * a) / _SQRT_PI
        scale_a = 1.0
    else:
        t = 1.0
        den = a * math.erfc(-a) + math.exp(-a * a) / _SQRT_PI
        scale_a = a
    # start from the normal quantile of u (exact when a = inf), kept inside the bracket
    x = _erfinv_guess(2.0 * u - 1.0)
    if not (lo < x < hi):
        x = 0.5 * (lo + hi)
    for _ in range(100):
        e = math.exp(-x * x)
        if a >= 1.0:
            c = (math.erfc(-x) + t * e / _SQRT_PI) / den - u
            d = 2.0 * e * (1.0 - x * t) / (_SQRT_PI * den)
        else:
            c = (scale_a * math.erfc(-x) + e / _SQRT_PI) / den - u
            d = 2.0 * e * (a - x) / (_SQRT_PI * den)
        if c > 0.0:
            hi = x
        elif c < 0.0:
            lo = x
        else:
            return x
        if d > 0.0:
            xn = x - c / d
        else:
            xn = 0.5 * (lo + hi)
        if not (lo < xn < hi):
            xn = 0.5 * (lo + hi)
        if abs(xn - x) <= 1e-15 * max(1.0, abs(x)) or hi - lo <= 1e-15 * max(1.0, abs(x)):
            return xn
        x = xn
    return x


@vectorize(["float64(float64, float64)"], cache=True)
def beckmann_slope_quantile(u, a):
    """Ufunc form of :func:`beckmann_slope_quantile_scalar` (``u`` in [0, 1), ``a = cot theta``)."""
    return beckmann_slope_quantile_scalar(u, a)


# -- fast quantile: tabulated start, safeguarded Halley steps --------------------------------
#: table size: view parameter p = sin / (sin + cos) of the stretched wo, times u
SLOPE_TABLE_SHAPE = (129, 1025)
_SLOPE_TABLE = None


def slope_table() -> "np.ndarray":
    """Start values x(p, u) of the visible-slope quantile on a (129, 1025) grid (built once).

    Row j is the view p_j = j / 128 with p = sin theta / (sin theta + cos theta) (a smooth,
    monotone reparametrisation of theta in [0, pi/2]); column i is u_i = i / 1024. Built
    with the exact solver :func:`beckmann_slope_quantile` (on first use).
    """
    global _SLOPE_TABLE
    if _SLOPE_TABLE is None:
        import numpy as np

        n_p, n_u = SLOPE_TABLE_SHAPE
        p = np.linspace(0.0, 1.0, n_p)
        with np.errstate(divide="ignore"):
            a = np.where(p > 0, (1.0 - p) / np.where(p > 0, p, 1.0), np.inf)
        u = np.linspace(0.0, 1.0, n_u)
        u[-1] = np.nextafter(1.0, 0.0)
        _SLOPE_TABLE = np.ascontiguousarray(beckmann_slope_quantile(u[None, :], a[:, None]))
    return _SLOPE_TABLE


@njit(cache=True, nogil=True, error_model="numpy")
def beckmann_slope_quantile_fast(u, p, table):
    """The visible-slope quantile of :func:`beckmann_slope_quantile_scalar`, fast.

    ``p = sin theta / (sin theta + cos theta)`` of the stretched view (0: normal
    incidence, where this is the normal quantile erfinv(2u - 1)). Starts from bilinear
    interpolation in :func:`slope_table` and takes Halley steps on C(x) - u (bisection
    when a step leaves the bracket [-7, min(a, 7)]) until a step is below 1e-4 (1 + |x|)
    where the curvature is moderate; Halley's cubic convergence then leaves an error of
    order 1e-11 at most (the slope is a sample coordinate: its pdf is evaluated exactly).
    """
    if p < 0.5:
        A = 1.0
        B = p / (1.0 - p)  # tan theta
        a = (1.0 - p) / p if p > 0.0 else math.inf
    else:
        A = (1.0 - p) / p  # cot theta
        B = 1.0
        a = A
    if a > 6.0:  # erfc(-a) rounds to 2 and B exp(-a^2)/sqrt(pi) (B <= 1) is below half an ulp of 2
        den = 2.0
    else:
        den = A * math.erfc(-a) + B * math.exp(-a * a) / _SQRT_PI
    lo = -_SLOPE_LIMIT
    hi = min(a, _SLOPE_LIMIT)
    # bilinear start
    n_p = table.shape[0] - 1
    n_u = table.shape[1] - 1
    fp = p * n_p
    jp = min(int(fp), n_p - 1)
    tp = fp - jp
    fu = u * n_u
    iu = min(int(fu), n_u - 1)
    tu = fu - iu
    x = ((1.0 - tp) * ((1.0 - tu) * table[jp, iu] + tu * table[jp, iu + 1])
         + tp * ((1.0 - tu) * table[jp + 1, iu] + tu * table[jp + 1, iu + 1]))
    if not (lo < x < hi):
        x = 0.5 * (lo + hi)
    k = 2.0 / (_SQRT_PI * den)
    for _ in range(100):
        e = math.exp(-x * x)
        c = (A * math.erfc(-x) + B * e / _SQRT_PI) / den - u
        lin = A - B * x
        d1 = k * e * lin
        if c > 0.0:
            hi = x
        elif c < 0.0:
            lo = x
        else:
            return x
        if d1 > 0.0:
            d2 = k * e * (-2.0 * x * lin - B)
            step = c / (d1 - 0.5 * c * d2 / d1)
            xn = x - step
            if lo < xn < hi:
                # Halley converges cubically where the curvature is moderate: an accepted
                # step of relative size 1e-4 leaves an error of order 1e-11 or less
                if abs(step) <= 1e-4 * (1.0 + abs(x)) and abs(step * d2) <= 1e-3 * abs(d1):
                    return xn
                x = xn
                continue
        xn = 0.5 * (lo + hi)
        if hi - lo <= 1e-15 * (1.0 + abs(xn)):
            return xn
        x = xn
    return x


@njit(parallel=True, cache=True, nogil=True, error_model="numpy")
def beckmann_slope_quantile_array(u, p, table):
    """Vectorised :func:`beckmann_slope_quantile_fast` over (N,) ``u`` and ``p``."""
    n = u.shape[0]
    out = np.empty(n)
    for i in prange(n):
        out[i] = beckmann_slope_quantile_fast(u[i], p[i], table)
    return out
