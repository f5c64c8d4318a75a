"""numpy references of the empirical analytic models (the runtime's are compiled kernels,
:mod:`brdf.models.kernels.empirical`): eval, pdf and sample with the same uniforms.

Each function takes the model's parameters as the registry validated them (colors as
(C,) arrays) and unit, above-horizon directions (N, 3): the input handling of
:class:`brdf.models.base.BRDF` is :func:`brdf_pair` / :func:`brdf_sample` below, written
with numpy masks as the reference of the kernels' per-row branches.
"""

from __future__ import annotations

import numpy as np

import reference_frame as rf
import reference_warps as warps

ONE_MINUS = np.nextafter(1.0, 0.0)


class Reference:
    """A model's numpy formulas: ``f(wi, wo)`` (N, C), ``p_spec(wo)``, ``spec_pdf(wi, wo)``,
    ``spec_sample(wo, u2)``; diffuse lobe cosine-weighted."""

    channels: int

    def p_spec(self, wo):
        return np.zeros(wo.shape[0])

    def spec_pdf(self, wi, wo):
        return np.zeros(wi.shape[0])

    def pdf(self, wi, wo):
        p = self.p_spec(wo)
        with np.errstate(all="ignore"):
            ps = np.where(p > 0, self.spec_pdf(wi, wo), 0.0)
        return (1.0 - p) * warps.cosine_hemisphere_pdf(wi) + p * ps

    def sample(self, wo, u):
        """(wi, pdf, weight) of unit wo above the horizon and uniforms in [0, 1)."""
        spec = u[:, 0] < self.p_spec(wo)
        wi = warps.sample_cosine_hemisphere(u[:, 1:])
        if spec.any():
            wi[spec] = self.spec_sample(wo[spec], u[spec, 1:])
        up = wi[:, 2] > 0
        pdf = np.zeros(wo.shape[0])
        w = np.zeros((wo.shape[0], self.channels))
        if up.any():
            pdf[up] = self.pdf(wi[up], wo[up])
            with np.errstate(all="ignore"):
                w[up] = self.f(wi[up], wo[up]) * (wi[up, 2] / pdf[up])[:, None]
        good = (pdf > 0) & np.isfinite(pdf) & np.all(np.isfinite(w), axis=1)
        return wi, np.where(good, pdf, 0.0), np.where(good[:, None], w, 0.0)


class Lambert(Reference):
    def __init__(self, albedo):
        self.albedo = np.asarray(albedo, dtype=np.float64)
        self.channels = self.albedo.size

    def f(self, wi, wo):
        return np.broadcast_to(self.albedo / np.pi, (wi.shape[0], self.channels))


class _Lobes(Reference):
    """Diffuse kd/pi plus ks times a specular lobe; constant lobe probability."""

    def __init__(self, kd, ks, albedo_per_ks=1.0):
        self.kd = np.asarray(kd, dtype=np.float64)
        self.ks = np.asarray(ks, dtype=np.float64)
        self.channels = max(self.kd.size, self.ks.size)
        w_d, w_s = float(np.mean(self.kd)), float(np.mean(self.ks)) * albedo_per_ks
        self._p = w_s / (w_d + w_s) if w_d + w_s > 0 else 0.5

    def p_spec(self, wo):
        return np.full(wo.shape[0], self._p)

    def f(self, wi, wo):
        return self.kd / np.pi + self.lobe(wi, wo)[:, None] * self.ks


class Phong(_Lobes):
    """``phong`` (normalized=False) and ``phong-normalized``."""

    def __init__(self, kd, ks, n, normalized):
        self.n = float(n)
        self.scale = (self.n + 2.0) / (2 * np.pi) if normalized else 1.0
        super().__init__(kd, ks, 1.0 if normalized else 2 * np.pi / (self.n + 2.0))

    def lobe(self, wi, wo):
        c = rf.dot(rf.reflect(wi), wo)
        pos = c > 0
        return self.scale * np.where(pos, np.power(np.where(pos, c, 1.0), self.n), 0.0)

    def spec_sample(self, wo, u2):
        return warps.sample_power_cosine_about(u2, self.n, rf.reflect(wo))

    def spec_pdf(self, wi, wo):
        return warps.power_cosine_about_pdf(wi, rf.reflect(wo), self.n)


class BlinnPhong(_Lobes):
    def __init__(self, kd, ks, n):
        self.n = float(n)
        super().__init__(kd, ks)

    def lobe(self, wi, wo):
        h, _ = rf.half_vector(wi, wo)
        return (self.n + 8.0) / (8 * np.pi) * np.power(h[:, 2], self.n)

    def spec_sample(self, wo, u2):
        return warps.reflect_about(wo, warps.sample_power_cosine(u2, self.n))

    def spec_pdf(self, wi, wo):
        h, _ = rf.half_vector(wi, wo)
        return warps.half_to_incident_pdf(warps.power_cosine_pdf(h[:, 2], self.n), rf.dot(wo, h))


class Ward(_Lobes):
    def __init__(self, rho_d, rho_s, alpha_x, alpha_y):
        self.ax, self.ay = float(alpha_x), float(alpha_y)
        super().__init__(rho_d, rho_s)

    def lobe(self, wi, wo):
        h = wi + wo
        hz = np.maximum(h[:, 2], 1e-140)
        tx, ty = h[:, 0] / hz, h[:, 1] / hz
        q = (tx / self.ax) ** 2 + (ty / self.ay) ** 2
        return (1.0 + tx * tx + ty * ty) * np.exp(-q) / (hz * hz) / (np.pi * self.ax * self.ay)

    def spec_sample(self, wo, u2):
        return warps.reflect_about(wo, warps.sample_ward_half(u2, self.ax, self.ay))

    def spec_pdf(self, wi, wo):
        h, _ = rf.normalize(wi + wo)
        return warps.half_to_incident_pdf(warps.ward_half_pdf(h, self.ax, self.ay), rf.dot(wo, h))


class AshikhminShirley(Reference):
    def __init__(self, rd, rs, nu, nv):
        self.rd = np.asarray(rd, dtype=np.float64)
        self.rs = np.asarray(rs, dtype=np.float64)
        self.nu, self.nv = float(nu), float(nv)
        self.channels = max(self.rd.size, self.rs.size)

    def f(self, wi, wo):
        h, _ = rf.half_vector(wi, wo)
        kh = rf.dot(wi, h)
        e = warps.anisotropic_power_exponent(h, self.nu, self.nv)
        den = np.maximum(kh * np.maximum(wi[:, 2], wo[:, 2]), 1e-290)
        spec = np.sqrt((self.nu + 1.0) * (self.nv + 1.0)) / (8 * np.pi) * np.power(h[:, 2], e) / den
        c = np.clip(kh, 0.0, 1.0)[:, None]
        f_s = spec[:, None] * (self.rs + (1.0 - self.rs) * (1.0 - c) ** 5)
        g = (1.0 - (1.0 - 0.5 * wi[:, 2]) ** 5) * (1.0 - (1.0 - 0.5 * wo[:, 2]) ** 5)
        return f_s + (28.0 / (23.0 * np.pi)) * self.rd * (1.0 - self.rs) * g[:, None]

    def p_spec(self, wo):
        w_d = float(np.mean(self.rd * (1.0 - self.rs)))
        rs = float(np.mean(self.rs))
        w_s = rs + (1.0 - rs) * np.clip(1.0 - wo[:, 2], 0.0, 1.0) ** 5
        tot = w_d + w_s
        return np.where(tot > 0, w_s / np.where(tot > 0, tot, 1.0), 0.5)

    def spec_pdf(self, wi, wo):
        h, _ = rf.half_vector(wi, wo)
        p_h = warps.anisotropic_power_cosine_pdf(h, self.nu, self.nv)
        return warps.half_to_incident_pdf(p_h, rf.dot(wo, h))

    def spec_sample(self, wo, u2):
        return warps.reflect_about(wo, warps.sample_anisotropic_power_cosine(u2, self.nu, self.nv))


class OrenNayar(Reference):
    def __init__(self, albedo, sigma):
        self.rho = np.asarray(albedo, dtype=np.float64)
        self.channels = self.rho.size
        s = float(sigma) ** 2
        self.c1 = 1.0 - 0.5 * s / (s + 0.33)
        self.b = 0.45 * s / (s + 0.09)
        self.c3 = 0.125 * s / (s + 0.09)
        self.k2 = 0.17 * s / (s + 0.13)

    def f(self, wi, wo):
        si = np.hypot(wi[:, 0], wi[:, 1])
        so = np.hypot(wo[:, 0], wo[:, 1])
        th_i = np.arctan2(si, wi[:, 2])
        th_o = np.arctan2(so, wo[:, 2])
        alpha = np.maximum(th_i, th_o)
        beta = np.minimum(th_i, th_o)
        ss = si * so
        pos = ss > 1e-300
        cphi = np.where(pos, (wi[:, 0] * wo[:, 0] + wi[:, 1] * wo[:, 1]) / np.where(pos, ss, 1.0), 0.0)
        cphi = np.clip(cphi, -1.0, 1.0)
        near_i = th_i <= th_o
        tan_b = np.where(near_i, si, so) / np.maximum(np.where(near_i, wi[:, 2], wo[:, 2]), 1e-150)
        b2 = 2.0 * beta / np.pi
        c2 = self.b * np.where(cphi >= 0, np.sin(alpha), np.sin(alpha) - b2**3)
        c3 = self.c3 * (4.0 * alpha * beta / np.pi**2) ** 2
        direct = self.c1 + cphi * c2 * tan_b + (1.0 - np.abs(cphi)) * c3 * np.tan(0.5 * (alpha + beta))
        inter = self.k2 * (1.0 - cphi * b2**2)
        f = (self.rho / np.pi) * direct[:, None] + (self.rho**2 / np.pi) * inter[:, None]
        return np.maximum(f, 0.0)


def of_brdf(brdf) -> Reference:
    """The reference of a model built by the registry, from its validated parameters."""
    name = brdf.name
    if name == "lambert":
        return Lambert(brdf.albedo_)
    if name in ("phong", "phong-normalized"):
        return Phong(brdf.kd, brdf.ks, brdf.n, name == "phong-normalized")
    if name == "blinn-phong":
        return BlinnPhong(brdf.kd, brdf.ks, brdf.n)
    if name == "ward":
        return Ward(brdf.rho_d, brdf.rho_s, brdf.alpha_x, brdf.alpha_y)
    if name == "ashikhmin-shirley":
        return AshikhminShirley(brdf.rd, brdf.rs, brdf.nu, brdf.nv)
    if name == "oren-nayar":
        return OrenNayar(brdf.rho, brdf.sigma)
    raise KeyError(name)


# -- the input handling of brdf.models.base.BRDF, with numpy masks ---------------------------
def brdf_pair(ref: Reference, wi, wo):
    """(f (N, C), pdf (N,)) of raw (wi, wo): normalised, 0 on invalid/below-horizon pairs."""
    ui, uo, ok = rf.prepare_pair(wi, wo)
    f = np.zeros((ui.shape[0], ref.channels))
    p = np.zeros(ui.shape[0])
    if ok.any():
        f[ok] = ref.f(ui[ok], uo[ok])
        p[ok] = ref.pdf(ui[ok], uo[ok])
    return f, p


def brdf_sample(ref: Reference, wo, u):
    """(wi, pdf, weight) of raw (wo, u): invalid rows give wi = +z, pdf 0, weight 0."""
    wo, u = np.broadcast_arrays(np.asarray(wo, dtype=np.float64), np.asarray(u, dtype=np.float64))
    uo, okw = rf.normalize(wo)
    finite = np.all(np.isfinite(u), axis=1)
    uc = np.clip(np.where(finite[:, None], u, 0.0), 0.0, ONE_MINUS)
    ok = okw & finite & (uo[:, 2] > 0)
    n = wo.shape[0]
    wi = np.tile([0.0, 0.0, 1.0], (n, 1))
    pdf = np.zeros(n)
    w = np.zeros((n, ref.channels))
    if ok.any():
        wi[ok], pdf[ok], w[ok] = ref.sample(uo[ok], uc[ok])
    return wi, pdf, w
