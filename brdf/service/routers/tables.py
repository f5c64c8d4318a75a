"""A material as a half-angle table file (OpenEXR or MERL binary)."""

from __future__ import annotations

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


def parse_shape(text: str | None) -> tuple[int, int, int] | None:
    """``"NH,ND,NP"`` -> (NH, ND, NP); ``ValueError`` naming the problem."""
    if text is None:
        return None
    parts = text.split(",")
    if len(parts) != 3 or not all(p.strip().isdigit() for p in parts):
        raise ValueError(f"shape: expected three positive integers NH,ND,NP, got {text!r}")
    shape = tuple(int(p) for p in parts)
    if min(shape) < 1 or max(shape) > 1024:
        raise ValueError(f"shape: each resolution must be in [1, 1024], got {list(shape)}")
    return shape


@router.get("/{material_id}/table", summary="the baked half-angle table as a file",
            response_class=Response,
            responses={200: {"content": {"image/x-exr": {}, "application/octet-stream": {}},
                             "description": "the table file"}, **NOT_FOUND, **BAD_INPUT})
async def table(material_id: str = MaterialPath, format: Literal["exr", "merl"] = Query("exr"),
                shape: str | None = Query(None, description="NH,ND,NP (theta_h, theta_d, phi_d)"),
                catalog: Catalog = Depends(get_catalog)) -> Response:
    entry = catalog.entry(material_id)
    dims = parse_shape(shape)
    key = (format, dims)

    def work():
        brdf = catalog.brdf(material_id)
        data = entry.tables.get(key)
        if data is None:
            data = entry.tables[key] = compute.export_table(brdf, format, dims)
        return data

    data = await run_in_threadpool(work)
    suffix = compute.TABLE_FORMATS[format]
    return Response(data, media_type=_MEDIA[format],
                    headers={"Content-Disposition": f'attachment; filename="{material_id}{suffix}"'})
