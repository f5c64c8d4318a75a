"""RGL measured-material files (``.bsdf``, brdf.tabulate.rgl) against a reference reader.

The reference here is written from the format's description (docs/rgl-format.md: Dupuy and
Jakob 2018, and the fields as Mitsuba 3's ``measured`` plugin reads them), in slow numpy and
independently of the package: its own container parser and writer (``struct``), and its own
warp, defined by the bilinear density of each table, that density's CDFs integrated in closed
form cell by cell, and their inversion by bisection (the package inverts them with the
quadratic formula, as Mitsuba does). The files are written by the test: plausible synthetic
materials whose NDF, projected area, VNDF, luminance and spectra tables are computed from an
analytic GGX (isotropic, and anisotropic with each symmetry reduction), spectral and RGB,
with and without the ``jacobian`` flag. What is proven:

* the container reads what the reference writes and writes what the reference reads;
* the warp's sample, inverse and density equal the reference's, in and between parameter
  nodes;
* eval and pdf equal the reference's at random directions (RGB and per-wavelength channels),
  and f is the GGX the tables were made from, within the tables' interpolation error;
* sampling: chi-square against the pdf; pdf(sample) equals the sample's pdf; weight = f cos /
  pdf; the samples equal the reference sampler's for the same uniforms;
* malformed files (truncated, wrong dtypes and shapes, NaN, inconsistent isotropic and
  anisotropic fields, hostile sizes) raise ValueError naming the field, within bounded memory;
* Mitsuba 3's own ``measured`` plugin, where it is installed, gives the same eval and pdf;
* files written by brdf.tabulate.rgl.write (from an RGB, a spectral and an anisotropic GGX
  source) read back as their source within the format's interpolation error, are what the
  reference reads, pass chi-square, and load in Mitsuba (spectral files in its spectral
  variant, RGB files in its RGB variant).

Reciprocity is not asserted: the format's interpolation does not have it (the view direction
is a table parameter, the light is not).
"""

from __future__ import annotations

import math
import os
import struct
import tracemalloc

import numpy as np
import pytest

from brdf import models
from brdf.models import optics
from brdf.tabulate.rgl import tensor
from brdf.tabulate.rgl.model import RGLBRDF
from brdf.tabulate.rgl.warp import Marginal2D

from chi2 import chi2_test, sidak

# -- reference container (from the description: little-endian, aligned data) ----------------
CODES = {np.dtype("uint8"): 1, np.dtype("float32"): 10, np.dtype("float64"): 11, np.dtype("int32"): 6}
TYPES = {1: "<u1", 2: "<i1", 3: "<u2", 4: "<i2", 5: "<u4", 6: "<i4", 7: "<u8", 8: "<i8", 9: "<f2", 10: "<f4",
         11: "<f8"}


def ref_write(path, fields: dict, shapes: dict | None = None, codes: dict | None = None) -> None:
    """A tensor file of ``fields``; ``shapes`` / ``codes`` override what the header states."""
    shapes, codes = shapes or {}, codes or {}
    arrays = {k: np.frombuffer(v.encode(), np.uint8) if isinstance(v, str) else np.ascontiguousarray(v)
              for k, v in fields.items()}
    head = b"tensor_file\0" + bytes([1, 0]) + struct.pack("<I", len(arrays))
    entries = []
    for name, a in arrays.items():
        shape = shapes.get(name, a.shape)
        entries.append((name, a, shape, codes.get(name, CODES[a.dtype])))
    size = len(head) + sum(2 + len(n.encode()) + 2 + 1 + 8 + 8 * len(s) for n, _, s, _ in entries)
    offsets, pos = [], size
    for _, a, _, _ in entries:
        pos = (pos + 7) // 8 * 8
        offsets.append(pos)
        pos += a.nbytes
    out = bytearray(head)
    for (name, a, shape, code), off in zip(entries, offsets):
        out += struct.pack("<H", len(name.encode())) + name.encode() + struct.pack("<HBQ", len(shape), code, off)
        out += struct.pack(f"<{len(shape)}Q", *shape)
    for (_, a, _, _), off in zip(entries, offsets):
        out += bytes(off - len(out)) + a.astype(a.dtype.newbyteorder("<")).tobytes()
    with open(path, "wb") as f:
        f.write(out)


def ref_read(path) -> dict:
    with open(path, "rb") as f:
        data = f.read()
    assert data[:12] == b"tensor_file\0" and data[12:14] == bytes([1, 0])
    (n,) = struct.unpack_from("<I", data, 14)
    pos, out = 18, {}
    for _ in range(n):
        (ln,) = struct.unpack_from("<H", data, pos)
        name = data[pos + 2:pos + 2 + ln].decode()
        pos += 2 + ln
        ndim, code, off = struct.unpack_from("<HBQ", data, pos)
        pos += 11
        shape = struct.unpack_from(f"<{ndim}Q", data, pos)
        pos += 8 * ndim
        count = int(np.prod(shape))
        out[name] = np.frombuffer(data, TYPES[code], count, off).reshape(shape)
    return out


# -- reference warp (bilinear density, closed-form CDFs, bisection) -----------------------------
class RefWarp:
    """The density over [0, 1]^2 that a table (P, T, H, W) defines at parameters (phi, theta)."""

    def __init__(self, data, phi, theta):
        self.d = np.asarray(data, np.float64)
        self.phi, self.theta = np.asarray(phi, np.float64), np.asarray(theta, np.float64)
        p, t, h, w = self.d.shape
        self.h, self.w = h, w
        # every slice normalised so that its bilinear interpolant integrates to 1
        total = np.array([[self._integral(self.d[i, j]) for j in range(t)] for i in range(p)])
        self.d = self.d / total[:, :, None, None]
        # each row's integral over x (trapezoids: the interpolant is linear in x between nodes)
        self.rows = (self.d[..., 1:] + self.d[..., :-1]).sum(axis=-1) / (2 * (w - 1))

    @staticmethod
    def _integral(v):
        h, w = v.shape
        inner = (v[:-1, :-1] + v[1:, :-1] + v[:-1, 1:] + v[1:, 1:]) / 4.0
        return inner.sum() / ((h - 1) * (w - 1))

    @staticmethod
    def _axis(nodes, x):
        """(index (N,), weight of index + 1 (N,)) of x on the nodes, clamped to the ends."""
        if nodes.size == 1:
            return np.zeros(x.shape, int), np.zeros(x.shape)
        i = np.clip(np.searchsorted(nodes, x) - 1, 0, nodes.size - 2)
        t = np.clip((x - nodes[i]) / (nodes[i + 1] - nodes[i]), 0.0, 1.0)
        return i, t

    def corners(self, params):
        """The four (phi, theta) node pairs and weights around each row of params (N, 2)."""
        ip, tp = self._axis(self.phi, params[:, 0])
        it, tt = self._axis(self.theta, params[:, 1])
        dp = 1 if self.phi.size > 1 else 0
        dt = 1 if self.theta.size > 1 else 0
        return [(ip, it, (1 - tp) * (1 - tt)), (ip, it + dt, (1 - tp) * tt),
                (ip + dp, it, tp * (1 - tt)), (ip + dp, it + dt, tp * tt)]

    def _rows_at(self, v, y):
        """Each slice's values along x at height y: (N, W), from the tables v (N, H, W)."""
        yy = np.clip(y, 0, 1) * (self.h - 1)
        r = np.minimum(yy.astype(int), self.h - 2)
        t = (yy - r)[:, None]
        n = np.arange(v.shape[0])
        return (1 - t) * v[n, r] + t * v[n, r + 1]

    def _partial(self, g, x):
        """int_0^x of the piecewise-linear function with node values g (N, K) on [0, 1]."""
        k = g.shape[1]
        hx = 1.0 / (k - 1)
        xx = np.clip(x, 0, 1) * (k - 1)
        c = np.minimum(xx.astype(int), k - 2)
        t = xx - c
        n = np.arange(g.shape[0])
        trap = np.concatenate([np.zeros((g.shape[0], 1)), np.cumsum(hx * (g[:, 1:] + g[:, :-1]) / 2, axis=1)], axis=1)
        return trap[n, c] + hx * (g[n, c] * t + (g[n, c + 1] - g[n, c]) * t * t / 2)

    def density(self, x, y, params):
        out = 0.0
        for ip, it, w in self.corners(params):
            g = self._rows_at(self.d[ip, it], y)
            xx = np.clip(x, 0, 1) * (self.w - 1)
            c = np.minimum(xx.astype(int), self.w - 2)
            t = xx - c
            n = np.arange(g.shape[0])
            out = out + w * ((1 - t) * g[n, c] + t * g[n, c + 1])
        return out

    def cdf_y(self, y, params):
        """F_Y(y): the blended density's integral over [0, 1] x [0, y]."""
        return sum(w * self._partial(self.rows[ip, it], y) for ip, it, w in self.corners(params))

    def cdf_x(self, x, y, params):
        """F_X(x | y): the conditional CDF along x at height y."""
        num, den = 0.0, 0.0
        for ip, it, w in self.corners(params):
            g = self._rows_at(self.d[ip, it], y)
            num = num + w * self._partial(g, x)
            den = den + w * self._partial(g, np.ones(len(x)))
        return num / den

    def invert(self, xy, params):
        x, y = xy[:, 0], xy[:, 1]
        return (np.stack([self.cdf_x(x, y, params), self.cdf_y(y, params)], axis=1),
                self.density(x, y, params))

    def sample(self, u, params, iterations=60):
        lo, hi = np.zeros(len(u)), np.ones(len(u))
        for _ in range(iterations):  # y: F_Y(y) = u_y
            mid = (lo + hi) / 2
            below = self.cdf_y(mid, params) < u[:, 1]
            lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
        y = (lo + hi) / 2
        lo, hi = np.zeros(len(u)), np.ones(len(u))
        for _ in range(iterations):  # x: F_X(x | y) = u_x
            mid = (lo + hi) / 2
            below = self.cdf_x(mid, y, params) < u[:, 0]
            lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
        xy = np.stack([(lo + hi) / 2, y], axis=1)
        return xy, self.density(xy[:, 0], xy[:, 1], params)


def bilinear(table, x, y):
    """Plain bilinear interpolation of a 2D table (H, W) at (x, y) in [0, 1]^2, x along W."""
    h, w = table.shape
    xx, yy = np.clip(x, 0, 1) * (w - 1), np.clip(y, 0, 1) * (h - 1)
    c, r = np.minimum(xx.astype(int), w - 2), np.minimum(yy.astype(int), h - 2)
    tx, ty = xx - c, yy - r
    return ((1 - ty) * ((1 - tx) * table[r, c] + tx * table[r, c + 1])
            + ty * ((1 - tx) * table[r + 1, c] + tx * table[r + 1, c + 1]))


# -- reference BRDF (the format's definition, from the description) ----------------------------
def u_of(theta, phi):
    return np.sqrt(theta * 2 / np.pi), (phi + np.pi) / (2 * np.pi)


class RefRGL:
    """f, pdf and sampling of a file read by :func:`ref_read`, by the format's definition."""

    def __init__(self, path, wavelengths=None):
        a = ref_read(path)
        self.a = a
        self.iso = a["phi_i"].size <= 2
        self.red = 0 if self.iso else int(round(2 * np.pi / (a["phi_i"][-1] - a["phi_i"][0])))
        self.vndf = RefWarp(a["vndf"], a["phi_i"], a["theta_i"])
        self.lum = RefWarp(a["luminance"], a["phi_i"], a["theta_i"])
        self.jac = bool(a["jacobian"][0])
        self.spectral = "wavelengths" in a
        self.values = np.asarray(a["spectra" if self.spectral else "rgb"], np.float64)
        self.out_wl = wavelengths

    def fold(self, v, l):
        """The view direction into the stored phi_i range, the light with the same map."""
        v, l = v.copy(), l.copy()
        if self.red == 4:  # mirror in x and in y: v into x <= 0, y <= 0
            for axis in (0, 1):
                flip = np.signbit(v[:, axis]) == 0
                v[flip, axis] *= -1
                l[flip, axis] *= -1
        elif self.red == 2:  # rotation by pi: v into y <= 0
            flip = np.signbit(v[:, 1]) == 0
            v[flip, :2] *= -1
            l[flip, :2] *= -1
        return v, l

    def spectrum(self, s, params):
        """The stored values at the primary-square points s (N, 2), (N, L), interpolated in
        the view parameters."""
        out = 0.0
        for ip, it, w in self.vndf.corners(params):
            vals = np.stack([np.array([bilinear(self.values[ip[n], it[n], j], s[n, 0], s[n, 1])
                                       for j in range(self.values.shape[2])]) for n in range(len(s))])
            out = out + w[:, None] * vals
        return out

    def channels(self, spec):
        if not self.spectral:
            return spec
        lam = self.a["wavelengths"].astype(np.float64)
        if self.out_wl is not None:
            return np.stack([np.array([np.interp(x, lam, row) for x in self.out_wl]) for row in spec])
        grid, w = optics.spectral_weights()
        return np.stack([np.interp(grid, lam, row) for row in spec]) @ w

    def scale(self, u_m, v):
        if not self.jac:
            return np.ones(len(v))
        theta_v = np.arccos(np.clip(v[:, 2], -1, 1))
        ux, uy = u_of(theta_v, np.arctan2(v[:, 1], v[:, 0]))
        return bilinear(self.a["ndf"].astype(float), u_m[:, 0], u_m[:, 1]) / (
            4 * bilinear(self.a["sigma"].astype(float), ux, uy))

    def _half(self, l, v):
        m = l + v
        m /= np.linalg.norm(m, axis=1)[:, None]
        theta_m = np.arccos(np.clip(m[:, 2], -1, 1))
        phi_v = np.arctan2(v[:, 1], v[:, 0])
        phi_m = np.arctan2(m[:, 1], m[:, 0]) - (phi_v if self.iso else 0.0)
        ux, uy = u_of(theta_m, phi_m)
        return m, np.stack([ux, uy % 1.0], axis=1)

    def params(self, v):
        return np.stack([np.arctan2(v[:, 1], v[:, 0]), np.arccos(np.clip(v[:, 2], -1, 1))], axis=1)

    def eval_pdf(self, l, v):
        """(f (N, C), pdf (N,)) for unit l (light) and v (view) above the horizon."""
        v, l = self.fold(v, l)
        m, u_m = self._half(l, v)
        par = self.params(v)
        s, p_vndf = self.vndf.invert(u_m, par)
        f = self.channels(self.spectrum(s, par)) * (self.scale(u_m, v) / l[:, 2])[:, None]
        sin_m = np.linalg.norm(m[:, :2], axis=1)
        jac = np.maximum(2 * np.pi ** 2 * u_m[:, 0] * sin_m, 1e-6) * 4 * np.sum(v * m, axis=1)
        return np.maximum(f, 0.0), p_vndf * self.lum.density(s[:, 0], s[:, 1], par) / jac

    def sample(self, v, u):
        """(l, pdf) for uniforms u (N, 3) (u[:, 1:] used, as the package does)."""
        folded, _ = self.fold(v, v)
        par = self.params(folded)
        s, p_lum = self.lum.sample(np.stack([u[:, 2], u[:, 1]], axis=1), par)
        u_m, p_vndf = self.vndf.sample(s, par)
        theta_m = u_m[:, 0] ** 2 * np.pi / 2
        phi_m = (2 * u_m[:, 1] - 1) * np.pi + (par[:, 0] if self.iso else 0.0)
        m = np.stack([np.cos(phi_m) * np.sin(theta_m), np.sin(phi_m) * np.sin(theta_m), np.cos(theta_m)], axis=1)
        d = np.sum(folded * m, axis=1)
        l = 2 * d[:, None] * m - folded
        pdf = p_lum * p_vndf / (np.maximum(2 * np.pi ** 2 * u_m[:, 0] * np.sin(theta_m), 1e-6) * 4 * d)
        _, l = self.fold(v, l)  # back: the fold's sign flips are their own inverse
        return l, pdf


# -- synthetic materials from an analytic GGX --------------------------------------------------
def ggx_d(m, ax, ay):
    c2 = np.clip(m[..., 2], 1e-12, 1) ** 2
    e = (m[..., 0] / ax) ** 2 + (m[..., 1] / ay) ** 2
    return np.where(m[..., 2] > 0, 1.0 / (np.pi * ax * ay * (c2 + e) ** 2), 0.0)


def ggx_lambda(w, ax, ay):
    c2 = np.clip(w[..., 2], 1e-12, 1) ** 2
    a2t2 = ((w[..., 0] * ax) ** 2 + (w[..., 1] * ay) ** 2) / c2
    return 0.5 * (np.sqrt(1 + a2t2) - 1)


def rotate(w, angle):
    """w expressed in a frame rotated by ``angle`` about z (the GGX's own axes)."""
    c, s = np.cos(angle), np.sin(angle)
    out = w.copy()
    out[..., 0] = c * w[..., 0] + s * w[..., 1]
    out[..., 1] = -s * w[..., 0] + c * w[..., 1]
    return out


def f0(lam):
    """A smooth reflectance spectrum (nm -> [0.2, 0.9])."""
    return 0.55 + 0.35 * np.sin((np.asarray(lam) - 360.0) / 120.0)


class GGX:
    """Anisotropic GGX with a Schlick Fresnel of spectrum :func:`f0`, axes rotated by ``angle``:
    the analytic material the test files tabulate."""

    def __init__(self, ax, ay, angle=0.0):
        self.ax, self.ay, self.angle = ax, ay, angle

    def d(self, m):
        return ggx_d(rotate(m, self.angle), self.ax, self.ay)

    def lam(self, w):
        return ggx_lambda(rotate(w, self.angle), self.ax, self.ay)

    def sigma(self, w):
        """cos theta (1 + Lambda), written so that it stays exact at the horizon."""
        r = rotate(w, self.angle)
        return 0.5 * w[..., 2] + 0.5 * np.sqrt(w[..., 2] ** 2 + (r[..., 0] * self.ax) ** 2 + (r[..., 1] * self.ay) ** 2)

    def fresnel(self, lam, cos):
        return f0(lam) + (1 - f0(lam)) * (1 - np.clip(cos, 0, 1))[..., None] ** 5

    def f(self, l, v, lam):
        """f (N, L) without the cosine (height-correlated masking-shadowing)."""
        m = l + v
        m /= np.linalg.norm(m, axis=-1)[..., None]
        g2 = 1 / (1 + self.lam(l) + self.lam(v))
        ok = (l[..., 2] > 0) & (v[..., 2] > 0)
        val = self.d(m) * g2 / (4 * np.clip(l[..., 2], 1e-12, 1) * np.clip(v[..., 2], 1e-12, 1))
        return np.where(ok, val, 0.0)[..., None] * self.fresnel(lam, np.sum(l * m, axis=-1))


def direction(theta, phi):
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1)


def write_material(path, ggx: GGX, phi_i, n_theta=6, ndf_res=24, vndf_res=20, res=12, wavelengths=8,
                   jacobian=True, rgb=False, iso=None):
    """A ``.bsdf`` file tabulating ``ggx`` (see the module docstring); returns its arrays."""
    phi_i = np.asarray(phi_i, np.float64)
    iso = phi_i.size <= 2 if iso is None else iso
    theta_i = np.linspace(0, 1, n_theta) ** 2 * (np.pi / 2) * 0.999  # the u^2 spacing, below the horizon
    lam = np.linspace(360.0, 1000.0, wavelengths) if not rgb else np.array([450.0, 550.0, 650.0])
    # ndf and sigma on the u^2 grid of (theta, phi), x = theta along the last axis
    ux, uy = np.meshgrid(np.linspace(0, 1, ndf_res), np.linspace(0, 1, ndf_res))
    w_grid = direction(ux ** 2 * np.pi / 2, (2 * uy - 1) * np.pi)
    ndf = ggx.d(w_grid)
    sigma = ggx.sigma(w_grid)
    # vndf: the visible-normal density in the u coordinates of m, per view node
    P, T = phi_i.size, theta_i.size
    vx, vy = np.meshgrid(np.linspace(0, 1, vndf_res), np.linspace(0, 1, vndf_res))
    vndf = np.empty((P, T, vndf_res, vndf_res))
    for p in range(P):
        for t in range(T):
            v = direction(theta_i[t], phi_i[p])
            theta_m = vx ** 2 * np.pi / 2
            phi_m = (2 * vy - 1) * np.pi + (phi_i[p] if iso else 0.0)
            m = direction(theta_m, phi_m)
            dv = np.maximum(np.sum(m * v, axis=-1), 0) * ggx.d(m) / ggx.sigma(v)
            vndf[p, t] = dv * 2 * np.pi ** 2 * vx * np.sin(theta_m) + 1e-6
    vndf32 = vndf.astype(np.float32)
    # spectra and luminance on the primary square's grid: the GGX at the warped nodes
    warp = RefWarp(vndf32, phi_i.astype(np.float32), theta_i.astype(np.float32))
    sx, sy = np.meshgrid(np.linspace(0, 1, res), np.linspace(0, 1, res))
    s = np.stack([sx.ravel(), sy.ravel()], axis=1)
    spectra = np.empty((P, T, lam.size, res, res))
    for p in range(P):
        for t in range(T):
            par = np.tile([np.float32(phi_i[p]), np.float32(theta_i[t])], (len(s), 1)).astype(np.float64)
            u_m, _ = warp.sample(np.clip(s, 1e-9, 1 - 1e-9), par, iterations=40)
            theta_m = u_m[:, 0] ** 2 * np.pi / 2
            phi_m = (2 * u_m[:, 1] - 1) * np.pi + (phi_i[p] if iso else 0.0)
            m = direction(theta_m, phi_m)
            v = np.tile(direction(theta_i[t], phi_i[p]), (len(s), 1))
            l = 2 * np.sum(m * v, axis=1)[:, None] * m - v
            if jacobian:  # f cos / (D / (4 sigma)) = F G2 sigma(v) / cos(theta_v), no division by D
                g2 = np.where(l[:, 2] > 0, 1 / (1 + ggx.lam(l) + ggx.lam(v)), 0.0)
                value = ggx.fresnel(lam, np.sum(l * m, axis=1)) * (g2 * ggx.sigma(v) / v[:, 2])[:, None]
            else:
                value = ggx.f(l, v, lam) * np.maximum(l[:, 2], 0)[:, None]
            spectra[p, t] = value.T.reshape(lam.size, res, res)
    luminance = spectra.mean(axis=2) + 1e-4
    arrays = {"description": f"GGX {ggx.ax} x {ggx.ay} at {ggx.angle:g} rad (test material)",
              "phi_i": phi_i.astype(np.float32), "theta_i": theta_i.astype(np.float32),
              "ndf": ndf.astype(np.float32), "sigma": sigma.astype(np.float32), "vndf": vndf32,
              "luminance": luminance.astype(np.float32), "jacobian": np.array([int(jacobian)], np.uint8)}
    if rgb:
        arrays["rgb"] = spectra.astype(np.float32)
    else:
        arrays["wavelengths"] = lam.astype(np.float32)
        arrays["spectra"] = spectra.astype(np.float32)
    ref_write(path, arrays)
    return arrays


#: name -> (GGX, phi_i nodes, options): isotropic with one and two phi_i nodes, anisotropic
#: with each symmetry reduction (4: mirror-symmetric GGX; 2 and 1: GGX with rotated axes)
MATERIALS = {
    "iso1": (GGX(0.3, 0.3), [0.0], {}),
    "iso2-rgb": (GGX(0.4, 0.4), [-np.pi, np.pi], {"rgb": True}),
    "iso1-nojac": (GGX(0.35, 0.35), [0.0], {"jacobian": False}),
    "aniso4": (GGX(0.2, 0.45), np.linspace(-np.pi, -np.pi / 2, 4), {}),
    "aniso2": (GGX(0.25, 0.5, 0.5), np.linspace(-np.pi, 0, 5), {}),
    "aniso1": (GGX(0.3, 0.5, 0.5), np.linspace(-np.pi, np.pi, 7), {"n_theta": 5}),
}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rgl")
    cache = {}

    def get(name):
        if name not in cache:
            ggx, phi, opts = MATERIALS[name]
            path = folder / f"{name}.bsdf"
            write_material(path, ggx, phi, **opts)
            cache[name] = path
        return cache[name]

    return get


def random_pairs(n, seed, max_theta=80.0):
    rng = np.random.default_rng(seed)
    ct = np.cos(np.radians(max_theta))
    def one():
        z = rng.uniform(ct, 1, n)
        phi = rng.uniform(-np.pi, np.pi, n)
        r = np.sqrt(1 - z * z)
        return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    return one(), one()


# -- the container ---------------------------------------------------------------------------
def test_container_round_trips(tmp_path):
    rng = np.random.default_rng(0)
    fields = {"a": rng.random((3, 4)).astype(np.float32), "text": "héllo",
              "b": rng.integers(0, 9, (2, 1, 5)).astype(np.int32), "c": np.array([7], np.uint8),
              "d": rng.random(5)}
    tensor.write(tmp_path / "ours.t", fields)
    theirs = ref_read(tmp_path / "ours.t")
    assert set(theirs) == set(fields)
    for k, v in fields.items():
        want = np.frombuffer(v.encode(), np.uint8) if isinstance(v, str) else v
        np.testing.assert_array_equal(theirs[k], want)
    header = tensor.read_header(tmp_path / "ours.t")
    assert all(f.offset % 8 == 0 for f in header.values())
    ref_write(tmp_path / "ref.t", fields)
    header, ours = tensor.read(tmp_path / "ref.t")
    for k, v in fields.items():
        want = np.frombuffer(v.encode(), np.uint8) if isinstance(v, str) else v
        np.testing.assert_array_equal(ours[k], want)
        assert header[k].shape == want.shape
    assert not any(p.name.endswith(".tmp") for p in tmp_path.iterdir())


# -- the warp --------------------------------------------------------------------------------
@pytest.mark.parametrize("shape", [(1, 1, 5, 7), (3, 4, 6, 5)])
def test_warp_equals_reference(shape):
    rng = np.random.default_rng(sum(shape))
    data = rng.random(shape) + 0.05
    data[..., 0, :] *= 0.01  # a nearly empty row and a steep slope
    phi = np.sort(rng.uniform(-3, 3, shape[0])) if shape[0] > 1 else np.array([0.0])
    theta = np.sort(rng.uniform(0, 1.5, shape[1])) if shape[1] > 1 else np.array([0.0])
    ours, ref = Marginal2D(data, phi, theta), RefWarp(data, phi, theta)
    n = 400
    params = np.stack([rng.uniform(-3.5, 3.5, n), rng.uniform(-0.2, 1.7, n)], axis=1)
    params[:20] = np.stack([phi[rng.integers(0, phi.size, 20)], theta[rng.integers(0, theta.size, 20)]], axis=1)
    u = rng.random((n, 2))
    x, p = ours.sample(u, params)
    x_ref, p_ref = ref.sample(u, params)
    np.testing.assert_allclose(x, x_ref, atol=2e-5)
    np.testing.assert_allclose(p, ref.density(x[:, 0], x[:, 1], params), rtol=1e-9)
    np.testing.assert_allclose(p, p_ref, rtol=1e-3)
    back, p_back = ours.invert(x, params)
    back_ref, _ = ref.invert(x, params)
    np.testing.assert_allclose(back, back_ref, atol=1e-9)
    np.testing.assert_allclose(back, u, atol=2e-5)
    np.testing.assert_allclose(p_back, p, rtol=1e-9)
    np.testing.assert_allclose(ours.eval(x, params)[:, 0], p, rtol=1e-9)


def test_warp_density_integrates_to_one():
    rng = np.random.default_rng(5)
    w = Marginal2D(rng.random((2, 3, 4, 6)) + 0.1, [0.0, 1.0], [0.0, 0.5, 1.0])
    g = (np.arange(400) + 0.5) / 400
    x, y = np.meshgrid(g, g)
    pts = np.stack([x.ravel(), y.ravel()], axis=1)
    for par in ([0.3, 0.7], [-1.0, 2.0], [1.0, 0.25]):
        assert abs(w.eval(pts, np.array(par))[:, 0].mean() - 1.0) < 1e-4


# -- eval and pdf against the reference ----------------------------------------------------------
def assert_equals_reference(path, n, seed):
    """eval and pdf of the package equal the reference reader's at n random pairs."""
    ours, ref = RGLBRDF(path), RefRGL(path)
    l, v = random_pairs(n, seed)
    f_ref, p_ref = ref.eval_pdf(l, v)
    np.testing.assert_allclose(ours.eval(l, v), f_ref, rtol=1e-4, atol=1e-6 * f_ref.max())
    np.testing.assert_allclose(ours.pdf(l, v), p_ref, rtol=1e-4, atol=1e-6 * p_ref.max())
    assert ours.isotropic == ref.iso
    assert ours.reduction == ref.red


@pytest.mark.parametrize("name", list(MATERIALS))
def test_eval_pdf_equal_reference(files, name):
    assert_equals_reference(files(name), 150, 1)


@pytest.mark.parametrize("name", ["iso1", "aniso4"])
def test_wavelength_channels_equal_reference(files, name):
    path = files(name)
    wl = [400.0, 555.5, 700.0, 990.0]
    ours, ref = RGLBRDF(path, wavelengths=wl), RefRGL(path, wavelengths=wl)
    assert ours.channels == 4 and ours.wavelengths == wl
    l, v = random_pairs(100, 2)
    f_ref, _ = ref.eval_pdf(l, v)
    np.testing.assert_allclose(ours.eval(l, v), f_ref, rtol=1e-4, atol=1e-6 * f_ref.max())
    with pytest.raises(ValueError, match="wavelengths"):
        RGLBRDF(path, wavelengths=[300.0])


@pytest.mark.parametrize("name", ["iso1", "iso1-nojac", "aniso4", "aniso2"])
def test_f_is_the_tabulated_ggx(files, name):
    """f as the format defines it reproduces the GGX the tables were made from (within their
    interpolation error): the definition, the jacobian and the cosine are right."""
    ggx = MATERIALS[name][0]
    wl = [450.0, 600.0]
    b = RGLBRDF(files(name), wavelengths=wl)
    l, v = random_pairs(3000, 3, max_theta=70.0)
    want = ggx.f(l, v, np.array(wl))
    got = b.eval(l, v)
    lit = want[:, 0] > 0.05 * want[:, 0].max()
    rel = np.abs(got[lit] - want[lit]) / want[lit]
    assert np.median(rel) < 0.05, np.median(rel)


def test_reference_below_horizon_and_invalid_are_zero(files):
    b = RGLBRDF(files("aniso4"))
    wi = np.array([[0.1, 0.2, -0.5], [0.0, 0.0, 0.0], [np.nan, 0, 1], [0.3, 0.1, 0.9]])
    wo = np.array([[0.0, 0.3, 0.9], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.2, 0.1, -0.9]])
    assert np.all(b.eval(wi, wo) == 0) and np.all(b.pdf(wi, wo) == 0)


# -- sampling ----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(MATERIALS))
def test_sample_agrees_with_pdf_and_eval(files, name):
    b = RGLBRDF(files(name))
    rng = np.random.default_rng(4)
    _, v = random_pairs(4000, 5, max_theta=85.0)
    s = b.sample(v, rng.random((len(v), 3)))
    ok = s.pdf > 0
    assert ok.mean() > 0.8
    assert np.all(s.weight[~ok] == 0) and np.all(s.wi[ok, 2] > 0)
    np.testing.assert_allclose(b.pdf(s.wi[ok], v[ok]), s.pdf[ok], rtol=1e-4)
    f = b.eval(s.wi[ok], v[ok])
    np.testing.assert_allclose(s.weight[ok], f * (s.wi[ok, 2] / s.pdf[ok])[:, None], rtol=1e-4,
                               atol=1e-9 * s.weight[ok].max())


@pytest.mark.parametrize("name", ["iso1", "aniso4", "aniso2"])
def test_sample_equals_reference_sampler(files, name):
    path = files(name)
    b, ref = RGLBRDF(path), RefRGL(path)
    rng = np.random.default_rng(6)
    _, v = random_pairs(100, 7)
    u = rng.random((100, 3))
    s = b.sample(v, u)
    l_ref, p_ref = ref.sample(v, u)
    ok = (s.pdf > 0) & (l_ref[:, 2] > 0)
    np.testing.assert_allclose(s.wi[ok], l_ref[ok], atol=2e-4)
    np.testing.assert_allclose(s.pdf[ok], p_ref[ok], rtol=2e-3)


CHI2 = [(n, t, p) for n in ("iso1", "aniso4", "aniso2", "aniso1") for t, p in ((10.0, 30.0), (55.0, 130.0), (78.0, -60.0))]
LEVEL = sidak(0.01, len(CHI2))


@pytest.mark.parametrize("name, theta, phi", CHI2)
def test_chi2(files, name, theta, phi):
    b = RGLBRDF(files(name))
    wo = direction(np.radians(theta), np.radians(phi))
    r = chi2_test(b, wo, 100_000, res=(30, 30), seed=int(theta) + 3)
    assert r.passed(LEVEL), f"{name} at theta_o={theta}:\n" + r.report(LEVEL)


# -- the spec ------------------------------------------------------------------------------------
def test_spec(files):
    path = os.fspath(files("aniso4"))
    b = models.from_spec({"model": "rgl", "path": path})
    assert isinstance(b, RGLBRDF) and b.channels == 3 and not b.isotropic and b.reduction == 4
    assert b.spec == {"model": "rgl", "path": path}
    b = models.from_spec({"model": "rgl", "path": path, "wavelengths": [500, 600]})
    assert b.channels == 2 and b.spec["wavelengths"] == [500.0, 600.0]
    assert models.from_spec({"model": "rgl", "path": os.fspath(files("iso1"))}).isotropic
    with pytest.raises(ValueError, match="rgl.path"):
        models.from_spec({"model": "rgl", "path": path + ".missing"})
    with pytest.raises(ValueError, match="rgl.wavelengths"):
        models.from_spec({"model": "rgl", "path": os.fspath(files("iso2-rgb")), "wavelengths": [500]})


# -- malformed files ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def good(files):
    """The arrays of a valid anisotropic file (copies, to be spoiled)."""
    return {k: np.array(v) for k, v in ref_read(files("aniso4")).items()}


def _write(tmp_path, arrays, **kw):
    path = tmp_path / "bad.bsdf"
    ref_write(path, {k: (bytes(v).decode() if k == "description" else v) for k, v in arrays.items()}, **kw)
    return path


def _refused(path, field, *more):
    tracemalloc.start()
    try:
        with pytest.raises(ValueError) as e:
            RGLBRDF(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    msg = str(e.value)
    assert f"'{field}'" in msg or field in msg, msg
    for word in more:
        assert word in msg, msg
    assert peak < 4 * os.path.getsize(path) + (1 << 20), peak  # no allocation beyond the file's size
    return msg


def test_truncated(tmp_path, files):
    data = open(files("aniso4"), "rb").read()
    header = tensor.read_header(files("aniso4"))
    last = max(header.values(), key=lambda f: f.offset)
    for cut, field in ((10, "tensor"), (30, "field"), (last.offset + 5, last.name)):
        path = tmp_path / f"cut{cut}.bsdf"
        path.write_bytes(data[:cut])
        _refused(path, field, "truncated")


def test_hostile_sizes(tmp_path, good):
    # a field claiming 2^40 x ... elements: refused before any allocation
    huge = dict(good)
    _refused(_write(tmp_path, huge, shapes={"vndf": (1 << 40, 6, 20, 20)}), "vndf", "past the end")
    path = tmp_path / "many.bsdf"
    path.write_bytes(b"tensor_file\0" + bytes([1, 0]) + struct.pack("<I", 0xFFFFFFFF) + bytes(64))
    _refused(path, "fields")
    path.write_bytes(b"tensor_file\0" + bytes([1, 0]) + struct.pack("<I", 1) + struct.pack("<H", 60000) + bytes(20))
    _refused(path, "field 0", "truncated")
    path.write_bytes(b"not_a_tensor" + bytes(40))
    _refused(path, "tensor_file")


def test_wrong_dtypes(tmp_path, good):
    for name, dtype in (("vndf", np.float64), ("jacobian", np.int32), ("phi_i", np.float64)):
        bad = dict(good)
        bad[name] = good[name].astype(dtype)
        _refused(_write(tmp_path, bad), name, "dtype")
    _refused(_write(tmp_path, good, codes={"ndf": 200}), "ndf", "dtype")


def test_wrong_shapes(tmp_path, good):
    cases = {
        "vndf": good["vndf"][:, :-1],             # theta_i has one node more
        "luminance": good["luminance"][:-1],      # phi_i has one node more
        "spectra": good["spectra"][:, :, :-1],    # a wavelength short
        "ndf": good["ndf"][None],                 # three axes
        "sigma": good["sigma"][:1],               # one row: no bilinear patch
        "jacobian": np.array([1, 1], np.uint8),
    }
    for name, value in cases.items():
        bad = dict(good)
        bad[name] = np.ascontiguousarray(value)
        _refused(_write(tmp_path, bad), name)
    for missing in ("sigma", "spectra", "theta_i"):
        bad = {k: v for k, v in good.items() if k != missing}
        _refused(_write(tmp_path, bad), missing, "missing")


def test_bad_values(tmp_path, good):
    for name, index, value in (("vndf", (1, 2, 3, 4), np.nan), ("spectra", (0, 0, 1, 2, 2), np.inf),
                               ("ndf", (2, 2), np.nan), ("sigma", (0, 0), -1.0), ("luminance", (0, 0, 1, 1), -0.5)):
        bad = {k: v.copy() for k, v in good.items()}
        bad[name][index] = value
        _refused(_write(tmp_path, bad), name)
    bad = {k: v.copy() for k, v in good.items()}
    bad["vndf"][2, 3] = 0.0
    _refused(_write(tmp_path, bad), "vndf", "integrates to 0")
    bad = {k: v.copy() for k, v in good.items()}
    bad["theta_i"][[1, 2]] = bad["theta_i"][[2, 1]]
    _refused(_write(tmp_path, bad), "theta_i", "increasing")


def test_inconsistent_isotropy(tmp_path, good):
    bad = dict(good)
    bad["phi_i"] = np.linspace(-np.pi, -np.pi + 1.0, 4).astype(np.float32)  # 2 pi / 1 rad: no reduction
    _refused(_write(tmp_path, bad), "phi_i", "reduction")
    bad["phi_i"] = np.linspace(0.0, np.pi / 2, 4).astype(np.float32)  # a quarter, not where folds land
    _refused(_write(tmp_path, bad), "phi_i", "-pi")
    # an isotropic phi_i (one node) with anisotropic tables (four phi nodes)
    bad["phi_i"] = np.array([0.0], np.float32)
    _refused(_write(tmp_path, bad), "vndf", "phi_i has 1 nodes")


def test_bad_spec_file_is_a_value_error(tmp_path):
    path = tmp_path / "empty.bsdf"
    path.write_bytes(b"")
    with pytest.raises(ValueError, match="truncated"):
        models.from_spec({"model": "rgl", "path": os.fspath(path)})


# -- Mitsuba 3 as an independent check -----------------------------------------------------------
def _mitsuba(variant):
    mi = pytest.importorskip("mitsuba")
    try:
        mi.set_variant(variant)
    except (AttributeError, ImportError) as e:  # pragma: no cover - a build without the variant
        pytest.skip(f"mitsuba has no {variant} variant: {e}")
    return mi


@pytest.mark.parametrize("name", ["iso1", "iso1-nojac", "aniso4", "aniso2", "aniso1"])
def test_mitsuba_measured_plugin_agrees(files, name):
    """Mitsuba's ``measured`` plugin (scalar_spectral) on our test files: its eval (which
    includes the cosine of its outgoing direction, our wi) and pdf, with its si.wi our wo."""
    mi = _mitsuba("scalar_spectral")
    plugin = mi.load_dict({"type": "measured", "filename": os.fspath(files(name))})
    wl = [420.0, 515.0, 640.0, 760.0]
    ours = RGLBRDF(files(name), wavelengths=wl)
    ctx, si = mi.BSDFContext(), mi.SurfaceInteraction3f()
    si.wavelengths = wl
    l, v = random_pairs(200, 8, max_theta=85.0)
    f, p = ours.eval(l, v), ours.pdf(l, v)
    rng = np.random.default_rng(9)
    u = rng.random((len(v), 3))
    s = ours.sample(v, u)
    for j in range(len(v)):
        si.wi = mi.Vector3f(*v[j])
        got = np.array(plugin.eval(ctx, si, mi.Vector3f(*l[j])))
        np.testing.assert_allclose(got, f[j] * l[j, 2], rtol=2e-3, atol=1e-5 * max(f[j].max(), 1e-3))
        np.testing.assert_allclose(plugin.pdf(ctx, si, mi.Vector3f(*l[j])), p[j], rtol=2e-3, atol=1e-6)
        bs, weight = plugin.sample(ctx, si, 0.5, mi.Point2f(u[j, 1], u[j, 2]))
        if s.pdf[j] > 0 and bs.pdf > 0:
            np.testing.assert_allclose(np.array(bs.wo), s.wi[j], atol=1e-3)
            np.testing.assert_allclose(bs.pdf, s.pdf[j], rtol=5e-3)
            np.testing.assert_allclose(np.array(weight), s.weight[j], rtol=5e-3, atol=1e-5)


def test_mitsuba_rgb_file_agrees(files):
    mi = _mitsuba("scalar_rgb")
    path = files("iso2-rgb")
    plugin = mi.load_dict({"type": "measured", "filename": os.fspath(path)})
    ours = RGLBRDF(path)
    ctx, si = mi.BSDFContext(), mi.SurfaceInteraction3f()
    l, v = random_pairs(100, 10, max_theta=85.0)
    f, p = ours.eval(l, v), ours.pdf(l, v)
    for j in range(len(v)):
        si.wi = mi.Vector3f(*v[j])
        got = np.array(plugin.eval(ctx, si, mi.Vector3f(*l[j])))
        np.testing.assert_allclose(got, f[j] * l[j, 2], rtol=2e-3, atol=1e-5 * max(f[j].max(), 1e-3))
        np.testing.assert_allclose(plugin.pdf(ctx, si, mi.Vector3f(*l[j])), p[j], rtol=2e-3, atol=1e-6)


# -- writing ---------------------------------------------------------------------------------
#: sources written by brdf.tabulate.rgl.write (at reduced resolutions, to keep the test short):
#: RGB through the upsampling, spectral at their own wavelengths, isotropic and anisotropic
WRITE_SOURCES = {
    "ggx-cu": {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "ior": "Cu"},
    "ggx-cu-spectral": {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "ior": "Cu",
                        "wavelengths": [450.0, 550.0, 650.0, 750.0]},
    "ggx-al-aniso": {"model": "microfacet", "distribution": "ggx", "alpha_u": 0.2, "alpha_v": 0.4, "ior": "Al"},
}
#: max_error: the writer's own E check (2^15 pairs, grazing ones included) is over its default
#: at these resolutions; the tests below bound the round trip themselves
WRITE_RES = dict(theta_i=6, ndf_res=48, vndf_res=32, res=16, max_error=1.0)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    from brdf.tabulate.rgl import write

    folder = tmp_path_factory.mktemp("rgl-written")
    cache = {}

    def get(name, spectral=True):
        if (name, spectral) not in cache:
            path = folder / f"{name}{'' if spectral else '-rgb'}.bsdf"
            write.write(WRITE_SOURCES[name], path, spectral=spectral, **WRITE_RES)
            cache[name, spectral] = path
        return cache[name, spectral]

    return get


def test_upsampling_basis_reduces_to_the_unit_colours():
    from brdf.tabulate.rgl import write

    basis = write.upsampling_basis()
    grid, w = optics.spectral_weights()
    rgb = np.stack([np.interp(grid, write.UPSAMPLE_LAMBDA, row) for row in basis]) @ w
    np.testing.assert_allclose(rgb, np.eye(3), atol=1e-12)


@pytest.mark.parametrize("name, median, l1", [("ggx-cu", 0.01, 0.03), ("ggx-cu-spectral", 0.01, 0.03),
                                              ("ggx-al-aniso", 0.01, 0.04)])
def test_written_file_reads_back_as_its_source(written, name, median, l1):
    """Read back, the file is the source within the format's interpolation error (here at
    reduced resolutions): median relative error of the lit pairs and relative L1."""
    spec = WRITE_SOURCES[name]
    src = models.from_spec(spec)
    b = RGLBRDF(written(name), wavelengths=spec.get("wavelengths"))
    assert b.isotropic == src.isotropic and b.channels == src.channels and b.jacobian
    l, v = random_pairs(20000, 11, max_theta=75.0)
    f, g = b.eval(l, v), src.eval(l, v)
    lit = g[:, 1] > 0.02 * g[:, 1].max()
    assert np.median(np.abs(f[lit] - g[lit]) / g[lit]) < median
    assert np.abs(f - g).sum() / np.abs(g).sum() < l1


@pytest.mark.parametrize("name", list(WRITE_SOURCES))
def test_written_file_is_what_the_reference_reads(written, name):
    assert_equals_reference(written(name), 40, 12)


@pytest.mark.parametrize("name, theta", [("ggx-cu", 40.0), ("ggx-al-aniso", 65.0)])
def test_written_file_sampler_chi2(written, name, theta):
    b = RGLBRDF(written(name))
    r = chi2_test(b, direction(np.radians(theta), np.radians(20.0)), 100_000, res=(30, 30), seed=int(theta))
    assert r.passed(sidak(0.01, 2)), r.report(sidak(0.01, 2))


def test_rgb_file_holds_the_source_rgb(written):
    spectral, rgb = RGLBRDF(written("ggx-cu")), RGLBRDF(written("ggx-cu", spectral=False))
    assert not rgb.spectral and "wavelengths" not in tensor.read_header(written("ggx-cu", spectral=False))
    l, v = random_pairs(2000, 13)
    a, b = rgb.eval(l, v), spectral.eval(l, v)
    # the same RGB: through the upsampling and back, up to float32 and the clamp at 0
    assert np.abs(a - b).sum() / np.abs(a).sum() < 1e-3


def test_mitsuba_loads_written_files(written):
    mi = _mitsuba("scalar_spectral")
    wl = [450.0, 550.0, 650.0, 750.0]
    for name in WRITE_SOURCES:
        path = written(name)
        plugin = mi.load_dict({"type": "measured", "filename": os.fspath(path)})
        ours = RGLBRDF(path, wavelengths=wl)
        ctx, si = mi.BSDFContext(), mi.SurfaceInteraction3f()
        si.wavelengths = wl
        l, v = random_pairs(50, 14, max_theta=85.0)
        f = ours.eval(l, v)
        for j in range(len(v)):
            si.wi = mi.Vector3f(*v[j])
            got = np.array(plugin.eval(ctx, si, mi.Vector3f(*l[j])))
            np.testing.assert_allclose(got, f[j] * l[j, 2], rtol=2e-3, atol=1e-5 * max(f[j].max(), 1e-3))
    mi = _mitsuba("scalar_rgb")
    assert mi.load_dict({"type": "measured", "filename": os.fspath(written("ggx-cu", spectral=False))}) is not None



def test_the_writer_chooses_the_ndf_by_measured_error(tmp_path):
    """Oren-Nayar's retro-reflection peaks at grazing angles, so the power iteration's D
    parameterises it badly (E of 10^9 % read back); the writer measures that and keeps the
    uniform D instead. Checked on pairs independent of the writer's own."""
    from brdf.tabulate import metrics
    from brdf.tabulate.rgl import write

    spec = {"model": "oren-nayar", "albedo": 0.6, "sigma": 0.3}
    path = tmp_path / "clay.bsdf"
    measured = write.write(spec, path)
    e = metrics.projected_rmse(RGLBRDF(path), models.from_spec(spec), n=1 << 17, seed=99)
    assert e < 0.03 and measured < 0.03, (e, measured)
    assert "E " in RGLBRDF(path).description


def test_the_writer_refuses_a_source_it_cannot_hold(tmp_path):
    """A file whose measured E is over the limit is not written and leaves nothing behind
    (here a limit no file meets; the default, 10 %, refuses e.g. the catalog's plastic-red,
    docs/rgl-format.md)."""
    from brdf.tabulate.rgl import write

    spec = {"model": "oren-nayar", "albedo": 0.6, "sigma": 0.3}
    path = tmp_path / "x.bsdf"
    with pytest.raises(ValueError, match="over 0.001 %: no file written"):
        write.write(spec, path, max_error=1e-5)
    assert not path.exists() and os.listdir(tmp_path) == []
