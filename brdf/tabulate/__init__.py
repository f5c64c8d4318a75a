"""Tabulation: half-angle tables, file formats, sampling structures, neural fits.

>>> from brdf import tabulate
>>> table = tabulate.bake({"model": "lambert"}, shape=(90, 90, 180), theta_h="sqrt")
>>> table.save("x.exr")                        # or "x.binary" (MERL, 90x90x180 RGB only)
>>> table = tabulate.load("x.exr", interpolation="linear")
>>> table.values                               # (n_theta_h, n_theta_d, n_phi_d, C)

``tabulate.fit(source)`` trains a neural fit (PyTorch, the ``train`` extra) and
``result.save("x.onnx")`` writes it; ``{"model": "neural", "path": "x.onnx"}`` serves it.

The "table", "nbrdf" and "neural" models are registered with :mod:`brdf.models.registry`
by :func:`brdf.tabulate.specs.register`, named in the ``brdf.models`` entry-point group:
``brdf.models`` itself never imports this package.
"""

from .tables.bake import bake
from .neural.fit import fit
from .tables.io import load, save
from .tables.table import HalfAngleTable

__all__ = ["HalfAngleTable", "bake", "fit", "load", "save"]
