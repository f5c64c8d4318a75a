"""eval, pdf, eval_pdf and sample over batches, as JSON or binary float32 rows (see
:mod:`brdf.service.codec`).

Each route checks the material and the media type, reads the body within its limit and
runs :func:`brdf.service.query.answer` in the thread pool, off the event loop. The queries
waiting for a thread in one worker are at most ``BRDF_MAX_QUEUED`` (:class:`QueryQueue`):
beyond, 503 with ``Retry-After``, so that a burst is refused instead of holding its bodies
and connections for as long as the pool takes to reach them.
"""

from __future__ import annotations

import threading

import anyio.to_thread
from fastapi import APIRouter, Depends, HTTPException, Query, Request, Response

from .. import codec, query
from ..catalog import Catalog
from ..deps import RETRY_AFTER_S, get_catalog, get_metrics, get_settings, media_type, read_body
from ..metrics import Metrics
from ..schemas import Error, EvalPdfResponse, EvalResponse, PairsRequest, PdfResponse, SampleRequest, SampleResponse
from ..settings import Settings
from ._docs import BAD_INPUT, MEDIA, NOT_FOUND, TOO_LARGE, two_answers, two_transports
from .materials import MaterialPath

router = APIRouter(prefix="/v1/materials", tags=["queries"])

_BUSY = {503: {"model": Error, "description": "the worker's query queue or body budget is full (Retry-After)"}}
_ERRORS = {**NOT_FOUND, **BAD_INPUT, **TOO_LARGE, **MEDIA, **_BUSY}
_PAIRS_BIN = "N x 6 little-endian float32: wi.xyz, wo.xyz"


class QueueFull(HTTPException):
    """More queries than ``BRDF_MAX_QUEUED`` wait for a thread in this worker (503)."""

    def __init__(self, waiting: int, max_queued: int):
        super().__init__(503, f"{waiting} queries wait for a thread in this worker, the most it queues "
                              f"(BRDF_MAX_QUEUED={max_queued}); retry later",
                         headers={"Retry-After": str(RETRY_AFTER_S)})


class QueryQueue:
    """The queries of one worker that wait for a thread of anyio's default pool (the one
    ``run_in_threadpool`` draws from, ``BRDF_THREADS`` tokens): :meth:`run` refuses a query
    when ``max_queued`` wait already beyond the threads that are free.

    A query counts as waiting from its admission until its function starts in a thread,
    counted here rather than read from the limiter's statistics, because anyio yields to the
    event loop once before it asks the limiter: a burst of requests would all pass a check of
    ``statistics().tasks_waiting`` before any of them was counted there.
    """

    def __init__(self, max_queued: int):
        self.max_queued = max_queued
        self.waiting = 0
        self._lock = threading.Lock()  # the counter is changed from the event loop and the threads

    async def run(self, func):
        """``func()`` in the thread pool, or :class:`QueueFull` when the queue is full."""
        limiter = anyio.to_thread.current_default_thread_limiter()
        with self._lock:
            free = max(int(limiter.total_tokens) - limiter.borrowed_tokens, 0)
            if self.waiting >= self.max_queued + free:
                raise QueueFull(self.waiting, self.max_queued)
            self.waiting += 1
        started = False

        def job():
            nonlocal started
            with self._lock:
                started = True
                self.waiting -= 1
            return func()

        try:
            return await anyio.to_thread.run_sync(job)
        finally:
            with self._lock:
                if not started:  # cancelled before it reached a thread
                    started = True
                    self.waiting -= 1


class _Call:
    """What every query route shares: checks, body reading, the threaded call."""

    def __init__(self, request: Request, material_id: str, catalog: Catalog, settings: Settings,
                 metrics: Metrics):
        self.request, self.material_id = request, material_id
        self.catalog, self.settings, self.metrics = catalog, settings, metrics

    async def __call__(self, op: str, cosine: bool = False) -> Response:
        catalog, settings = self.catalog, self.settings
        catalog.entry(self.material_id)  # 404 before reading the body
        try:
            kind = query.transport(media_type(self.request))
        except query.UnsupportedMedia as e:
            raise HTTPException(415, str(e)) from None
        body = await read_body(self.request, *query.body_limit(kind, settings))

        def work():
            return query.answer(op, catalog.brdf(self.material_id), kind, body, settings, cosine)

        done = await self.request.app.state.query_queue.run(work)
        self.metrics.add_queries(op, done.rows)
        if done.headers is not None:
            return Response(done.content, media_type=codec.MEDIA_TYPE, headers=done.headers)
        return Response(done.content, media_type=query.JSON_MEDIA)


async def _call(request: Request, material_id: str = MaterialPath, catalog: Catalog = Depends(get_catalog),
                settings: Settings = Depends(get_settings), metrics: Metrics = Depends(get_metrics)) -> _Call:
    return _Call(request, material_id, catalog, settings, metrics)


@router.post("/{material_id}/eval", summary="f_r(wi, wo) per pair (1/sr, no cosine unless ?cosine=true)",
             openapi_extra=two_transports(PairsRequest, _PAIRS_BIN),
             responses={**two_answers(EvalResponse, "N x C float32"), **_ERRORS})
async def eval_(call: _Call = Depends(_call),
                cosine: bool = Query(False, description="multiply by cos theta_i")) -> Response:
    return await call("eval", cosine)


@router.post("/{material_id}/pdf", summary="solid-angle density of sample(wo) returning wi",
             openapi_extra=two_transports(PairsRequest, _PAIRS_BIN),
             responses={**two_answers(PdfResponse, "N x 1 float32"), **_ERRORS})
async def pdf(call: _Call = Depends(_call)) -> Response:
    return await call("pdf")


@router.post("/{material_id}/eval_pdf",
             summary="f_r(wi, wo) and the pdf of sampling wi from wo, per pair (one round trip for MIS)",
             openapi_extra=two_transports(PairsRequest, _PAIRS_BIN),
             responses={**two_answers(EvalPdfResponse, "N x (C + 1) float32: f[C] (as eval), pdf"),
                        **_ERRORS})
async def eval_pdf(call: _Call = Depends(_call),
                   cosine: bool = Query(False, description="multiply f by cos theta_i")) -> Response:
    return await call("eval_pdf", cosine)


@router.post("/{material_id}/sample", summary="importance-sample wi for each wo",
             openapi_extra=two_transports(SampleRequest, "N x 6 little-endian float32: wo.xyz, u0, u1, u2"),
             responses={**two_answers(SampleResponse, "N x (3 + 1 + C) float32: wi.xyz, pdf, weight"),
                        **_ERRORS})
async def sample(call: _Call = Depends(_call)) -> Response:
    return await call("sample")
