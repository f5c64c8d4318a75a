"""The material catalog: list, inspect, create (spec or file upload), delete.

An uploaded file is checked before it becomes a material (:mod:`brdf.service.uploads`), in a
worker thread (an ONNX graph's validation and first run in a limited child process), and
refused with a JSON ``detail`` naming the upload: 422 for a file that is not a valid
material, 413 for one that asks for more than a reader's limit (channels, decoded bytes,
initialisers), 507 past the data quota (``BRDF_DATA_MAX_MB``), 503 with Retry-After when
every check slot stays busy. Answers never show a server path: a material's spec shows its
upload as ``{"file": {"name", "format", "bytes", "channels"}}``. A material whose spec is
``"auto"`` (chosen by error budget, :mod:`brdf.tabulate.choose`) shows its ``choice``.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException, Path as PathParam, Request, Response
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile
from starlette.requests import Request as StarletteRequest

from brdf.tabulate import choose
from brdf.tabulate.limits import LimitExceeded

from .. import uploads
from ..catalog.materials import public_spec
from ..catalog import DESCRIPTION_MAX_LENGTH, ID_MAX_LENGTH, ID_PATTERN, Catalog, check_description, check_id
from ..deps import get_catalog, get_settings, media_type, read_body, require_writer
from ..schemas import Error, MaterialCreate, MaterialDetail, MaterialSummary
from ..settings import Settings
from ._docs import AUTH, BAD_INPUT, MEDIA, NOT_FOUND, TOO_LARGE

BUSY = {503: {"model": Error, "description": "every check of uploaded files busy (Retry-After)"}}
QUOTA = {507: {"model": Error, "description": "an upload past the data quota (BRDF_DATA_MAX_MB)"}}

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
    return await run_in_threadpool(catalog.list)  # reads the store's records


@router.get("/{material_id}", summary="one material with its spec and statistics",
            responses={**NOT_FOUND, **BAD_INPUT})
async def get_material(material_id: str = MaterialPath, catalog: Catalog = Depends(get_catalog)) -> MaterialDetail:
    catalog.entry(material_id)
    return await run_in_threadpool(_details, catalog, material_id)


def _details(catalog: Catalog, material_id: str) -> dict:
    """The catalog's details, with what an auto spec chose (``choice``, else ``None``)."""
    details = catalog.details(material_id)
    choice = choose.describe(catalog.brdf(material_id))
    if choice is not None:  # its specs name files as the material's own spec does, by no path
        choice = public_spec(choice, catalog.file_names(catalog.entry(material_id)))
    return {**details, "choice": choice}


@router.post("", status_code=201, summary="create a material from a spec (JSON) or a file (multipart)",
             dependencies=[Depends(require_writer)], openapi_extra=_CREATE_BODY,
             responses={**AUTH, **BAD_INPUT, **TOO_LARGE, **MEDIA, 409: {"description": "id taken"}, **BUSY,
                        **QUOTA})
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
    name = uploads.display_name(file.filename)
    fmt = uploads.detect_format(data, file.filename)
    data_dir = request.app.state.data_dir

    def build():
        # checked (an ONNX graph in a child process) and built here, in a worker thread
        stored = uploads.store_checked(data, fmt, name, data_dir() / "files", settings.data_max_mb * 2**20)
        try:
            return catalog.add(material_id, stored.spec, description, "upload", files=(stored.path,),
                               upload=stored.upload)
        except BaseException:
            stored.path.unlink(missing_ok=True)
            raise

    try:
        entry = await run_in_threadpool(build)
    except uploads.QuotaExceeded as e:
        raise HTTPException(507, str(e)) from None
    except uploads.Busy as e:
        raise HTTPException(503, str(e), headers={"Retry-After": "5"}) from None
    except LimitExceeded as e:  # the file asks for more than a reader's limit
        raise HTTPException(413, str(e)) from None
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
