"""The HTTP/1.1 protocol the service runs under: uvicorn's httptools protocol, receiving
large query bodies straight into their own buffer, holding other request-body chunks as
they arrive instead of copying them twice, and answering queries of warm materials
without the application.

Received bodies: a binary ``POST /v1/materials/{id}/eval|pdf|sample`` of a warm material
(one that has answered that operation) with a declared body larger than
:data:`brdf.service.fastpath.MAX_INLINE_BYTES` is read by the socket straight into a buffer of
the body's length: the transport reads into the protocol's buffer (asyncio's buffered
protocol), and once the headers are parsed that buffer is the body's own. httptools, the
ASGI task and its ``receive`` would copy the body twice more and wake the task after
every 64 KiB (uvicorn pauses reading there until the application has taken it). The
query then runs in a worker thread (:meth:`brdf.service.fastpath.InlineQueries.answer_received`:
the same work, headers and metrics as the fast path) and its answer is written from the
event loop, a large answer after its head without joining the two. With this and the
client's lean transport, 65,536-pair Lambert batches through 2 workers went from 20-23
to 24-30 M pairs/s (measured in turn against the previous protocol and client), and one
request at a time from 15-17 to 20-21. Whatever it does not answer (the material was
replaced, an error) is started as an ASGI task with the body in place, so the
application answers it as usual. The parser saw only the body's first bytes, so a fresh
one takes the connection's next request.

Body chunks (other requests): uvicorn appends every chunk httptools hands over to a
``bytearray`` and copies that out again for the application (``bytes(bytearray)``). Here
a chunk that arrives while no earlier one waits is kept as the ``bytes`` object it is --
uvicorn's ``+=`` then binds it, and its ``bytes()`` returns it -- and a second chunk
before the application reads the first falls back to uvicorn's own appending, so many
small chunks still cost linear time.

Direct answers: a query with a small declared body is not handed to an ASGI task either.
Once its body is parsed, :meth:`brdf.service.fastpath.InlineQueries.answer` answers it on the
event loop and the response is written at once, in one write: a task, the application's
middleware and the ASGI messages cost more than a single-pair query itself. What it does
not answer (a cold material, an error, a body that turns out too large) is started as an
ASGI task then, with its body already in place. Requests waiting behind one in progress
(pipelining) keep their order: uvicorn starts each in turn, through the same hook, and
one whose body is already in is answered in the next turn of the event loop.

uvloop reads into a protocol's buffer only when the protocol is not an
``asyncio.Protocol``, which uvicorn's is: :class:`BufferedHttpProtocol`, the class uvicorn
is given, holds the HTTP protocol and passes the transport's calls on. Its ``idle`` tells
:class:`brdf.service.accept.Acceptor` whether the connection waits between requests (True
after an answer, until the next request begins) or is busy (a request in progress, or a
new connection that has not been answered yet).
"""

from __future__ import annotations

import asyncio
import os
import time
from concurrent.futures import ThreadPoolExecutor

import httptools
import numpy as np
from uvicorn.protocols.http.httptools_impl import STATUS_LINE, HttpToolsProtocol
from uvicorn.protocols.utils import get_client_addr, get_path_with_query_string

from .fastpath import MAX_INLINE_BYTES

#: bytes read from the socket at a time outside a received body (uvloop's own size)
READ_BYTES = 1 << 16
#: answers from this size are written after their head instead of copied into one bytes
SEPARATE_BYTES = 1 << 16

#: the ``--http`` / ``uvicorn.run(http=...)`` value naming this protocol
IMPORT_PATH = "brdf.service.protocol:BufferedHttpProtocol"


_threads: ThreadPoolExecutor | None = None


def _query_threads() -> ThreadPoolExecutor:
    """The worker threads of received queries (as many as asyncio's default executor)."""
    global _threads
    if _threads is None:
        _threads = ThreadPoolExecutor(min(32, (os.cpu_count() or 1) + 4), thread_name_prefix="brdf-query")
    return _threads


def inline_queries(app):
    """The :class:`brdf.service.fastpath.InlineQueries` of the service application inside
    uvicorn's wrappers (its proxy-headers middleware), or None: another application, or
    the fast path switched off."""
    for _ in range(8):
        queries = getattr(app, "inline_queries", None)
        if queries is not None:
            return queries if getattr(app, "fast_path", False) else None
        app = getattr(app, "app", None)
    return None


class _Received:
    """A query body received straight into its own buffer."""

    __slots__ = ("cycle", "route", "view", "got", "t0")

    def __init__(self, cycle, route, length: int, t0: float):
        self.cycle, self.route, self.t0 = cycle, route, t0
        self.view = memoryview(np.empty(length, dtype=np.uint8))  # reused heap, no zeroing
        self.got = 0

    def add(self, chunk) -> None:
        self.view[self.got:self.got + len(chunk)] = chunk
        self.got += len(chunk)


class BodyChunkProtocol(HttpToolsProtocol):
    """The HTTP protocol (see the module); fed by :class:`BufferedHttpProtocol`."""

    idle = False
    #: (cycle, route) of the request to answer directly once its body is in
    _direct = None
    _queries = None
    #: the query whose body is being received into its own buffer
    _received: _Received | None = None

    def connection_made(self, transport) -> None:
        super().connection_made(transport)
        self._queries = inline_queries(self.app)
        self._read = memoryview(bytearray(READ_BYTES))

    # -- reading -------------------------------------------------------------------------
    def get_buffer(self, sizehint: int):
        r = self._received
        if r is not None:  # the rest of the body, straight where it belongs
            return r.view[r.got:]
        return self._read

    def buffer_updated(self, nbytes: int) -> None:
        r = self._received
        if r is not None:
            r.got += nbytes
            if r.got == len(r.view):
                self._fresh_parser()  # the parser saw the body's start only
                self.on_message_complete()
            return
        self.data_received(self._read[:nbytes])

    def _fresh_parser(self) -> None:
        """A parser for the connection's next request, set up as uvicorn sets up its own."""
        self.parser = httptools.HttpRequestParser(self)
        try:
            self.parser.set_dangerous_leniencies(lenient_data_after_close=True)
        except AttributeError:  # pragma: no cover - httptools < 0.6.3
            pass

    def connection_lost(self, exc) -> None:
        self._received = None  # a body cut short: its buffer goes
        super().connection_lost(exc)

    def on_message_begin(self) -> None:
        self.idle = False
        super().on_message_begin()

    def on_response_complete(self) -> None:
        self.idle = True
        super().on_response_complete()

    def on_body(self, body: bytes) -> None:
        r = self._received
        if r is not None and r.cycle is self.cycle:
            r.add(body)  # the body's start, read with the headers
            return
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
            if app is self.app and cycle is self.cycle and cycle.more_body and self._receive(cycle):
                return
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

    def _receive(self, cycle) -> bool:
        """Receive a large binary query of a warm material into a buffer of its own (then
        answered by :meth:`_answer_received`); False when the application takes it."""
        if self._queries is None or cycle.waiting_for_100_continue or cycle.body:
            return False
        for name, value in cycle.scope["headers"]:
            if name == b"content-length":
                if not value.isdigit() or int(value) <= MAX_INLINE_BYTES:
                    return False
                length = int(value)
                route = self._queries.route(cycle.scope)
                if route is None or not self._queries.streams(cycle.scope, route, length):
                    return False
                self._received = _Received(cycle, route, length, time.perf_counter())
                return True
        return False

    def on_message_complete(self) -> None:
        super().on_message_complete()
        r = self._received
        if r is not None and r.cycle is self.cycle:
            self._received = None
            if not self.cycle.response_complete:
                self._answer_received(r)
            return
        direct = self._direct
        if direct is not None and direct[0] is self.cycle:
            self._direct = None
            if not self.cycle.response_complete:
                self._answer(*direct)

    def _answer_received(self, r: _Received) -> None:
        """Answer a received body in a worker thread, which hands the answer back to the
        event loop in one call (no futures: their callbacks cost a second turn of the
        loop)."""
        body = r.view.obj  # the whole buffer (the view's slices are of it)
        loop = self.loop

        def work() -> None:
            answer = None
            try:
                answer = self._queries.answer_received(r.route, body, r.t0)
            finally:
                try:
                    loop.call_soon_threadsafe(self._finish_received, r, body, answer)
                except RuntimeError:  # the loop has closed: the server is gone
                    pass

        _query_threads().submit(work)

    def _finish_received(self, r: _Received, body, answer) -> None:
        """Write the answer of a received query, or start the application on its body (a
        cold or replaced material, an error), unless the client has gone."""
        cycle = r.cycle
        if cycle.disconnected:
            return
        if answer is None:
            cycle.body = body.tobytes()
            super()._start_asgi_task(cycle, self.app)
        else:
            self._write(cycle, *answer)

    def _answer(self, cycle, route) -> None:
        if cycle.disconnected:
            return
        body = cycle.body if type(cycle.body) is bytes else bytes(cycle.body)
        answer = self._queries.answer(cycle.scope, route, body)
        if answer is None:  # the application answers it (the body waits in the cycle)
            super()._start_asgi_task(cycle, self.app)
            return
        self._write(cycle, *answer)

    def _write(self, cycle, headers, content) -> None:
        """Write a 200 answer as uvicorn's send would: in one write, or a large one as the
        head and the content as it is."""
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
        out.append(b"\r\n")
        cycle.response_started = cycle.response_complete = True
        if len(content) < SEPARATE_BYTES:
            out.append(content)
            self.transport.write(b"".join(out))
        else:  # the head, then the rows where they are (one vectored write under uvloop)
            self.transport.writelines([b"".join(out), content])
        if not cycle.keep_alive:
            self.transport.close()
        self.on_response_complete()


class BufferedHttpProtocol(asyncio.BufferedProtocol):
    """:class:`BodyChunkProtocol` behind the buffered-protocol interface. uvloop reads
    into a protocol's own buffer only when it is not an ``asyncio.Protocol``, which
    uvicorn's protocol is; this holds one and passes every call on."""

    def __init__(self, *args, **kwargs):
        self.http = BodyChunkProtocol(*args, **kwargs)

    @property
    def idle(self) -> bool:
        return self.http.idle

    def connection_made(self, transport) -> None:
        self.http.connection_made(transport)

    def connection_lost(self, exc) -> None:
        self.http.connection_lost(exc)

    def pause_writing(self) -> None:
        self.http.pause_writing()

    def resume_writing(self) -> None:
        self.http.resume_writing()

    def eof_received(self):
        return self.http.eof_received()

    def get_buffer(self, sizehint: int):
        return self.http.get_buffer(sizehint)

    def buffer_updated(self, nbytes: int) -> None:
        self.http.buffer_updated(nbytes)
