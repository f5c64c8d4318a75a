"""A material as a half-angle table file (OpenEXR or MERL binary).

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
from ..deps import get_catalog
from ._docs import BAD_INPUT, NOT_FOUND
from .materials import MaterialPath

router = APIRouter(prefix="/v1/materials", tags=["tables"])

_MEDIA = {"exr": "image/x-exr", "merl": "application/octet-stream"}
_DIGITS = re.compile(r"[0-9]{1,7}")


def parse_shape(text: str | None) -> tuple[int, int, int] | None:
    """``"NH,ND,NP"`` -> (NH, ND, NP), each in [1, 1024] and at most
    :data:`brdf.service.compute.MAX_TABLE_CELLS` cells in all (checked before any work);
    ``ValueError`` naming the problem."""
    if text is None:
        return None
    parts = text.split(",")
    if len(parts) != 3 or not all(_DIGITS.fullmatch(p.strip()) for p in parts):
        raise ValueError(f"shape: expected three positive integers NH,ND,NP, got {text[:64]!r}")
    shape = tuple(int(p) for p in parts)
    if min(shape) < 1 or max(shape) > 1024:
        raise ValueError(f"shape: each resolution must be in [1, 1024], got {list(shape)}")
    if math.prod(shape) > compute.MAX_TABLE_CELLS:
        raise ValueError(f"shape: {list(shape)} has more than {compute.MAX_TABLE_CELLS} cells")
    return shape


@router.get("/{material_id}/table", summary="the baked half-angle table as a file",
            response_class=Response,
            responses={200: {"content": {"image/x-exr": {}, "application/octet-stream": {}},
                             "description": "the table file"}, **NOT_FOUND, **BAD_INPUT})
async def table(material_id: str = MaterialPath, format: Literal["exr", "merl"] = Query("exr"),
                shape: str | None = Query(None, description="NH,ND,NP (theta_h, theta_d, phi_d)"),
                catalog: Catalog = Depends(get_catalog)) -> Response:
    catalog.entry(material_id)
    dims = parse_shape(shape)
    key = (format, dims)

    def work():
        brdf = catalog.brdf(material_id)
        entry = catalog.entry(material_id)
        data = catalog.cache.table(entry, key)
        if data is None:
            data = compute.export_table(brdf, format, dims)
            catalog.cache.keep_table(entry, key, data, brdf)  # counted in BRDF_CACHE_MB
        return data

    data = await run_in_threadpool(work)
    suffix = compute.TABLE_FORMATS[format]
    return Response(data, media_type=_MEDIA[format],
                    headers={"Content-Disposition": f'attachment; filename="{material_id}{suffix}"'})
