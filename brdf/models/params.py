"""Parameter schema: what a model accepts, with meaning, unit, range and default.

Each model class declares ``params = (Param(...), ...)``; the registry validates a spec
against it and ``models.list_models()`` publishes it. Kinds:

* ``float``  -- one number in [lo, hi]
* ``color``  -- one number, or one per channel (3 for RGB, or one per wavelength)
* ``floats`` -- a non-empty list of numbers, each in [lo, hi]
* ``choice`` -- a string from ``choices``
* ``string`` -- free text (names such as an IOR material; checked by the model)
* ``int``    -- one integer in [lo, hi]
* ``ints``   -- a non-empty list of integers, each in [lo, hi]
* ``spec``   -- a model spec (a JSON object, or its text; checked when it is built)
* ``list``   -- a non-empty JSON list (its items checked by the model)

:func:`check_spec` checks a whole spec against a model's parameters; the registry uses it
for the model classes, and the layers that register factories for their specs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Param:
    name: str
    kind: str
    meaning: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    default: Any = None
    choices: tuple[str, ...] = field(default_factory=tuple)
    #: True when the parameter may be omitted and has no default (the model decides)
    optional: bool = False

    def describe(self) -> dict:
        d = {"name": self.name, "kind": self.kind, "meaning": self.meaning, "unit": self.unit}
        if self.kind in ("float", "color", "floats", "int", "ints"):
            d["range"] = [self.lo, self.hi]
        if self.choices:
            d["choices"] = list(self.choices)
        d["default"] = self.default
        d["required"] = self.default is None and not self.optional
        return d

    def _check_number(self, model: str, x, where: str = "") -> float:
        label = f"{model}.{self.name}{where}"
        if isinstance(x, bool) or not isinstance(x, (int, float, np.integer, np.floating)):
            raise ValueError(f"{label}: expected a number, got {type(x).__name__} {x!r}")
        x = float(x)
        if not math.isfinite(x):
            raise ValueError(f"{label}: must be finite, got {x}")
        if (self.lo is not None and x < self.lo) or (self.hi is not None and x > self.hi):
            raise ValueError(f"{label}: {x} is outside the accepted range [{self.lo}, {self.hi}]")
        return x

    def _check_int(self, model: str, x, where: str = "") -> int:
        label = f"{model}.{self.name}{where}"
        if isinstance(x, bool) or not isinstance(x, (int, np.integer)):
            raise ValueError(f"{label}: expected an integer, got {type(x).__name__} {x!r}")
        x = int(x)
        if (self.lo is not None and x < self.lo) or (self.hi is not None and x > self.hi):
            raise ValueError(f"{label}: {x} is outside the accepted range [{self.lo}, {self.hi}]")
        return x

    def validate(self, model: str, value, channels: int):
        """Return the checked value: float, (C,) array, list of floats or str."""
        label = f"{model}.{self.name}"
        if self.kind == "float":
            return self._check_number(model, value)
        if self.kind == "color":
            if isinstance(value, (list, tuple, np.ndarray)):
                vals = list(value)
                if len(vals) not in (1, channels):
                    raise ValueError(
                        f"{label}: expected one value or {channels} (one per channel), got {len(vals)}"
                    )
                arr = np.array([self._check_number(model, v, f"[{i}]") for i, v in enumerate(vals)])
                return np.broadcast_to(arr, (channels,)).copy()
            return np.full(channels, self._check_number(model, value))
        if self.kind == "floats":
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                value = [value]
            if not isinstance(value, (list, tuple)) or len(value) == 0:
                raise ValueError(f"{label}: expected a non-empty list of numbers, got {value!r}")
            return [self._check_number(model, v, f"[{i}]") for i, v in enumerate(value)]
        if self.kind == "choice":
            if value not in self.choices:
                raise ValueError(f"{label}: {value!r} is not one of {list(self.choices)}")
            return value
        if self.kind == "string":
            if not isinstance(value, str):
                raise ValueError(f"{label}: expected a string, got {type(value).__name__}")
            return value
        if self.kind == "int":
            return self._check_int(model, value)
        if self.kind == "ints":
            if not isinstance(value, (list, tuple)) or len(value) == 0:
                raise ValueError(f"{label}: expected a non-empty list of integers, got {value!r}")
            return [self._check_int(model, v, f"[{i}]") for i, v in enumerate(value)]
        if self.kind == "spec":
            if not isinstance(value, (dict, str)):
                raise ValueError(f"{label}: expected a model spec (a JSON object), got {type(value).__name__}")
            return value
        if self.kind == "list":
            if not isinstance(value, (list, tuple)) or len(value) == 0:
                raise ValueError(f"{label}: expected a non-empty list, got {type(value).__name__} {value!r}")
            return list(value)
        raise AssertionError(f"unknown parameter kind {self.kind}")  # pragma: no cover


def check_spec(model: str, params, spec: dict, channels: int = 3, reserved=("model",)) -> dict:
    """{name: checked value} of every parameter in ``params``: the spec's value, else the
    default, else None for an optional one; ``ValueError`` naming the field for an unknown
    key (other than ``reserved``), a missing required parameter or an invalid value."""
    known = {p.name: p for p in params}
    for key in spec:
        if key not in known and key not in reserved:
            raise ValueError(f"{model}.{key}: unknown parameter (accepted: {', '.join(sorted(known)) or 'none'})")
    values = {}
    for p in params:
        if p.name in spec:
            values[p.name] = p.validate(model, spec[p.name], channels)
        elif p.default is not None:
            values[p.name] = p.validate(model, p.default, channels)
        elif p.optional:
            values[p.name] = None
        else:
            raise ValueError(f"{model}.{p.name}: missing required parameter ({p.meaning})")
    return values


#: parameters shared by every model that reflects through a Fresnel term
INDEX_PARAMS = (
    Param("ior", "string", "named optical constants (see models.optics.list_materials())", optional=True),
    Param("eta", "color", "real part n of the complex refractive index (relative to the outside medium)", "", 1e-3, 100.0, optional=True),
    Param("k", "color", "extinction coefficient (imaginary part of the index); 0 for dielectrics", "", 0.0, 100.0, optional=True),
)
