"""Scenes: prepare exactly the materials (and operations) a render needs."""

from __future__ import annotations

from fastapi import APIRouter, Depends
from starlette.concurrency import run_in_threadpool

from ..catalog import Catalog
from ..deps import get_catalog
from ..schemas import SceneRequest, SceneResponse
from ._docs import BAD_INPUT, NOT_FOUND

router = APIRouter(prefix="/v1", tags=["scenes"])


def scene_wavelengths(scene: SceneRequest):
    return None if scene.channels == "rgb" else list(scene.channels)


@router.post("/scenes", summary="load the named materials and build what the needs use",
             responses={**NOT_FOUND, **BAD_INPUT})
async def prepare_scene(scene: SceneRequest, catalog: Catalog = Depends(get_catalog)) -> SceneResponse:
    return await run_in_threadpool(catalog.prepare_scene, scene.materials, scene.needs,
                                   scene_wavelengths(scene))
