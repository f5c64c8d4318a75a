"""Spec factories for the representations built in this layer ("table", "nbrdf", "neural").

``{"model": "table", "path": "x.exr" | "x.binary", "interpolation": "linear"}`` loads a
file; ``{"model": "table", "source": SPEC, "shape": [90, 90, 180], "theta_h": "sqrt",
"interpolation": "linear"}`` bakes a spec. Bakes are cached in memory (the few most
recent, keyed by the canonical JSON of source, shape and mapping); cached tables share
their read-only values.
"""

from __future__ import annotations

import json
from collections import OrderedDict

from brdf import models
from brdf.models.registry import register_factory

from .neural import nbrdf, onnx_model as neural
from .tables.table import INTERPOLATIONS, MAPPINGS, MERL_SHAPE, WEIGHTINGS, HalfAngleTable, check_mapping, check_shape

CACHE_SIZE = 4
_cache: "OrderedDict[str, HalfAngleTable]" = OrderedDict()

TABLE_KEYS = ("model", "path", "source", "shape", "theta_h", "interpolation", "weighting")

TABLE_DESCRIBE = {
    "description": "Half-angle table: a MERL .binary or table .exr file, or a baked spec",
    "energy_conserving": False,
    "parameters": [
        {"name": "path", "kind": "string", "meaning": "table file (.exr or MERL .binary)", "unit": "",
         "default": None, "required": False},
        {"name": "source", "kind": "spec", "meaning": "spec of the BRDF to bake (instead of path)",
         "unit": "", "default": None, "required": False},
        {"name": "shape", "kind": "ints", "meaning": "[n_theta_h, n_theta_d, n_phi_d] of a bake",
         "unit": "", "default": list(MERL_SHAPE), "required": False},
        {"name": "theta_h", "kind": "choice", "meaning": "theta_h mapping of a bake", "unit": "",
         "choices": list(MAPPINGS), "default": "sqrt", "required": False},
        {"name": "interpolation", "kind": "choice", "meaning": "lookup between bin centres", "unit": "",
         "choices": list(INTERPOLATIONS), "default": "linear", "required": False},
        {"name": "weighting", "kind": "choice", "unit": "", "choices": list(WEIGHTINGS), "default": "cos",
         "required": False, "meaning": "bin weights of the linear lookup: 'cos' weights each neighbour by "
         "cos theta_i cos theta_o of its centre, 'none' is plain multilinear"},
    ],
}


def table_from_spec(spec: dict) -> HalfAngleTable:
    from .tables.bake import bake
    from .tables.io import load

    for key in spec:
        if key not in TABLE_KEYS:
            raise ValueError(f"table.{key}: unknown parameter (accepted: {', '.join(TABLE_KEYS[1:])})")
    interpolation = spec.get("interpolation", "linear")
    if interpolation not in INTERPOLATIONS:
        raise ValueError(f"table.interpolation: {interpolation!r} is not one of {list(INTERPOLATIONS)}")
    weighting = spec.get("weighting", "cos")
    if weighting not in WEIGHTINGS:
        raise ValueError(f"table.weighting: {weighting!r} is not one of {list(WEIGHTINGS)}")
    if ("path" in spec) == ("source" in spec):
        raise ValueError("table.path: give exactly one of 'path' (a file) or 'source' (a spec to bake)")
    if "path" in spec:
        for key in ("shape", "theta_h"):
            if key in spec:
                raise ValueError(f"table.{key}: only with 'source' (a file has its own grid)")
        path = spec["path"]
        if not isinstance(path, str):
            raise ValueError(f"table.path: expected a string, got {type(path).__name__}")
        try:
            table = load(path, interpolation=interpolation)
        except FileNotFoundError:
            raise ValueError(f"table.path: {path}: no such file") from None
        return table if weighting == "cos" else table.with_interpolation(interpolation, weighting)
    shape = check_shape(spec.get("shape", MERL_SHAPE), "table.shape")
    theta_h = check_mapping(spec.get("theta_h", "sqrt"), "table.theta_h")
    source = models.registry.parse_spec(spec["source"])
    key = json.dumps({"source": source, "shape": shape, "theta_h": theta_h}, sort_keys=True)
    table = _cache.get(key)
    if table is None:
        table = bake(source, shape=shape, theta_h=theta_h)
        _cache[key] = table
        while len(_cache) > CACHE_SIZE:
            _cache.popitem(last=False)
    else:
        _cache.move_to_end(key)
    out = table.with_interpolation(interpolation, weighting)
    out.spec = {"model": "table", "source": source, "shape": list(shape), "theta_h": theta_h,
                "interpolation": interpolation}
    if weighting != "cos":
        out.spec["weighting"] = weighting
    return out


def register() -> None:
    register_factory("table", table_from_spec, TABLE_DESCRIBE)
    register_factory("nbrdf", nbrdf.from_spec, nbrdf.DESCRIBE)
    register_factory("neural", neural.from_spec, neural.DESCRIBE)
