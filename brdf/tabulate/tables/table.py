"""The isotropic half-angle table: a BRDF sampled on a grid in Rusinkiewicz coordinates.

Parameters
----------
=============  ====================================================  =====  ===============  ========
name           meaning                                               unit   range            default
=============  ====================================================  =====  ===============  ========
values         f_r per bin and channel, (n_theta_h, n_theta_d,       1/sr   >= 0, or < 0     --
               n_phi_d, C); negative = not measured                         (not measured)
theta_h        mapping of theta_h to its index: "sqrt" (MERL) or     --     sqrt | linear    sqrt
               "linear"
interpolation  "linear" (multilinear) or "nearest" (MERL's lookup)   --     linear|nearest   linear
weighting      bin weights of the linear lookup: "cos" or "none"     --     cos | none       cos
wavelengths    one channel per wavelength instead of RGB             nm     360-830          None
=============  ====================================================  =====  ===============  ========

Grid (decided once for the project; see docs/table-format.md)
-------------------------------------------------------------
Bin (i, j, k) of an (nh, nd, np) table holds f at its centre,

* theta_h = ((i + 1/2) / nh)^2 pi/2 for ``sqrt`` (MERL: index = sqrt(theta_h / (pi/2)) nh),
  theta_h = (i + 1/2) / nh pi/2 for ``linear``;
* theta_d = (j + 1/2) / nd pi/2;
* phi_d = (k + 1/2) / np pi, phi_d folded into [0, pi) by reciprocity (phi_d ~ phi_d + pi).

Interpolation
-------------
``nearest`` is MERL's reference reader (floor of the mapped coordinate, clamped;
phi_d += pi when negative); a not-measured bin gives 0.

``linear`` is multilinear in the mapped coordinates between bin centres, periodic in
phi_d, clamped in theta_h and theta_d. Each of the 8 neighbours i has its multilinear
weight w_i times the bin weight c_i = cos theta_i cos theta_o of its centre, and

    f = sum_i w_i c_i f_i / sum_i w_i c_i

over the *valid* neighbours only: a neighbour that is not measured (negative value) or
whose centre lies below the horizon is left out and the weights renormalised. Where no
neighbour is valid (a grazing pair whose neighbouring centres all lie below the horizon),
the measured below-horizon neighbours answer instead: they carry the bin weight
``FALLBACK_WEIGHT`` (2^-60) rather than 0, which changes nothing where a valid neighbour
exists, and a bake fills them with the nearest valid value
(:func:`brdf.tabulate.tables.bake.fill_below_horizon`); 0 if nothing is measured near.
This reproduces every bin value at its centre and every constant exactly, and stays
within the neighbours' range. The cosine weights make the lookup
interpolate the projected BRDF f cos theta_i cos theta_o (smooth up to the horizon)
rather than f itself (which grows like 1 / (cos theta_i cos theta_o) for many
microfacet models near grazing): for Cook-Torrance copper at m = 0.2 this halves the
error E (see docs/table-format.md); ``weighting="none"`` gives plain multilinear.
Interpolating with MERL's -1 markers, or with the values below the horizon at full
weight, would cost several percent of error near grazing angles.

Known limits
------------
Isotropic only (phi_h is ignored). Sampling follows f cos theta_i over the half
vector (:mod:`brdf.tabulate.sampling.sampler`). f is not clamped to conserve energy: measured
tables may reflect more than they receive (``energy_conserving`` is False).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import threading
from collections import OrderedDict

import numpy as np

from brdf.models import frame
from brdf.models.base import BRDF
from brdf.models.halfdiff import from_halfdiff

from . import lookup as kernels

MAPPINGS = ("sqrt", "linear")
INTERPOLATIONS = ("linear", "nearest")
MERL_SHAPE = (90, 90, 180)
#: at most this many bins in a table (33.5 M; a 180 x 180 x 720 table is 23 M)
MAX_BINS = 1 << 25


def check_shape(shape, label: str = "shape") -> tuple[int, int, int]:
    """A validated (n_theta_h, n_theta_d, n_phi_d) of positive ints."""
    try:
        dims = tuple(int(x) for x in shape)
        ok = len(dims) == 3 and all(int(x) == x and not isinstance(x, bool) for x in shape)
    except (TypeError, ValueError, OverflowError):  # OverflowError: an infinite float
        ok = False
    if not ok:
        raise ValueError(f"{label}: expected three positive integers [n_theta_h, n_theta_d, n_phi_d], got {shape!r}")
    if min(dims) < 1 or dims[0] * dims[1] * dims[2] > MAX_BINS:
        raise ValueError(f"{label}: {list(dims)} must be positive with at most {MAX_BINS} bins")
    return dims


def check_mapping(theta_h: str, label: str = "theta_h") -> str:
    if theta_h not in MAPPINGS:
        raise ValueError(f"{label}: {theta_h!r} is not one of {list(MAPPINGS)}")
    return theta_h


def bin_centres(shape, theta_h: str = "sqrt"):
    """The 1-D centre angles (theta_h (nh,), theta_d (nd,), phi_d (np,)) in radians."""
    nh, nd, npd = check_shape(shape)
    u = (np.arange(nh) + 0.5) / nh
    th = (u * u if check_mapping(theta_h) == "sqrt" else u) * (np.pi / 2)
    td = (np.arange(nd) + 0.5) / nd * (np.pi / 2)
    pd = (np.arange(npd) + 0.5) / npd * np.pi
    return th, td, pd


def centre_directions(shape, theta_h: str = "sqrt"):
    """(wi, wo) at every bin centre with phi_h = 0, each (nh * nd * np, 3), C order."""
    th, td, pd = bin_centres(shape, theta_h)
    TH, TD, PD = np.meshgrid(th, td, pd, indexing="ij")
    wi, wo = from_halfdiff(TH.ravel(), 0.0, TD.ravel(), PD.ravel())
    return wi, wo


#: bytes of grid arrays (masks, bin weights) kept for the next table of the same grid, in
#: all: a 90 x 90 x 180 grid's weights take 11.7 MB; an array larger than half of it is
#: computed each time (a table's own lookup array dwarfs it) and not kept
GRID_CACHE_BYTES = 32 << 20
_grid_arrays: "OrderedDict[tuple, np.ndarray]" = OrderedDict()
_grid_lock = threading.Lock()


def _grid_cached(fn):
    """Cache ``fn``'s read-only array by its (hashable) arguments, least recently used first
    out, within :data:`GRID_CACHE_BYTES` together with every other function cached so."""

    @functools.wraps(fn)
    def cached(*args):
        key = (fn.__name__,) + args
        with _grid_lock:
            hit = _grid_arrays.get(key)
            if hit is not None:
                _grid_arrays.move_to_end(key)
                return hit
        value = fn(*args)
        if value.nbytes <= GRID_CACHE_BYTES // 2:
            with _grid_lock:
                _grid_arrays[key] = value
                while sum(a.nbytes for a in _grid_arrays.values()) > GRID_CACHE_BYTES:
                    _grid_arrays.popitem(last=False)
        return value

    return cached


@_grid_cached
def _above_horizon(shape, theta_h):
    wi, wo = centre_directions(shape, theta_h)
    mask = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    mask = mask.reshape(shape)
    mask.setflags(write=False)
    return mask


def above_horizon(shape, theta_h: str = "sqrt") -> np.ndarray:
    """Boolean (nh, nd, np): the bin centre's wi and wo are both above the horizon."""
    return _above_horizon(check_shape(shape), check_mapping(theta_h))


WEIGHTINGS = ("cos", "none")

#: bin weight of a measured bin whose centre lies below the horizon: it counts only where
#: no neighbour above the horizon does (see the module notes)
FALLBACK_WEIGHT = 2.0 ** -60


@_grid_cached
def _corner_weights(shape, theta_h, weighting):
    if weighting not in WEIGHTINGS:
        raise ValueError(f"table weighting: {weighting!r} is not one of {list(WEIGHTINGS)}")
    if weighting == "none":
        w = np.ones(shape)
    else:
        wi, wo = centre_directions(shape, theta_h)
        w = np.maximum(wi[:, 2], 0) * np.maximum(wo[:, 2], 0)
        w = w.reshape(shape)
    w.setflags(write=False)
    return w


def corner_weights(shape, theta_h: str = "sqrt", weighting: str = "cos") -> np.ndarray:
    """Weights c of the bins in the linear lookup: cos theta_i cos theta_o of each bin
    centre for "cos", 1 for "none"; read-only (nh, nd, np)."""
    return _corner_weights(check_shape(shape), check_mapping(theta_h), weighting)


class HalfAngleTable(BRDF):
    """An isotropic BRDF tabulated in Rusinkiewicz half/difference angles."""

    name = "table"
    energy_conserving = False

    def __init__(self, values, theta_h: str = "sqrt", interpolation: str = "linear",
                 wavelengths=None, source: dict | None = None, error: dict | None = None,
                 path: str | None = None, weighting: str = "cos"):
        values = np.asarray(values, dtype=np.float64)
        if values.flags.writeable or not values.flags.c_contiguous:
            values = values.copy()  # the table owns its values (caches depend on them)
        if values.ndim == 3:
            values = values[..., None]
        if values.ndim != 4:
            raise ValueError(f"table values must be (n_theta_h, n_theta_d, n_phi_d, C), got shape {values.shape}")
        check_shape(values.shape[:3], "table shape")
        if not np.all(np.isfinite(values)):
            raise ValueError("table values must be finite (use a negative value for 'not measured')")
        values.setflags(write=False)
        #: (nh, nd, np, C) float64, read-only; negative = not measured
        self.values = values
        self.theta_h = check_mapping(theta_h)
        self.interpolation = interpolation
        self.channels = values.shape[3]
        self.wavelengths = None if wavelengths is None else np.asarray(wavelengths, dtype=np.float64)
        if self.wavelengths is not None and self.wavelengths.size != self.channels:
            raise ValueError(f"{self.wavelengths.size} wavelengths for {self.channels} channels")
        #: where the values came from: {"spec": {...}} or {"file": name, "sha256": hex}
        self.source = source or {}
        #: the bake's measured error ({"metric": ..., "interpolation": ..., "value": E, ...})
        self.error = error
        self.path = path
        if weighting not in WEIGHTINGS:
            raise ValueError(f"table weighting: {weighting!r} is not one of {list(WEIGHTINGS)}")
        #: "cos": the linear lookup weights each bin by its centre's cos theta_i cos theta_o
        self.weighting = weighting
        self._lin = None
        self._raw_merl = None  # the stored values of a MERL file this table was read from

    # -- properties ---------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.values.shape[:3])

    @property
    def interpolation(self) -> str:
        return self._interpolation

    @interpolation.setter
    def interpolation(self, value: str) -> None:
        if value not in INTERPOLATIONS:
            raise ValueError(f"table.interpolation: {value!r} is not one of {list(INTERPOLATIONS)}")
        self._interpolation = value

    @property
    def measured(self) -> np.ndarray:
        """Boolean (nh, nd, np, C): bins holding a measured (non-negative) value."""
        return self.values >= 0

    def interpolation_values(self) -> np.ndarray:
        """The packed array the linear lookup reads, float32 (nh, nd, np, C + 1) or
        (..., 2C): c f in the first C channels, then the bin weight c (cos theta_i
        cos theta_o of the centre, or 1; ``FALLBACK_WEIGHT`` where the centre lies below
        the horizon; 0 where the bin is not measured) -- once when every channel is
        measured in the same bins, else once per channel."""
        if self._lin is None:
            c = self.corner_weights()
            measured = self.measured
            above = above_horizon(self.shape, self.theta_h)[..., None]
            w = np.where(measured, np.where(above, c[..., None], FALLBACK_WEIGHT), 0.0)
            shared = bool(np.all(w == w[..., :1]))
            n = self.channels + (1 if shared else self.channels)
            packed = np.empty(self.values.shape[:3] + (n,), dtype=np.float32)
            packed[..., :self.channels] = np.where(measured, self.values, 0.0) * w
            packed[..., self.channels:] = w[..., :1] if shared else w
            self._lin = packed
        return self._lin

    def corner_weights(self) -> np.ndarray:
        """Per-bin weights of the linear lookup, (nh, nd, np) (see the module notes)."""
        return corner_weights(self.shape, self.theta_h, self.weighting)

    def with_interpolation(self, interpolation: str, weighting: str | None = None) -> "HalfAngleTable":
        """A view of the same values with another interpolation (arrays are shared).

        A different ``weighting`` gets its own lookup array and sampling structures.
        """
        t = object.__new__(type(self))
        t.__dict__.update(self.__dict__)
        t.interpolation = interpolation
        if weighting is not None and weighting != self.weighting:
            if weighting not in WEIGHTINGS:
                raise ValueError(f"table.weighting: {weighting!r} is not one of {list(WEIGHTINGS)}")
            t.weighting = weighting
            t._lin = None
            t.__dict__.pop("_sampling", None)
        if self.spec is not None:
            t.spec = {**self.spec, "interpolation": interpolation}
            if t.weighting != "cos":
                t.spec["weighting"] = t.weighting
        return t

    def source_json(self) -> str:
        """The source as a JSON string (for file headers); hashes a source file lazily."""
        src = dict(self.source)
        if "file" in src and "sha256" not in src and self.path and os.path.exists(self.path):
            src["sha256"] = sha256_file(self.path)
            self.source = src
        return json.dumps(src, sort_keys=True)

    # -- BRDF interface -----------------------------------------------------------------
    def eval(self, wi, wo) -> np.ndarray:
        """f_r(wi, wo), (N, C): one compiled pass (validation, normalisation, lookup)."""
        wi = frame.as_directions(wi)
        wo = frame.as_directions(wo)
        if wi.shape[0] != wo.shape[0] and 1 not in (wi.shape[0], wo.shape[0]):
            raise ValueError(
                f"wi and wo must have the same number of rows, got {wi.shape[0]} and {wo.shape[0]}")
        return self._lookup(wi, wo)

    def _eval(self, wi, wo):
        return self._lookup(np.asarray(wi, dtype=np.float64), np.asarray(wo, dtype=np.float64))

    def sample(self, wo, u):
        """Importance sample of f cos(theta_i) (:mod:`brdf.tabulate.sampling.sampler`; one compiled pass,
        the structure built on first use and cached)."""
        from ..sampling import sampler as sampling

        return sampling.sample(self, wo, u)

    def pdf(self, wi, wo):
        """Solid-angle density of :meth:`sample` (exact; 0 where nothing is measured)."""
        from ..sampling import sampler as sampling

        return sampling.pdf(self, wi, wo)

    def _sample(self, wo, u):
        return tuple(self.sample(wo, u))

    def _pdf(self, wi, wo):
        return self.pdf(wi, wo)

    def _lookup(self, wi, wo):
        nearest = self._interpolation == "nearest"
        lin = self.values if nearest else self.interpolation_values()
        return kernels.eval_directions(np.ascontiguousarray(wi), np.ascontiguousarray(wo),
                                       self.values, lin, self.theta_h == "sqrt", nearest)

    def save(self, path) -> None:
        """Write to ``path``: ``.exr`` (any shape) or ``.binary`` (MERL, 90x90x180 RGB)."""
        from .io import save

        save(self, path)

    def __repr__(self) -> str:
        return (f"HalfAngleTable(shape={self.shape}, channels={self.channels}, "
                f"theta_h={self.theta_h!r}, interpolation={self._interpolation!r})")


def sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
