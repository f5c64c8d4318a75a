"""Checks of a material file that came from elsewhere (an upload), by format, before it is
served: the whole file read under :mod:`brdf.tabulate.limits` (EXR: header first, then
pixels; MERL: header against length, then values; ONNX: validated and run once in a
limited child process; RGL ``.bsdf``: the tensor header against the length, then every
field), every error naming the file by the ``name`` given.
"""

from __future__ import annotations

import os

from .neural import validate
from .tables import exr, merl

FORMATS = ("exr", "merl", "onnx", "rgl")


def check_material_file(path, fmt: str, name: str, **limit_kw) -> dict:
    """Read and check the file at ``path`` of format ``fmt`` (one of :data:`FORMATS`);
    return ``{"format": fmt, "channels": C}``. ``ValueError`` (``LimitExceeded`` for a
    limit) whose message starts with ``name`` and holds no part of ``path``.
    ``limit_kw``: limits of :func:`.exr.check_layout` (exr) or of
    :func:`.validate.check_upload` (onnx); none for merl and rgl (the reader checks every
    size against the file's length before it allocates)."""
    if fmt == "exr":
        return {"format": fmt, "channels": exr.read(path, name=name, **limit_kw).channels}
    if fmt == "merl":
        if limit_kw:
            raise TypeError(f"merl files take no limits, got {sorted(limit_kw)}")
        return {"format": fmt, "channels": merl.read_raw(path, name).shape[0]}
    if fmt == "onnx":
        return {"format": fmt, "channels": int(validate.check_upload(path, name, **limit_kw)["channels"])}
    if fmt == "rgl":
        from .rgl.model import RGLBRDF

        if limit_kw:
            raise TypeError(f"rgl files take no limits, got {sorted(limit_kw)}")
        try:
            return {"format": fmt, "channels": RGLBRDF(path).channels}
        except ValueError as e:  # the reader names the file by its path: name it as given
            raise ValueError(str(e).replace(os.fspath(path), name)) from None
    raise ValueError(f"{name}: unknown material format {fmt!r} (one of {', '.join(FORMATS)})")
