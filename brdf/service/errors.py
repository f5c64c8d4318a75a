"""Mapping of errors to HTTP answers: every bad input is a 4xx with ``{"detail": ...}``.

* ``ValueError`` from the model layer (bad spec, bad shapes) -> 422 with its message;
* malformed binary bodies and JSON syntax -> 400; batches or bodies over a limit -> 413;
* a Content-Type that is neither JSON nor binary rows -> 415;
* a client gone before its whole body arrived -> 400 (nobody reads it; nothing is logged);
* a body that sends nothing for ``BRDF_BODY_TIMEOUT_S`` (or is trickled) -> 408 and the
  connection closed; a worker out of its body budget, or with its query queue full -> 503
  with ``Retry-After`` (``HTTPException`` raised by :mod:`brdf.service.deps` and the query
  routes, answered by FastAPI's own handler, headers included);
* unknown material -> 404; an id already taken, or deleting a catalog material -> 409;
* anything else -> 500 with a generic message (the traceback goes to the log only).
"""

from __future__ import annotations

import json
import logging

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.responses import JSONResponse
from pydantic import ValidationError
from starlette.requests import ClientDisconnect

from .catalog import CatalogFileError, Conflict, MaterialNotFound
from .codec import BatchTooLarge, CodecError
from .deps import BodyTooLarge
from .query import UnsupportedMedia

log = logging.getLogger("brdf.service")


def _answer(status: int, detail) -> JSONResponse:
    return JSONResponse({"detail": detail}, status_code=status)


def validation_detail(e: ValidationError) -> list:
    return jsonable_encoder(e.errors(include_url=False, include_context=False, include_input=False))


#: exceptions that are the client's fault and their status, most specific first
CLIENT_ERRORS = ((MaterialNotFound, 404), (Conflict, 409), (ValidationError, 422),
                 (json.JSONDecodeError, 400), (CodecError, 400), (ClientDisconnect, 400), (UnsupportedMedia, 415),
                 (CatalogFileError, 422), (BatchTooLarge, 413), (BodyTooLarge, 413), (ValueError, 422))


def client_error(e: BaseException) -> tuple[int, object] | None:
    """(status, detail) of an exception that is the client's fault, None for anything else
    (the handlers :func:`install` registers answer with it)."""
    for kind, status in CLIENT_ERRORS:
        if isinstance(e, kind):
            if isinstance(e, ValidationError):
                return status, validation_detail(e)
            if isinstance(e, json.JSONDecodeError):
                return status, f"body is not valid JSON: {e}"
            if isinstance(e, ClientDisconnect):
                return status, "the client went away before sending its whole body"
            return status, str(e)
    return None


def install(app: FastAPI) -> None:
    async def _client_error(request: Request, e: Exception):
        status, detail = client_error(e)
        return _answer(status, detail)

    for kind, _ in CLIENT_ERRORS:
        app.add_exception_handler(kind, _client_error)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, e: Exception):  # pragma: no cover - a bug if reached
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return _answer(500, "internal server error")
