"""A measured material of the RGL format (``.bsdf``) as a BRDF: eval, pdf and sample as
Mitsuba 3's ``measured`` plugin defines them.

Dupuy and Jakob 2018, "An Adaptive Parameterization for Efficient Material Acquisition and
Rendering" (ACM TOG 37(6), the EPFL RGL material database) tabulate a BRDF over the
*visible-normal* parameterization: for each view direction (theta_i, phi_i) of a grid, the
2D VNDF warp R (:mod:`brdf.tabulate.rgl.warp` over the field ``vndf``) maps the unit square
to half vectors, and the spectra are stored on the square's regular grid, so that their
nodes crowd where the material's lobe is. The fields (names as in the file; Mitsuba's
``src/bsdfs/measured.cpp`` and pbrt-v4's ``MeasuredBxDF``, ``src/pbrt/bxdfs.cpp``, read
them):

==============  =====================  =====================================================
field           shape, dtype           meaning
==============  =====================  =====================================================
theta_i, phi_i  (T,), (P,) float32     view-direction nodes (radians)
ndf             (NPm, NTm) float32     D(m) on the u^2 grid of half vectors (below)
sigma           (NPi, NTi) float32     projected area sigma(w) = int D(m) <m, w>+ dm
vndf            (P, T, H, W) float32   visible-normal density over the u^2 grid of m
luminance       (P, T, H', W') float32 density over the unit square sampled before R
spectra         (P, T, L, H', W')      the spectrum on the unit square's grid (or ``rgb``,
                float32                L = 3, in RGB files)
wavelengths     (L,) float32           nm (spectral files)
jacobian        (1,) uint8             whether spectra are divided by D / (4 sigma)
description     (n,) uint8             UTF-8 text
==============  =====================  =====================================================

The u^2 mapping: a direction (theta, phi) lies at u = (sqrt(2 theta / pi), (phi + pi) /
(2 pi)) of the unit square (x along the last axis), which puts more nodes near the pole.
With wv the view direction (our ``wo``, Mitsuba's ``si.wi``) and wl the light (our ``wi``),
m their half vector, u_m its coordinates (phi_m taken relative to phi_v in isotropic
files), and s = R^-1(u_m) its point in the warp's primary square, the format defines

    f(wl, wv) cos(theta_l) = S(s; phi_v, theta_v) [D(u_m) / (4 sigma(u_v)) if jacobian]

(S, D, sigma the bilinear interpolants of ``spectra``, ``ndf``, ``sigma``; S also linear
in phi_v, theta_v and wavelength). Mitsuba's ``eval`` returns this product (its BSDFs include
the cosine); :meth:`RGLBRDF.eval` returns f, the product divided by cos(theta_l), as pbrt
does. Sampling draws s from the ``luminance`` warp, then u_m = R(s), and reflects wv about
m; its density in solid angle is exact:

    pdf(wl) = p_lum(s) p_vndf(u_m) / (max(2 pi^2 u_m,x sin theta_m, 1e-6) 4 <wv, m>)

(2 pi^2 u_x sin theta is the Jacobian of the u^2 mapping, 4 <wv, m> that of reflection).

Anisotropic files (more than two phi_i nodes) store one symmetry reduction: 2 pi / (phi_i
range) = 1 (none), 2 (f symmetric under a rotation by pi: phi_i covers [-pi, 0]) or 4
(mirror-symmetric in x and y: [-pi, -pi/2]); directions are folded into the stored range
as Mitsuba folds them. Isotropic files (at most two phi_i nodes) are looked up with phi_m
relative to phi_v.

Channels: RGB by reducing the spectra to linear sRGB with the CIE 1931 observer under D65,
as for named optical constants (:func:`brdf.models.optics.spectral_weights`; the file's
spectra interpolated linearly onto its 1 nm grid, end values held beyond the file's
range), or one channel per wavelength with ``wavelengths`` (linear in wavelength, as
Mitsuba's spectral lookup). The reduction is linear, so it is applied once to the tables.
RGB files (field ``rgb``, no ``wavelengths``) give their three channels. f is clamped at 0
(as pbrt does: a negative interpolated or reduced value is not a reflectance).

Known limits: the format's interpolation is not reciprocal (f(wl, wv) != f(wv, wl) in
general; the view direction is a table parameter, the light is not); the material is
one-sided (0 below the horizon).
"""

from __future__ import annotations

import math
import os
from collections import namedtuple

import numpy as np
from numba import njit, prange

from brdf.models.base import BRDF, Sample
from brdf.models.params import Param, check_spec

from . import tensor
from .warp import PARALLEL_ROWS, Marginal2D, eval_channels, eval_point, invert_point, sample_point, slices

_jit = dict(cache=True, nogil=True, error_model="numpy")
_F32, _U8 = np.dtype("<f4"), np.dtype("<u1")
#: the fields every file has: dtype and number of axes
REQUIRED = {"theta_i": (_F32, 1), "phi_i": (_F32, 1), "ndf": (_F32, 2), "sigma": (_F32, 2),
            "vndf": (_F32, 4), "luminance": (_F32, 4), "jacobian": (_U8, 1)}
#: the fields that only some files have
OPTIONAL = {"description": (_U8, 1), "wavelengths": (_F32, 1), "spectra": (_F32, 5), "rgb": (_F32, 5)}
#: symmetry reductions of anisotropic files: 2 pi / (phi_i range)
REDUCTIONS = (1, 2, 4)
#: relative tolerance on the phi_i range of an anisotropic file
PHI_TOLERANCE = 1e-3
#: the tables of a file as the kernels read them (numba takes a namedtuple of arrays as one argument)
_Tables = namedtuple("_Tables", "phi_i theta_i vndf vndf_marg vndf_cond luminance lum_marg lum_cond luminance4 "
                                "spectra ndf sigma reduction jacobian")


# -- reading and checking -------------------------------------------------------------------
def _check_layout(path, fields: dict) -> bool:
    """Check dtypes and shapes of the header's fields; returns whether the file is spectral."""
    def fail(name, what):
        return ValueError(f"{os.fspath(path)}: field '{name}': {what}")

    spectral = "wavelengths" in fields
    values = "spectra" if spectral else "rgb"
    for name in list(REQUIRED) + [values]:
        if name not in fields:
            extra = " (a spectral file has 'wavelengths' and 'spectra', an RGB file 'rgb')" if name == values else ""
            raise ValueError(f"{os.fspath(path)}: field '{name}' is missing{extra}")
    for name, (dtype, ndim) in {**REQUIRED, **OPTIONAL}.items():
        if name in fields:
            f = fields[name]
            if f.dtype != dtype:
                raise fail(name, f"dtype {f.dtype.name}, expected {dtype.name}")
            if len(f.shape) != ndim:
                raise fail(name, f"{len(f.shape)} axes {list(f.shape)}, expected {ndim}")
    nt, npi = fields["theta_i"].shape[0], fields["phi_i"].shape[0]
    if nt < 1 or npi < 1:
        raise fail("theta_i" if nt < 1 else "phi_i", "no nodes")
    nl = fields["wavelengths"].shape[0] if spectral else 3
    lum = fields["luminance"].shape
    expect = {"vndf": (npi, nt, None, None), "luminance": (npi, nt, None, None),
              values: (npi, nt, nl, lum[2], lum[3]), "jacobian": (1,)}
    for name, want in expect.items():
        got = fields[name].shape
        if any(w is not None and g != w for g, w in zip(got, want)):
            shown = ", ".join("*" if w is None else str(w) for w in want)
            raise fail(name, f"shape {list(got)}, expected [{shown}] (phi_i has {npi} nodes, theta_i {nt}"
                       + (f", wavelengths {nl}" if spectral and name == values else "") + ")")
    for name in ("ndf", "sigma", "vndf", "luminance", values):
        if min(fields[name].shape[-2:]) < 2:
            raise fail(name, f"shape {list(fields[name].shape)}: each table needs at least 2 x 2 nodes")
    if spectral and nl < 1:
        raise fail("wavelengths", "no wavelengths")
    return spectral


def _check_values(path, arrays: dict) -> None:
    def fail(name, what):
        return ValueError(f"{os.fspath(path)}: field '{name}': {what}")

    for name, a in arrays.items():
        if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
            i = np.unravel_index(int(np.flatnonzero(~np.isfinite(a))[0]), a.shape)
            raise fail(name, f"holds NaN or Inf (first at index {list(map(int, i))})")
    for name in ("ndf", "sigma", "vndf", "luminance"):
        if np.any(arrays[name] < 0):
            raise fail(name, "holds negative values (a density)")
    for name in ("theta_i", "phi_i", "wavelengths"):
        if name in arrays and arrays[name].size > 1 and not np.all(np.diff(arrays[name]) > 0):
            raise fail(name, "nodes must be strictly increasing")
    t = arrays["theta_i"]
    if t[0] < -1e-6 or t[-1] > np.pi / 2 + 1e-6:
        raise fail("theta_i", f"nodes must lie in [0, pi/2], got [{t[0]:g}, {t[-1]:g}]")
    if arrays["jacobian"][0] > 1:
        raise fail("jacobian", f"must be 0 or 1, got {int(arrays['jacobian'][0])}")


def _reduction(path, phi_i: np.ndarray) -> int:
    """0 for an isotropic file, else its symmetry reduction (1, 2 or 4), checked against the
    phi_i nodes (start at -pi, span 2 pi / reduction)."""
    if phi_i.size <= 2:
        return 0
    span = float(phi_i[-1]) - float(phi_i[0])
    r = int(np.rint(2 * np.pi / span))
    where = f"{os.fspath(path)}: field 'phi_i'"
    if r not in REDUCTIONS or abs(span * r - 2 * np.pi) > PHI_TOLERANCE * 2 * np.pi:
        raise ValueError(f"{where}: {phi_i.size} nodes (an anisotropic file) spanning {span:g} rad; the span must "
                         f"be 2 pi / r for a symmetry reduction r in {list(REDUCTIONS)}")
    if abs(float(phi_i[0]) + np.pi) > PHI_TOLERANCE * np.pi:
        raise ValueError(f"{where}: an anisotropic file's nodes start at -pi (where directions are folded), "
                         f"got {float(phi_i[0]):g}")
    return r


def read(path) -> tuple[dict, bool, int]:
    """(arrays, spectral, reduction) of a ``.bsdf`` file, every field checked (header sizes
    against the file's length, dtypes and shapes, then values): ``ValueError`` naming the
    file and the field otherwise."""
    fields = tensor.read_header(path)
    spectral = _check_layout(path, fields)
    names = [n for n in list(REQUIRED) + list(OPTIONAL) if n in fields and not (spectral and n == "rgb")]
    _, arrays = tensor.read(path, names)
    _check_values(path, arrays)
    return arrays, spectral, _reduction(path, arrays["phi_i"])


def rgb_weights(lam) -> np.ndarray:
    """(L, 3): linear sRGB of a spectrum sampled at the wavelengths ``lam`` (nm, increasing),
    interpolated linearly onto the 1 nm grid of :func:`brdf.models.optics.spectral_weights`
    (end values held) and reduced there."""
    from brdf.models import optics

    grid, w = optics.spectral_weights()
    lam = np.asarray(lam, dtype=np.float64)
    return np.stack([np.interp(grid, lam, e) for e in np.eye(lam.size)]) @ w


def _channel_weights(path, arrays: dict, spectral: bool, wavelengths) -> tuple[np.ndarray, list | None]:
    """(M (L, C), the output wavelengths or None): channel c = sum_j M[j, c] spectrum_j."""
    if not spectral:
        if wavelengths is not None:
            raise ValueError(f"rgl.wavelengths: {os.fspath(path)} is an RGB file (field 'rgb'), it has no spectra")
        return np.eye(3), None
    lam = arrays["wavelengths"].astype(np.float64)
    eye = np.eye(lam.size)
    if wavelengths is None:
        return rgb_weights(lam), None
    wl = np.atleast_1d(np.asarray(wavelengths, dtype=np.float64))
    outside = (wl < lam[0]) | (wl > lam[-1])
    if np.any(outside):
        i = int(np.flatnonzero(outside)[0])
        raise ValueError(f"rgl.wavelengths[{i}]: {wl[i]:g} nm is outside the file's {lam[0]:g}-{lam[-1]:g} nm")
    return np.stack([np.interp(wl, lam, e) for e in eye]), wl.tolist()


# -- kernels --------------------------------------------------------------------------------
@njit(**_jit)
def _elevation(x, y, z):
    """theta of a unit vector, accurate near the pole (Mitsuba's ``elevation``)."""
    return 2.0 * math.asin(min(0.5 * math.sqrt(x * x + y * y + (z - 1.0) * (z - 1.0)), 1.0))


@njit(**_jit)
def _fold(x, y, reduction):
    """Sign factors (fx, fy) folding the view direction into the file's phi_i range."""
    if reduction < 2:
        return 1.0, 1.0
    fy = -math.copysign(1.0, y)
    fx = -math.copysign(1.0, x) if reduction == 4 else fy
    return fx, fy


@njit(**_jit)
def _u_theta(theta):
    return math.sqrt(theta * (2.0 / math.pi))


@njit(**_jit)
def _u_phi(phi):
    return (phi + math.pi) * (0.5 / math.pi)


@njit(**_jit)
def _scale(t, u_mx, u_my, theta_v, phi_v):
    """D(u_m) / (4 sigma(u_v)) where the file is divided by it, else 1 (0 where sigma is 0)."""
    if not t.jacobian:
        return 1.0
    one, wone = (0, 0, 0, 0), (1.0, 0.0, 0.0, 0.0)
    s = eval_point(t.sigma, 0, one, wone, _u_theta(theta_v), _u_phi(phi_v))
    if not s > 0.0:
        return 0.0
    return eval_point(t.ndf, 0, one, wone, u_mx, u_my) / (4.0 * s)


@njit(**_jit)
def _eval_row(t, lx, ly, lz, vx, vy, vz, r, f, want_f):
    """f(l, v) into f[r] when ``want_f`` (then returns 0), else returns pdf(l | v). l, v unit,
    above the horizon."""
    fx, fy = _fold(vx, vy, t.reduction)
    lx, ly, vx, vy = lx * fx, ly * fy, vx * fx, vy * fy
    mx, my, mz = lx + vx, ly + vy, lz + vz
    n = math.sqrt(mx * mx + my * my + mz * mz)
    mx, my, mz = mx / n, my / n, mz / n
    theta_v, phi_v = _elevation(vx, vy, vz), math.atan2(vy, vx)
    theta_m, phi_m = _elevation(mx, my, mz), math.atan2(my, mx)
    u_mx = _u_theta(theta_m)
    u_my = _u_phi(phi_m - phi_v if t.reduction == 0 else phi_m)
    u_my -= math.floor(u_my)
    k, w = slices(t.phi_i, t.theta_i, phi_v, theta_v)
    sx, sy, p_vndf = invert_point(t.vndf, t.vndf_marg, t.vndf_cond, k, w, u_mx, u_my)
    if want_f:
        eval_channels(t.spectra, k, w, sx, sy, _scale(t, u_mx, u_my, theta_v, phi_v) / lz, f, r)
    if want_f:  # eval does not need the density
        return 0.0
    p_lum = eval_point(t.luminance4, 0, k, w, sx, sy)
    jac = max(2.0 * math.pi * math.pi * u_mx * math.sqrt(mx * mx + my * my), 1e-6) * 4.0 * (vx * mx + vy * my + vz * mz)
    return p_vndf * p_lum / jac


@njit(**_jit)
def _sample_row(t, vx, vy, vz, u1, u2, r, wi, pdf, weight):
    fx, fy = _fold(vx, vy, t.reduction)
    vx, vy = vx * fx, vy * fy
    theta_v, phi_v = _elevation(vx, vy, vz), math.atan2(vy, vx)
    k, w = slices(t.phi_i, t.theta_i, phi_v, theta_v)
    sx, sy, p_lum = sample_point(t.luminance, t.lum_marg, t.lum_cond, k, w, u2, u1)
    u_mx, u_my, p_vndf = sample_point(t.vndf, t.vndf_marg, t.vndf_cond, k, w, sx, sy)
    phi_m = (2.0 * u_my - 1.0) * math.pi + (phi_v if t.reduction == 0 else 0.0)
    theta_m = u_mx * u_mx * (0.5 * math.pi)
    st = math.sin(theta_m)
    mx, my, mz = math.cos(phi_m) * st, math.sin(phi_m) * st, math.cos(theta_m)
    d = vx * mx + vy * my + vz * mz
    lx, ly, lz = 2.0 * d * mx - vx, 2.0 * d * my - vy, 2.0 * d * mz - vz
    p = p_vndf * p_lum / (max(2.0 * math.pi * math.pi * u_mx * st, 1e-6) * 4.0 * d)
    wi[r, 0], wi[r, 1], wi[r, 2] = lx * fx, ly * fy, lz
    if not (lz > 0.0 and d > 0.0 and p > 0.0 and math.isfinite(p)):
        pdf[r] = 0.0
        for c in range(weight.shape[1]):
            weight[r, c] = 0.0
        return
    pdf[r] = p
    eval_channels(t.spectra, k, w, sx, sy, _scale(t, u_mx, u_my, theta_v, phi_v) / p, weight, r)


@njit(parallel=True, **_jit)
def _eval_all(t, wi, wo, f, pdf, want_f, parallel):
    if parallel:
        for r in prange(wi.shape[0]):
            pdf[r] = _eval_row(t, wi[r, 0], wi[r, 1], wi[r, 2], wo[r, 0], wo[r, 1], wo[r, 2], r, f, want_f)
    else:
        for r in range(wi.shape[0]):
            pdf[r] = _eval_row(t, wi[r, 0], wi[r, 1], wi[r, 2], wo[r, 0], wo[r, 1], wo[r, 2], r, f, want_f)


@njit(parallel=True, **_jit)
def _sample_all(t, wo, u, wi, pdf, weight, parallel):
    if parallel:
        for r in prange(wo.shape[0]):
            _sample_row(t, wo[r, 0], wo[r, 1], wo[r, 2], u[r, 1], u[r, 2], r, wi, pdf, weight)
    else:
        for r in range(wo.shape[0]):
            _sample_row(t, wo[r, 0], wo[r, 1], wo[r, 2], u[r, 1], u[r, 2], r, wi, pdf, weight)


# -- the model ------------------------------------------------------------------------------
class RGLBRDF(BRDF):
    """A ``.bsdf`` file of the RGL material format (see the module docstring).

    Not reciprocal (``reciprocal = False``): the format tabulates f per view direction and
    interpolates between view nodes and warped coordinates, which is not symmetric in the
    two directions (the stress report shows its reciprocity error, not counted).

    Parameters
    ----------
    path : str or path-like
        The file. Every field is checked on reading; a malformed file raises ``ValueError``
        naming the file and the field.
    wavelengths : sequence of float (nm), optional
        One output channel per wavelength, each inside the file's wavelength range (spectral
        files only). Without it, 3 channels of linear sRGB (D65).

    Attributes: ``isotropic`` (at most two phi_i nodes), ``reduction`` (symmetry reduction
    of an anisotropic file: 1, 2 or 4; 0 when isotropic), ``jacobian``, ``description``,
    ``spectral`` (whether the file holds spectra), ``wavelengths`` (the output wavelengths or
    None), ``channels``.
    """

    reciprocal = False

    energy_conserving = False  # measured data: not guaranteed

    def __init__(self, path, wavelengths=None):
        arrays, spectral, reduction = read(path)
        weights, self.wavelengths = _channel_weights(path, arrays, spectral, wavelengths)
        values = arrays["spectra" if spectral else "rgb"]
        self.path = os.fspath(path)
        self.spectral = spectral
        self.reduction = reduction
        self.isotropic = reduction == 0
        self.jacobian = bool(arrays["jacobian"][0])
        self.description = bytes(arrays.get("description", np.zeros(0, np.uint8))).decode("utf-8", "replace")
        self.channels = weights.shape[1]
        phi_i, theta_i = arrays["phi_i"], arrays["theta_i"]
        fname = f"{self.path}: field"
        vndf = Marginal2D(arrays["vndf"], phi_i, theta_i, name=f"{fname} 'vndf'")
        lum = Marginal2D(arrays["luminance"], phi_i, theta_i, name=f"{fname} 'luminance'")
        p, t, _, h, w = values.shape
        chan = np.empty((p * t, self.channels, h, w))
        flat = values.reshape(p * t, -1, h, w)
        for s in range(p * t):  # reduce slice by slice: no float64 copy of the whole spectra
            chan[s] = np.tensordot(weights.T, flat[s].astype(np.float64), axes=1)
        self._tables = _Tables(
            phi_i=vndf.phi_values, theta_i=vndf.theta_values,
            vndf=vndf.data, vndf_marg=vndf.marg, vndf_cond=vndf.cond,
            luminance=lum.data, lum_marg=lum.marg, lum_cond=lum.cond, luminance4=lum.data[:, None],
            spectra=chan, ndf=arrays["ndf"].astype(np.float64)[None, None],
            sigma=arrays["sigma"].astype(np.float64)[None, None],
            reduction=reduction, jacobian=self.jacobian)

    def _run(self, wi, wo, want_f):
        n = max(wi.shape[0], wo.shape[0])
        wi = np.ascontiguousarray(np.broadcast_to(wi, (n, 3)))
        wo = np.ascontiguousarray(np.broadcast_to(wo, (n, 3)))
        f = np.empty((n if want_f else 0, self.channels))
        pdf = np.empty(n)
        _eval_all(self._tables, wi, wo, f, pdf, want_f, n >= PARALLEL_ROWS)
        return f, pdf

    def _eval(self, wi, wo):
        return self._run(wi, wo, True)[0]

    def _pdf(self, wi, wo):
        return self._run(wi, wo, False)[1]

    def _sample(self, wo, u):
        n = wo.shape[0]
        wi, pdf, weight = np.empty((n, 3)), np.empty(n), np.empty((n, self.channels))
        _sample_all(self._tables, wo, np.ascontiguousarray(u), wi, pdf, weight, n >= PARALLEL_ROWS)
        return Sample(wi, pdf, weight)



def from_spec(spec: dict) -> RGLBRDF:
    """``{"model": "rgl", "path": FILE, "wavelengths": [nm, ...]}`` (wavelengths optional)."""
    values = check_spec("rgl", PARAMS, spec)
    try:
        brdf = RGLBRDF(values["path"], wavelengths=values["wavelengths"])
    except FileNotFoundError:
        raise ValueError(f"rgl.path: {values['path']}: no such file") from None
    except IsADirectoryError:
        raise ValueError(f"rgl.path: {values['path']}: a folder, not a file") from None
    except ValueError as e:
        if str(e).startswith("rgl."):
            raise
        raise ValueError(f"rgl.path: {e}") from None
    brdf.spec = {"model": "rgl", "path": values["path"]}
    if values["wavelengths"] is not None:
        brdf.spec["wavelengths"] = list(values["wavelengths"])
    return brdf


PARAMS = (
    Param("path", "string", "RGL material file (.bsdf, tensor file of the EPFL RGL database)"),
    Param("wavelengths", "floats", "output wavelengths (one channel each, inside the file's range); without it "
          "linear sRGB", "nm", 1.0, 10000.0, optional=True),
)
DESCRIPTION = "Measured material in the RGL format (.bsdf, Dupuy and Jakob 2018), as Mitsuba 3's 'measured' plugin"


def registry_info() -> dict:
    """What :func:`brdf.models.list_models` publishes of "rgl"."""
    return {"description": DESCRIPTION, "energy_conserving": False, "parameters": [p.describe() for p in PARAMS]}
