"""Scenes: prepare exactly the materials (and operations) a render needs.

Preparing is open to every client (no token) because it changes no material's answers:
wavelengths other than a material's own are served by derived materials, whose ids the
answer gives (:mod:`brdf.service.catalog.scenes`). An error budget whose choice is stored
(by a start-up scene, or an earlier scene with the token) is open too; one not chosen yet
needs the token, like a write: choosing measures candidates, bakes tables and may fit
models (seconds to minutes of a worker), and stores the choice for every client.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, Header, HTTPException
from starlette.concurrency import run_in_threadpool

from ..catalog import Catalog
from ..deps import get_catalog, get_settings, require_writer
from ..settings import Settings
from ..schemas import Error, SceneRequest, SceneResponse
from ._docs import BAD_INPUT, NOT_FOUND

router = APIRouter(prefix="/v1", tags=["scenes"])


def scene_wavelengths(scene: SceneRequest):
    return None if scene.channels == "rgb" else list(scene.channels)


def scene_budgets(scene: SceneRequest) -> dict:
    """{id: {"max_error", "optimize"}} of the materials with a budget (the scene's or their own)."""
    out = {m: {"max_error": x, "optimize": scene.optimize} for m, x in scene.budgets.items()}
    if scene.max_error is not None:
        for m in scene.materials:
            out.setdefault(m, {"max_error": scene.max_error, "optimize": scene.optimize})
    return out


@router.post("/scenes", summary="load the named materials and build what the needs use; other channels "
             "(wavelengths) get derived materials <id>.nm<C>-<hash>, named in the answer",
             responses={**NOT_FOUND, **BAD_INPUT,
                        401: {"model": Error, "description": "a budget not chosen yet, without the token"},
                        403: {"model": Error, "description": "a budget not chosen yet, with a wrong token or none "
                              "configured"},
                        409: {"model": Error, "description": "a catalog material has the derived id"},
                        413: {"model": Error, "description": "a derived material larger than the cache budget"}})
async def prepare_scene(scene: SceneRequest, catalog: Catalog = Depends(get_catalog),
                        authorization: str | None = Header(None, description="Bearer <BRDF_API_TOKEN>: needed "
                                                           "for a budget not chosen yet"),
                        settings: Settings = Depends(get_settings)) -> SceneResponse:
    """Build the named materials and what ``needs`` uses of them, and report time and memory.

    ``channels`` other than a material's own (a list of wavelengths, at most 64) never change
    what its id answers for other clients: the scene gets a derived material, id
    ``<id>.nm<C>-<hash>`` (C wavelengths; the hash of the id, its spec and the wavelengths),
    built from the material's spec with those wavelengths and evicted from memory like any
    other; query it by the ``id`` the answer gives for each material. ``"rgb"`` (the
    default) keeps each material's own channels.

    ``max_error`` (and per material ``budgets``) answers each material in the cheapest
    representation (by ``optimize``) whose error E is shown within the budget at 95 %
    confidence, as a derived material ``<id>.auto-<hash>``; the answer says per material
    what was chosen (``choice``), and the choice is stored so that the same scene started
    again measures and bakes nothing but the chosen representation. A budget not chosen yet
    needs the token (401 / 403 otherwise, naming the materials).
    """
    budgets, wavelengths = scene_budgets(scene), scene_wavelengths(scene)
    if budgets:
        unchosen = await run_in_threadpool(catalog.unchosen, budgets, wavelengths)
        if unchosen:
            try:
                await require_writer(authorization, settings)
            except HTTPException as e:
                raise HTTPException(e.status_code, f"{e.detail}: choosing a representation within a new budget "
                                    f"(for {', '.join(map(repr, unchosen[:5]))}) needs the token; a budget "
                                    "chosen before needs none", headers=e.headers) from None
    return await run_in_threadpool(catalog.prepare_scene, scene.materials, scene.needs, wavelengths,
                                   budgets=budgets)
