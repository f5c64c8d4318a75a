"""Optical constants of named materials, and Fresnel reflectance per output channel.

Named materials (``"ior": "Cu"`` in a spec, case-insensitive, aliases such as ``"copper"``,
``"glass"``) are complex refractive indices n + i k against vacuum wavelength, read from
package data (``models/data/ior/<name>.csv``; provenance in ``models/data/ior/README.md``).
See :func:`list_materials` and :func:`index_at`.

Two ways to turn them into a Fresnel term (:class:`Fresnel`):

* **exact** -- per channel indices ``eta``, ``k`` (C,), evaluated with the exact Fresnel
  equations (:func:`brdf.models.kernels.fresnel.reflectance`: dielectric where k = 0,
  conductor otherwise). Used for explicit numbers and for
  spectral output (one channel per requested wavelength, n and k interpolated there).
* **table** -- ``table`` (M, C) over cos theta = linspace(0, 1, M), interpolated linearly.
  Used for RGB output: the spectral reflectance is reduced to linear sRGB once per material
  (cached), see :func:`reduce_to_rgb`.

Spectral reduction to RGB
-------------------------
For a spectral quantity F(lambda) on 360-830 nm,

    F_c = [M_XYZ->sRGB . int F(l) (xbar, ybar, zbar)(l) D65(l) dl]_c / W_c,
    W_c = [M_XYZ->sRGB . int (xbar, ybar, zbar)(l) D65(l) dl]_c,

with the CIE 1931 2-degree colour-matching functions, CIE illuminant D65 (linearly
interpolated from 5 nm onto the 1 nm CMF grid), the trapezoidal rule on that 1 nm grid, and
M_XYZ->sRGB built from the sRGB primaries and white point (IEC 61966-2-1). Dividing by W_c is
a white balance: F(lambda) = 1 maps to (1, 1, 1) exactly (to rounding, 1e-15). It differs
from dividing by the luminance int ybar D65 only by factors W_c within 2.5e-4 of 1, as the
white of the tabulated D65 and CMFs is not exactly the sRGB white x, y = (0.3127, 0.3290).

Known limits
------------
* The reduction weights of every channel are negative in places, so a spectrally uneven F
  can leave the sRGB gamut: gold's red channel reaches 1.038 at normal incidence. The table
  is clipped to [0, 1] per channel (hue and saturation of gold at normal incidence are
  slightly reduced); no other shipped material leaves [0, 1] beyond rounding.
* Where a material's data do not reach 360 or 830 nm the reduction holds the nearest
  tabulated value (only TiO2, whose Devore formula starts at 430 nm). Explicit wavelengths
  outside a material's data range raise ``ValueError`` naming the range.
* Indices are relative to vacuum (air); a material under water or glass needs its index
  divided by the outer one, which only the numeric ``eta``/``k`` form allows.
"""

from __future__ import annotations

import functools
from importlib import resources

import numpy as np

from . import fresnel as _fr
from .kernels.fresnel import EXACT, TABLE, no_table

#: kernel modes returned by :meth:`Fresnel.kernel_data` (``EXACT``, ``TABLE``) are those of
#: :func:`brdf.models.kernels.fresnel.reflectance`

#: wavelength span (nm) of the RGB reduction, on the 1 nm grid of the CIE tables
SPECTRAL_RANGE = (360.0, 830.0)

#: points of a Fresnel RGB table over cos theta in [0, 1]. Measured against direct spectral
#: integration at 20001 cosines for every shipped material, the linear interpolation error
#: is at most 2.2e-5 (Si; 1.3e-5 for W, the worst metal); 513 points give 8.9e-5, 257 give 3.5e-4.
TABLE_SIZE = 1025

#: sRGB primaries and white point (IEC 61966-2-1), CIE 1931 xy
_SRGB_XY = np.array([[0.64, 0.33], [0.30, 0.60], [0.15, 0.06]])
_D65_XY = np.array([0.3127, 0.3290])


class Fresnel:
    """Fresnel reflectance F(cos theta) for each output channel.

    Parameters
    ----------
    eta, k : array_like (C,), optional
        Exact mode: real and imaginary parts of the relative index (k defaults to 0).
    table : array_like (M, C), optional
        Table mode: F sampled at cos theta = linspace(0, 1, M), M >= 2, interpolated
        linearly (RGB reduction of spectral data).
    source : str
        Human-readable provenance (material, data set, reduction).

    Give either ``eta`` (and ``k``) or ``table``. ``__call__`` takes cos theta (N,) between
    the incident direction and the (micro)normal and returns F (N, C) in [0, 1]; cos theta is
    clipped to [0, 1] and NaN is treated as 0 (grazing).
    """

    def __init__(self, eta=None, k=None, table=None, source: str = ""):
        if (eta is None) == (table is None):
            raise ValueError("Fresnel: give either eta (and k) or table")
        self.eta = self.k = self.table = None
        if table is not None:
            t = np.array(table, dtype=np.float64, order="C")  # own copy
            if t.ndim != 2 or t.shape[0] < 2 or t.shape[1] < 1:
                raise ValueError(f"Fresnel.table: expected shape (M >= 2, C), got {t.shape}")
            if not np.all(np.isfinite(t)) or t.min() < 0.0 or t.max() > 1.0:
                raise ValueError("Fresnel.table: values must be finite and in [0, 1]")
            self.table = t
            self.channels = t.shape[1]
        else:
            e = np.atleast_1d(np.array(eta, dtype=np.float64))
            kk = np.zeros_like(e) if k is None else np.atleast_1d(np.array(k, dtype=np.float64))
            if e.ndim != 1 or kk.shape != e.shape:
                raise ValueError(f"Fresnel: eta and k must both have shape (C,), got {e.shape} and {kk.shape}")
            if not (np.all(np.isfinite(e)) and np.all(np.isfinite(kk)) and np.all(e > 0) and np.all(kk >= 0)):
                raise ValueError("Fresnel: eta must be finite and > 0, k finite and >= 0")
            self.eta, self.k = e, kk
            self.channels = e.size
        self.source = source

    @property
    def mode(self) -> int:
        """``EXACT`` (0) or ``TABLE`` (1)."""
        return TABLE if self.table is not None else EXACT

    def __call__(self, cos_theta) -> np.ndarray:
        return _fr.reflectance(cos_theta, *self.kernel_data())

    @property
    def f0(self) -> np.ndarray:
        """Reflectance at normal incidence, (C,)."""
        return self(np.ones(1))[0]

    def kernel_data(self):
        """Arrays for compiled kernels: ``(mode, eta (C,), k (C,), table (M, C))``.

        ``mode`` is ``EXACT`` (0) or ``TABLE`` (1); the arrays of the unused mode are dummies
        of the right dtype and channel count (zeros; the dummy table has M = 2). All are
        C-contiguous float64.
        """
        if self.table is not None:
            return TABLE, np.zeros(self.channels), np.zeros(self.channels), self.table
        return EXACT, self.eta, self.k, no_table(self.channels)

    def __repr__(self) -> str:
        kind = f"table {self.table.shape}" if self.table is not None else "exact"
        return f"Fresnel({kind}, channels={self.channels}, source={self.source!r})"


# -- package data ---------------------------------------------------------------------
def _data(*parts: str):
    return resources.files(__package__).joinpath("data", *parts)


def _header(lines) -> dict:
    """The ``# key: value`` lines that open a data file."""
    meta = {}
    for line in lines:
        if not line.startswith("#"):
            break
        key, sep, value = line[1:].partition(":")
        if sep:
            meta[key.strip()] = value.strip()
    return meta


def _read_csv(path, ncol: int) -> np.ndarray:
    """The (rows, ncol) numbers of a data file: ``#`` lines, a column header, then rows."""
    lines = [line.strip() for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
    body = [line for line in lines if not line.startswith("#")]
    if not body or len(body[0].split(",")) != ncol:
        raise ValueError(f"{path.name}: expected a header of {ncol} columns")
    try:
        a = np.array([line.split(",") for line in body[1:]], dtype=np.float64)
    except ValueError as e:
        raise ValueError(f"{path.name}: unreadable numbers ({e})") from None
    if a.ndim != 2 or a.shape[0] < 2 or a.shape[1] != ncol:
        raise ValueError(f"{path.name}: expected at least 2 rows of {ncol} columns, got shape {a.shape}")
    if not np.all(np.isfinite(a)) or np.any(np.diff(a[:, 0]) <= 0):
        raise ValueError(f"{path.name}: values must be finite with increasing wavelengths")
    return a


@functools.lru_cache(maxsize=None)
def _catalogue() -> dict:
    """Material name -> header fields of its file (only the comment lines are parsed)."""
    out = {}
    for entry in sorted(_data("ior").iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".csv"):
            meta = _header(entry.read_text(encoding="utf-8").splitlines())
            meta["file"] = entry.name
            out[meta.get("material", entry.name[:-4])] = meta
    return out


@functools.lru_cache(maxsize=None)
def _lookup() -> dict:
    table = {}
    for name, meta in _catalogue().items():
        for alias in [name] + meta.get("aliases", "").split():
            table[alias.lower()] = name
    return table


def material_names() -> list[str]:
    """Canonical names of every named material."""
    return sorted(_catalogue())


def resolve(name: str) -> str:
    """Canonical name of a material (case-insensitive, aliases allowed).

    Raises ``ValueError`` listing the accepted names when ``name`` is unknown.
    """
    key = name.strip().lower() if isinstance(name, str) else None
    if key in _lookup():
        return _lookup()[key]
    accepted = ", ".join(material_names())
    aliases = ", ".join(sorted(a for a, n in _lookup().items() if a != n.lower()))
    raise ValueError(f"unknown material {name!r} (accepted: {accepted}; aliases: {aliases})")


@functools.lru_cache(maxsize=None)
def _material(name: str):
    """(wavelength_nm, n, k) arrays of a canonical material name, read-only."""
    path = _data("ior", _catalogue()[name]["file"])
    a = _read_csv(path, 3)
    if np.any(a[:, 1] <= 0) or np.any(a[:, 2] < 0):
        raise ValueError(f"{path.name}: n must be > 0 and k >= 0")
    a.setflags(write=False)
    return a[:, 0], a[:, 1], a[:, 2]


def list_materials() -> list[dict]:
    """Every named material: name, aliases, kind, reference, source, wavelength range (nm)."""
    out = []
    for name in material_names():
        meta = _catalogue()[name]
        lam = _material(name)[0]
        out.append({
            "name": name,
            "aliases": meta.get("aliases", "").split(),
            "kind": meta.get("kind", ""),
            "reference": meta.get("reference", ""),
            "source": meta.get("source", ""),
            "wavelength_range_nm": [float(lam[0]), float(lam[-1])],
        })
    return out


def index_at(name: str, wavelengths_nm):
    """Complex index (n, k) of a named material at vacuum wavelengths in nm.

    Linear interpolation of the tabulated data (dispersion formulas are stored evaluated on
    a 1 nm grid). Returns two float64 arrays shaped like ``np.atleast_1d(wavelengths_nm)``.
    Raises ``ValueError`` naming the data range if a wavelength lies outside it.
    """
    name = resolve(name)
    lam, n, k = _material(name)
    w = np.atleast_1d(np.asarray(wavelengths_nm, dtype=np.float64))
    bad = ~((w >= lam[0]) & (w <= lam[-1]))  # NaN is bad too
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(
            f"{name}: optical constants cover {lam[0]:g}-{lam[-1]:g} nm; "
            f"wavelength {w.flat[i]:g} nm (index {i}) is outside"
        )
    return np.interp(w, lam, n), np.interp(w, lam, k)


# -- colorimetry --------------------------------------------------------------------------
def xyz_to_linear_srgb_matrix() -> np.ndarray:
    """3x3 matrix from CIE XYZ to linear sRGB, built from the sRGB primaries and D65 white.

    (IEC 61966-2-1; the white x, y = 0.3127, 0.3290 with Y = 1 maps to (1, 1, 1).)
    """
    xy = _SRGB_XY
    prim = np.stack([xy[:, 0] / xy[:, 1], np.ones(3), (1 - xy.sum(1)) / xy[:, 1]])  # columns: XYZ of R, G, B
    white = np.array([_D65_XY[0] / _D65_XY[1], 1.0, (1 - _D65_XY.sum()) / _D65_XY[1]])
    scale = np.linalg.solve(prim, white)
    return np.linalg.inv(prim * scale[None, :])


@functools.lru_cache(maxsize=None)
def _cie():
    """(lambda (L,), cmf (L, 3), d65 (L,)) on the 1 nm CMF grid over 360-830 nm."""
    cmf = _read_csv(_data("cie", "cie1931_2deg_cmf.csv"), 4)
    d65 = _read_csv(_data("cie", "cie_d65_spd.csv"), 2)
    lam = cmf[:, 0]
    if lam[0] != SPECTRAL_RANGE[0] or lam[-1] != SPECTRAL_RANGE[1] or np.any(np.diff(lam) != 1.0):
        raise ValueError("cie1931_2deg_cmf.csv: expected 360-830 nm at 1 nm")
    if d65[0, 0] > lam[0] or d65[-1, 0] < lam[-1]:
        raise ValueError("cie_d65_spd.csv: must cover 360-830 nm")
    s = np.interp(lam, d65[:, 0], d65[:, 1])
    for a in (lam, cmf, s):
        a.setflags(write=False)
    return lam, cmf[:, 1:], s


@functools.lru_cache(maxsize=None)
def spectral_weights():
    """Wavelength grid (L,) in nm and the reduction weights w (L, 3), each column summing to 1.

    ``F_rgb = F(lambda) @ w`` is the white-balanced linear-sRGB reduction described in the
    module docstring (trapezoidal rule on the 1 nm grid).
    """
    lam, cmf, s = _cie()
    dl = np.ones_like(lam)
    dl[0] = dl[-1] = 0.5  # trapezoidal weights on the uniform 1 nm grid
    w = (cmf @ xyz_to_linear_srgb_matrix().T) * (s * dl)[:, None]
    w = w / w.sum(axis=0)
    w.setflags(write=False)
    return lam, w


def reduce_to_rgb(values) -> np.ndarray:
    """Reduce spectral values (..., L) sampled on :func:`spectral_weights`' grid to (..., 3)."""
    _, w = spectral_weights()
    values = np.asarray(values, dtype=np.float64)
    if values.shape[-1] != w.shape[0]:
        raise ValueError(f"reduce_to_rgb: expected {w.shape[0]} wavelengths on the last axis, got {values.shape[-1]}")
    return values @ w


def index_on_spectral_grid(name: str):
    """(n, k) of a named material on the reduction grid, holding end values outside its data."""
    name = resolve(name)
    lam_m, n, k = _material(name)
    lam, _ = spectral_weights()
    return np.interp(lam, lam_m, n), np.interp(lam, lam_m, k)


@functools.lru_cache(maxsize=None)
def rgb_table(name: str, size: int = TABLE_SIZE) -> np.ndarray:
    """Fresnel reflectance of a named material reduced to linear sRGB, (size, 3), read-only.

    Row j is F_rgb(cos theta = j / (size - 1)): the exact Fresnel reflectance at each
    wavelength of the 1 nm grid, reduced with :func:`reduce_to_rgb`, clipped to [0, 1]
    (baking-time float64: the compiled formula, reduced once per material by numpy).
    """
    n, k = index_on_spectral_grid(name)
    cos = np.linspace(0.0, 1.0, size)
    table = np.clip(reduce_to_rgb(_fr.reflectance(cos, EXACT, n, k, no_table(n.size))), 0.0, 1.0)
    table.setflags(write=False)
    return table


def fresnel_from_params(model: str, ior, eta, k, wavelengths, channels: int, default_ior=None) -> Fresnel:
    """Resolve the index parameters of a spec into a :class:`Fresnel`.

    Parameters
    ----------
    model : str
        Model name, used in error messages (``"<model>.<field>: ..."``).
    ior : str or None
        Material name (case-insensitive, aliases allowed); excludes ``eta``/``k``.
    eta, k : float or array_like (C,) or None
        Numeric relative index; ``k`` defaults to 0 and needs ``eta``.
    wavelengths : array_like (C,) of nm, or None
        Spectral output: one channel per wavelength. None means linear sRGB (C = 3).
    channels : int
        Output channels C.
    default_ior : str or float, optional
        Used when neither ``ior`` nor ``eta`` is given (a name, or a real index).

    Returns
    -------
    Fresnel
        Named + RGB: table mode (cached reduction). Named + wavelengths: exact mode with n, k
        interpolated at the wavelengths. Numbers: exact mode.
    """
    if ior is not None and (eta is not None or k is not None):
        raise ValueError(f"{model}.ior: give either 'ior' (a material name) or 'eta'/'k' numbers, not both")
    if eta is None and k is not None:
        raise ValueError(f"{model}.eta: missing ('k' needs 'eta')")
    if wavelengths is not None:
        wavelengths = np.atleast_1d(np.asarray(wavelengths, dtype=np.float64))
        if wavelengths.size != channels:
            raise ValueError(f"{model}.wavelengths: {wavelengths.size} wavelengths for {channels} channels")
    if ior is None and eta is None:
        if default_ior is None:
            raise ValueError(f"{model}.ior: missing (give 'ior' by name, or 'eta' and optionally 'k')")
        if isinstance(default_ior, str):
            ior = default_ior
        else:
            eta = default_ior
    if ior is not None:
        try:
            name = resolve(ior)
            meta = _catalogue()[name]
            if wavelengths is None:
                if channels != 3:
                    raise ValueError(f"RGB output has 3 channels, not {channels}")
                return Fresnel(table=rgb_table(name), source=(
                    f"{name} ({meta.get('source', '')}), reduced to linear sRGB (CIE 1931 2deg, D65)"))
            n, kk = index_at(name, wavelengths)
        except ValueError as e:
            raise ValueError(f"{model}.ior: {e}") from None
        return Fresnel(eta=n, k=kk, source=f"{name} ({meta.get('source', '')}) at {wavelengths.tolist()} nm")
    e = _channels_of(model, "eta", eta, channels)
    kk = np.zeros(channels) if k is None else _channels_of(model, "k", k, channels)
    if np.any(e <= 0):
        raise ValueError(f"{model}.eta: must be > 0, got {e.tolist()}")
    if np.any(kk < 0):
        raise ValueError(f"{model}.k: must be >= 0, got {kk.tolist()}")
    return Fresnel(eta=e, k=kk, source=f"eta={e.tolist()}, k={kk.tolist()}")


def _channels_of(model: str, field: str, value, channels: int) -> np.ndarray:
    a = np.atleast_1d(np.asarray(value, dtype=np.float64))
    if a.ndim != 1 or a.size not in (1, channels):
        raise ValueError(f"{model}.{field}: expected one value or {channels}, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{model}.{field}: must be finite, got {a.tolist()}")
    return np.broadcast_to(a, (channels,)).copy()
