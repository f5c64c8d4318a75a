"""Importance sampling of half-angle tables: f cos(theta_i) over the half vector.

Parameters
----------
==========  ==========================================================  ====  ===========  =============
name        meaning                                                     unit  range        default
==========  ==========================================================  ====  ===========  =============
slices      number S of theta_o slices (0 to ``THETA_O_MAX``)           --    >= 2         32
n_v         cells of the v = 1 - cos theta_h grid (sqrt-spaced theta_h)  --    >= 2         256
n_phi       cells of the phi_h grid over [0, pi] (mirrored to 2 pi)     --    >= 2         64
defensive   fraction eps of cosine-weighted samples mixed in            --    [0, 1)       0.02
==========  ==========================================================  ====  ===========  =============

The resolution shrinks for small tables so that the structure never holds more bytes
than the table's values (:func:`resolution_for`).

Method
------
Isotropy: the distribution of wi given wo depends on theta_o only. Rotate wo to
phi_o = 0, wo = (sin theta_o, 0, cos theta_o), and describe wi by the half vector
h = (wi + wo) / |wi + wo|, wi = 2 (wo.h) h - wo. The target density over h is

    g(h) = Y(f(wi, wo)) cos(theta_i) |dwi / dwh| = Y(f) cos(theta_i) 4 (wo.h)

(Y the luminance, :func:`brdf.tabulate.metrics.luminance`; dwi = 4 (wo.h) dwh, Walter et al.
2007, eq. 14; 0 where wi is below the horizon). Specular lobes of every view gather
near theta_h = 0, where the grid is dense: h is parameterised by the equal-area
coordinates (v, phi) = (1 - cos theta_h, phi_h), dwh = dv dphi, on a grid whose v nodes
sit at theta_h = pi/2 (i / n_v)^2 (MERL's sqrt spacing: node 1 at 0.0055 deg for
n_v = 256, where chrome's peak has a half-width of about 0.15 deg) and whose phi nodes
are uniform on [0, pi] (g is symmetric in phi_h -> -phi_h once phi_o = 0).

For each slice theta_o^s, g is evaluated at the grid's vertices (with the table's own
lookup) and interpolated *bilinearly* in (v, phi): a continuous, piecewise-bilinear
density, normalised to 1 over (v, phi) in [0, 1] x [0, pi]. It is sampled exactly: the
marginal over v is piecewise linear (node values = the rows' integrals m_i over phi),
and a cell i is chosen by inverting it (index table, then a short walk). Within the
cell the density is (1 - tv) F_i(phi) + tv F_{i+1}(phi), tv the fraction across the
cell: a mixture of two parts, of masses in the ratio m_i : m_{i+1}. What is left of the
cell's uniform chooses the part and tv in it (density 2 (1 - tv), tv = 1 - sqrt(1 - xi),
or 2 tv, tv = sqrt(xi)), and phi is drawn from that part's row by inverting its
piecewise-linear integral (a quadratic in the cell). This gives the same density as the
marginal-conditional scheme of Mitsuba 3's ``MarginalContinuous2D`` (after Dupuy &
Jakob 2018), where the conditional at v is the blend of the two rows, but tv and phi no
longer depend on each other, so that their square roots are computed side by side. A
random sign gives phi_h in (-pi, pi], and the density of h is F(v, phi) / 2.

Viewing angles between slices: with cos theta_o^s >= cos theta_o > cos theta_o^{s+1}
and t = (cos theta_o^s - cos theta_o) / (cos theta_o^s - cos theta_o^{s+1}), slice
s + 1 is chosen with probability t and slice s with 1 - t; the density is the same
mixture, so it stays exact. (t is linear in the cosine, so that a view's slices come
from wo's z by an index table, :func:`slice_table`, without an arccosine.)
Beyond the last slice (``THETA_O_MAX``) the last slice is used alone. At theta_o = 0,
phi_o is undefined; the slice there is radially symmetric and any rotation (phi_o = 0)
is used.

With probability ``defensive`` the direction is instead drawn from the cosine-weighted
hemisphere (Hesterberg's defensive mixture; it bounds the weight by pi f / eps where the
grid misses reflectance). The solid-angle density of wi is therefore

    pdf(wi) = [table measured at (wi, wo)] ((1 - eps) F_t(v, phi) / (2 * 4 (wo.h)) + eps cos(theta_i) / pi)

where F_t is the slice mixture and the bracket is 1 where the table's lookup finds a
measured value (any channel) and 0 where it does not: a sample that lands where nothing
is measured, or below the horizon, is a failed sample (pdf 0, weight 0), and ``pdf``
says 0 there too. ``sample`` computes its pdf by evaluating that same expression at
the direction it returns, so ``pdf(sample.wi) == sample.pdf``, and its weight is
``eval * cos(theta_i) / pdf`` with the table's own lookup.

Known limits
------------
The slices resolve the theta_o dependence piecewise linearly; the grid resolves
features of g down to its cell size (bilinear interpolation of vertex values: a feature
narrower than a cell is seen only where a vertex falls on it; the defensive part keeps
the weight bounded there). Isotropic tables only, as the table itself.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from brdf.models import frame
from brdf.models.base import Sample

from . import kernels as sk
from ..metrics import RGB_LUMINANCE

DEFAULT_SLICES = 32
DEFAULT_N_V = 256
DEFAULT_N_PHI = 64
DEFENSIVE = 0.02
#: theta_o of the last slice (radians); wo closer to the horizon uses that slice
THETA_O_MAX = math.radians(89.0)
MIN_RESOLUTION = (4, 16, 8)
#: bins of the slices' index table over cos theta_o
SLICE_GUIDE = 1024

_lock = threading.Lock()


def slice_angles(n: int) -> np.ndarray:
    """theta_o of ``n`` slices in [0, THETA_O_MAX], denser towards grazing:
    theta = THETA_O_MAX (1 - (1 - x)^2), x uniform in [0, 1] (spacing 2 THETA_O_MAX / (n-1)
    at normal view, where the distribution is even in theta_o, shrinking linearly to
    THETA_O_MAX / (n-1)^2 at the last slice)."""
    x = np.linspace(0.0, 1.0, int(n))
    return THETA_O_MAX * (1.0 - (1.0 - x) ** 2)


def v_nodes(n_v: int) -> np.ndarray:
    """v = 1 - cos theta_h at theta_h = pi/2 (i / n_v)^2, i = 0..n_v (computed as
    2 sin^2(theta_h / 2), exact near 0)."""
    th = 0.5 * np.pi * (np.arange(n_v + 1) / n_v) ** 2
    return 2.0 * np.sin(0.5 * th) ** 2


def index_dtype(cells: int) -> np.dtype:
    """The smallest unsigned integer type holding a cell index below ``cells``."""
    for t in (np.uint8, np.uint16, np.uint32):
        if cells - 1 <= np.iinfo(t).max:
            return np.dtype(t)
    raise ValueError(f"{cells} cells: too many for an index table")


def structure_bytes(slices: int, n_v: int, n_phi: int) -> int:
    """Bytes of a structure of this resolution (FC, T, M and the node arrays float64;
    index tables of the smallest type, :func:`index_dtype`)."""
    f64 = (2 * slices * (n_v + 1) * (n_phi + 1) + 2 * slices * (n_v + 1) + 3 * slices
           + 2 * (n_v + 1) + 2 * (n_phi + 1))
    return (8 * f64 + index_dtype(n_v).itemsize * slices * n_v
            + index_dtype(n_phi).itemsize * slices * (n_v + 1) * n_phi
            + index_dtype(slices).itemsize * SLICE_GUIDE)


def resolution_for(table_bytes: int, slices=DEFAULT_SLICES, n_v=DEFAULT_N_V, n_phi=DEFAULT_N_PHI):
    """The default resolution, shrunk (halving n_phi, then n_v, then slices) until the
    structure is no larger than ``table_bytes``, down to ``MIN_RESOLUTION``."""
    res = [int(slices), int(n_v), int(n_phi)]
    order = (2, 1, 0)
    k = 0
    while structure_bytes(*res) > table_bytes and any(r > m for r, m in zip(res, MIN_RESOLUTION)):
        ax = order[k % 3]
        if res[ax] > MIN_RESOLUTION[ax]:
            res[ax] = max(MIN_RESOLUTION[ax], res[ax] // 2)
        k += 1
    return tuple(res)


def luminance_weights(channels: int) -> np.ndarray:
    """Weights of the target's luminance: Rec. 709 for RGB, the mean otherwise
    (as :func:`brdf.tabulate.metrics.luminance`)."""
    if channels == 3:
        return np.array(RGB_LUMINANCE, dtype=np.float64)
    return np.full(channels, 1.0 / channels)


@dataclass
class SamplingStructure:
    """Slices of piecewise-bilinear half-vector densities of one table (see module doc;
    array layout in :mod:`brdf.tabulate.sampling.kernels`)."""

    nodes: np.ndarray     # (S,) theta_o of the slices
    SN: np.ndarray        # (S, 2) cos theta_o of the slices, inverse steps
    SG: np.ndarray        # (SLICE_GUIDE,) index table of the slices over cos theta_o
    VN: np.ndarray        # (n_v + 1, 2) the v nodes (:func:`v_nodes`), inverse cell widths
    FC: np.ndarray        # (S, n_v + 1, n_phi + 1, 2) running integrals over phi, densities
    T: np.ndarray         # (S, n_v + 1) the rows' totals
    M: np.ndarray         # (S, n_v + 1) running integrals over v
    GV: np.ndarray        # (S, n_v) index table of M
    GP: np.ndarray        # (S, n_v + 1, n_phi) index tables of the rows
    CS: np.ndarray        # (n_phi + 1, 2) cos, sin of the phi nodes
    defensive: float
    interpolation: str    # the table lookup the densities were built from
    build_seconds: float = 0.0
    #: slices with no reflectance at all, which hold the cosine distribution instead
    empty_slices: int = 0

    @property
    def resolution(self) -> tuple[int, int, int]:
        return self.FC.shape[0], self.FC.shape[1] - 1, self.FC.shape[2] - 1

    @property
    def nbytes(self) -> int:
        return int(sum(a.nbytes for a in (self.nodes, self.SN, self.SG, self.VN, self.FC,
                                          self.T, self.M, self.GV, self.GP, self.CS)))


def slice_table(nodes: np.ndarray, bins: int | None = None):
    """``SN`` (S, 2): cos theta_o per slice and 1 / (cos theta_s - cos theta_s+1) (0 for the
    last), and ``SG`` (bins,): per bin k of cos theta_o in [0, 1] (width 1 / bins) the
    slice s <= S - 2 with cos theta_s >= (k + 1) / bins > cos theta_s+1 (the lowest slice any
    view in the bin needs; the kernel walks forward from it)."""
    bins = SLICE_GUIDE if bins is None else int(bins)
    c = np.cos(nodes)
    c[0] = 1.0
    inv = np.zeros_like(c)
    inv[:-1] = 1.0 / (c[:-1] - c[1:])
    top = (np.arange(bins) + 1.0) / bins
    lo = np.clip(np.searchsorted(-c, -top, side="right") - 1, 0, len(c) - 2)
    return np.ascontiguousarray(np.stack([c, inv], axis=1)), lo.astype(index_dtype(len(c)))


def _normalise(g, vnodes, n_phi):
    """Running integrals C over phi, M over v, and the total of the bilinear density."""
    dphi = np.pi / n_phi
    C = np.zeros_like(g)
    C[:, :, 1:] = np.cumsum(0.5 * dphi * (g[:, :, 1:] + g[:, :, :-1]), axis=2)
    row = C[:, :, -1]
    M = np.zeros((g.shape[0], 1, g.shape[1]))
    dv = np.diff(vnodes)
    M[:, 0, 1:] = np.cumsum(0.5 * dv * (row[:, 1:] + row[:, :-1]), axis=1)
    return C, M, M[:, 0, -1].copy()


def build(table, resolution=None, defensive: float = DEFENSIVE) -> SamplingStructure:
    """The sampling structure of ``table`` (a :class:`brdf.tabulate.tables.table.HalfAngleTable`)."""
    t0 = time.perf_counter()
    if resolution is None:
        resolution = resolution_for(table.values.nbytes)
    slices, n_v, n_phi = (int(r) for r in resolution)
    if slices < 2 or n_v < 2 or n_phi < 2:
        raise ValueError(f"sampling resolution {resolution!r}: each of slices, n_v, n_phi must be >= 2")
    if not 0.0 <= defensive < 1.0:
        raise ValueError(f"defensive fraction {defensive!r} must lie in [0, 1)")
    nodes = slice_angles(slices)
    vn = v_nodes(n_v)
    g, lam = sk.vertex_values(nodes, n_v, n_phi, *lookup_arrays(table),
                              luminance_weights(table.channels))
    C, M, total = _normalise(g, vn, n_phi)
    empty = ~(total > 0)
    if empty.any():  # nothing to follow: the half-vector form of cosine sampling
        g[empty] = lam[empty]
        C[empty], M[empty], total[empty] = _normalise(lam[empty], vn, n_phi)
    scale = 1.0 / total
    g *= scale[:, None, None]
    C *= scale[:, None, None]
    M = np.minimum(M * scale[:, None, None], 1.0)  # still non-decreasing
    M[:, 0, -1] = 1.0
    GV = sk.guide_tables(M, n_v, np.zeros((slices, 1, n_v), dtype=index_dtype(n_v)))[:, 0]
    GP = sk.guide_tables(C, n_phi, np.zeros((slices, n_v + 1, n_phi), dtype=index_dtype(n_phi)))
    FC = np.ascontiguousarray(np.stack([C, g], axis=-1))
    phi = np.pi * np.arange(n_phi + 1) / n_phi
    CS = np.ascontiguousarray(np.stack([np.cos(phi), np.sin(phi)], axis=1))
    SN, SG = slice_table(nodes)
    VN = np.zeros((n_v + 1, 2))
    VN[:, 0] = vn
    VN[:-1, 1] = 1.0 / np.diff(vn)
    return SamplingStructure(nodes, SN, SG, VN, FC, np.ascontiguousarray(C[:, :, -1]), np.ascontiguousarray(M[:, 0]),
                             np.ascontiguousarray(GV), GP, CS, float(defensive), table.interpolation,
                             time.perf_counter() - t0, int(empty.sum()))


def lookup_arrays(table):
    """The arguments of the table's compiled lookup for its current interpolation."""
    nearest = table.interpolation == "nearest"
    packed = table.values if nearest else table.interpolation_values()
    return table.values, packed, table.theta_h == "sqrt", nearest


def structure_for(table) -> SamplingStructure:
    """The table's structure for its current interpolation, built on first use and cached
    on the table (views made by ``with_interpolation`` share the cache)."""
    cache = table.__dict__.get("_sampling")
    if cache is None:
        with _lock:
            cache = table.__dict__.setdefault("_sampling", {})
    s = cache.get(table.interpolation)
    if s is None:
        with _lock:
            s = cache.get(table.interpolation)
            if s is None:
                s = build(table)
                cache[table.interpolation] = s
    return s


def _rows(a, name):
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3) or (3,), got {a.shape}")
    return np.ascontiguousarray(a)


def _check_rows(a, b, na, nb):
    if a.shape[0] != b.shape[0] and 1 not in (a.shape[0], b.shape[0]):
        raise ValueError(f"{na} and {nb} must have the same number of rows, got {a.shape[0]} and {b.shape[0]}")


def sample(table, wo, u, structure: SamplingStructure | None = None) -> Sample:
    """``Sample(wi, pdf, weight)`` of ``table`` for raw ``wo`` and uniforms ``u``."""
    wo = _rows(frame.as_directions(wo), "wo")
    u = _rows(u, "u")
    _check_rows(wo, u, "wo", "u")
    s = structure_for(table) if structure is None else structure
    wi, pdf, weight = sk.sample_directions(wo, u, s.SN, s.SG, s.VN, s.FC, s.T, s.M, s.GV, s.GP, s.CS,
                                           s.defensive, *lookup_arrays(table))
    return Sample(wi, pdf, weight)


def pdf(table, wi, wo, structure: SamplingStructure | None = None) -> np.ndarray:
    """Solid-angle density of :func:`sample` at raw pairs (wi, wo), (N,)."""
    wi = _rows(frame.as_directions(wi), "wi")
    wo = _rows(frame.as_directions(wo), "wo")
    _check_rows(wi, wo, "wi", "wo")
    s = structure_for(table) if structure is None else structure
    return sk.pdf_directions(wi, wo, s.SN, s.SG, s.VN, s.FC, s.defensive, *lookup_arrays(table))
