"""OpenAPI fragments shared by the routers (error answers, two-transport bodies)."""

from __future__ import annotations

from ..schemas import Error

_ERR = {"model": Error}
NOT_FOUND = {404: {**_ERR, "description": "unknown material"}}
BAD_INPUT = {400: {**_ERR, "description": "malformed body"}, 422: {**_ERR, "description": "invalid input"}}
TOO_LARGE = {413: {**_ERR, "description": "batch or body over its limit"}}
MEDIA = {415: {**_ERR, "description": "unsupported Content-Type"}}
AUTH = {401: {**_ERR, "description": "no bearer token"}, 403: {**_ERR, "description": "wrong token, or writes disabled"}}

BINARY_SCHEMA = {"type": "string", "format": "binary"}


def two_transports(model, binary_doc: str) -> dict:
    """``openapi_extra`` for a body accepted as JSON (``model``) or binary float32 rows."""
    return {"requestBody": {"required": True, "content": {
        "application/json": {"schema": model.model_json_schema()},
        "application/octet-stream": {"schema": {**BINARY_SCHEMA, "description": binary_doc}},
    }}}


def two_answers(model, binary_doc: str) -> dict:
    return {200: {"description": "JSON for a JSON request, float32 rows for a binary one",
                  "content": {"application/json": {"schema": model.model_json_schema()},
                              "application/octet-stream": {"schema": {**BINARY_SCHEMA, "description": binary_doc}}}}}
