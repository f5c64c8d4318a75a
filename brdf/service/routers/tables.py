"""A material as a table file: a half-angle table (OpenEXR or MERL binary) or an RGL
``.bsdf`` file (Dupuy and Jakob 2018, :mod:`brdf.tabulate.rgl`).

An anisotropic material leaves as a 4D table (``shape`` NH,NPH,ND,NP, default
:data:`brdf.tabulate.tables.table4d.DEFAULT_SHAPE`) or as RGL; MERL holds isotropic tables
only. An RGL file has the writer's own grids (no ``shape``).

A file is bounded like every answer: its values (cells x channels, float32 for OpenEXR,
three float64 for MERL) within ``BRDF_MAX_ANSWER_MB``, checked before any baking (413).
Exported files are kept with their material in the memory cache
(:meth:`brdf.service.catalog.MemoryCache.keep_table`: a few per material, counted against
``BRDF_CACHE_MB``). A file records its source as a spec that names files by name, never by
a server path (see :meth:`brdf.service.catalog.Catalog.file_names`).
"""

from __future__ import annotations

import math
import re
from typing import Literal

from fastapi import APIRouter, Depends, Query, Response
from starlette.concurrency import run_in_threadpool

from .. import compute
from ..catalog import Catalog
from ..codec import AnswerTooLarge
from ..deps import get_catalog, get_settings
from ..settings import Settings
from ._docs import BAD_INPUT, NOT_FOUND, TOO_LARGE
from .materials import MaterialPath

router = APIRouter(prefix="/v1/materials", tags=["tables"])

_MEDIA = {"exr": "image/x-exr", "merl": "application/octet-stream", "rgl": "application/octet-stream"}
_DIGITS = re.compile(r"[0-9]{1,7}")
#: the shape a table is baked at when none is asked (MERL's)
DEFAULT_SHAPE = (90, 90, 180)


def file_bytes(fmt: str, shape: tuple[int, ...], channels: int) -> int:
    """Bytes of the values of a table file: float32 per channel for OpenEXR, MERL's three
    float64 channels whatever the material's."""
    cells = math.prod(shape)
    return cells * 3 * 8 if fmt == "merl" else cells * max(int(channels), 1) * 4


def check_file_size(fmt: str, shape, channels: int, max_answer_mb: float) -> None:
    """:class:`AnswerTooLarge` (413) when the file would exceed ``BRDF_MAX_ANSWER_MB``."""
    size, limit = file_bytes(fmt, shape, channels), int(max_answer_mb * 2**20)
    if size > limit:
        raise AnswerTooLarge(f"a {fmt} table of shape {list(shape)} with {channels} channels holds {size} "
                             f"bytes of values, over the answer limit of {limit} bytes (BRDF_MAX_ANSWER_MB)")


def parse_shape(text: str | None) -> tuple[int, ...] | None:
    """``"NH,ND,NP"`` -> (NH, ND, NP), or ``"NH,NPH,ND,NP"`` for a 4D table, each in
    [1, 1024] and at most :data:`brdf.service.compute.MAX_TABLE_CELLS` cells in all (checked
    before any work); ``ValueError`` naming the problem."""
    if text is None:
        return None
    parts = text.split(",")
    if len(parts) not in (3, 4) or not all(_DIGITS.fullmatch(p.strip()) for p in parts):
        raise ValueError(f"shape: expected three (NH,ND,NP) or four (NH,NPH,ND,NP) positive integers, "
                         f"got {text[:64]!r}")
    shape = tuple(int(p) for p in parts)
    if min(shape) < 1 or max(shape) > 1024:
        raise ValueError(f"shape: each resolution must be in [1, 1024], got {list(shape)}")
    if math.prod(shape) > compute.MAX_TABLE_CELLS:
        raise ValueError(f"shape: {list(shape)} has more than {compute.MAX_TABLE_CELLS} cells")
    return shape


@router.get("/{material_id}/table", summary="the baked half-angle table as a file",
            response_class=Response,
            responses={200: {"content": {"image/x-exr": {}, "application/octet-stream": {}},
                             "description": "the table file"}, **NOT_FOUND, **BAD_INPUT, **TOO_LARGE})
async def table(material_id: str = MaterialPath, format: Literal["exr", "merl", "rgl"] = Query("exr"),
                shape: str | None = Query(None, description="NH,ND,NP (theta_h, theta_d, phi_d), or "
                                                            "NH,NPH,ND,NP for a 4D table; not with rgl"),
                catalog: Catalog = Depends(get_catalog), settings: Settings = Depends(get_settings)) -> Response:
    catalog.entry(material_id)
    dims = parse_shape(shape)
    if format == "rgl" and dims is not None:
        raise ValueError("shape: not with format=rgl (an RGL file has the writer's own grids)")
    key = (format, dims)

    def work():
        brdf = catalog.brdf(material_id)
        if format == "merl" and (not brdf.isotropic or (dims is not None and len(dims) == 4)):
            raise ValueError(f"format=merl: a MERL file holds an isotropic 3D table; {material_id!r} "
                             + ("is anisotropic" if not brdf.isotropic else "was asked for a 4D shape")
                             + ": ask for format=exr (a 4D table) or format=rgl")
        if format != "rgl":
            own = tuple(getattr(brdf, "shape", ())) if hasattr(brdf, "save") else ()
            default = DEFAULT_SHAPE if brdf.isotropic else compute.default_shape_4d()
            check_file_size(format, dims or own or default, brdf.channels, settings.max_answer_mb)
        entry = catalog.entry(material_id)
        data = catalog.cache.table(entry, key)
        if data is None:
            data = compute.export_table(brdf, format, dims)
            if len(data) > settings.max_answer_mb * 2**20:  # an RGL file's size is the writer's
                raise AnswerTooLarge(f"the {format} file holds {len(data)} bytes, over the answer limit of "
                                     f"{int(settings.max_answer_mb * 2**20)} bytes (BRDF_MAX_ANSWER_MB)")
            catalog.cache.keep_table(entry, key, data, brdf)  # counted in BRDF_CACHE_MB
        return data

    data = await run_in_threadpool(work)
    suffix = compute.TABLE_FORMATS[format]
    return Response(data, media_type=_MEDIA[format],
                    headers={"Content-Disposition": f'attachment; filename="{material_id}{suffix}"'})
