"""Liveness, readiness and Prometheus metrics."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from starlette.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, PlainTextResponse, Response

from ..deps import get_catalog, get_metrics

router = APIRouter(tags=["health"])


@router.get("/healthz", summary="liveness: the process answers")
async def healthz():
    return {"status": "ok"}


@router.get("/readyz", summary="readiness: the start-up scene is prepared",
            responses={503: {"description": "still preparing, or the start-up scene failed"}})
async def readyz(request: Request):
    state = request.app.state
    if state.startup_error is not None:
        return JSONResponse({"status": "failed", "detail": state.startup_error}, status_code=503)
    if not state.ready.is_set():
        return JSONResponse({"status": "starting"}, status_code=503)
    return {"status": "ready", "materials": len(state.catalog)}


@router.get("/metrics", summary="Prometheus text exposition, summed over every worker",
            response_class=PlainTextResponse)
async def metrics(metrics=Depends(get_metrics), catalog=Depends(get_catalog)):
    text, content_type = await run_in_threadpool(metrics.render, catalog)  # reads every worker's files
    return Response(text, media_type=content_type)
