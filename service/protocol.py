"""The HTTP/1.1 protocol the service runs under: uvicorn's httptools protocol, holding
each request-body chunk as it arrives instead of copying it twice.

uvicorn appends every chunk httptools hands over to a ``bytearray`` and copies that out
again for the application (``bytes(bytearray)``): two copies of every request body, made
on the event loop while it holds the GIL. A 65,536-pair binary query is 1.5 MB, so these
copies were about a third of the loop's work per request (profiled). Here a chunk that
arrives while no earlier one waits is kept as the ``bytes`` object it is -- uvicorn's
``+=`` then binds it, and its ``bytes()`` returns it -- and a second chunk before the
application reads the first falls back to uvicorn's own appending, so many small chunks
still cost linear time.

``idle`` tells :class:`service.accept.Acceptor` whether the connection waits between
requests (True after an answer, until the next request begins) or is busy (a request in
progress, or a new connection that has not been answered yet).
"""

from __future__ import annotations

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

#: the ``--http`` / ``uvicorn.run(http=...)`` value naming this protocol
IMPORT_PATH = "service.protocol:BodyChunkProtocol"


class BodyChunkProtocol(HttpToolsProtocol):
    idle = False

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
