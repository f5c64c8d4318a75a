"""The model families the service can build, with their parameter schemas."""

from __future__ import annotations

from fastapi import APIRouter
from starlette.concurrency import run_in_threadpool

from brdf import models as brdf_models

router = APIRouter(prefix="/v1", tags=["models"])


@router.get("/models", summary="every model with its parameter schema")
async def list_models() -> list[dict]:
    return await run_in_threadpool(brdf_models.list_models)
