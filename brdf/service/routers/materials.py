"""The material catalog: list, inspect, create (spec or file upload), delete."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, Depends, HTTPException, Path as PathParam, Request, Response
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile
from starlette.requests import Request as StarletteRequest

from .. import uploads
from ..catalog import DESCRIPTION_MAX_LENGTH, ID_MAX_LENGTH, ID_PATTERN, Catalog, check_description, check_id
from ..deps import get_catalog, get_settings, media_type, read_body, require_writer
from ..schemas import MaterialCreate, MaterialDetail, MaterialSummary
from ..settings import Settings
from ._docs import AUTH, BAD_INPUT, MEDIA, NOT_FOUND, TOO_LARGE

router = APIRouter(prefix="/v1/materials", tags=["materials"])

MaterialPath = PathParam(pattern=ID_PATTERN, min_length=1, max_length=ID_MAX_LENGTH, description="material id",
                         examples=["white-lambert"])


_CREATE_BODY = {"requestBody": {"required": True, "content": {
    "application/json": {"schema": MaterialCreate.model_json_schema()},
    "multipart/form-data": {"schema": {
        "type": "object", "required": ["id", "file"],
        "properties": {"id": {"type": "string", "pattern": ID_PATTERN, "minLength": 1, "maxLength": ID_MAX_LENGTH},
                       "description": {"type": "string", "maxLength": DESCRIPTION_MAX_LENGTH},
                       "file": {"type": "string", "format": "binary",
                                "description": "MERL .binary, OpenEXR table or .onnx fit"}}}},
}}}


@router.get("", summary="every material (id, model, description, channels, loaded)")
async def list_materials(catalog: Catalog = Depends(get_catalog)) -> list[MaterialSummary]:
    return catalog.list()


@router.get("/{material_id}", summary="one material with its spec and statistics",
            responses={**NOT_FOUND, **BAD_INPUT})
async def get_material(material_id: str = MaterialPath, catalog: Catalog = Depends(get_catalog)) -> MaterialDetail:
    catalog.entry(material_id)
    return await run_in_threadpool(catalog.details, material_id)


@router.post("", status_code=201, summary="create a material from a spec (JSON) or a file (multipart)",
             dependencies=[Depends(require_writer)], openapi_extra=_CREATE_BODY,
             responses={**AUTH, **BAD_INPUT, **TOO_LARGE, **MEDIA, 409: {"description": "id taken"}})
async def create_material(request: Request, catalog: Catalog = Depends(get_catalog),
                          settings: Settings = Depends(get_settings)) -> MaterialSummary:
    kind = media_type(request)
    if kind in ("application/json", ""):
        body = await read_body(request, int(settings.max_json_mb * 2**20))
        item = MaterialCreate.model_validate_json(body or b"null")
        entry = await run_in_threadpool(catalog.add, item.id, item.spec, item.description, "api")
        return entry.summary()
    if kind == "multipart/form-data":
        return await _create_from_upload(request, catalog, settings)
    raise HTTPException(415, f"Content-Type {kind!r}: send application/json or multipart/form-data")


async def _create_from_upload(request: Request, catalog: Catalog, settings: Settings) -> dict:
    body = await read_body(request, int(settings.max_upload_mb * 2**20) + 64 * 1024)
    form = await _replay(request, body).form(max_files=1, max_fields=8)
    material_id, file = form.get("id"), form.get("file")
    if not isinstance(file, UploadFile):
        raise HTTPException(422, "file: missing (a multipart field named 'file')")
    check_id(material_id)
    description = check_description(form.get("description") or "")
    if material_id in catalog:
        raise HTTPException(409, f"material {material_id!r} exists already")
    data = await file.read()
    fmt = uploads.detect_format(data, file.filename)
    data_dir = request.app.state.data_dir() / "files"

    def build():
        path, spec = uploads.store(data, fmt, data_dir)
        try:
            return catalog.add(material_id, spec, description, "upload", files=(path,))
        except BaseException:
            Path(path).unlink(missing_ok=True)
            raise

    entry = await run_in_threadpool(build)
    return entry.summary()


def _replay(request: Request, body: bytes) -> StarletteRequest:
    """A request whose body is ``body`` (already read and size-checked)."""
    sent = False

    async def receive():
        nonlocal sent
        if sent:
            return {"type": "http.disconnect"}
        sent = True
        return {"type": "http.request", "body": body, "more_body": False}

    return StarletteRequest(request.scope, receive)


@router.delete("/{material_id}", status_code=204, summary="delete a material created over the API",
               dependencies=[Depends(require_writer)],
               responses={**AUTH, **NOT_FOUND, 409: {"description": "a catalog material (not deletable)"}})
async def delete_material(material_id: str = MaterialPath, catalog: Catalog = Depends(get_catalog)):
    await run_in_threadpool(catalog.remove, material_id)
    return Response(status_code=204)
