"""numpy references of the microfacet family (the runtime's are compiled kernels:
:mod:`brdf.models.kernels.distributions`, :mod:`brdf.models.kernels.microfacet`).

Distributions: D, Smith Lambda / G1, separable G, visible-normal sampling; the half-vector
distributions of the classic models; and, at the end, the three models (``microfacet``,
``cook-torrance``, ``blinn-torrance-sparrow``) as :mod:`reference_empirical` harnesses them.
Written with numpy masks and a different arrangement of the formulas (the Gaussian lobe
by Gauss-Legendre quadrature and Newton's method, not the runtime's Chebyshev series).

Everything is vectorised over (N, 3) unit vectors in the local
frame (normal +z); ``ax``/``ay`` are the roughnesses along the tangent x and the
bitangent y (scalars or (N,)). ``dist`` is ``"ggx"`` or ``"beckmann"``.

References
----------
* Walter, Marschner, Li, Torrance 2007, "Microfacet models for refraction through rough
  surfaces": D (eqs. 25, 33), Smith G1 (eqs. 27, 34).
* Heitz 2014, "Understanding the masking-shadowing function in microfacet-based BRDFs":
  anisotropic D, Lambda with alpha_o^2 = cos^2 phi ax^2 + sin^2 phi ay^2 (sec. 5), visible
  normals D_wo(wm) = G1(wo) max(0, wo.wm) D(wm) / cos theta_o (sec. 3).
* Heitz 2018, "Sampling the GGX distribution of visible normals" (JCGT 7(4)), listing 1.
* Heitz & d'Eon 2014, "Importance sampling microfacet-based BSDFs using the distribution
  of visible normals" (stretching, sec. 4), and Jakob 2014, "An improved visible normal
  sampling routine for the Beckmann distribution" (slope CDF inversion).
"""

from __future__ import annotations

import numpy as np

import reference_fresnel as rfr
import reference_frame as rf
import reference_warps as rw
from brdf.models.kernels.special import beckmann_slope_quantile_array, erfc, slope_table

DISTRIBUTIONS = ("ggx", "beckmann")
_SQRT_PI = np.sqrt(np.pi)


def _check(dist):
    if dist not in DISTRIBUTIONS:
        raise ValueError(f"distribution must be one of {DISTRIBUTIONS}, got {dist!r}")


def _stretched_slope2(w, ax, ay):
    """(wx/ax)^2 + (wy/ay)^2 and wz^2 (the slope of w in the alpha = 1 configuration)."""
    x = w[:, 0] / ax
    y = w[:, 1] / ay
    return x * x + y * y, w[:, 2] * w[:, 2]


def D(dist, wm, ax, ay):
    """Normal distribution D(wm) (1/sr), normalised: int D(wm) cos theta_m dwm = 1.

    GGX:      D = 1 / (pi ax ay ((mx/ax)^2 + (my/ay)^2 + mz^2)^2)
    Beckmann: D = exp(-((mx/ax)^2 + (my/ay)^2) / mz^2) / (pi ax ay mz^4)
    Zero where mz <= 0.
    """
    _check(dist)
    s2, z2 = _stretched_slope2(wm, ax, ay)
    up = wm[:, 2] > 0
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        if dist == "ggx":
            q = s2 + z2
            d = 1.0 / (np.pi * ax * ay * q * q)
        else:
            zz = np.where(up, z2, 1.0)
            d = np.exp(-s2 / zz) / (np.pi * ax * ay * zz * zz)
    return np.where(up & np.isfinite(d), d, 0.0)


def tan2_alpha(w, ax, ay):
    """alpha_o^2 tan^2 theta = (ax^2 wx^2 + ay^2 wy^2) / wz^2 (+inf at the horizon)."""
    x = ax * w[:, 0]
    y = ay * w[:, 1]
    num = x * x + y * y
    z2 = w[:, 2] * w[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(z2 > 0, num / np.where(z2 > 0, z2, 1.0), np.inf)


def Lambda(dist, w, ax, ay):
    """Smith Lambda(w).

    GGX:      Lambda = (sqrt(1 + alpha_o^2 tan^2 theta) - 1) / 2
    Beckmann: Lambda = (exp(-a^2) / (a sqrt(pi)) - erfc(a)) / 2,  a = 1 / (alpha_o tan theta)
    (+inf at or below the horizon).
    """
    _check(dist)
    s = tan2_alpha(w, ax, ay)
    out = np.full(w.shape[0], np.inf)
    fin = np.isfinite(s) & (w[:, 2] > 0)
    s = np.where(fin, s, 0.0)
    if dist == "ggx":
        # (sqrt(1+s) - 1)/2 written without cancellation
        lam = 0.5 * s / (1.0 + np.sqrt(1.0 + s))
    else:
        pos = s > 0
        a = 1.0 / np.sqrt(np.where(pos, s, 1.0))
        lam = np.where(pos, 0.5 * (np.exp(-a * a) / (a * _SQRT_PI) - erfc(a)), 0.0)
        lam = np.maximum(lam, 0.0)
    out[fin] = lam[fin]
    return out


def G1(dist, w, ax, ay, wm=None):
    """Smith masking G1(w) = 1 / (1 + Lambda(w)); times chi+(w.wm) when ``wm`` is given.

    GGX closed form: 2 / (1 + sqrt(1 + alpha_o^2 tan^2 theta)).
    """
    _check(dist)
    if dist == "ggx":
        s = tan2_alpha(w, ax, ay)
        with np.errstate(invalid="ignore"):
            g = 2.0 / (1.0 + np.sqrt(1.0 + s))
    else:
        g = 1.0 / (1.0 + Lambda(dist, w, ax, ay))
    g = np.where(w[:, 2] > 0, g, 0.0)
    if wm is not None:
        g = np.where(np.einsum("ij,ij->i", w, wm) > 0, g, 0.0)
    return g


def G_separable(dist, wi, wo, ax, ay, wm=None):
    """Separable Smith masking-shadowing G(wi, wo) = G1(wi) G1(wo)."""
    return G1(dist, wi, ax, ay, wm) * G1(dist, wo, ax, ay, wm)


def D_visible(dist, wo, wm, ax, ay):
    """Distribution of visible normals D_wo(wm) = G1(wo) max(0, wo.wm) D(wm) / cos theta_o."""
    c = np.einsum("ij,ij->i", wo, wm)
    cos_o = wo[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        v = G1(dist, wo, ax, ay) * np.maximum(c, 0.0) * D(dist, wm, ax, ay) / np.where(cos_o > 0, cos_o, 1.0)
    return np.where(cos_o > 0, v, 0.0)


def _unit(x, y, z):
    n = np.sqrt(x * x + y * y + z * z)
    n = np.where(n > 0, n, 1.0)
    return x / n, y / n, z / n


def sample_visible_ggx(wo, u, ax, ay):
    """Visible normals of GGX (Heitz 2018, listing 1): wm with density D_wo(wm); (N, 3)."""
    # stretch the view direction into the hemisphere configuration
    vx, vy, vz = _unit(ax * wo[:, 0], ay * wo[:, 1], wo[:, 2])
    lensq = vx * vx + vy * vy
    has = lensq > 0
    inv = 1.0 / np.sqrt(np.where(has, lensq, 1.0))
    t1x = np.where(has, -vy * inv, 1.0)
    t1y = np.where(has, vx * inv, 0.0)
    # T2 = cross(V, T1), with T1 = (t1x, t1y, 0)
    t2x = -vz * t1y
    t2y = vz * t1x
    t2z = vx * t1y - vy * t1x
    # uniform point on the disk, warped onto the projected hemisphere
    r = np.sqrt(u[:, 0])
    phi = 2.0 * np.pi * u[:, 1]
    p1 = r * np.cos(phi)
    p2 = r * np.sin(phi)
    s = 0.5 * (1.0 + vz)
    p2 = (1.0 - s) * np.sqrt(np.maximum(0.0, 1.0 - p1 * p1)) + s * p2
    p3 = np.sqrt(np.maximum(0.0, 1.0 - p1 * p1 - p2 * p2))
    nx = p1 * t1x + p2 * t2x + p3 * vx
    ny = p1 * t1y + p2 * t2y + p3 * vy
    nz = p2 * t2z + p3 * vz
    # unstretch
    mx, my, mz = _unit(ax * nx, ay * ny, np.maximum(0.0, nz))
    return np.stack([mx, my, mz], axis=1)


def sample_visible_beckmann(wo, u, ax, ay):
    """Visible normals of Beckmann: wm with density D_wo(wm); (N, 3).

    Stretch wo to the alpha = 1 configuration (Heitz & d'Eon 2014, sec. 4), draw the
    visible slopes there by inverting their CDF (x: the marginal with the (1 - x tan theta)
    factor, y: the normal quantile; solved to ~1e-11 by
    :func:`brdf.models.kernels.special.beckmann_slope_quantile_fast`), rotate back by the
    azimuth of the stretched wo, unstretch the slopes by (ax, ay) and form the normal.
    """
    sx, sy, sz = _unit(ax * wo[:, 0], ay * wo[:, 1], wo[:, 2])
    sin_t = np.sqrt(sx * sx + sy * sy)
    has = sin_t > 0
    inv = 1.0 / np.where(has, sin_t, 1.0)
    cos_p = np.where(has, sx * inv, 1.0)
    sin_p = np.where(has, sy * inv, 0.0)
    # view parameter p = sin / (sin + cos) of the stretched wo (0 at normal incidence)
    p = sin_t / (sin_t + sz)
    table = slope_table()
    x = beckmann_slope_quantile_array(np.ascontiguousarray(u[:, 0]), p, table)
    y = beckmann_slope_quantile_array(np.ascontiguousarray(u[:, 1]), np.zeros_like(p), table)
    xr = (cos_p * x - sin_p * y) * ax
    yr = (sin_p * x + cos_p * y) * ay
    mx, my, mz = _unit(-xr, -yr, np.ones_like(xr))
    return np.stack([mx, my, mz], axis=1)


def sample_visible(dist, wo, u, ax, ay):
    """Visible-normal sample wm ~ D_wo for ``u`` (N, 2) in [0, 1)."""
    _check(dist)
    if dist == "ggx":
        return sample_visible_ggx(wo, u, ax, ay)
    return sample_visible_beckmann(wo, u, ax, ay)


def visible_pdf(dist, wo, wm, ax, ay):
    """Density of :func:`sample_visible` in wm: D_wo(wm)."""
    return D_visible(dist, wo, wm, ax, ay)


def reflect(wo, wm):
    """Mirror wo about the microfacet normal wm: 2 (wo.wm) wm - wo."""
    c = np.einsum("ij,ij->i", wo, wm)
    return 2.0 * c[:, None] * wm - wo


# -- half-vector distributions of the classic models (isotropic, in the angle b of h) ----
# Each D below is normalised: int D(h) cos(b) dh = 1 over the hemisphere, so that
# D(h) cos(b) is the density of the sampler next to it (Walter et al. 2007, sec. 3.1).

def cos_theta_clamped(h):
    return np.clip(h[:, 2], 0.0, 1.0)


def beckmann_iso_D(h, m):
    """Isotropic Beckmann D = exp(-tan^2 b / m^2) / (pi m^2 cos^4 b) (``m`` scalar or (N,))."""
    return D("beckmann", h, m, m)


def cook_torrance_D(h, m):
    """Cook & Torrance 1982, their Beckmann distribution: exp(-(tan b/m)^2) / (4 m^2 cos^4 b).

    Equal to pi/4 times :func:`beckmann_iso_D`.
    """
    c = h[:, 2]
    up = c > 0
    cc = np.where(up, c * c, 1.0)
    s2 = np.maximum(0.0, h[:, 0] ** 2 + h[:, 1] ** 2)
    with np.errstate(divide="ignore", over="ignore", under="ignore", invalid="ignore"):
        d = np.exp(-s2 / (cc * m * m)) / (4.0 * m * m * cc * cc)
    return np.where(up & np.isfinite(d), d, 0.0)


def sample_beckmann_h(u, m):
    """h with density beckmann_iso_D(h) cos(b): tan^2 b = -m^2 ln(1 - u0), phi = 2 pi u1."""
    t2 = -(m * m) * np.log1p(-u[:, 0])
    return _from_tan2(t2, u[:, 1])


def trowbridge_reitz_D(h, m):
    """Trowbridge-Reitz (as in Blinn 1977) normalised: m^2 / (pi cos^4 b (m^2 + tan^2 b)^2).

    Blinn's (c^2 / (cos^2 b (c^2 - 1) + 1))^2 with c = m, times 1/(pi m^2); identical to
    isotropic GGX with alpha = m.
    """
    return D("ggx", h, m, m)


def sample_trowbridge_reitz_h(u, m):
    """h with density trowbridge_reitz_D(h) cos(b): tan^2 b = m^2 u0 / (1 - u0)."""
    t2 = (m * m) * u[:, 0] / (1.0 - u[:, 0])
    return _from_tan2(t2, u[:, 1])


def phong_exponent(m):
    """Blinn's cos^e exponent for roughness m: e = 2 / m^2 - 2 (Walter et al. 2007, sec. 5.2)."""
    return 2.0 / (m * m) - 2.0


def phong_D(h, e):
    """Normalised Blinn-Phong D = (e + 2) / (2 pi) cos^e b."""
    c = cos_theta_clamped(h)
    with np.errstate(under="ignore"):
        return np.where(h[:, 2] > 0, (e + 2.0) / (2.0 * np.pi) * c ** e, 0.0)


def sample_phong_h(u, e):
    """h with density phong_D(h) cos(b): cos b = (1 - u0)^(1 / (e + 2))."""
    c = (1.0 - u[:, 0]) ** (1.0 / (e + 2.0))
    s = np.sqrt(np.maximum(0.0, 1.0 - c * c))
    phi = 2.0 * np.pi * u[:, 1]
    return np.stack([s * np.cos(phi), s * np.sin(phi), c], axis=1)


def _from_tan2(t2, u1):
    c = 1.0 / np.sqrt(1.0 + t2)
    s = np.sqrt(np.maximum(0.0, 1.0 - c * c))
    # for large tan^2, sin from tan keeps precision
    s = np.where(t2 > 1.0, np.sqrt(t2) * c, s)
    phi = 2.0 * np.pi * u1
    return np.stack([s * np.cos(phi), s * np.sin(phi), c], axis=1)


_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)


class GaussianLobe:
    """Torrance-Sparrow's Gaussian in the angle b of h, normalised: D = C exp(-(b/m)^2).

    No closed form exists for C (the integral over the hemisphere ends at b = pi/2) or
    for the CDF of b, so both come from a table of the CDF built once per ``m`` with
    8-point Gauss-Legendre quadrature on 256 intervals of [0, b_max], b_max =
    min(pi/2, 9 m) (the mass beyond 9 m is below e^-81). Sampling inverts the CDF with
    Newton's method inside the table interval (same quadrature), to ~1e-14.
    """

    _cache: dict = {}

    def __new__(cls, m: float):
        m = float(m)
        if m not in cls._cache:
            obj = super().__new__(cls)
            obj._build(m)
            cls._cache[m] = obj
        return cls._cache[m]

    def _build(self, m):
        self.m = m
        self.b_max = min(np.pi / 2, 9.0 * m)
        self.nodes = np.linspace(0.0, self.b_max, 257)
        a, b = self.nodes[:-1], self.nodes[1:]
        part = self._integral(a, b)
        cdf = np.concatenate([[0.0], np.cumsum(part)])
        # 2 pi C * int exp(-b^2/m^2) cos b sin b db = 1
        self.total = cdf[-1]
        self.C = 1.0 / (2.0 * np.pi * self.total)
        self.cdf = cdf / self.total

    def _unnorm(self, b):
        with np.errstate(under="ignore"):
            return np.exp(-(b / self.m) ** 2) * np.cos(b) * np.sin(b)

    def _integral(self, a, b):
        """int_a^b exp(-t^2/m^2) cos t sin t dt, vectorised over intervals."""
        half = 0.5 * (b - a)
        mid = 0.5 * (b + a)
        t = mid[:, None] + half[:, None] * _GL_X[None, :]
        return half * (self._unnorm(t) @ _GL_W)

    def D(self, h):
        b = np.arctan2(np.sqrt(np.maximum(0.0, h[:, 0] ** 2 + h[:, 1] ** 2)), h[:, 2])
        with np.errstate(under="ignore"):
            return np.where(h[:, 2] > 0, self.C * np.exp(-(b / self.m) ** 2), 0.0)

    def sample_b(self, u):
        """Angle b with density 2 pi C exp(-b^2/m^2) cos b sin b, for uniforms ``u`` (N,)."""
        k = np.clip(np.searchsorted(self.cdf, u, side="right") - 1, 0, len(self.cdf) - 2)
        lo = self.nodes[k]
        hi = self.nodes[k + 1]
        target = (u - self.cdf[k]) * self.total  # unnormalised mass to cover inside the interval
        width = self.cdf[k + 1] - self.cdf[k]
        b = lo + (hi - lo) * np.where(width > 0, (u - self.cdf[k]) / np.where(width > 0, width, 1.0), 0.5)
        for _ in range(200):  # Newton halves the error per step from a poor start at tiny u
            g = self._integral(lo, b) - target
            d = self._unnorm(b)
            step = np.where(d > 0, g / np.where(d > 0, d, 1.0), 0.0)
            b_new = np.clip(b - step, lo, hi)
            done = np.all(np.abs(b_new - b) <= 1e-15 * np.maximum(b, 1e-300))
            b = b_new
            if done:
                break
        return b

    def sample_h(self, u):
        b = self.sample_b(u[:, 0])
        phi = 2.0 * np.pi * u[:, 1]
        s = np.sin(b)
        return np.stack([s * np.cos(phi), s * np.sin(phi), np.cos(b)], axis=1)


def v_cavity_G(wi, wo, h):
    """Torrance-Sparrow V-cavity G = min(1, 2 (n.h)(n.v)/(v.h), 2 (n.h)(n.l)/(v.h)) (Blinn 1977)."""
    vh = np.einsum("ij,ij->i", wo, h)
    pos = vh > 0
    vh = np.where(pos, vh, 1.0)
    g = np.minimum(1.0, np.minimum(2.0 * h[:, 2] * wo[:, 2] / vh, 2.0 * h[:, 2] * wi[:, 2] / vh))
    return np.where(pos, np.maximum(g, 0.0), 0.0)


# -- the models --------------------------------------------------------------------------------
ONE_MINUS = np.nextafter(1.0, 0.0)


def fresnel_of(fresnel):
    """The numpy reference of a :class:`brdf.models.optics.Fresnel`: F(cos) -> (N, C)."""
    if fresnel.table is not None:
        return lambda c: rfr.table(c, fresnel.table)
    return lambda c: rfr.exact(c, fresnel.eta, fresnel.k)


def _finite(x):
    return np.where(np.isfinite(x), x, 0.0)


class Microfacet:
    """f = F(wo.h) D(h) G1(wi) G1(wo) / (4 cos_i cos_o); visible-normal sampling."""

    def __init__(self, dist, ax, ay, fresnel, channels):
        self.dist, self.ax, self.ay, self.F, self.channels = dist, ax, ay, fresnel, channels

    def f(self, wi, wo):
        h, _ = rf.half_vector(wi, wo)
        d = D(self.dist, h, self.ax, self.ay)
        g = G_separable(self.dist, wi, wo, self.ax, self.ay, h)
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            s = _finite(d * g / (4.0 * wi[:, 2] * wo[:, 2]))
        return self.F(rf.dot(wo, h)) * s[:, None]

    def pdf(self, wi, wo):
        h, _ = rf.half_vector(wi, wo)
        c = rf.dot(wo, h)
        dv = D_visible(self.dist, wo, h, self.ax, self.ay)
        return np.where(c > 0, dv / (4.0 * np.where(c > 0, c, 1.0)), 0.0)

    def sample(self, wo, u):
        wm = sample_visible(self.dist, wo, u[:, 1:], self.ax, self.ay)
        wi = reflect(wo, wm)
        c = rf.dot(wo, wm)
        pos = (c > 0) & (wi[:, 2] > 0)
        dv = D_visible(self.dist, wo, wm, self.ax, self.ay)
        with np.errstate(over="ignore"):
            pdf = _finite(np.where(pos, dv / (4.0 * np.where(pos, c, 1.0)), 0.0))
        weight = self.F(c) * G1(self.dist, wi, self.ax, self.ay, wm)[:, None]  # F G1(wi)
        weight = np.where((pdf > 0)[:, None], weight, 0.0)
        return wi, pdf, weight


class Lobes:
    """diffuse / pi + ks D(h) G_V F(wo.h) / (4 cos_i cos_o), G_V the V-cavity; mixture sampling."""

    def __init__(self, diffuse, ks, D, sample_h, fresnel, channels):
        self.diffuse, self.ks, self.D, self.sample_h, self.F, self.channels = (
            diffuse, ks, D, sample_h, fresnel, channels)

    def f(self, wi, wo):
        h, _ = rf.half_vector(wi, wo)
        g = v_cavity_G(wi, wo, h)
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            s = _finite(self.ks * self.D(h) * g / (4.0 * wi[:, 2] * wo[:, 2]))
        return self.diffuse[None, :] / np.pi + self.F(rf.dot(wo, h)) * s[:, None]

    def p_spec(self, wo):
        s = self.ks * np.mean(self.F(wo[:, 2]), axis=1)
        tot = s + float(np.mean(self.diffuse))
        return np.where(tot > 0, s / np.where(tot > 0, tot, 1.0), 1.0)

    def pdf(self, wi, wo):
        h, _ = rf.half_vector(wi, wo)
        c = rf.dot(wo, h)
        pos = c > 0
        with np.errstate(over="ignore", invalid="ignore"):
            ps = _finite(np.where(pos, self.D(h) * cos_theta_clamped(h) / (4.0 * np.where(pos, c, 1.0)), 0.0))
        p = self.p_spec(wo)
        return p * ps + (1.0 - p) * wi[:, 2] / np.pi

    def sample(self, wo, u):
        p = self.p_spec(wo)
        spec = u[:, 0] < p
        u_lobe = np.minimum(u[:, 0] / np.where(p > 0, p, 1.0), ONE_MINUS)
        wi_s = reflect(wo, self.sample_h(u_lobe, u[:, 1:]))
        wi_d = rw.sample_cosine_hemisphere(u[:, 1:])
        wi = np.where(spec[:, None], wi_s, wi_d)
        up = wi[:, 2] > 0
        pdf = np.zeros(wo.shape[0])
        w = np.zeros((wo.shape[0], self.channels))
        if up.any():
            pdf[up] = self.pdf(wi[up], wo[up])
            ok = up & (pdf > 0) & np.isfinite(pdf)
            w[ok] = self.f(wi[ok], wo[ok]) * (wi[ok, 2] / pdf[ok])[:, None]
            pdf = np.where(ok, pdf, 0.0)
        return wi, pdf, w


def of_brdf(brdf):
    """The reference of a microfacet-family model built by the registry."""
    F = fresnel_of(brdf.fresnel)
    if brdf.name == "microfacet":
        return Microfacet(brdf.distribution.name, brdf.ax, brdf.ay, F, brdf.channels)
    if brdf.name == "cook-torrance":
        m, w = brdf.m, brdf.weights
        cum = np.cumsum(w)

        def d_mix(h):
            return sum(wj * beckmann_iso_D(h, mj) for mj, wj in zip(m, w))

        def sample_h(u_lobe, u2):
            j = np.minimum(np.searchsorted(cum, u_lobe, side="right"), m.size - 1)
            return sample_beckmann_h(u2, m[j])

        return Lobes(brdf.diffuse, brdf.ks, d_mix, sample_h, F, brdf.channels)
    if brdf.name == "blinn-torrance-sparrow":
        name, m = brdf.components[0].name, brdf.m
        if name == "gaussian":
            lobe = GaussianLobe(m)
            d, sample_h = lobe.D, (lambda u_lobe, u2: lobe.sample_h(u2))
        elif name == "trowbridge-reitz":
            d, sample_h = (lambda h: trowbridge_reitz_D(h, m)), (lambda u_lobe, u2: sample_trowbridge_reitz_h(u2, m))
        else:
            e = phong_exponent(m)
            d, sample_h = (lambda h: phong_D(h, e)), (lambda u_lobe, u2: sample_phong_h(u2, e))
        return Lobes(brdf.diffuse, brdf.ks, d, sample_h, F, brdf.channels)
    raise KeyError(brdf.name)
