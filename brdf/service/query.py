"""The query operations: eval, pdf, eval_pdf and sample of one material over a JSON or
binary body.

:func:`answer` is the work behind the query routes (:mod:`brdf.service.routers.queries`),
run in a worker thread: decode the body, call the BRDF interface, encode the answer. The
transports are described in :mod:`brdf.service.codec` and the JSON bodies in
:mod:`brdf.service.schemas`.
"""

from __future__ import annotations

import json
from typing import NamedTuple

import numpy as np

from . import codec, compute
from .schemas import PairsRequest, SampleRequest

OPERATIONS = ("eval", "pdf", "eval_pdf", "sample")
JSON_MEDIA = "application/json"


class UnsupportedMedia(ValueError):
    """A Content-Type that is neither JSON nor binary rows (answered 415)."""


class Answer(NamedTuple):
    """An operation's answer: the body, the rows answered and, for binary rows, the shape
    headers (``None`` for JSON)."""

    content: bytes | memoryview
    rows: int
    headers: dict[str, str] | None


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


def answer(op: str, brdf, kind: str, body: bytes, max_batch: int, cosine: bool = False) -> Answer:
    """The :class:`Answer` of ``op`` on ``body`` (``cosine``: f times cos theta_i, for eval
    and eval_pdf).

    Raises ``ValueError`` (422), ``pydantic.ValidationError`` (422), ``codec.CodecError``
    (400) or ``codec.BatchTooLarge`` (413) for bad input.
    """
    if op == "sample":
        return _sample(brdf, kind, body, max_batch)
    if kind == "binary":  # wi, wo: float32 views of the body, read in place by the models
        wi, wo = codec.pair_views(body, max_batch)
    else:
        req = PairsRequest.model_validate_json(body)
        codec.check_rows(max(len(req.wi), len(req.wo)), max_batch)
        wi, wo = _triples(req.wi), _triples(req.wo)
    if op == "eval":
        f = compute.eval_pairs(brdf, wi, wo, cosine)
        return _pack(kind, f.shape[1], value=f)
    if op == "pdf":
        return _pack(kind, 1, pdf=brdf.pdf(wi, wo))
    f, p = compute.eval_pdf_pairs(brdf, wi, wo, cosine)
    return _pack(kind, f.shape[1], value=f, pdf=p)


def _sample(brdf, kind: str, body: bytes, max_batch: int) -> Answer:
    if kind == "binary":  # wo, u: float64 (the samplers take float64 uniforms)
        wo, u = codec.decode_pairs(body, max_batch)
    else:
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
    return _pack(kind, s.weight.shape[1], wi=s.wi, pdf=s.pdf, weight=s.weight)


def _pack(kind: str, channels: int, **fields: np.ndarray) -> Answer:
    """The fields (all of N rows) as JSON members or as float32 rows side by side in
    their order, with ``channels`` as the binary answer's ``X-Channels``."""
    n = len(next(iter(fields.values())))
    if kind == "binary":
        return Answer(codec.encode_rows(*fields.values()), n, codec.headers(n, channels))
    doc = {name: a.tolist() for name, a in fields.items()}
    return Answer(json.dumps(doc, separators=(",", ":")).encode(), n, None)


def _triples(rows) -> np.ndarray:
    return np.asarray(rows, dtype=np.float64).reshape(-1, 3)
