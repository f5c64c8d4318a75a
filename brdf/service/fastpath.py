"""Plain-ASGI fast path for ``POST /v1/materials/{id}/eval|pdf|sample``.

FastAPI's routing, dependency resolution and middleware layers cost about a millisecond
per request on a small machine, more than a single-pair query itself. Renderers send
many small requests, so the query routes are answered here, in front of the FastAPI
application, by the same work (:func:`brdf.service.query.answer`), error mapping
(:func:`brdf.service.errors.client_error`) and metrics as the routes in
:mod:`brdf.service.routers.queries`, which stay the documented (OpenAPI) form of these routes.

A request the fast path does not handle exactly as FastAPI would (an id outside the
pattern, an unusual query string) is passed on to the application untouched, before any
of its body is read.

Small batches (``INLINE_ROWS`` or fewer) of a material that has already answered that
operation run inline on the event loop: they take microseconds, less than a hop to the
thread pool. Everything else -- first use (which may build tables or compile kernels)
and large batches -- runs in the thread pool, so the loop keeps answering ``/healthz``.

:class:`InlineQueries` holds what decides and does that inline work. The HTTP protocol
(:mod:`brdf.service.protocol`) uses it too, to answer such a request as soon as its body is
parsed, without an ASGI task, and to answer a large binary query of a warm material whose
body it has received into a buffer of its own (:meth:`InlineQueries.streams`,
:meth:`InlineQueries.answer_received`, in a worker thread); anything it does not answer
-- including every error -- comes here as a normal request.
"""

from __future__ import annotations

import logging
import re
import time
import weakref
from urllib.parse import parse_qsl

from starlette.concurrency import run_in_threadpool
from starlette.responses import JSONResponse

from . import codec, errors, query
from .catalog import ID_PATTERN
from .deps import BodyTooLarge, get_catalog, get_metrics, get_settings

log = logging.getLogger("brdf.service")

#: rows up to which a warm material answers on the event loop
INLINE_ROWS = 64
_ROUTE = re.compile(r"/v1/materials/([^/]+)/(eval|pdf|sample)")
_ID = re.compile(ID_PATTERN)
#: query-string spellings of booleans FastAPI accepts (case-insensitive)
_BOOL = {"true": True, "1": True, "yes": True, "on": True, "t": True, "y": True,
         "false": False, "0": False, "no": False, "off": False, "f": False, "n": False}
#: bytes of a JSON row of short numbers ([0.1,0.2,0.3], twice for eval)
_JSON_ROW_BYTES = 32
_JSON_HEADERS = [(b"content-type", b"application/json")]
_BINARY_TYPE = (b"content-type", codec.MEDIA_TYPE.encode())
#: the metrics' route name of each operation (FastAPI's path template)
_TEMPLATES = {op: f"/v1/materials/{{material_id}}/{op}" for op in query.OPERATIONS}
#: body bytes of about ``INLINE_ROWS`` rows, per transport
_INLINE_BYTES = {"binary": INLINE_ROWS * codec.ROW_COLUMNS * 4, "json": INLINE_ROWS * _JSON_ROW_BYTES}
MAX_INLINE_BYTES = max(_INLINE_BYTES.values())


class InlineQueries:
    """The inline answers of one application: which query a request names, and the answer
    of a small batch of a material that has answered that operation before."""

    def __init__(self, app):
        self.app = app
        #: BRDF -> operations it has answered (so compiled and built: quick to answer)
        self.warm: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

    def route(self, scope) -> tuple[str, str, bool] | None:
        """(material id, operation, cosine) of a query this module answers exactly as the
        FastAPI route would, else None."""
        if scope["method"] != "POST" or scope.get("root_path"):
            return None
        m = _ROUTE.fullmatch(scope["path"])
        if m is None or not _ID.match(m[1]):
            return None
        cosine = _cosine(scope.get("query_string", b""), m[2])
        return None if cosine is None else (m[1], m[2], cosine)

    def state(self):
        """(catalog, settings, metrics), honouring FastAPI's dependency overrides (as the
        routes see them)."""
        return (self._state(get_catalog, "catalog"), self._state(get_settings, "settings"),
                self._state(get_metrics, "metrics"))

    def _state(self, dep, attribute):
        override = self.app.dependency_overrides.get(dep)
        return override() if override is not None else getattr(self.app.state, attribute)

    def warm_brdf(self, catalog, material_id: str, op: str, kind: str, body: bytes | None):
        """The BRDF if ``body`` may be answered inline (small, the material built and warm
        for ``op``), else None. Raises MaterialNotFound for an unknown id."""
        if body is None or len(body) > _INLINE_BYTES[kind] or not _small(op, body):
            return None
        return self._warm(catalog, material_id, op)

    def _warm(self, catalog, material_id: str, op: str):
        """The material's BRDF if it is built and has answered ``op`` before, else None.
        Raises MaterialNotFound for an unknown id."""
        brdf = catalog.loaded(material_id)
        return brdf if brdf is not None and op in self.warm.get(brdf, ()) else None

    @staticmethod
    def _counted(metrics, op: str, rows: int, t0: float, headers, content):
        """The answer of a query answered here, after counting it as the routes do."""
        metrics.add_queries(op, rows)
        metrics.observe(_TEMPLATES[op], "POST", 200, time.perf_counter() - t0)
        return _headers(headers), content

    def answer(self, scope, route, body: bytes):
        """(headers, content) of a query answered inline, counted in the metrics; None
        (nothing counted) when it takes the normal path: not small, not warm, or an error."""
        t0 = time.perf_counter()
        material_id, op, cosine = route
        try:
            catalog, settings, metrics = self.state()
            kind = query.transport(_media_type(scope))
            brdf = self.warm_brdf(catalog, material_id, op, kind, body)
            if brdf is None:
                return None
            content, rows, headers = query.answer(op, brdf, kind, body, settings.max_batch, cosine)
        except Exception:  # noqa: BLE001 - the normal path answers it, with its error
            return None
        return self._counted(metrics, op, rows, t0, headers, content)

    def streams(self, scope, route, length: int) -> bool:
        """Whether a query with a body of ``length`` bytes may be received into a buffer of
        its own and answered by :meth:`answer_received`: binary, within the batch limit,
        and its material built and warm for the operation (so that no error is expected;
        one is still answered by the application)."""
        try:
            catalog, settings, _ = self.state()
            if query.transport(_media_type(scope)) != "binary":
                return False
            if length > query.body_limit("binary", settings)[0]:
                return False
            return self._warm(catalog, route[0], route[1]) is not None
        except Exception:  # noqa: BLE001 - the normal path answers it, with its error
            return False

    def answer_received(self, route, body, t0: float):
        """(headers, content) of a binary query whose whole body has been received (see
        :meth:`streams`), counted in the metrics with ``t0`` as its start; run in a worker
        thread. None (nothing counted) when it takes the normal path: the material is no
        longer warm, or an error."""
        material_id, op, cosine = route
        try:
            catalog, settings, metrics = self.state()
            brdf = self._warm(catalog, material_id, op)
            if brdf is None:
                return None
            content, rows, headers = query.answer(op, brdf, "binary", body, settings.max_batch, cosine)
        except Exception:  # noqa: BLE001 - the normal path answers it, with its error
            return None
        return self._counted(metrics, op, rows, t0, headers, content)


class QueryFastPath:
    """ASGI wrapper answering the query routes of ``app`` (a FastAPI application whose
    ``inline_queries`` is its :class:`InlineQueries`)."""

    def __init__(self, inner, app):
        self.inner = inner
        self.queries: InlineQueries = app.inline_queries

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http":
            route = self.queries.route(scope)
            if route is not None:
                await self._query(scope, receive, send, route)
                return
        await self.inner(scope, receive, send)

    async def _query(self, scope, receive, send, route) -> None:
        t0 = time.perf_counter()
        catalog, settings, metrics = self.queries.state()
        op = route[1]
        status = 500
        try:
            headers, content, rows = await self._answer(scope, receive, catalog, settings, route)
            status = 200
            metrics.add_queries(op, rows)
        except _Disconnected:
            return
        except Exception as e:  # noqa: BLE001 - mapped below; a 500 is a bug, logged
            mapped = errors.client_error(e)
            if mapped is None:
                log.exception("unhandled error on POST %s", scope["path"])
                mapped = (500, "internal server error")
            status, detail = mapped
            headers, content = _JSON_HEADERS, JSONResponse({"detail": detail}).body  # as FastAPI renders it
        finally:
            metrics.observe(_TEMPLATES[op], "POST", status, time.perf_counter() - t0)
        await send({"type": "http.response.start", "status": status,
                    "headers": headers + [(b"content-length", str(len(content)).encode())]})
        await send({"type": "http.response.body", "body": content})

    async def _answer(self, scope, receive, catalog, settings, route):
        material_id, op, cosine = route
        catalog.entry(material_id)  # 404 before reading the body
        kind = query.transport(_media_type(scope))
        chunks, size = await _read_body(scope, receive, *query.body_limit(kind, settings))
        # a small body is joined here (cheap); a large one in the worker thread, where the
        # copy (which releases the GIL) stays off the event loop
        body = _join(chunks) if size <= _INLINE_BYTES[kind] else None
        brdf = self.queries.warm_brdf(catalog, material_id, op, kind, body)
        if brdf is not None:
            content, rows, headers = query.answer(op, brdf, kind, body, settings.max_batch, cosine)
        else:
            warm = self.queries.warm

            def work():
                b = catalog.brdf(material_id)
                out = query.answer(op, b, kind, body if body is not None else _join(chunks),
                                   settings.max_batch, cosine)
                try:
                    warm.setdefault(b, set()).add(op)
                except TypeError:  # not weakly referenceable: it always takes the pool
                    pass
                return out

            content, rows, headers = await run_in_threadpool(work)
        return _headers(headers), content, rows


def _headers(headers: dict | None) -> list[tuple[bytes, bytes]]:
    """ASGI response headers (without the length) of :func:`brdf.service.query.answer`'s headers
    (None for JSON)."""
    if headers is None:
        return _JSON_HEADERS
    return [_BINARY_TYPE] + [(k.lower().encode(), v.encode()) for k, v in headers.items()]


class _Disconnected(Exception):
    """The client went away before sending its whole body."""


def _small(op: str, body: bytes) -> bool:
    """Whether a body of at most ``_INLINE_BYTES`` may run inline: a JSON sample with
    ``count`` may ask for any number of rows, so it never does."""
    return not (op == "sample" and b"count" in body)


def _join(chunks: list[bytes]) -> bytes:
    return chunks[0] if len(chunks) == 1 else b"".join(chunks)


def _cosine(query_string: bytes, op: str) -> bool | None:
    """The ``cosine`` flag of an eval query string; None when FastAPI should answer
    instead (a parameter other than ``cosine``, a repeated or unreadable value)."""
    if not query_string:
        return False
    if op != "eval":
        return None
    try:
        pairs = parse_qsl(query_string.decode("latin-1"), keep_blank_values=True, strict_parsing=True)
    except ValueError:
        return None
    if len(pairs) != 1 or pairs[0][0] != "cosine":
        return None
    return _BOOL.get(pairs[0][1].lower())


def _media_type(scope) -> str:
    for name, value in scope["headers"]:
        if name == b"content-type":
            return value.decode("latin-1").split(";")[0].strip().lower()
    return ""


async def _read_body(scope, receive, limit: int, what: str) -> tuple[list[bytes], int]:
    """The whole body as its chunks and their total size, refusing (413) more than
    ``limit`` bytes before reading it all."""
    for name, value in scope["headers"]:
        if name == b"content-length":
            declared = value.decode("latin-1")
            if declared.isdigit() and int(declared) > limit:
                raise BodyTooLarge(f"request body of {declared} bytes exceeds {what}")
    chunks, size = [], 0
    while True:
        message = await receive()
        if message["type"] == "http.disconnect":
            raise _Disconnected()
        chunk = message.get("body", b"")
        if chunk:
            size += len(chunk)
            if size > limit:
                raise BodyTooLarge(f"request body exceeds {what}")
            chunks.append(chunk)
        if not message.get("more_body", False):
            return chunks or [b""], size
