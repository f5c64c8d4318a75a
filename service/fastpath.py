"""Plain-ASGI fast path for ``POST /v1/materials/{id}/eval|pdf|sample``.

FastAPI's routing, dependency resolution and middleware layers cost about a millisecond
per request on a small machine, more than a single-pair query itself. Renderers send
many small requests, so the query routes are answered here, in front of the FastAPI
application, by the same work (:func:`service.query.answer`), error mapping
(:func:`service.errors.client_error`) and metrics as the routes in
:mod:`service.routers.queries`, which stay the documented (OpenAPI) form of these routes.

A request the fast path does not handle exactly as FastAPI would (an id outside the
pattern, an unusual query string) is passed on to the application untouched, before any
of its body is read.

Small batches (``INLINE_ROWS`` or fewer) of a material that has already answered that
operation run inline on the event loop: they take microseconds, less than a hop to the
thread pool. Everything else -- first use (which may build tables or compile kernels)
and large batches -- runs in the thread pool, so the loop keeps answering ``/healthz``.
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

log = logging.getLogger("service")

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
#: body bytes of about ``INLINE_ROWS`` rows, per transport
_INLINE_BYTES = {"binary": INLINE_ROWS * codec.ROW_COLUMNS * 4, "json": INLINE_ROWS * _JSON_ROW_BYTES}


class QueryFastPath:
    """ASGI wrapper answering the query routes of ``app`` (a FastAPI application)."""

    def __init__(self, inner, app):
        self.inner = inner
        self.app = app
        self._warm: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http" and scope["method"] == "POST" and not scope.get("root_path"):
            m = _ROUTE.fullmatch(scope["path"])
            if m is not None and _ID.match(m[1]):
                cosine = _cosine(scope.get("query_string", b""), m[2])
                if cosine is not None:
                    await self._query(scope, receive, send, m[1], m[2], cosine)
                    return
        await self.inner(scope, receive, send)

    # -- state, honouring FastAPI's dependency overrides (as the routes see it) ------------
    def _state(self, dep, attribute):
        override = self.app.dependency_overrides.get(dep)
        return override() if override is not None else getattr(self.app.state, attribute)

    async def _query(self, scope, receive, send, material_id: str, op: str, cosine: bool) -> None:
        t0 = time.perf_counter()
        catalog = self._state(get_catalog, "catalog")
        settings = self._state(get_settings, "settings")
        metrics = self._state(get_metrics, "metrics")
        status = 500
        try:
            status, headers, content, rows = await self._answer(scope, receive, catalog, settings,
                                                                material_id, op, cosine)
            if status == 200:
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
            metrics.observe(f"/v1/materials/{{material_id}}/{op}", "POST", status, time.perf_counter() - t0)
        await send({"type": "http.response.start", "status": status,
                    "headers": headers + [(b"content-length", str(len(content)).encode())]})
        await send({"type": "http.response.body", "body": content})

    async def _answer(self, scope, receive, catalog, settings, material_id, op, cosine):
        catalog.entry(material_id)  # 404 before reading the body
        kind = query.transport(_media_type(scope))
        chunks, size = await _read_body(scope, receive, *query.body_limit(kind, settings))
        # a small body is joined here (cheap); a large one in the worker thread, where the
        # copy (which releases the GIL) stays off the event loop
        body = _join(chunks) if size <= _INLINE_BYTES[kind] else None
        brdf = catalog.loaded(material_id) if body is not None and _small(op, body) else None
        if brdf is not None and op in self._warm.get(brdf, ()):
            content, rows, headers = query.answer(op, brdf, kind, body, settings.max_batch, cosine)
        else:
            def work():
                b = catalog.brdf(material_id)
                out = query.answer(op, b, kind, body if body is not None else _join(chunks),
                                   settings.max_batch, cosine)
                try:
                    self._warm.setdefault(b, set()).add(op)
                except TypeError:  # not weakly referenceable: it always takes the pool
                    pass
                return out

            content, rows, headers = await run_in_threadpool(work)
        if headers is None:
            return 200, _JSON_HEADERS, content, rows
        return 200, [(b"content-type", codec.MEDIA_TYPE.encode())] + [
            (k.lower().encode(), v.encode()) for k, v in headers.items()], content, rows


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
