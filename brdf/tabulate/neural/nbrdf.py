"""Neural fits of real MERL materials (NBRDF; Sztrajman, Rainer, Ritschel & Weyrich 2021,
"Neural BRDF Representation and Importance Sampling").

Parameters
----------
========  ==============================================  ====  ==========================  =======
name      meaning                                         unit  range                       default
========  ==============================================  ====  ==========================  =======
material  which fitted MERL material (see ``MATERIALS``)  --    one of the 12 shipped fits  --
========  ==============================================  ====  ==========================  =======

Each fit is a 6-21-21-3 MLP evaluated in float32:

    x  = [h_x, h_y, h_z, d_x, d_y, d_z],  h = (sin th, 0, cos th),
         d = (sin td cos pd, sin td sin pd, cos td)
    h1 = relu(x W1 + b1);  h2 = relu(h1 W2 + b2);  f_rgb = max(exp(h2 W3 + b3) - 1, 0)

with (th, td, pd) the Rusinkiewicz angles of (wi, wo) and pd folded into [0, pi) by
reciprocity, as MERL stores it (so f(wi, wo) = f(wo, wi) exactly).

Units: the nets were trained on MERL values already multiplied by MERL's RGB scales
(1/1500, 1.15/1500, 1.66/1500), so their output is f_r in 1/sr and no further scale is
applied. Check: white-diffuse-bball evaluates to 0.1-0.15 /sr at normal incidence and
chrome to more than 500 /sr at theta_h = 0; with the scales applied again they would be
~1e-4 /sr, without the exp they would be negative.

Known limits: a fit, not the measurement (errors of a few percent against MERL, larger at
grazing angles); RGB only; not energy conserving by construction. Sampling is the base
class's cosine sampler. Data: ``tabulate/data/nbrdf`` (provenance and licence there).
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources

import numpy as np

from brdf.models.base import BRDF
from brdf.models.halfdiff import fold_phi_d, to_halfdiff

MATERIALS = (
    "alum-bronze", "black-obsidian", "blue-acrylic", "chrome", "gold-metallic-paint",
    "green-latex", "nickel", "pearl-paint", "pink-felt", "red-fabric", "two-layer-gold",
    "white-diffuse-bball",
)

DESCRIBE = {
    "description": "Neural fit (NBRDF MLP) of a real MERL material, 1/sr RGB",
    "energy_conserving": False,
    "parameters": [{
        "name": "material", "kind": "choice", "meaning": "fitted MERL material", "unit": "",
        "choices": list(MATERIALS), "default": None, "required": True,
    }],
}

_LAYERS = ("W1", "b1", "W2", "b2", "W3", "b3")
_SHAPES = {"W1": (6, 21), "b1": (21,), "W2": (21, 21), "b2": (21,), "W3": (21, 3), "b3": (3,)}


@lru_cache(maxsize=None)
def load_weights(material: str) -> tuple[np.ndarray, ...]:
    """The six float32 arrays of a shipped fit (checked shapes)."""
    if material not in MATERIALS:
        raise ValueError(f"nbrdf.material: unknown material {material!r} (one of: {', '.join(MATERIALS)})")
    ref = resources.files("brdf.tabulate") / "data" / "nbrdf" / f"{material}.npz"
    with resources.as_file(ref) as path, np.load(path) as z:
        out = []
        for name in _LAYERS:
            a = np.asarray(z[name], dtype=np.float32)
            if a.shape != _SHAPES[name]:
                a = a.reshape(_SHAPES[name])
            a.setflags(write=False)
            out.append(a)
    return tuple(out)


def mlp(x: np.ndarray, weights) -> np.ndarray:
    """The NBRDF network on float32 inputs (N, 6) -> float32 (N, 3), clamped at 0."""
    W1, b1, W2, b2, W3, b3 = weights
    h = np.maximum(x @ W1 + b1, np.float32(0))
    h = np.maximum(h @ W2 + b2, np.float32(0))
    z = h @ W3 + b3
    with np.errstate(over="ignore"):
        f = np.exp(z) - np.float32(1)
    f = np.where(np.isfinite(f), f, np.float32(0))  # an overflowing exp is not a value
    return np.maximum(f, np.float32(0))


def net_inputs(theta_h, theta_d, phi_d) -> np.ndarray:
    """x = [h, d] of the README formula, float32 (N, 6)."""
    x = np.empty((np.size(theta_h), 6), dtype=np.float32)
    x[:, 0] = np.sin(theta_h)
    x[:, 1] = 0.0
    x[:, 2] = np.cos(theta_h)
    sd = np.sin(theta_d)
    x[:, 3] = sd * np.cos(phi_d)
    x[:, 4] = sd * np.sin(phi_d)
    x[:, 5] = np.cos(theta_d)
    return x


class NeuralMERL(BRDF):
    """Neural (NBRDF) fit of a measured MERL material."""

    name = "nbrdf"
    energy_conserving = False

    def __init__(self, material: str):
        self.material = material
        self.weights = load_weights(material)
        self.channels = 3

    def eval_angles(self, theta_h, theta_d, phi_d) -> np.ndarray:
        """f at Rusinkiewicz angles (phi_d folded here), (N, 3) float64."""
        x = net_inputs(np.ravel(theta_h), np.ravel(theta_d), fold_phi_d(np.ravel(phi_d)))
        return mlp(x, self.weights).astype(np.float64)

    def _eval(self, wi, wo):
        theta_h, _, theta_d, phi_d = to_halfdiff(wi, wo)
        return self.eval_angles(theta_h, theta_d, phi_d)


def from_spec(spec: dict) -> NeuralMERL:
    for key in spec:
        if key not in ("model", "material"):
            raise ValueError(f"nbrdf.{key}: unknown parameter (accepted: material)")
    if "material" not in spec:
        raise ValueError("nbrdf.material: missing required parameter (one of: " + ", ".join(MATERIALS) + ")")
    material = spec["material"]
    if not isinstance(material, str):
        raise ValueError(f"nbrdf.material: expected a string, got {type(material).__name__}")
    brdf = NeuralMERL(material)
    brdf.spec = {"model": "nbrdf", "material": material}
    return brdf
