"""Baking any BRDF (a spec, a model, or another table) into a half-angle table.

Each bin holds the source's f at the bin centre (see :mod:`brdf.tabulate.tables.table`), with
phi_h = 0 (the table is isotropic). Where the centre's wi or wo lies below the horizon
the source has no value (f = 0 there); such a bin holds the value of the nearest bin
above the horizon instead (:func:`fill_below_horizon`), which the nearest lookup returns
for pairs above the horizon that fall in it and the linear lookup uses only where no
neighbour above the horizon exists. A table source with the same grid is copied (its
not-measured markers kept); on another grid it is resampled with its own linear lookup,
and bins with no measured neighbour stay not measured (-1).

After baking, the error E of the linear table against the source (tabulate.metrics) is
measured on ``error_pairs`` random direction pairs and kept in ``table.error``.

The table is isotropic: an anisotropic source (``brdf.isotropic`` False) is refused, since
f at phi_h = 0 would silently stand for every phi_h. With ``average_phi_h`` the bins hold
instead the average of f over phi_h (:func:`average_values`: the midpoint rule with
:data:`PHI_H_NODES` nodes on [0, 2 pi), exact for the Fourier modes of f in phi_h below
that count), and the stored error is that average's E against the anisotropic source.
The 4D table (:mod:`brdf.tabulate.tables.table4d`) keeps phi_h.
"""

from __future__ import annotations

import json

import numpy as np

from brdf import models
from brdf.models.base import BRDF
from brdf.models.halfdiff import from_halfdiff

from . import lookup as kernels

from .. import metrics
from .table import (MERL_SHAPE, HalfAngleTable, above_horizon, bin_centres, centre_directions,
                    check_mapping, check_shape)

#: pairs used for the error stored with a bake (the docs' error tables use 2^20 or more)
DEFAULT_ERROR_PAIRS = 1 << 18
_CHUNK = 1 << 18
#: nodes of the phi_h average (midpoint rule on [0, 2 pi))
PHI_H_NODES = 32


def _as_brdf(source) -> BRDF:
    if isinstance(source, BRDF):
        return source
    return models.from_spec(source)


def describe_source(brdf: BRDF) -> dict:
    """What a baked table records as its source: the spec, or the source file."""
    if isinstance(brdf, HalfAngleTable) and brdf.source:
        return json.loads(brdf.source_json())  # hashes a source file on first use
    if brdf.spec is not None:
        return dict(brdf.spec)
    return {"model": type(brdf).__name__}


#: the passes of :func:`fill_below_horizon`: (axis, from the high end), theta_d towards the
#: pole first (the bin with the same half vector and a smaller difference angle)
_FILL_PASSES = ((1, False), (0, False), (1, True), (0, True), (2, False), (2, True))


def _propagate(v, have, target, axis, reverse):
    """Give every ``target`` bin without a value (``~have``) the value of the last bin with
    one before it along ``axis`` (after it with ``reverse``); in place, returns the new
    ``have``."""
    sl = [slice(None)] * v.ndim
    sl[axis] = slice(None, None, -1) if reverse else slice(None)
    sl = tuple(sl)
    fv, fh = v[sl], have[sl]  # views
    shape = [1] * v.ndim
    shape[axis] = v.shape[axis]
    idx = np.arange(v.shape[axis]).reshape(shape)
    last = np.maximum.accumulate(np.where(fh, idx, -1), axis=axis)
    take = target[sl] & ~fh & (last >= 0)
    fv[take] = np.take_along_axis(fv, np.maximum(last, 0), axis=axis)[take]
    return have | take[sl]


def fill_below_horizon(values: np.ndarray, theta_h: str) -> np.ndarray:
    """``values`` (nh, nd, np, C) with each bin whose centre lies below the horizon given
    the value of the nearest measured bin above it, in place; returns ``values``.

    Nearest along the grid's lines: first the largest smaller theta_d of the same theta_h
    and phi_d, then along theta_h, then the other way and along phi_d, repeated until every
    bin that any measured bin reaches has a value. Bins not measured (negative) above the
    horizon stay so; a channel with no measured bin keeps its zeros."""
    above = above_horizon(values.shape[:3], theta_h)
    for c in range(values.shape[3]):
        v = values[..., c]
        have = above & (v >= 0)
        if not have.any():
            continue
        target = ~above
        v[target] = 0.0
        while True:
            before = int(have.sum())
            for axis, reverse in _FILL_PASSES:
                have = _propagate(v, have, target, axis, reverse)
            if int(have.sum()) == before or have[target].all():
                break
    return values


def check_isotropic(brdf: BRDF, average_phi_h: bool = False) -> None:
    """``ValueError`` naming the way out when ``brdf`` is anisotropic and ``average_phi_h``
    is not set: a 3D table would keep only its phi_h = 0 slice."""
    if not average_phi_h and not brdf.isotropic:
        raise ValueError(
            "table.average_phi_h: the source is anisotropic (f depends on phi_h), which a 3D table "
            "cannot hold; bake a 4D table (shape [NH, NPH, ND, NP], brdf bake --shape NH,NPH,ND,NP) "
            "or set \"average_phi_h\": true to bake the phi_h average")


def average_values(brdf: BRDF, shape, theta_h: str, nodes: int = PHI_H_NODES) -> np.ndarray:
    """The average over phi_h of f at every bin centre, (nh * nd * np, C): the midpoint
    rule, phi_h = (m + 1/2) 2 pi / ``nodes``, m = 0 .. nodes - 1."""
    th, td, pd = bin_centres(shape, theta_h)
    TH, TD, PD = np.meshgrid(th, td, pd, indexing="ij")
    TH, TD, PD = TH.ravel(), TD.ravel(), PD.ravel()
    out = np.zeros((TH.size, brdf.channels))
    for m in range(int(nodes)):
        phi_h = (m + 0.5) * (2 * np.pi / nodes)
        for start in range(0, TH.size, _CHUNK):
            sl = slice(start, start + _CHUNK)
            wi, wo = from_halfdiff(TH[sl], np.full(TH[sl].size, phi_h), TD[sl], PD[sl])
            out[sl] += brdf.eval(wi, wo)
    return out / nodes


def centre_values(brdf: BRDF, shape, theta_h: str, average_phi_h: bool = False) -> np.ndarray:
    """f of ``brdf`` at every bin centre, (nh, nd, np, C); below the horizon, where the
    source has no value, that of the nearest bin above it (:func:`fill_below_horizon`).
    An anisotropic source is refused unless ``average_phi_h`` (then the phi_h average,
    :func:`average_values`)."""
    shape = check_shape(shape)
    check_isotropic(brdf, average_phi_h)
    if average_phi_h and not brdf.isotropic:
        out = average_values(brdf, shape, theta_h)
        return fill_below_horizon(out.reshape(shape + (brdf.channels,)), theta_h)
    wi, wo = centre_directions(shape, theta_h)
    out = np.empty((wi.shape[0], brdf.channels))
    for start in range(0, wi.shape[0], _CHUNK):
        sl = slice(start, start + _CHUNK)
        out[sl] = brdf.eval(wi[sl], wo[sl])
    return fill_below_horizon(out.reshape(shape + (brdf.channels,)), theta_h)


def resample(table: HalfAngleTable, shape, theta_h: str) -> np.ndarray:
    """``table``'s values on another grid (linear lookup); -1 where nothing is measured,
    below the horizon the nearest value above it (:func:`fill_below_horizon`)."""
    shape = check_shape(shape)
    if shape == table.shape and theta_h == table.theta_h:
        return np.array(table.values)
    th, td, pd = bin_centres(shape, theta_h)
    TH, TD, PD = np.meshgrid(th, td, pd, indexing="ij")
    v = kernels.interp_angles(TH.ravel(), TD.ravel(), PD.ravel(), table.interpolation_values(),
                              table.theta_h == "sqrt", table.channels)
    return fill_below_horizon(v.reshape(shape + (table.channels,)), theta_h)


def _wavelengths(brdf: BRDF):
    w = getattr(brdf, "wavelengths", None)
    if w is None and brdf.spec is not None:
        w = brdf.spec.get("wavelengths")
    return None if w is None or len(w) != brdf.channels else np.asarray(w, dtype=np.float64)


def error_record(table: BRDF, brdf: BRDF, error_pairs: int, seed: int) -> dict:
    """What a bake stores as ``table.error``: E of the linear ``table`` against ``brdf``
    on ``error_pairs`` random pairs, and how it was measured."""
    return {
        "metric": metrics.METRIC_NAME,
        "interpolation": "linear",
        "pairs": int(error_pairs),
        "seed": int(seed),
        "value": metrics.projected_rmse(table, brdf, n=int(error_pairs), seed=seed),
    }


def bake(source, shape=MERL_SHAPE, theta_h: str = "sqrt", error_pairs: int | None = None,
         seed: int = 0, average_phi_h: bool = False) -> HalfAngleTable:
    """Tabulate ``source`` (a BRDF, a spec dict/JSON, or a HalfAngleTable).

    Parameters
    ----------
    shape : (n_theta_h, n_theta_d, n_phi_d), default MERL's (90, 90, 180)
    theta_h : "sqrt" (MERL) or "linear" mapping of theta_h
    error_pairs : direction pairs for the stored error (0 to skip it; default
        ``DEFAULT_ERROR_PAIRS``)
    average_phi_h : bake an anisotropic source's phi_h average (refused without it)
    """
    if error_pairs is None:
        error_pairs = DEFAULT_ERROR_PAIRS
    shape = check_shape(shape)
    theta_h = check_mapping(theta_h)
    brdf = _as_brdf(source)
    average_phi_h = bool(average_phi_h) and not brdf.isotropic
    if isinstance(brdf, HalfAngleTable):
        values = resample(brdf, shape, theta_h)
    else:
        values = centre_values(brdf, shape, theta_h, average_phi_h)
    table = HalfAngleTable(values, theta_h=theta_h, interpolation="linear",
                           wavelengths=_wavelengths(brdf),
                           source=describe_source(brdf))
    table.spec = {"model": "table", "source": describe_source(brdf), "shape": list(shape),
                  "theta_h": theta_h}
    if average_phi_h:
        table.spec["average_phi_h"] = True
    if error_pairs:
        table.error = error_record(table, brdf, error_pairs, seed)
        if average_phi_h:  # the value is the average's E against the anisotropic source
            table.error["average_phi_h"] = {"rule": "midpoint", "nodes": PHI_H_NODES}
    return table
