"""The query operations: eval, pdf, eval_pdf and sample of one material over a JSON or
binary body.

:func:`answer` is the work behind the query routes (:mod:`brdf.service.routers.queries`),
run in a worker thread: decode the body, call the BRDF interface, encode the answer. The
transports are described in :mod:`brdf.service.codec` and the JSON bodies in
:mod:`brdf.service.schemas`.

Every answer is bounded before any work (:class:`Limits`): its rows x columns x 4 bytes
(the columns from the material's channels C: eval C, pdf 1, eval_pdf C + 1, sample
3 + 1 + C) within ``BRDF_MAX_ANSWER_MB``, and a JSON request's or answer's rows (``count``
of a seeded sample included) within ``BRDF_MAX_JSON_ROWS``. A JSON body's rows are counted
by a scan of its bytes before it is parsed into Python objects. Beyond a limit: 413.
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


class Limits(NamedTuple):
    """The size limits of one query: request rows (``BRDF_MAX_BATCH``), answer bytes
    (``BRDF_MAX_ANSWER_MB``) and JSON rows (``BRDF_MAX_JSON_ROWS``)."""

    max_batch: int
    max_answer_bytes: int
    max_json_rows: int

    @classmethod
    def of(cls, settings) -> "Limits":
        """The limits of a :class:`brdf.service.settings.Settings`."""
        return cls(int(settings.max_batch), int(settings.max_answer_mb * 2**20), int(settings.max_json_rows))


def columns(op: str, channels: int) -> int:
    """float32 columns of an answer of ``op`` for a material of ``channels`` channels."""
    return {"eval": channels, "pdf": 1, "eval_pdf": channels + 1, "sample": 3 + 1 + channels}[op]


class Answer(NamedTuple):
    """An operation's answer: the body, the rows answered and, for binary rows, the shape
    headers (``None`` for JSON)."""

    content: bytes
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


def answer(op: str, brdf, kind: str, body: bytes, limits, cosine: bool = False) -> Answer:
    """The :class:`Answer` of ``op`` on ``body`` (``cosine``: f times cos theta_i, for eval
    and eval_pdf) within ``limits`` (:class:`Limits`, or the settings to read them from).

    Raises ``ValueError`` (422), ``pydantic.ValidationError`` (422), ``codec.CodecError``
    (400) or ``codec.BatchTooLarge`` (413: a batch, body or answer over its limit) for bad
    input.
    """
    limits = limits if isinstance(limits, Limits) else Limits.of(limits)
    width = columns(op, int(brdf.channels))
    if kind == "binary":  # the answer's rows are the body's: checked before decoding
        codec.check_answer(len(body) // (codec.ROW_COLUMNS * 4), width, limits.max_answer_bytes)
    else:
        _check_json_body(body, limits.max_json_rows)
    if op == "sample":
        return _sample(brdf, kind, body, limits, width)
    if kind == "binary":  # wi, wo: float32 views of the body, read in place by the models
        wi, wo = codec.pair_views(body, limits.max_batch)
    else:
        req = PairsRequest.model_validate_json(body)
        _check_json_rows(max(len(req.wi), len(req.wo)), width, limits)
        wi, wo = _triples(req.wi), _triples(req.wo)
    if op == "eval":
        f = compute.eval_pairs(brdf, wi, wo, cosine)
        return _pack(kind, f.shape[1], value=f)
    if op == "pdf":
        return _pack(kind, 1, pdf=brdf.pdf(wi, wo))
    f, p = compute.eval_pdf_pairs(brdf, wi, wo, cosine)
    return _pack(kind, f.shape[1], value=f, pdf=p)


def _check_json_body(body: bytes, max_rows: int) -> None:
    """Refuse a JSON body with more rows than its lists (wi and wo, or wo and u) may hold
    together, before parsing it: every row is a ``[`` (as is every list holding rows)."""
    brackets = body.count(b"[")
    if brackets > 2 * max_rows + 3:
        raise codec.BatchTooLarge(f"JSON body of more than {2 * max_rows} rows ({brackets} lists, counted before "
                                  f"parsing) exceeds the limit of {max_rows} rows per list (BRDF_MAX_JSON_ROWS); "
                                  f"send {codec.MEDIA_TYPE} rows for larger batches")


def _check_json_rows(rows: int, width: int, limits: Limits) -> None:
    """A JSON query of ``rows`` rows answering ``width`` columns: within every limit."""
    codec.check_json_rows(rows, limits.max_json_rows)
    codec.check_rows(rows, limits.max_batch)
    codec.check_answer(rows, width, limits.max_answer_bytes)


def _sample(brdf, kind: str, body: bytes, limits: Limits, width: int) -> Answer:
    if kind == "binary":  # wo, u: float64 (the samplers take float64 uniforms)
        wo, u = codec.decode_pairs(body, limits.max_batch)
    else:
        req = SampleRequest.model_validate_json(body)
        if req.u is not None:
            _check_json_rows(max(len(req.wo), len(req.u)), width, limits)
            wo, u = _triples(req.wo), _triples(req.u)
        else:
            count = req.count if req.count is not None else len(req.wo)
            if len(req.wo) not in (1, count):
                raise ValueError(f"wo: {len(req.wo)} rows; with seed give 1 row or count ({count}) rows")
            _check_json_rows(count, width, limits)  # before drawing count uniforms
            wo, u = _triples(req.wo), compute.uniforms(req.seed, count)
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
