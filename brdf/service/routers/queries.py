"""eval, pdf, eval_pdf and sample over batches, as JSON or binary float32 rows (see
:mod:`brdf.service.codec`).

Each route checks the material and the media type, reads the body within its limit and
runs :func:`brdf.service.query.answer` in the thread pool, off the event loop.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from .. import codec, query
from ..catalog import Catalog
from ..deps import get_catalog, get_metrics, get_settings, media_type, read_body
from ..metrics import Metrics
from ..schemas import EvalPdfResponse, EvalResponse, PairsRequest, PdfResponse, SampleRequest, SampleResponse
from ..settings import Settings
from ._docs import BAD_INPUT, MEDIA, NOT_FOUND, TOO_LARGE, two_answers, two_transports
from .materials import MaterialPath

router = APIRouter(prefix="/v1/materials", tags=["queries"])

_ERRORS = {**NOT_FOUND, **BAD_INPUT, **TOO_LARGE, **MEDIA}
_PAIRS_BIN = "N x 6 little-endian float32: wi.xyz, wo.xyz"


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

        done = await run_in_threadpool(work)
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
