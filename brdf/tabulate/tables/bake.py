"""Baking any BRDF (a spec, a model, or another table) into a half-angle table.

Each bin holds the source's f at the bin centre (see :mod:`brdf.tabulate.tables.table`), with
phi_h = 0 (the table is isotropic). Where the centre's wi or wo lies below the horizon
the bin holds 0 (the base class's eval gives 0 there); the linear lookup ignores those
bins. A table source with the same grid is copied (its not-measured markers kept); on
another grid it is resampled with its own linear lookup, and bins with no measured
neighbour stay not measured (-1).

After baking, the error E of the linear table against the source (tabulate.metrics) is
measured on ``error_pairs`` random direction pairs and kept in ``table.error``.
"""

from __future__ import annotations

import json

import numpy as np

from brdf import models
from brdf.models.base import BRDF

from . import lookup as kernels

from .. import metrics
from .table import (MERL_SHAPE, HalfAngleTable, above_horizon, bin_centres, centre_directions,
                    check_mapping, check_shape)

#: pairs used for the error stored with a bake (the docs' error tables use 2^20 or more)
DEFAULT_ERROR_PAIRS = 1 << 18
_CHUNK = 1 << 18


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


def centre_values(brdf: BRDF, shape, theta_h: str) -> np.ndarray:
    """f of ``brdf`` at every bin centre, (nh, nd, np, C); 0 below the horizon."""
    shape = check_shape(shape)
    wi, wo = centre_directions(shape, theta_h)
    out = np.empty((wi.shape[0], brdf.channels))
    for start in range(0, wi.shape[0], _CHUNK):
        sl = slice(start, start + _CHUNK)
        out[sl] = brdf.eval(wi[sl], wo[sl])
    return out.reshape(shape + (brdf.channels,))


def resample(table: HalfAngleTable, shape, theta_h: str) -> np.ndarray:
    """``table``'s values on another grid (linear lookup); -1 where nothing is measured."""
    shape = check_shape(shape)
    if shape == table.shape and theta_h == table.theta_h:
        return np.array(table.values)
    th, td, pd = bin_centres(shape, theta_h)
    TH, TD, PD = np.meshgrid(th, td, pd, indexing="ij")
    v = kernels.interp_angles(TH.ravel(), TD.ravel(), PD.ravel(), table.interpolation_values(),
                              table.theta_h == "sqrt", table.channels)
    v = v.reshape(shape + (table.channels,))
    v[~above_horizon(shape, theta_h)] = 0.0
    return v


def _wavelengths(brdf: BRDF):
    w = getattr(brdf, "wavelengths", None)
    if w is None and brdf.spec is not None:
        w = brdf.spec.get("wavelengths")
    return None if w is None or len(w) != brdf.channels else np.asarray(w, dtype=np.float64)


def bake(source, shape=MERL_SHAPE, theta_h: str = "sqrt", error_pairs: int | None = None,
         seed: int = 0) -> HalfAngleTable:
    """Tabulate ``source`` (a BRDF, a spec dict/JSON, or a HalfAngleTable).

    Parameters
    ----------
    shape : (n_theta_h, n_theta_d, n_phi_d), default MERL's (90, 90, 180)
    theta_h : "sqrt" (MERL) or "linear" mapping of theta_h
    error_pairs : direction pairs for the stored error (0 to skip it; default
        ``DEFAULT_ERROR_PAIRS``)
    """
    if error_pairs is None:
        error_pairs = DEFAULT_ERROR_PAIRS
    shape = check_shape(shape)
    theta_h = check_mapping(theta_h)
    brdf = _as_brdf(source)
    if isinstance(brdf, HalfAngleTable):
        values = resample(brdf, shape, theta_h)
    else:
        values = centre_values(brdf, shape, theta_h)
    table = HalfAngleTable(values, theta_h=theta_h, interpolation="linear",
                           wavelengths=_wavelengths(brdf),
                           source=describe_source(brdf))
    table.spec = {"model": "table", "source": describe_source(brdf), "shape": list(shape),
                  "theta_h": theta_h}
    if error_pairs:
        table.error = {
            "metric": metrics.METRIC_NAME,
            "interpolation": "linear",
            "pairs": int(error_pairs),
            "seed": int(seed),
            "value": metrics.projected_rmse(table, brdf, n=int(error_pairs), seed=seed),
        }
    return table
