"""Shared state handed to the routers through ``Depends`` (override these in tests).

The dependencies are ``async`` on purpose: FastAPI runs plain ``def`` dependencies in the
thread pool, which would cost a thread hop each per request.
"""

from __future__ import annotations

import hmac

from fastapi import Depends, Header, HTTPException, Request

from .catalog import Catalog
from .metrics import Metrics
from .settings import Settings


async def get_settings(request: Request) -> Settings:
    return request.app.state.settings


async def get_catalog(request: Request) -> Catalog:
    return request.app.state.catalog


async def get_metrics(request: Request) -> Metrics:
    return request.app.state.metrics


async def require_writer(authorization: str | None = Header(None, description="Bearer <BRDF_API_TOKEN>"),
                         settings: Settings = Depends(get_settings)) -> None:
    """Writes need ``Authorization: Bearer <BRDF_API_TOKEN>``; none are allowed without a token."""
    if not settings.api_token:
        raise HTTPException(403, "writes are disabled: the server has no BRDF_API_TOKEN configured")
    if not authorization:
        raise HTTPException(401, "missing Authorization: Bearer <token>", headers={"WWW-Authenticate": "Bearer"})
    scheme, _, token = authorization.partition(" ")
    if scheme.lower() != "bearer" or not token:
        raise HTTPException(401, "Authorization must be 'Bearer <token>'", headers={"WWW-Authenticate": "Bearer"})
    if not hmac.compare_digest(token.strip().encode(), settings.api_token.encode()):
        raise HTTPException(403, "invalid token")


class BodyTooLarge(Exception):
    """A request body over its size limit (answered 413)."""


async def read_body(request: Request, limit: int, what: str = "") -> bytes:
    """The request body, refusing (413) more than ``limit`` bytes before reading it all.

    ``what`` names the limit in the message (e.g. the batch limit in rows).
    """
    what = what or f"the limit of {limit} bytes"
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit:
        raise BodyTooLarge(f"request body of {declared} bytes exceeds {what}")
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise BodyTooLarge(f"request body exceeds {what}")
        chunks.append(chunk)
    return b"".join(chunks)


def media_type(request: Request) -> str:
    """The request's media type, lower case, without parameters ('' when absent)."""
    return request.headers.get("content-type", "").split(";")[0].strip().lower()
