"""Loading and saving tables by file name: ``.binary`` (MERL) or ``.exr`` (the isotropic
table, or the anisotropic 4D table of :mod:`brdf.tabulate.tables.table4d`, told apart by the
file's ``brdfFormat``)."""

from __future__ import annotations

import os

from . import exr, merl
from .table import HalfAngleTable

SUFFIXES = {".binary": merl, ".exr": exr}


def _module(path):
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext not in SUFFIXES:
        raise ValueError(f"{os.fspath(path)}: unknown table format {ext!r} (expected .exr or .binary)")
    return SUFFIXES[ext]


def load(path, interpolation: str = "linear") -> HalfAngleTable:
    """Read a table file (3D or 4D); ``interpolation`` is "linear" or "nearest"."""
    mod = _module(path)
    if not os.path.isfile(os.fspath(path)):
        raise FileNotFoundError(f"{os.fspath(path)}: no such file")
    table = mod.read(path, interpolation=interpolation)
    table.spec = {"model": "table", "path": os.fspath(path), "interpolation": interpolation}
    return table


def save(table: HalfAngleTable, path) -> None:
    """Write ``table`` to ``path`` (format from the suffix)."""
    _module(path).write(table, path)
