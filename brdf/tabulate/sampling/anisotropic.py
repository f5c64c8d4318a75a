"""Importance sampling of anisotropic BRDFs, guided by any BRDF's ``eval``.

The sampler of 4D (anisotropic) half-angle tables, written for any BRDF whose vectorised
``eval`` it may call while it builds: a table is one such BRDF, the analytic anisotropic
models (anisotropic GGX, Ward, Ashikhmin-Shirley) are others. It extends the 3D table sampler
(:mod:`brdf.tabulate.sampling.sampler`) from slices over theta_o to a grid of view nodes
over (theta_o, phi_o), and reuses its kernels for everything within a node.

Parameters
----------
==========  ==============================================================  ====  =========  ==========
name        meaning                                                         unit  range      default
==========  ==============================================================  ====  =========  ==========
n_theta_o   rows of view nodes in theta_o (0 to ``THETA_O_MAX``)            --    >= 2       16
n_phi_o     columns of view nodes in phi_o (over [0, 2 pi), or [0, pi/2]    --    >= 2       16 (5)
            with ``symmetry="orthotropic"``, ends included)
n_v         cells of the v = 1 - cos theta_h grid (sqrt-spaced theta_h)     --    >= 2       64
n_phi       cells of the phi_h grid over [0, 2 pi] (not mirrored)           --    >= 4       96
defensive   fraction eps of cosine-weighted samples mixed in                --    [0, 1)     0.02
symmetry    "general", or "orthotropic" (f even in x and in y)              --               "general"
==========  ==============================================================  ====  =========  ==========

``resolution`` is the tuple (n_theta_o, n_phi_o, n_v, n_phi). The default is sized by the
guide's needs on the three anisotropic materials of the tests (anisotropic GGX alpha
0.1 / 0.4, Ward brushed steel, Ashikhmin-Shirley satin): the efficiency E[w]^2 / E[w^2] of
their worst view, a grazing one, is set by the phi_o spacing (it drops by about 0.04 from
16 to 12 columns), while n_v beyond 64 and n_phi beyond 96 gain nothing measurable
(figures in docs/sampling.md). The orthotropic fold keeps the same 22.5 deg phi_o spacing
with 5 columns over the quadrant, and so the same density in a third of the memory.

Method
------
Without isotropy the distribution of wi given wo depends on both theta_o and phi_o, and the
half vector is described in the surface frame itself (phi_h from the tangent +x, over
[0, 2 pi): no mirror in phi_h, since the material's axes, not wo's plane, orient the lobe).
As in the 3D sampler, the target density over h of a view is

    g(h) = Y(f(wi, wo)) cos(theta_i) 4 (wo.h),     wi = 2 (wo.h) h - wo

(Y the luminance; dwi = 4 (wo.h) dwh, Walter et al. 2007, eq. 14; 0 where wi is below the
horizon), over the equal-area coordinates (v, phi_h) = (1 - cos theta_h, phi_h) on a grid
with v nodes at theta_h = pi/2 (i / n_v)^2 and uniform phi_h nodes over [0, 2 pi]. At every
view node, g is evaluated at the grid's vertices with ``brdf.eval`` (float64, in chunks),
interpolated bilinearly and normalised: a piecewise-bilinear density F_n(v, phi_h), sampled
exactly by the 3D sampler's per-slice sampler (:func:`.kernels._sample_half`). A node whose
g vanishes everywhere holds the half-vector form of the cosine distribution instead.

View nodes: rows theta_o^s at the 3D sampler's slice angles (:func:`.sampler.slice_angles`,
denser towards grazing, up to ``THETA_O_MAX``), columns phi_o^k uniform. A view between
nodes is the stochastic bilinear blend of its four neighbours: with t linear in cos theta_o
between rows (as the 3D sampler's slices) and tq linear in phi_o between columns, row s + 1
is chosen with probability t and column k + 1 with probability tq (from what is left of
u[:, 0]); the density is the same mixture of the four nodes' densities, so it stays exact.
Beyond the last row the last row is used alone; at theta_o = 0 (phi_o undefined) phi_o = 0
(the nodes of row 0 are one view and hold the same density). The solid-angle density is

    pdf(wi) = (1 - eps) F(v, phi_h) / (2 |wi + wo|) + eps cos(theta_i) / pi

where F is the blend of the four nodes' densities at h (F is a density over h and
wo.h = |wi + wo| / 2), and eps the defensive cosine fraction (Hesterberg's defensive mixture:
the weight stays below pi f / eps where the grid misses reflectance). ``sample`` evaluates
that expression at the point of the grid it sampled (for a cosine sample, at the direction),
so ``pdf(sample.wi) == sample.pdf`` to rounding (the bilinear density is continuous; 3e-11
relative at most, measured), without recomputing the half vector's angles.

Orthotropic fold: for a material even in x and in y (f(Mx wi, Mx wo) = f(wi, wo) with
Mx = diag(-1, 1, 1), and likewise My: brushed metals, satin, one-dimensional grooves, every
anisotropic model with axes along x and y), wo is mirrored into the quadrant phi_o in
[0, pi/2], sampled there, and wi mirrored back; the pdf of (wi, wo) is that of the mirrored
pair. Mirrors keep solid angle, so the pdf stays exact for any material; the fold only
saves memory (columns over a quarter of the circle), and it is refused for a BRDF that is
not symmetric (asymmetry measured on random pairs, :func:`asymmetry`), whose efficiency it
would lose. Reciprocity does not fold a sampler conditioned on wo.

Known limits
------------
The view nodes resolve the dependence on wo piecewise linearly: where a lobe is cut by the
horizon (grazing views of a wide lobe) the cut moves between nodes, and the blend loses
the samples the neighbours send below the horizon (failed samples, pdf 0). The grid resolves
g down to its cell size, as in the 3D sampler; phi_h cells are uniform, so a lobe far
narrower in phi_h than 2 pi / n_phi (at large theta_h) is seen only through its vertices.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from brdf.models import frame
from brdf.models.base import BRDF, Sample

from . import kernels as sk
from . import kernels4d as k4
from .sampler import (DEFENSIVE, THETA_O_MAX, _check_rows, _rows, index_dtype, luminance_weights,
                      slice_angles, slice_table, v_nodes)

DEFAULT_RESOLUTION = (16, 16, 64, 96)
DEFAULT_RESOLUTION_ORTHOTROPIC = (16, 5, 64, 96)
SYMMETRIES = ("general", "orthotropic")
#: largest asymmetry (:func:`asymmetry`) an orthotropic fold accepts
ASYMMETRY_TOLERANCE = 1e-4
#: rows per ``brdf.eval`` call of the build
EVAL_CHUNK = 1 << 18

__all__ = ["AnisotropicSampling", "GuidedBRDF", "build", "asymmetry", "phi_o_nodes",
           "DEFAULT_RESOLUTION", "DEFAULT_RESOLUTION_ORTHOTROPIC", "THETA_O_MAX"]


def phi_o_nodes(n: int, symmetry: str = "general") -> np.ndarray:
    """phi_o of the ``n`` columns: 2 pi k / n (periodic), or pi/2 k / (n - 1) (orthotropic)."""
    if symmetry == "orthotropic":
        return 0.5 * np.pi * np.arange(n) / (n - 1)
    return 2.0 * np.pi * np.arange(n) / n


def asymmetry(brdf, pairs: int = 4096, seed: int = 0) -> float:
    """Largest |f(M wi, M wo) - f(wi, wo)| over random pairs above the horizon and the two
    mirrors M = diag(-1, 1, 1), diag(1, -1, 1), relative to the largest f of the pairs
    (0 for a material even in x and in y; 0 when f vanishes on every pair)."""
    from brdf.models import warps

    rng = np.random.default_rng(seed)
    wi = warps.sample_cosine_hemisphere(rng.random((pairs, 2)))
    wo = warps.sample_cosine_hemisphere(rng.random((pairs, 2)))
    f = np.asarray(brdf.eval(wi, wo), dtype=np.float64)
    scale = float(np.max(np.abs(f))) if f.size else 0.0
    if not scale > 0.0:
        return 0.0
    worst = 0.0
    for m in (np.array([-1.0, 1.0, 1.0]), np.array([1.0, -1.0, 1.0])):
        g = np.asarray(brdf.eval(wi * m, wo * m), dtype=np.float64)
        worst = max(worst, float(np.max(np.abs(g - f))))
    return worst / scale


@dataclass
class AnisotropicSampling:
    """View nodes of piecewise-bilinear half-vector densities of one BRDF (see module doc;
    array layout in :mod:`brdf.tabulate.sampling.kernels4d`)."""

    theta_o: np.ndarray   # (S,) theta_o of the rows
    phi_o: np.ndarray     # (P,) phi_o of the columns
    SN: np.ndarray        # (S, 2) cos theta_o of the rows, inverse steps
    SG: np.ndarray        # index table of the rows over cos theta_o
    VN: np.ndarray        # (n_v + 1, 2) v nodes, inverse cell widths
    FC: np.ndarray        # (S P, n_v + 1, n_phi + 1, 2) running integrals over phi_h, densities
    T: np.ndarray         # (S P, n_v + 1) the rows' totals
    M: np.ndarray         # (S P, n_v + 1) running integrals over v
    GV: np.ndarray        # (S P, n_v) index tables of M
    GP: np.ndarray        # (S P, n_v + 1, n_phi) index tables of the rows
    CS: np.ndarray        # (n_phi + 1, 2) cos, sin of the phi_h nodes
    defensive: float
    symmetry: str
    build_seconds: float = 0.0
    #: nodes with no reflectance at all, which hold the cosine distribution instead
    empty_nodes: int = 0

    @property
    def resolution(self) -> tuple[int, int, int, int]:
        return len(self.theta_o), len(self.phi_o), self.FC.shape[1] - 1, self.FC.shape[2] - 1

    @property
    def nbytes(self) -> int:
        return int(sum(a.nbytes for a in (self.theta_o, self.phi_o, self.SN, self.SG, self.VN, self.FC,
                                          self.T, self.M, self.GV, self.GP, self.CS)))

    def sample(self, wo, u) -> tuple[np.ndarray, np.ndarray]:
        """``(wi (N, 3), pdf (N,))`` for raw ``wo`` and uniforms ``u`` (N, 3) (either may be
        one row); wi = +z and pdf 0 for invalid input and failed samples."""
        wo = _rows(frame.as_directions(wo), "wo")
        u = _rows(u, "u")
        _check_rows(wo, u, "wo", "u")
        return k4.sample_directions(wo, u, self.SN, self.SG, self.VN, self.FC, self.T, self.M,
                                    self.GV, self.GP, self.CS, len(self.phi_o),
                                    self.symmetry == "orthotropic", self.defensive)

    def pdf(self, wi, wo) -> np.ndarray:
        """Solid-angle density of :meth:`sample` at raw pairs (wi, wo), (N,)."""
        wi = _rows(frame.as_directions(wi), "wi")
        wo = _rows(frame.as_directions(wo), "wo")
        _check_rows(wi, wo, "wi", "wo")
        return k4.pdf_directions(wi, wo, self.SN, self.SG, self.VN, self.FC, len(self.phi_o),
                                 self.symmetry == "orthotropic", self.defensive)


def _resolution(resolution, symmetry):
    if resolution is None:
        resolution = DEFAULT_RESOLUTION_ORTHOTROPIC if symmetry == "orthotropic" else DEFAULT_RESOLUTION
    try:
        res = tuple(int(r) for r in resolution)
    except (TypeError, ValueError):
        raise ValueError(f"sampling resolution {resolution!r}: expected (n_theta_o, n_phi_o, n_v, n_phi)")
    if len(res) != 4 or res[0] < 2 or res[1] < 2 or res[2] < 2 or res[3] < 4:
        raise ValueError(f"sampling resolution {resolution!r}: (n_theta_o, n_phi_o, n_v, n_phi) with"
                         " n_theta_o, n_phi_o, n_v >= 2 and n_phi >= 4")
    return res


def _half_vectors(n_v, n_phi):
    """Unit half vectors at the grid's vertices, (n_v + 1, n_phi + 1, 3)."""
    th = 0.5 * np.pi * (np.arange(n_v + 1) / n_v) ** 2
    phi = 2.0 * np.pi * np.arange(n_phi + 1) / n_phi
    st = np.sin(th)[:, None]
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.broadcast_to(np.cos(th)[:, None], (n_v + 1, n_phi + 1))],
                    axis=-1)


def _vertex_values(brdf, views, h, lum):
    """g(h) (Y(f) cos theta_i 4 (wo.h)) and the cosine's own (1/pi instead of Y(f)) at every
    vertex ``h`` (V, 3) of every view (N, 3): two (N, V) arrays, 0 where wi is below the horizon."""
    nv = h.shape[0]
    g = np.zeros((len(views), nv))
    lam = np.zeros((len(views), nv))
    per = max(1, EVAL_CHUNK // nv)
    for a in range(0, len(views), per):
        wo = views[a:a + per]
        d = wo @ h.T                                       # (n, V) wo.h
        wi = 2.0 * d[:, :, None] * h[None] - wo[:, None]   # mirror of wo about h
        jac = wi[:, :, 2] * 4.0 * d
        ok = (d > 0.0) & (wi[:, :, 2] > 0.0)
        rows = np.flatnonzero(ok)
        if not len(rows):
            continue
        wo_rows = np.broadcast_to(wo[:, None], wi.shape).reshape(-1, 3)[rows]
        f = np.asarray(brdf.eval(wi.reshape(-1, 3)[rows], wo_rows), dtype=np.float64)
        y = np.maximum(np.nan_to_num(f @ lum, nan=0.0, posinf=0.0, neginf=0.0), 0.0)
        flat_g = np.zeros(ok.size)
        flat_l = np.zeros(ok.size)
        flat_g[rows] = y * jac.ravel()[rows]
        flat_l[rows] = jac.ravel()[rows] / np.pi
        g[a:a + per] = flat_g.reshape(ok.shape)
        lam[a:a + per] = flat_l.reshape(ok.shape)
    return g, lam


def _integrals(g, vn, dphi):
    """Running integrals C over phi_h of each row (trapezoid: exact for the piecewise-linear
    rows), and M over v of the rows' totals (exact for the bilinear density), per node."""
    C = np.zeros_like(g)
    np.cumsum(0.5 * dphi * (g[:, :, 1:] + g[:, :, :-1]), axis=2, out=C[:, :, 1:])
    row = C[:, :, -1]
    M = np.zeros(row.shape)
    np.cumsum(0.5 * np.diff(vn) * (row[:, 1:] + row[:, :-1]), axis=1, out=M[:, 1:])
    return C, M


def build(brdf, resolution=None, defensive: float = DEFENSIVE, symmetry: str = "general") -> AnisotropicSampling:
    """The sampling structure of ``brdf`` (anything with a vectorised ``eval`` and
    ``channels``), from ``eval`` alone; ``resolution`` = (n_theta_o, n_phi_o, n_v, n_phi)."""
    t0 = time.perf_counter()
    if symmetry not in SYMMETRIES:
        raise ValueError(f"symmetry {symmetry!r}: expected one of {', '.join(SYMMETRIES)}")
    n_to, n_po, n_v, n_phi = _resolution(resolution, symmetry)
    if not 0.0 <= defensive < 1.0:
        raise ValueError(f"defensive fraction {defensive!r} must lie in [0, 1)")
    if symmetry == "orthotropic":
        a = asymmetry(brdf)
        if a > ASYMMETRY_TOLERANCE:
            raise ValueError(f"symmetry 'orthotropic': the BRDF is not even in x and y (asymmetry"
                             f" {a:.3g} of its largest value on random pairs, tolerance {ASYMMETRY_TOLERANCE:g})")
    theta_o = slice_angles(n_to)
    phi_o = phi_o_nodes(n_po, symmetry)
    st = np.sin(theta_o)[:, None]
    views = np.stack([st * np.cos(phi_o), st * np.sin(phi_o),
                      np.broadcast_to(np.cos(theta_o)[:, None], (n_to, n_po))], axis=-1).reshape(-1, 3)
    h = _half_vectors(n_v, n_phi)
    g, lam = _vertex_values(brdf, views, h.reshape(-1, 3), luminance_weights(int(brdf.channels)))
    shape = (len(views), n_v + 1, n_phi + 1)
    g, lam = g.reshape(shape), lam.reshape(shape)
    vn = v_nodes(n_v)
    dphi = 2.0 * np.pi / n_phi
    C, M = _integrals(g, vn, dphi)
    empty = ~(M[:, -1] > 0.0)
    if empty.any():  # nothing to follow: the half-vector form of cosine sampling
        g[empty] = lam[empty]
        C[empty], M[empty] = _integrals(lam[empty], vn, dphi)
    scale = 1.0 / M[:, -1]
    g *= scale[:, None, None]
    C *= scale[:, None, None]
    M = np.minimum(M * scale[:, None], 1.0)  # still non-decreasing
    M[:, -1] = 1.0
    GV = sk.guide_tables(M[:, None, :], n_v, np.zeros((len(views), 1, n_v), dtype=index_dtype(n_v)))[:, 0]
    GP = sk.guide_tables(C, n_phi, np.zeros((len(views), n_v + 1, n_phi), dtype=index_dtype(n_phi)))
    FC = np.ascontiguousarray(np.stack([C, g], axis=-1))
    phi = dphi * np.arange(n_phi + 1)
    CS = np.ascontiguousarray(np.stack([np.cos(phi), np.sin(phi)], axis=1))
    SN, SG = slice_table(theta_o)
    VN = np.zeros((n_v + 1, 2))
    VN[:, 0] = vn
    VN[:-1, 1] = 1.0 / np.diff(vn)
    return AnisotropicSampling(theta_o, phi_o, SN, SG, VN, FC, np.ascontiguousarray(C[:, :, -1]),
                               np.ascontiguousarray(M), np.ascontiguousarray(GV), GP, CS, float(defensive),
                               symmetry, time.perf_counter() - t0, int(empty.sum()))


class GuidedBRDF(BRDF):
    """``brdf`` sampled with an :class:`AnisotropicSampling` structure: ``eval`` is the
    BRDF's own, ``sample`` returns ``Sample(wi, pdf, weight = eval cos(theta_i) / pdf)``
    (0 where the sample failed or the weight is not finite) and ``pdf`` the structure's.
    A table samples itself with ``GuidedBRDF(table, build(table))``."""

    def __init__(self, brdf, structure: AnisotropicSampling | None = None, **build_args):
        self.brdf = brdf
        self.structure = build(brdf, **build_args) if structure is None else structure
        self.channels = int(brdf.channels)
        self.spec = getattr(brdf, "spec", None)
        self.energy_conserving = getattr(brdf, "energy_conserving", True)

    def eval(self, wi, wo) -> np.ndarray:
        return self.brdf.eval(wi, wo)

    def pdf(self, wi, wo) -> np.ndarray:
        return self.structure.pdf(wi, wo)

    def sample(self, wo, u) -> Sample:
        wi, pdf = self.structure.sample(wo, u)
        # eval at every row (failed ones hold wi = +z, harmless) rather than gather the good
        # rows: no fancy indexing on the common path
        f = np.asarray(self.brdf.eval(wi, wo), dtype=np.float64)
        k = np.divide(wi[:, 2], pdf, out=np.zeros(len(pdf)), where=pdf > 0.0)
        weight = f * k[:, None]
        bad = ~np.isfinite(weight)
        if bad.any():
            weight[bad] = 0.0
        return Sample(wi, pdf, weight)

    def __repr__(self) -> str:
        return f"GuidedBRDF({self.brdf!r}, resolution={self.structure.resolution})"

