"""Shared state handed to the routers through ``Depends`` (override these in tests), and
the reading of request bodies within bounds of size, time and memory (:func:`read_body`,
:class:`BodyGuard`).

The dependencies are ``async`` on purpose: FastAPI runs plain ``def`` dependencies in the
thread pool, which would cost a thread hop each per request.
"""

from __future__ import annotations

import asyncio
import hmac
import threading

from fastapi import Depends, Header, HTTPException, Request
from fastapi.responses import JSONResponse

from .catalog import Catalog
from .metrics import Metrics
from .settings import Settings


async def get_settings(request: Request) -> Settings:
    return request.app.state.settings


async def get_catalog(request: Request) -> Catalog:
    return request.app.state.catalog


async def get_metrics(request: Request) -> Metrics:
    return request.app.state.metrics


async def require_writer(authorization: str | None = Header(None, description="Bearer <BRDF_API_TOKEN>"),
                         settings: Settings = Depends(get_settings)) -> None:
    """Writes need ``Authorization: Bearer <BRDF_API_TOKEN>``; none are allowed without a token."""
    if not settings.api_token:
        raise HTTPException(403, "writes are disabled: the server has no BRDF_API_TOKEN configured")
    if not authorization:
        raise HTTPException(401, "missing Authorization: Bearer <token>", headers={"WWW-Authenticate": "Bearer"})
    scheme, _, token = authorization.partition(" ")
    if scheme.lower() != "bearer" or not token:
        raise HTTPException(401, "Authorization must be 'Bearer <token>'", headers={"WWW-Authenticate": "Bearer"})
    if not hmac.compare_digest(token.strip().encode(), settings.api_token.encode()):
        raise HTTPException(403, "invalid token")


class BodyTooLarge(Exception):
    """A request body over its size limit (answered 413)."""


#: seconds a client is asked to wait (``Retry-After``) when the worker is out of body budget
#: or its query queue is full: both drain as the requests in flight finish
RETRY_AFTER_S = 1


#: bytes a second a request body must keep up on average, beyond its first
#: ``BRDF_BODY_TIMEOUT_S`` (Apache's mod_reqtimeout ``MinRate``, whose default is 500): a
#: body trickled a byte at a time never stalls, and without this would hold its connection
#: for as long as it takes
BODY_MIN_RATE = 1024


class BodyTimeout(HTTPException):
    """A request body that sent nothing for ``BRDF_BODY_TIMEOUT_S``, or fell behind
    :data:`BODY_MIN_RATE`: 408, and the connection is closed (the server closes it after an
    answer with ``Connection: close``)."""

    def __init__(self, detail: str):
        super().__init__(408, detail, headers={"Connection": "close"})


class OutOfBodyBudget(HTTPException):
    """Request bodies in flight in this worker would exceed ``BRDF_BODY_BUDGET_MB``: 503 with
    ``Retry-After``. The connection is closed, since the rest of the body is not read."""

    def __init__(self, detail: str):
        super().__init__(503, detail, headers={"Retry-After": str(RETRY_AFTER_S), "Connection": "close"})


class BodyBudget:
    """Bytes of request bodies held in this worker process, at most ``limit``.

    Bytes are reserved as they arrive (never from a declared Content-Length) and released
    when the request that read them has been answered, whichever way it ended.
    """

    def __init__(self, limit: int):
        self.limit = limit
        self.held = 0
        self._lock = threading.Lock()  # the event loop's, and a test's thread now and then

    @property
    def available(self) -> int:
        return self.limit - self.held

    def reserve(self, n: int) -> bool:
        """Hold ``n`` more bytes; False (nothing held) when that would pass the limit."""
        with self._lock:
            if self.held + n > self.limit:
                return False
            self.held += n
            return True

    def release(self, n: int) -> None:
        with self._lock:
            self.held -= n


class BodyGuard:
    """Pure ASGI middleware over every HTTP request's body, however the route reads it
    (:func:`read_body`, Starlette's form parsing, FastAPI's body models):

    * each wait for the next piece of the body is bounded by ``timeout_s``, and the whole
      body by ``timeout_s`` plus a second per :data:`BODY_MIN_RATE` bytes received
      (:class:`BodyTimeout`, 408 and the connection closed);
    * each piece is reserved against ``budget`` as it arrives (:class:`OutOfBodyBudget`,
      503 beyond) and the request's bytes are released once the app is done with it.

    Waits after the body is complete (a route listening for the client's disconnect) are
    not bounded. The errors are ``HTTPException`` so that they pass through FastAPI's body
    parsing unchanged and are answered ``{"detail": ...}`` by its handler.

    A request whose ``Transfer-Encoding`` names ``chunked`` more than once (in one field or
    repeated fields) is answered 400 and its connection closed before the app sees it: RFC
    9112 (6.1) forbids applying chunked twice, and a server that decodes it once (as the
    HTTP server does) while something in front of it decodes it twice disagrees with that
    proxy on where the body ends, which is request smuggling.
    """

    def __init__(self, app, budget: BodyBudget, timeout_s: float):
        self.app, self.budget, self.timeout_s = app, budget, timeout_s

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        if _chunked_twice(scope["headers"]):
            refusal = JSONResponse({"detail": "Transfer-Encoding names chunked more than once"}, status_code=400,
                                   headers={"Connection": "close"})
            await refusal(scope, receive, send)
            return
        held = 0
        complete = False
        loop = asyncio.get_running_loop()
        started = None

        async def guarded_receive():
            nonlocal held, complete, started
            if complete:
                return await receive()
            now = loop.time()
            started = now if started is None else started
            behind = started + self.timeout_s + held / BODY_MIN_RATE - now  # seconds left at the least rate
            try:
                async with asyncio.timeout(min(self.timeout_s, behind)):
                    message = await receive()
            except TimeoutError:
                if behind < self.timeout_s:
                    raise BodyTimeout(f"the request body came slower than {BODY_MIN_RATE} bytes/s: {held} bytes "
                                      f"in {loop.time() - started:.0f} s") from None
                raise BodyTimeout(f"the request body sent nothing for {self.timeout_s:g} s "
                                  "(BRDF_BODY_TIMEOUT_S)") from None
            if message["type"] != "http.request":
                complete = True  # http.disconnect
                return message
            n = len(message.get("body", b""))
            if not self.budget.reserve(n):
                raise OutOfBodyBudget(f"this worker holds its budget of request bodies "
                                      f"({self.budget.limit} bytes, BRDF_BODY_BUDGET_MB); retry later")
            held += n
            complete = not message.get("more_body", False)
            return message

        try:
            await self.app(scope, guarded_receive, send)
        finally:
            self.budget.release(held)


def _chunked_twice(headers) -> bool:
    codings = [c.strip().lower() for name, value in headers if name.lower() == b"transfer-encoding"
               for c in value.split(b",")]
    return codings.count(b"chunked") > 1


async def read_body(request: Request, limit: int, what: str = "") -> bytes:
    """The request body, refusing (413) more than ``limit`` bytes before reading it all.

    ``what`` names the limit in the message (e.g. the batch limit in rows). A declared
    Content-Length over what is left of the worker's body budget is refused (503, see
    :class:`BodyGuard`) before any of the body is read; otherwise the body is gathered as
    it arrives, never into a buffer sized from the declaration.
    """
    what = what or f"the limit of {limit} bytes"
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit():
        if int(declared) > limit:
            raise BodyTooLarge(f"request body of {declared} bytes exceeds {what}")
        budget = getattr(request.app.state, "body_budget", None)
        if budget is not None and int(declared) > budget.available:
            raise OutOfBodyBudget(f"a request body of {declared} bytes is more than this worker has left of "
                                  f"its budget of request bodies ({budget.limit} bytes, BRDF_BODY_BUDGET_MB); "
                                  "retry later")
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise BodyTooLarge(f"request body exceeds {what}")
        chunks.append(chunk)
    return b"".join(chunks)


def media_type(request: Request) -> str:
    """The request's media type, lower case, without parameters ('' when absent)."""
    return request.headers.get("content-type", "").split(";")[0].strip().lower()
