"""Model registry: ``from_spec`` (validation, then construction) and ``list_models``.

A spec is a JSON object ``{"model": NAME, ...parameters}``. Every model also accepts
``"wavelengths": [nm, ...]`` (one output channel per wavelength, 360-830 nm); without it
the output is linear sRGB (D65), 3 channels. Unknown models, unknown parameters, wrong
types and out-of-range values raise ``ValueError`` naming the field.

Keys in :data:`METADATA_KEYS` (``"fit"``: how a fitted spec was made, its measured error)
are provenance stored beside the parameters: ``from_spec`` drops them, at every level
(a table's ``source``, a sum's ``terms``), before the spec is checked and built.
"""

from __future__ import annotations

import json
import math
from importlib.metadata import entry_points
from typing import Callable

import numpy as np

from .params import Param, check_spec

_MODELS: dict[str, type] = {}
_FACTORIES: dict[str, Callable[[dict], object]] = {}

WAVELENGTH_RANGE = (360.0, 830.0)
#: top-level keys of a spec that describe it rather than parameterise it; ignored when building
METADATA_KEYS = ("fit",)


def register(cls):
    """Class decorator: add a model (``cls.name``, ``cls.params``) to the registry."""
    if cls.name in _MODELS or cls.name in _FACTORIES:
        raise ValueError(f"model {cls.name!r} registered twice")
    _MODELS[cls.name] = cls
    return cls


def unregister(name: str) -> None:
    """Remove a model added with :func:`register` (a test's own model, when it is done)."""
    _MODELS.pop(name, None)


def register_factory(name: str, factory: Callable[[dict], object], describe: dict) -> None:
    """Register a model built by another layer (tables, neural nets): ``factory(spec)``.

    Other layers call this from a function named in the ``brdf.models`` entry-point group
    (the tabulate layer's is ``brdf.tabulate.specs:register``), so ``brdf.models`` itself
    imports nothing of ours.
    """
    _FACTORIES[name] = factory
    _FACTORY_INFO[name] = describe


_FACTORY_INFO: dict[str, dict] = {}
#: entry-point group whose functions register representations built in other layers
ENTRY_POINT_GROUP = "brdf.models"
_plugins_loaded = False


def _ensure_plugins() -> None:
    """Call every registration function of the ``brdf.models`` entry-point group, once."""
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True
    for entry in entry_points(group=ENTRY_POINT_GROUP):
        entry.load()()


def parse_spec(spec) -> dict:
    if isinstance(spec, (str, bytes)):
        try:
            spec = json.loads(spec)
        except json.JSONDecodeError as e:
            raise ValueError(f"spec is not valid JSON: {e}") from None
    if not isinstance(spec, dict):
        raise ValueError(f"spec must be a JSON object, got {type(spec).__name__}")
    if "model" not in spec:
        raise ValueError("spec.model: missing (one of: " + ", ".join(sorted(all_names())) + ")")
    return spec


def all_names() -> list[str]:
    _ensure_plugins()
    return sorted(set(_MODELS) | set(_FACTORIES))


def parse_wavelengths(value) -> np.ndarray:
    if not isinstance(value, (list, tuple)) or len(value) == 0:
        raise ValueError("spec.wavelengths: expected a non-empty list of wavelengths in nm")
    if len(value) > 256:
        raise ValueError("spec.wavelengths: at most 256 wavelengths")
    out = []
    for i, x in enumerate(value):
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise ValueError(f"spec.wavelengths[{i}]: expected a number, got {x!r}")
        if not WAVELENGTH_RANGE[0] <= x <= WAVELENGTH_RANGE[1]:
            raise ValueError(
                f"spec.wavelengths[{i}]: {x} nm is outside the accepted range {list(WAVELENGTH_RANGE)}"
            )
        out.append(float(x))
    return np.array(out)


def from_spec(spec):
    """Build a BRDF from a spec (dict or JSON string); raises ``ValueError`` if invalid."""
    spec = parse_spec(spec)
    if any(key in spec for key in METADATA_KEYS):
        spec = {key: value for key, value in spec.items() if key not in METADATA_KEYS}
    name = spec["model"]
    if not isinstance(name, str):
        raise ValueError(f"spec.model: expected a string, got {name!r}")
    if name not in _MODELS:
        _ensure_plugins()
    if name in _FACTORIES:
        return _FACTORIES[name](spec)
    if name not in _MODELS:
        raise ValueError(f"spec.model: unknown model {name!r} (one of: {', '.join(all_names())})")
    cls = _MODELS[name]
    wavelengths = parse_wavelengths(spec["wavelengths"]) if "wavelengths" in spec else None
    channels = 3 if wavelengths is None else len(wavelengths)
    values = check_spec(name, cls.params, spec, channels, reserved=("model", "wavelengths"))
    brdf = cls(wavelengths=wavelengths, **values)
    brdf.channels = channels
    brdf.spec = _jsonable(spec)
    return brdf


def _jsonable(spec: dict) -> dict:
    return json.loads(json.dumps(spec, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


def list_models() -> list[dict]:
    """Every model with its parameters: name, kind, meaning, unit, range, default."""
    _ensure_plugins()
    out = []
    for name, cls in sorted(_MODELS.items()):
        out.append({
            "model": name,
            "description": (cls.__doc__ or "").strip().splitlines()[0],
            "energy_conserving": cls.energy_conserving,
            "parameters": [p.describe() for p in cls.params]
            + [Param("wavelengths", "floats", "output one channel per wavelength instead of RGB",
                     "nm", *WAVELENGTH_RANGE, optional=True).describe()],
        })
    for name, info in sorted(_FACTORY_INFO.items()):
        out.append({"model": name, **info})
    return out
