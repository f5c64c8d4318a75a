"""The HTTP/1.1 protocol the service runs under: uvicorn's httptools protocol, holding
each request-body chunk as it arrives instead of copying it twice, and answering small
queries of warm materials directly.

Body chunks: uvicorn appends every chunk httptools hands over to a ``bytearray`` and
copies that out again for the application (``bytes(bytearray)``): two copies of every
request body, made on the event loop while it holds the GIL. A 65,536-pair binary query
is 1.5 MB, so these copies were about a third of the loop's work per request (profiled).
Here a chunk that arrives while no earlier one waits is kept as the ``bytes`` object it
is -- uvicorn's ``+=`` then binds it, and its ``bytes()`` returns it -- and a second chunk
before the application reads the first falls back to uvicorn's own appending, so many
small chunks still cost linear time.

Direct answers: a request for ``POST /v1/materials/{id}/eval|pdf|sample`` with a small
declared body (:data:`service.fastpath.MAX_INLINE_BYTES`) is not handed to an ASGI task.
Once its body is parsed, :meth:`service.fastpath.InlineQueries.answer` answers it -- the
same work, headers and metrics as the fast path -- and the response is written at once,
in one write. A task, the application's middleware and the ASGI messages cost more than a
single-pair query itself. Whatever it does not answer (a cold material, an error, a body
that turns out too large) is started as an ASGI task then, with its body already in
place, so the application answers it as usual. Requests waiting behind one in progress
(pipelining) keep their order: uvicorn starts each in turn, through the same hook, and
one whose body is already in is answered in the next turn of the event loop.

``idle`` tells :class:`service.accept.Acceptor` whether the connection waits between
requests (True after an answer, until the next request begins) or is busy (a request in
progress, or a new connection that has not been answered yet).
"""

from __future__ import annotations

from uvicorn.protocols.http.httptools_impl import STATUS_LINE, HttpToolsProtocol
from uvicorn.protocols.utils import get_client_addr, get_path_with_query_string

from .fastpath import MAX_INLINE_BYTES

#: the ``--http`` / ``uvicorn.run(http=...)`` value naming this protocol
IMPORT_PATH = "service.protocol:BodyChunkProtocol"


def inline_queries(app):
    """The :class:`service.fastpath.InlineQueries` of the service application inside
    uvicorn's wrappers (its proxy-headers middleware), or None: another application, or
    the fast path switched off."""
    for _ in range(8):
        queries = getattr(app, "inline_queries", None)
        if queries is not None:
            return queries if getattr(app, "fast_path", False) else None
        app = getattr(app, "app", None)
    return None


class BodyChunkProtocol(HttpToolsProtocol):
    idle = False
    #: (cycle, route) of the request to answer directly once its body is in
    _direct = None
    _queries = None

    def connection_made(self, transport) -> None:
        super().connection_made(transport)
        self._queries = inline_queries(self.app)

    def on_message_begin(self) -> None:
        self.idle = False
        super().on_message_begin()

    def on_response_complete(self) -> None:
        self.idle = True
        super().on_response_complete()

    def on_body(self, body: bytes) -> None:
        cycle = self.cycle
        if not cycle.body:
            cycle.body = b""  # empty bytes: ``cycle.body += body`` binds the chunk itself
        elif type(cycle.body) is bytes:
            cycle.body = bytearray(cycle.body)  # a chunk already waits: append as uvicorn does
        super().on_body(body)

    # -- direct answers ------------------------------------------------------------------
    def _start_asgi_task(self, cycle, app) -> None:
        route = self._route(cycle) if app is self.app else None
        if route is None:
            super()._start_asgi_task(cycle, app)
        elif cycle.more_body:
            self._direct = (cycle, route)  # answered in on_message_complete
        else:  # a pipelined request whose body is here already: answered next, not from
            # within the answer before it (a long pipeline would recurse that deep)
            self.loop.call_soon(self._answer, cycle, route)

    def _route(self, cycle):
        if self._queries is None or cycle.waiting_for_100_continue:
            return None
        for name, value in cycle.scope["headers"]:
            if name == b"content-length":
                if not (value.isdigit() and int(value) <= MAX_INLINE_BYTES):
                    return None
                return self._queries.route(cycle.scope)
        return None  # no declared length (chunked): may be any size

    def on_message_complete(self) -> None:
        super().on_message_complete()
        direct = self._direct
        if direct is not None and direct[0] is self.cycle:
            self._direct = None
            if not self.cycle.response_complete:
                self._answer(*direct)

    def _answer(self, cycle, route) -> None:
        if cycle.disconnected:
            return
        body = cycle.body if type(cycle.body) is bytes else bytes(cycle.body)
        answer = self._queries.answer(cycle.scope, route, body)
        if answer is None:  # the application answers it (the body waits in the cycle)
            super()._start_asgi_task(cycle, self.app)
            return
        headers, content = answer
        if self.access_log:  # the line uvicorn's send writes
            scope = cycle.scope
            self.access_logger.info('%s - "%s %s HTTP/%s" %d', get_client_addr(scope), scope["method"],
                                    get_path_with_query_string(scope), scope["http_version"], 200)
        out = [STATUS_LINE[200]]
        for name, value in self.server_state.default_headers + headers:
            out += [name, b": ", value, b"\r\n"]
        out.append(b"content-length: %d\r\n" % len(content))
        if not cycle.keep_alive:
            out.append(b"connection: close\r\n")
        out += [b"\r\n", content]
        cycle.response_started = cycle.response_complete = True
        self.transport.write(b"".join(out))
        if not cycle.keep_alive:
            self.transport.close()
        self.on_response_complete()
