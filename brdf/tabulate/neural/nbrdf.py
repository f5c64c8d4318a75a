"""Neural fits of real MERL materials (NBRDF; Sztrajman, Rainer, Ritschel & Weyrich 2021,
"Neural BRDF Representation and Importance Sampling").

Parameters
----------
========  ==========================  ====  =================  =======
name      meaning                     unit  range              default
========  ==========================  ====  =================  =======
material  which fitted MERL material  --    see ``MATERIALS``  --
========  ==========================  ====  =================  =======

Each fit is a 6-21-21-3 MLP (:mod:`.network`: its formula, and why the float32 weights
are evaluated in float64) of the Rusinkiewicz angles of (wi, wo), phi_d folded into
[0, pi) by reciprocity, as MERL stores it (so f(wi, wo) = f(wo, wi) exactly).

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

from brdf.models.params import Param, check_spec

from .network import NetworkBRDF

MATERIALS = (
    "alum-bronze", "black-obsidian", "blue-acrylic", "chrome", "gold-metallic-paint",
    "green-latex", "nickel", "pearl-paint", "pink-felt", "red-fabric", "two-layer-gold",
    "white-diffuse-bball",
)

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


class NeuralMERL(NetworkBRDF):
    """Neural fit (NBRDF MLP) of a real MERL material, 1/sr RGB."""

    name = "nbrdf"
    params = (Param("material", "choice", "fitted MERL material", choices=MATERIALS),)

    def __init__(self, material: str):
        super().__init__(load_weights(material))
        self.material = material


def from_spec(spec: dict) -> NeuralMERL:
    values = check_spec("nbrdf", NeuralMERL.params, spec)
    brdf = NeuralMERL(values["material"])
    brdf.spec = {"model": "nbrdf", **values}
    return brdf
