"""Spec factories for the representations built in this layer ("table", "nbrdf", "neural").

``{"model": "table", "path": "x.exr" | "x.binary", "interpolation": "linear"}`` loads a
file; ``{"model": "table", "source": SPEC, "shape": [90, 90, 180], "theta_h": "sqrt",
"interpolation": "linear"}`` bakes a spec (an anisotropic one only with ``"average_phi_h":
true``); a four-entry ``"shape": [NH, NPH, ND, NP]`` (or a ``"symmetry"`` alone, with the
default 4D shape) bakes the anisotropic table of :mod:`brdf.tabulate.tables.table4d`. A bake is shared while something holds it:
the tables made from one (any interpolation or weighting) share its read-only values and
keep it alive, and the same source, shape and mapping (keyed by their canonical JSON) gets
it again instead of a new bake. The bakes are held only weakly here: once no table made from
a bake is held (by a caller, or the service's memory cache, which counts them against its
budget), it is freed, so this layer keeps no memory of its own outside its callers' budgets.
"""

from __future__ import annotations

import json
import threading
import weakref

from brdf import models
from brdf.models.params import Param, check_spec
from brdf.models.registry import register_factory

from .neural import nbrdf, onnx_model as neural
from .tables.table import (INTERPOLATIONS, MAPPINGS, MAX_BINS, MERL_SHAPE, WEIGHTINGS, HalfAngleTable,
                           check_shape)
from .tables.table4d import DEFAULT_SHAPE as DEFAULT_SHAPE_4D, SYMMETRIES, check_shape4

#: bakes by the canonical JSON of their source, shape and mapping, while a table made from them lives
_bakes: "weakref.WeakValueDictionary[str, HalfAngleTable]" = weakref.WeakValueDictionary()
_bakes_lock = threading.Lock()

#: the parameters of a "table" spec (``path``, or ``source`` with the grid of its bake)
TABLE_PARAMS = (
    Param("path", "string", "table file (.exr or MERL .binary)", optional=True),
    Param("source", "spec", "spec of the BRDF to bake (instead of path)", optional=True),
    Param("shape", "ints", "[n_theta_h, n_theta_d, n_phi_d] of a bake, or [n_theta_h, n_phi_h, n_theta_d, "
          "n_phi_d] of an anisotropic (4D) bake", "", 1, MAX_BINS, list(MERL_SHAPE)),
    Param("symmetry", "choice", "fold of phi_h of a 4D bake: 'orthotropic' (mirror-symmetric in x and y, "
          "phi_h in [0, pi/2]) or 'general' (phi_h in [0, 2 pi)); alone it selects the default 4D shape",
          optional=True, choices=SYMMETRIES),
    Param("average_phi_h", "choice", "bake an anisotropic source into a 3D table as its average over "
          "phi_h (true), instead of refusing it", default=False, choices=(False, True)),
    Param("theta_h", "choice", "theta_h mapping of a bake", default="sqrt", choices=MAPPINGS),
    Param("max_error", "float", "error target in (0, 1) of an adaptive bake: shape and theta_h are "
          "searched (instead of shape and theta_h)", "", 0.0, 1.0, optional=True),
    Param("interpolation", "choice", "lookup between bin centres", default="linear", choices=INTERPOLATIONS),
    Param("weighting", "choice", "bin weights of the linear lookup: 'cos' weights each neighbour by "
          "cos theta_i cos theta_o of its centre, 'none' is plain multilinear", default="cos",
          choices=WEIGHTINGS),
)
TABLE_DESCRIPTION = "Half-angle table: a MERL .binary or table .exr file, or a baked spec"


def table_from_spec(spec: dict) -> HalfAngleTable:
    from .tables.bake import bake
    from .tables.io import load

    if "average_phi_h" in spec and not isinstance(spec["average_phi_h"], bool):
        raise ValueError(f"table.average_phi_h: expected true or false, got {spec['average_phi_h']!r}")
    values = check_spec("table", TABLE_PARAMS, spec)
    interpolation, weighting = values["interpolation"], values["weighting"]
    if ("path" in spec) == ("source" in spec):
        raise ValueError("table.path: give exactly one of 'path' (a file) or 'source' (a spec to bake)")
    if "path" in spec:
        for key in ("shape", "theta_h", "max_error", "symmetry", "average_phi_h"):
            if key in spec:
                raise ValueError(f"table.{key}: only with 'source' (a file has its own grid)")
        path = values["path"]
        try:
            table = load(path, interpolation=interpolation)
        except FileNotFoundError:
            raise ValueError(f"table.path: {path}: no such file") from None
        return table if weighting == "cos" else table.with_interpolation(interpolation, weighting)
    four = values["symmetry"] is not None or ("shape" in spec and len(values["shape"]) == 4)
    if four:
        return _table4d(spec, values)
    average_phi_h = values["average_phi_h"]
    max_error = values.get("max_error")
    if max_error is not None:
        from .tables.adaptive import adaptive_bake, check_target

        max_error = check_target(max_error, "table.max_error")
        for key in ("shape", "theta_h"):
            if key in spec:
                raise ValueError(f"table.{key}: not with 'max_error' (the search chooses the grid)")
    shape = check_shape(values["shape"], "table.shape")
    theta_h = values["theta_h"]
    source = models.registry.parse_spec(values["source"])
    grid = {"max_error": max_error} if max_error is not None else {"shape": shape, "theta_h": theta_h}
    if average_phi_h:
        grid["average_phi_h"] = True
    key = json.dumps({"source": source, **grid}, sort_keys=True)
    with _bakes_lock:
        table = _bakes.get(key)
    if table is None:
        if max_error is not None and average_phi_h:
            raise ValueError("table.average_phi_h: not with 'max_error' (an adaptive bake is isotropic)")
        table = (adaptive_bake(source, max_error) if max_error is not None
                 else bake(source, shape=shape, theta_h=theta_h, average_phi_h=average_phi_h))
        with _bakes_lock:
            table = _bakes.setdefault(key, table)  # another thread's bake of the same, if first
    out = table.with_interpolation(interpolation, weighting)
    out.baked_from = table  # keeps the bake (shared values) alive, and findable, while ``out`` lives
    out.spec = {"model": "table", "source": source, **({"max_error": max_error} if max_error is not None else
                {"shape": list(shape), "theta_h": theta_h}), "interpolation": interpolation}
    if average_phi_h:
        out.spec["average_phi_h"] = True
    if weighting != "cos":
        out.spec["weighting"] = weighting
    return out


def _table4d(spec: dict, values: dict):
    """The anisotropic table of a spec with a four-entry shape or a symmetry (shared while
    held, as the 3D bakes)."""
    from .tables.table4d import DEFAULT_SYMMETRY, bake as bake4d

    for key in ("max_error", "average_phi_h"):
        if key in spec:
            raise ValueError(f"table.{key}: only for a 3D table (a 4D table keeps phi_h)")
    shape = check_shape4(values["shape"] if "shape" in spec else DEFAULT_SHAPE_4D, "table.shape")
    symmetry = values["symmetry"] or DEFAULT_SYMMETRY
    theta_h, interpolation, weighting = values["theta_h"], values["interpolation"], values["weighting"]
    source = models.registry.parse_spec(values["source"])
    grid = {"shape": list(shape), "theta_h": theta_h, "symmetry": symmetry}
    key = json.dumps({"source": source, **grid}, sort_keys=True)
    with _bakes_lock:
        table = _bakes.get(key)
    if table is None:
        table = bake4d(source, shape=shape, symmetry=symmetry, theta_h=theta_h)
        with _bakes_lock:
            table = _bakes.setdefault(key, table)
    out = table.with_interpolation(interpolation, weighting)
    out.baked_from = table
    out.spec = {"model": "table", "source": source, **grid, "interpolation": interpolation}
    if weighting != "cos":
        out.spec["weighting"] = weighting
    return out


def _describe(description: str, params) -> dict:
    """What :func:`brdf.models.list_models` publishes of a model registered here."""
    return {"description": description, "energy_conserving": False,
            "parameters": [p.describe() for p in params]}


def register() -> None:
    """Register "table", "nbrdf" and "neural" (named in the ``brdf.models`` entry-point group)."""
    register_factory("table", table_from_spec, _describe(TABLE_DESCRIPTION, TABLE_PARAMS))
    register_factory("nbrdf", nbrdf.from_spec, _describe(nbrdf.NeuralMERL.__doc__, nbrdf.NeuralMERL.params))
    register_factory("neural", neural.from_spec, _describe(neural.DESCRIPTION, neural.NeuralBRDF.params))
    from .rgl import model as rgl  # "rgl": a measured material of the RGL format (.bsdf)
    register_factory("rgl", rgl.from_spec, rgl.registry_info())
    from . import choose  # "auto": chosen by error budget among the representations above
    register_factory("auto", choose.from_spec, choose.registry_info())
