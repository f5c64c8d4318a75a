"""The anisotropic half-angle table: a BRDF sampled on a grid over all four Rusinkiewicz
angles (theta_h, phi_h, theta_d, phi_d).

Parameters
----------
=============  =====================================================  =====  ==================  ===========
name           meaning                                                unit   range               default
=============  =====================================================  =====  ==================  ===========
values         f_r per bin and channel, (n_theta_h, n_phi_h,          1/sr   >= 0, or < 0        --
               n_theta_d, n_phi_d, C)                                        (not measured)
theta_h        mapping of theta_h to the first index                  --     sqrt | linear       sqrt
symmetry       the fold of phi_h                                      --     general |           orthotropic
                                                                             orthotropic
interpolation  lookup between bin centres                             --     linear | nearest    linear
weighting      bin weights of the linear lookup                       --     cos | none          cos
isotropic      what the data says of its source (stored in files)     --     bool                False
=============  =====================================================  =====  ==================  ===========

The spec ``{"model": "table", "source": SPEC, "shape": [NH, NPH, ND, NP], "symmetry":
"general" | "orthotropic"}`` bakes one (a four-entry shape selects this table;
:func:`bake`); ``brdf bake --shape NH,NPH,ND,NP --symmetry ...`` writes one as EXR
(docs/table-format.md, "Anisotropic tables").

Coordinates (Rusinkiewicz 1998)
-------------------------------
h = (wi + wo) / |wi + wo| at (theta_h, phi_h), d = R_y(-theta_h) R_z(-phi_h) wi at
(theta_d, phi_d); so wi = R_z(phi_h) R_y(theta_h) d, and wo is wi mirrored about h, i.e.
-d_x, -d_y, d_z in the half vector's frame.

Folds, and why they hold
------------------------
*Reciprocity* (every BRDF): f(wi, wo) = f(wo, wi). Swapping wi and wo keeps h and turns d
into (-d_x, -d_y, d_z): phi_d -> phi_d + pi. So phi_d is stored on [0, pi), as in the
isotropic table.

*Orthotropy* (brushed metal, satin, grooves along x: f(M wi, M wo) = f(wi, wo) for both
mirrors M_x = diag(-1, 1, 1) and M_y = diag(1, -1, 1)). With R_z(a) for the rotation by a
about z, M_y R_z(a) M_y = R_z(-a), M_x = R_z(pi) M_y, and M_y commutes with R_y:

* M_y: h -> phi_h -> -phi_h, and d' = R_y(-theta_h) R_z(phi_h) M_y wi
  = R_y(-theta_h) M_y R_z(-phi_h) wi = M_y d, i.e. phi_d -> -phi_d.
  So f(theta_h, -phi_h, theta_d, -phi_d) = f(theta_h, phi_h, theta_d, phi_d).
* M_x: phi_h -> pi - phi_h, and d' = R_y(-theta_h) R_z(phi_h - pi) R_z(pi) M_y wi
  = R_y(-theta_h) R_z(phi_h) M_y wi = M_y d again: phi_d -> -phi_d.
  So f(theta_h, pi - phi_h, theta_d, -phi_d) = f(theta_h, phi_h, theta_d, phi_d).
* Both (M_x M_y = R_z(pi)): phi_h -> phi_h + pi with d unchanged.

Hence an orthotropic query is folded by phi_h -> phi_h mod 2 pi, then phi_h -> phi_h - pi
when phi_h >= pi (phi_d kept), then (phi_h, phi_d) -> (pi - phi_h, -phi_d) when
phi_h > pi/2, and finally phi_d by reciprocity into [0, pi): phi_h lies in [0, pi/2]. A
``general`` table folds only phi_d and keeps phi_h in [0, 2 pi). (-phi_d folded by
reciprocity is pi - phi_d.) Each fold is checked against the models it is applied to in
the tests, and :func:`bake` refuses a source that is not symmetric under it
(:func:`asymmetry`).

Grid
----
Bin (i, g, j, k) of an (nh, nph, nd, np) table holds f at its centre,

* theta_h, theta_d, phi_d as the isotropic table's
  (:mod:`brdf.tabulate.tables.table`: sqrt or linear theta_h, (j + 1/2) / nd pi/2,
  (k + 1/2) / np pi);
* phi_h = (g + 1/2) / nph P with P = 2 pi (general) or pi/2 (orthotropic).

The bake stores f at each centre; a centre whose wi or wo lies below the horizon holds the
value of the nearest bin above it, filled per phi_h slab by
:func:`brdf.tabulate.tables.bake.fill_below_horizon` (a rotation about z keeps the
heights of wi and wo, so which centres lie below the horizon does not depend on phi_h).

Interpolation
-------------
``nearest``: the bin of the folded angles (floor of each mapped coordinate, clamped); a
not-measured bin gives 0.

``linear``: multilinear in the mapped coordinates between the 16 neighbouring centres,
clamped in theta_h and theta_d, periodic in phi_d (period pi); in phi_h periodic (general)
or, orthotropic, mirrored at the domain's edges: the neighbour beyond phi_h = 0 (or pi/2)
is the edge bin read at -phi_d (the fold M_y, or M_x), so the lookup is continuous across
the folds. Each neighbour carries the bin weight of the isotropic table: c = cos theta_i
cos theta_o at its centre, ``FALLBACK_WEIGHT`` for a measured bin whose centre lies below
the horizon, 0 for a bin not measured, and f = sum w c f / sum w c (see
:meth:`brdf.tabulate.tables.table.HalfAngleTable.interpolation_values`). Kernels:
:mod:`brdf.tabulate.tables.lookup4d`.

Known limits
------------
Sampling follows the table itself: view nodes over (theta_o, phi_o) of piecewise-bilinear
half-vector densities (:mod:`brdf.tabulate.sampling.anisotropic`, built on the first
``sample`` or ``pdf``, folded like the table when it is orthotropic). f is not clamped to conserve
energy (``energy_conserving`` is False). Memory is 4 float32 per RGB bin for the lookup
(16 bytes) besides the float64 values.
"""

from __future__ import annotations

import json
import time

import numpy as np

from brdf.models.base import BRDF, Sample
from brdf.models.halfdiff import from_halfdiff

from .. import metrics
from . import lookup4d as kernels
from .table import (FALLBACK_WEIGHT, MAX_BINS, WEIGHTINGS, HalfAngleTable, above_horizon, bin_centres,
                    check_mapping, corner_weights)

SYMMETRIES = ("general", "orthotropic")
#: the phi_h period P of each symmetry
PHI_H_RANGE = {"general": 2 * np.pi, "orthotropic": np.pi / 2}
#: the default grid (n_theta_h, n_phi_h, n_theta_d, n_phi_d) with the orthotropic fold:
#: anisotropic GGX (alpha_u 0.1, alpha_v 0.4, Cu) within E 1 % (0.49 %) in 57 MiB float32 RGB
#: (docs/anisotropic-tables.md)
DEFAULT_SHAPE = (90, 24, 48, 48)
DEFAULT_SYMMETRY = "orthotropic"
#: random pairs on which a source's asymmetry under the table's folds is measured
ASYMMETRY_PAIRS = 1 << 15
#: refuse a source whose asymmetry under a fold exceeds this (see :func:`asymmetry`)
MAX_ASYMMETRY = 1e-3
_CHUNK = 1 << 18


def check_shape4(shape, label: str = "shape") -> tuple[int, int, int, int]:
    """A validated (n_theta_h, n_phi_h, n_theta_d, n_phi_d) of positive ints."""
    try:
        dims = tuple(int(x) for x in shape)
        ok = len(dims) == 4 and all(int(x) == x and not isinstance(x, bool) for x in shape)
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise ValueError(f"{label}: expected four positive integers [n_theta_h, n_phi_h, n_theta_d, n_phi_d], "
                         f"got {shape!r}")
    if min(dims) < 1 or int(np.prod(dims, dtype=np.int64)) > MAX_BINS:
        raise ValueError(f"{label}: {list(dims)} must be positive with at most {MAX_BINS} bins")
    return dims


def check_symmetry(symmetry: str, label: str = "symmetry") -> str:
    if symmetry not in SYMMETRIES:
        raise ValueError(f"{label}: {symmetry!r} is not one of {list(SYMMETRIES)}")
    return symmetry


def bin_centres4(shape, theta_h: str = "sqrt", symmetry: str = DEFAULT_SYMMETRY):
    """The 1-D centre angles (theta_h, phi_h, theta_d, phi_d) in radians."""
    nh, nph, nd, npd = check_shape4(shape)
    th, td, pd = bin_centres((nh, nd, npd), theta_h)
    ph = (np.arange(nph) + 0.5) / nph * PHI_H_RANGE[check_symmetry(symmetry)]
    return th, ph, td, pd


def _slab_directions(shape, theta_h, phi_h):
    """(wi, wo) at the centres of one phi_h slab, each (nh * nd * np, 3), C order."""
    th, td, pd = bin_centres(shape, theta_h)
    TH, TD, PD = np.meshgrid(th, td, pd, indexing="ij")
    return from_halfdiff(TH.ravel(), np.full(TH.size, phi_h), TD.ravel(), PD.ravel())


def _owned_values(values) -> np.ndarray:
    """A read-only C-contiguous float64 copy (unless already one) of checked table values."""
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 5:
        raise ValueError(f"4D table values must be (n_theta_h, n_phi_h, n_theta_d, n_phi_d, C), "
                         f"got shape {values.shape}")
    check_shape4(values.shape[:4], "table shape")
    if not np.all(np.isfinite(values)):
        raise ValueError("table values must be finite (use a negative value for 'not measured')")
    out = values.copy() if values.flags.writeable or not values.flags.c_contiguous else values
    out.setflags(write=False)  # the table owns its values (the packed lookup array depends on them)
    return out


class AnisotropicTable(BRDF):
    """A BRDF tabulated over (theta_h, phi_h, theta_d, phi_d), importance-sampled by its own
    view-node sampler (:mod:`brdf.tabulate.sampling.anisotropic`)."""

    name = "table"
    energy_conserving = False

    def __init__(self, values, theta_h: str = "sqrt", symmetry: str = DEFAULT_SYMMETRY,
                 interpolation: str = "linear", wavelengths=None, source: dict | None = None,
                 error: dict | None = None, path: str | None = None, weighting: str = "cos",
                 isotropic: bool = False):
        #: (nh, nph, nd, np, C) float64, read-only; negative = not measured
        self.values = _owned_values(values)
        self.theta_h = check_mapping(theta_h)
        self.symmetry = check_symmetry(symmetry)
        self.interpolation = interpolation
        self.channels = self.values.shape[4]
        self.wavelengths = None if wavelengths is None else np.asarray(wavelengths, dtype=np.float64)
        if self.wavelengths is not None and self.wavelengths.size != self.channels:
            raise ValueError(f"{self.wavelengths.size} wavelengths for {self.channels} channels")
        self.source, self.error, self.path = source or {}, error, path
        if weighting not in WEIGHTINGS:
            raise ValueError(f"table weighting: {weighting!r} is not one of {list(WEIGHTINGS)}")
        self.weighting = weighting
        #: the source's isotropy (a 4D table of an isotropic source repeats it over phi_h)
        self.isotropic = bool(isotropic)
        self._lin = None
        self._guided = None

    @property
    def shape(self) -> tuple[int, int, int, int]:
        return tuple(self.values.shape[:4])

    # the isotropic table's accessors and views apply unchanged (they read only values,
    # the interpolation and the weighting)
    interpolation = HalfAngleTable.interpolation
    measured = HalfAngleTable.measured
    with_interpolation = HalfAngleTable.with_interpolation
    eval = HalfAngleTable.eval
    _eval = HalfAngleTable._eval

    def corner_weights(self) -> np.ndarray:
        """Bin weights c of the linear lookup, (nh, nph, nd, np): those of the isotropic
        grid of the same (theta_h, theta_d, phi_d), the same for every phi_h."""
        nh, nph, nd, npd = self.shape
        c = corner_weights((nh, nd, npd), self.theta_h, self.weighting)
        return np.broadcast_to(c[:, None], self.shape)

    def interpolation_values(self) -> np.ndarray:
        """The packed float32 array of the linear lookup, (nh, nph, nd, np, C + 1) or
        (..., 2C): c f per channel, then the bin weight (``FALLBACK_WEIGHT`` below the
        horizon, 0 where not measured), as the isotropic table's."""
        if self._lin is None:
            nh, nph, nd, npd = self.shape
            c = self.corner_weights()
            measured = self.measured
            above = above_horizon((nh, nd, npd), self.theta_h)[:, None, :, :, None]
            w = np.where(measured, np.where(above, c[..., None], FALLBACK_WEIGHT), 0.0)
            shared = bool(np.all(w == w[..., :1]))
            n = self.channels + (1 if shared else self.channels)
            packed = np.empty(self.shape + (n,), dtype=np.float32)
            packed[..., :self.channels] = np.where(measured, self.values, 0.0) * w
            packed[..., self.channels:] = w[..., :1] if shared else w
            self._lin = packed
        return self._lin

    def sampling(self):
        """The table guiding its own sampler (a
        :class:`brdf.tabulate.sampling.anisotropic.GuidedBRDF`), built on first use (again
        for a view with another interpolation, whose copied attributes guide the other)."""
        if self._guided is None or self._guided.brdf is not self:
            from ..sampling.anisotropic import GuidedBRDF, build

            self._guided = GuidedBRDF(self, build(self, symmetry=self.symmetry))
        return self._guided

    def pdf(self, wi, wo) -> np.ndarray:
        """The density of :meth:`sample` in solid angle, (N,)."""
        return self.sampling().pdf(wi, wo)

    def sample(self, wo, u) -> Sample:
        """wi drawn from the table's sampler, with its pdf and weight f cos theta_i / pdf."""
        return self.sampling().sample(wo, u)

    def source_json(self) -> str:
        return json.dumps(self.source, sort_keys=True)

    def _lookup(self, wi, wo):
        nearest = self._interpolation == "nearest"
        packed = self.values if nearest else self.interpolation_values()
        return kernels.eval_directions(np.ascontiguousarray(wi), np.ascontiguousarray(wo), self.values,
                                       packed, self.theta_h == "sqrt", self.symmetry == "orthotropic", nearest)

    def save(self, path) -> None:
        """Write to ``path`` (``.exr``; see docs/table-format.md)."""
        from .io import save

        save(self, path)

    def __repr__(self) -> str:
        return (f"AnisotropicTable(shape={self.shape}, channels={self.channels}, theta_h={self.theta_h!r}, "
                f"symmetry={self.symmetry!r}, interpolation={self._interpolation!r})")


# -- the source's symmetry -------------------------------------------------------------------
def _mirror(w, axis):
    m = np.array(w, dtype=np.float64)
    m[:, axis] = -m[:, axis]
    return m


def asymmetry(brdf: BRDF, symmetry: str, pairs: int = ASYMMETRY_PAIRS, seed: int = 0) -> dict:
    """How far ``brdf`` is from the symmetries a table of ``symmetry`` folds by: for each
    fold ("reciprocity"; orthotropic also "mirror x", "mirror y") the projected relative
    RMS difference (:func:`brdf.tabulate.metrics.projected_rmse_values`) between f at
    ``pairs`` random pairs (uniform on the hemisphere, seeded) and f at their images
    under the fold. A table stores one value for both members of a folded pair, so a
    source of asymmetry a is baked with an error of about a / 2 that no resolution
    removes."""
    wi, wo = metrics.random_pairs(int(pairs), seed=seed)
    f = brdf.eval(wi, wo)
    images = {"reciprocity": (wo, wi)}
    if check_symmetry(symmetry) == "orthotropic":
        images["mirror x"] = (_mirror(wi, 0), _mirror(wo, 0))
        images["mirror y"] = (_mirror(wi, 1), _mirror(wo, 1))
    return {name: metrics.projected_rmse_values(brdf.eval(a, b), f, wi, wo) for name, (a, b) in images.items()}


def check_symmetric(brdf: BRDF, symmetry: str, label: str = "table.symmetry") -> dict:
    """The :func:`asymmetry` of ``brdf``; ``ValueError`` naming the fold when one exceeds
    :data:`MAX_ASYMMETRY` (1e-3: a tenth of the 1 % error budget of the default shape, and
    far above rounding, 1e-12 for float64 models and ~1e-6 for float32 representations)."""
    found = asymmetry(brdf, symmetry)
    for name, value in found.items():
        if not value <= MAX_ASYMMETRY:
            way_out = ('use "symmetry": "general" (brdf bake --symmetry general)' if name != "reciprocity"
                       else "a 4D table needs a reciprocal source")
            raise ValueError(f"{label}: the source is not {symmetry} ({name} changes f by {value:.3g}, "
                             f"more than {MAX_ASYMMETRY:g} relative); {way_out}")
    return found


# -- baking -----------------------------------------------------------------------------------
def centre_values4(brdf: BRDF, shape, theta_h: str = "sqrt", symmetry: str = DEFAULT_SYMMETRY) -> np.ndarray:
    """f of ``brdf`` at every bin centre, (nh, nph, nd, np, C); below the horizon the
    value of the nearest bin above it in the same phi_h slab
    (:func:`brdf.tabulate.tables.bake.fill_below_horizon`)."""
    from .bake import fill_below_horizon

    nh, nph, nd, npd = check_shape4(shape)
    _, ph, _, _ = bin_centres4(shape, theta_h, symmetry)
    out = np.empty((nh, nph, nd, npd, brdf.channels))
    slab = np.empty((nh * nd * npd, brdf.channels))
    for g in range(nph):
        wi, wo = _slab_directions((nh, nd, npd), theta_h, ph[g])
        for start in range(0, wi.shape[0], _CHUNK):
            sl = slice(start, start + _CHUNK)
            slab[sl] = brdf.eval(wi[sl], wo[sl])
        out[:, g] = fill_below_horizon(slab.reshape(nh, nd, npd, brdf.channels).copy(), theta_h)
    return out


def bake(source, shape=DEFAULT_SHAPE, symmetry: str = DEFAULT_SYMMETRY, theta_h: str = "sqrt",
         error_pairs: int | None = None, seed: int = 0) -> AnisotropicTable:
    """Tabulate ``source`` (a BRDF or a spec) on a 4D grid; ``ValueError`` when the source
    is not symmetric under the folds of ``symmetry`` (:func:`check_symmetric`).

    The error E of the linear table against the source (:mod:`brdf.tabulate.metrics`) on
    ``error_pairs`` random pairs (default :data:`brdf.tabulate.tables.bake.DEFAULT_ERROR_PAIRS`,
    0 to skip) is kept in ``table.error``, with the measured asymmetry and the bake's time.
    """
    from .bake import DEFAULT_ERROR_PAIRS, _as_brdf, _wavelengths, describe_source, error_record

    if error_pairs is None:
        error_pairs = DEFAULT_ERROR_PAIRS
    shape = check_shape4(shape)
    theta_h = check_mapping(theta_h)
    symmetry = check_symmetry(symmetry)
    brdf = _as_brdf(source)
    found = check_symmetric(brdf, symmetry)
    start = time.perf_counter()
    values = centre_values4(brdf, shape, theta_h, symmetry)
    seconds = time.perf_counter() - start
    described = describe_source(brdf)
    table = AnisotropicTable(values, theta_h=theta_h, symmetry=symmetry, wavelengths=_wavelengths(brdf),
                             source=described, isotropic=bool(brdf.isotropic))
    table.spec = {"model": "table", "source": described, "shape": list(shape), "theta_h": theta_h,
                  "symmetry": symmetry}
    if error_pairs:
        table.error = {**error_record(table, brdf, error_pairs, seed),
                       "asymmetry": {k: float(v) for k, v in found.items()}, "bake_seconds": round(seconds, 3)}
    return table
