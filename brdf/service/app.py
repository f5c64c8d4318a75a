"""App factory: ``create_app(settings)`` builds the FastAPI application.

Layout follows FastAPI's "Bigger Applications": one router per area (``service.routers``),
shared state (settings, catalog, metrics) reached through ``Depends`` (``service.deps``),
errors mapped to 4xx answers in one place (``service.errors``).
"""

from __future__ import annotations

import logging
import os
import shutil
import threading
from contextlib import asynccontextmanager
from pathlib import Path

import anyio.to_thread
from fastapi import FastAPI

from . import errors, tuning, uploads
from .catalog import Catalog, CatalogFileError, read_document
from .catalog.store import private_folder
from .deps import BodyBudget, BodyGuard
from .metrics import Metrics, MetricsMiddleware
from .routers import health, materials, models, queries, scenes, tables
from .routers.scenes import scene_budgets, scene_wavelengths
from .schemas import SceneRequest
from .settings import Settings

log = logging.getLogger("brdf.service")
#: what each process logs (with its pid) once it answers queries (``/readyz`` 200)
READY_LOG = "ready: process"

DESCRIPTION = """Evaluate, sample and tabulate BRDFs in batches.

* Local shading frame: normal +z, tangent +x; `wi` towards the light, `wo` towards the
  viewer, both pointing away from the surface; `eval` is f_r in 1/sr without the cosine
  (`?cosine=true` multiplies by cos theta_i).
* Query bodies are JSON or `application/octet-stream` little-endian float32 rows
  (eval, pdf, eval_pdf: `wi.xyz, wo.xyz`; sample: `wo.xyz, u0, u1, u2`); binary answers
  carry `X-Count` and `X-Channels` (eval: N x C, pdf: N x 1, eval_pdf: N x (C + 1) with f
  then pdf, sample: N x (3 + 1 + C)).
* Directions below the horizon, of zero length, or with a NaN/Inf component are invalid:
  f = 0 and pdf = 0, and a sample from them has pdf 0 and weight 0. Nothing answers NaN.
* Errors are 4xx with `{"detail": ...}`; writes need `Authorization: Bearer <token>`.
"""


def load_scene(path) -> SceneRequest:
    """Read and check a scene file (JSON or TOML, the body of ``POST /v1/scenes``)."""
    from pydantic import ValidationError

    try:
        return SceneRequest.model_validate(read_document(path))
    except ValidationError as e:
        raise CatalogFileError(f"{path}: not a valid scene: {errors.validation_detail(e)}") from None


def create_app(settings: Settings | None = None) -> FastAPI:
    """The service for ``settings`` (default: read from the ``BRDF_*`` environment).

    Catalog and scene files are read and checked here, so a bad file fails at start-up;
    the scene itself is prepared in the background (``/readyz`` answers 503 until done).
    """
    settings = settings or Settings()
    catalog = Catalog.from_settings(settings)
    scene = load_scene(settings.scene) if settings.scene else None
    if scene is not None:
        unknown = [m for m in scene.materials if m not in catalog]
        if unknown:
            raise CatalogFileError(f"{settings.scene}: unknown materials {unknown}")

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        # the pool run_in_threadpool draws from: bounded, so memory stays bounded under load
        anyio.to_thread.current_default_thread_limiter().total_tokens = settings.threads
        tuning.keep_freed_memory()  # per-request arrays reuse their pages (service.tuning)
        store = app.state.catalog.store
        if store is not None:  # the first process of a server start sweeps what a killed one left
            store.attach(uploads=app.state.data_dir.uploads())
        if scene is None:
            _ready(app)
        else:
            threading.Thread(target=_prepare_startup_scene, args=(app, scene), daemon=True,
                             name="brdf-scene").start()
        try:
            yield
        finally:
            if store is not None:
                store.detach()
            app.state.data_dir.remove_scratch()

    app = FastAPI(title="BRDF service", version="1", description=DESCRIPTION, lifespan=lifespan)
    app.state.settings = settings
    app.state.catalog = catalog
    app.state.metrics = Metrics()
    catalog.cache.on_change = app.state.metrics.cache_changed
    app.state.ready = threading.Event()
    app.state.startup_error = None
    app.state.scene_report = None
    app.state.data_dir = _DataDir(settings)
    # bounds per worker: request-body bytes in flight and their stalls, queries waiting for a thread
    app.state.body_budget = BodyBudget(int(settings.body_budget_mb * 2**20))
    app.state.query_queue = queries.QueryQueue(settings.max_queued)
    errors.install(app)
    app.add_middleware(BodyGuard, budget=app.state.body_budget, timeout_s=settings.body_timeout_s)
    app.add_middleware(MetricsMiddleware, metrics=app.state.metrics)
    for module in (health, models, materials, queries, tables, scenes):
        app.include_router(module.router)
    return app


def _ready(app: FastAPI) -> None:
    """Mark this process ready (``/readyz``) and say so in the log (one line per worker)."""
    app.state.ready.set()
    log.info("%s %d", READY_LOG, os.getpid())


def _prepare_startup_scene(app: FastAPI, scene: SceneRequest) -> None:
    try:
        report = app.state.catalog.prepare_scene(scene.materials, scene.needs, scene_wavelengths(scene),
                                                 in_place=True,  # operator config: sets the materials' channels
                                                 budgets=scene_budgets(scene))
        app.state.scene_report = report
        log.info("scene prepared: %d materials in %.2f s", len(report["materials"]), report["seconds"])
        _ready(app)
    except Exception as e:  # reported by /readyz
        log.exception("start-up scene failed")
        app.state.startup_error = str(e)


class _DataDir:
    """The data folder: ``BRDF_DATA_DIR``, or a scratch folder made on first use and removed
    at shutdown. It holds ``materials`` (the :mod:`store <brdf.service.catalog.store>`) and
    ``files`` (uploads); the folders the service makes are its user's only (0700), so other
    users of the host can neither read uploads nor plant files the service would adopt."""

    def __init__(self, settings: Settings):
        self.configured = Path(settings.data_dir) if settings.data_dir else None
        self.scratch: Path | None = None
        self._lock = threading.Lock()

    def __call__(self) -> Path:
        """The data folder, with its ``files`` folder for uploads, made private if new."""
        with self._lock:
            if self.configured is not None:
                root = self.configured
                if not root.exists():
                    private_folder(root)
            else:
                if self.scratch is None:
                    self.scratch = uploads.default_data_dir()
                root = self.scratch
            private_folder(root / "files")
            return root

    def uploads(self) -> Path | None:
        """The uploads folder of ``BRDF_DATA_DIR`` (``None`` without one: a scratch folder
        is new at each start)."""
        return None if self.configured is None else self.configured / "files"

    def remove_scratch(self) -> None:
        if self.scratch is not None:
            shutil.rmtree(self.scratch, ignore_errors=True)
            self.scratch = None
