"""The query operations: eval, pdf and sample of one material over a JSON or binary body.

Shared by the FastAPI routes (:mod:`brdf.service.routers.queries`) and the plain-ASGI fast path
(:mod:`brdf.service.fastpath`), so both answer alike. :func:`answer` is the work itself (run in
a worker thread, or inline for small batches of a warm material); the transports are
described in :mod:`brdf.service.codec` and the JSON bodies in :mod:`brdf.service.schemas`.
"""

from __future__ import annotations

import json

import numpy as np

from . import codec, compute
from .schemas import PairsRequest, SampleRequest

OPERATIONS = ("eval", "pdf", "sample")
JSON_MEDIA = "application/json"


class UnsupportedMedia(ValueError):
    """A Content-Type that is neither JSON nor binary rows (answered 415)."""


def transport(media_type: str) -> str:
    """"binary" or "json" for a request's media type; :class:`UnsupportedMedia` otherwise."""
    if media_type == codec.MEDIA_TYPE:
        return "binary"
    if media_type in (JSON_MEDIA, ""):
        return "json"
    raise UnsupportedMedia(f"Content-Type {media_type!r}: send {JSON_MEDIA} or {codec.MEDIA_TYPE}")


def body_limit(kind: str, settings) -> tuple[int, str]:
    """Largest body in bytes for a transport, and how the 413 message names that limit."""
    if kind == "binary":
        limit = settings.max_batch * codec.ROW_COLUMNS * 4
        return limit, f"the batch limit of {settings.max_batch} rows (BRDF_MAX_BATCH; {limit} bytes)"
    limit = int(settings.max_json_mb * 2**20)
    return limit, f"the limit of {limit} bytes"


def _triples(rows) -> np.ndarray:
    return np.asarray(rows, dtype=np.float64).reshape(-1, 3)


def _dumps(obj) -> bytes:
    return json.dumps(obj, separators=(",", ":")).encode()


def answer(op: str, brdf, kind: str, body: bytes, max_batch: int, cosine: bool = False):
    """(content, rows, headers) of ``op`` on ``body``; headers is None for JSON answers.

    Raises ``ValueError`` (422), ``pydantic.ValidationError`` (422), ``codec.CodecError``
    (400) or ``codec.BatchTooLarge`` (413) for bad input.
    """
    if kind == "binary":
        if op == "sample":  # wo, u: float64 in one pass (the samplers take float64 uniforms)
            a, b = codec.decode_pairs(body, max_batch)
        else:  # wi, wo: float32 views, read in place by the models
            a, b = codec.pair_views(body, max_batch)
        if op == "eval":  # written as the answer's float32 rows (no float64 result, no packing pass)
            f = brdf.eval_float32(a, b, cosine)
            return codec.row_bytes(f), len(f), codec.headers(len(f), f.shape[1])
        if op == "pdf":
            p = brdf.pdf(a, b)
            return codec.encode_rows(p), len(p), codec.headers(len(p), 1)
        s = brdf.sample(a, b)
        return (codec.encode_rows(s.wi, s.pdf, s.weight), len(s.pdf),
                codec.headers(len(s.pdf), s.weight.shape[1]))
    if op in ("eval", "pdf"):
        req = PairsRequest.model_validate_json(body)
        codec.check_rows(max(len(req.wi), len(req.wo)), max_batch)
        wi, wo = _triples(req.wi), _triples(req.wo)
        if op == "eval":
            f = compute.eval_pairs(brdf, wi, wo, cosine)
            return _dumps({"value": f.tolist()}), len(f), None
        p = brdf.pdf(wi, wo)
        return _dumps({"pdf": p.tolist()}), len(p), None
    req = SampleRequest.model_validate_json(body)
    wo = _triples(req.wo)
    if req.u is not None:
        u = _triples(req.u)
    else:
        count = req.count if req.count is not None else len(wo)
        if len(wo) not in (1, count):
            raise ValueError(f"wo: {len(wo)} rows; with seed give 1 row or count ({count}) rows")
        codec.check_rows(count, max_batch)
        u = compute.uniforms(req.seed, count)
    codec.check_rows(max(len(wo), len(u)), max_batch)
    s = brdf.sample(wo, u)
    return _dumps({"wi": s.wi.tolist(), "pdf": s.pdf.tolist(), "weight": s.weight.tolist()}), len(s.pdf), None
