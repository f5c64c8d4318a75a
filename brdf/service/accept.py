"""Least-busy accepting for worker processes that share one listening socket.

With ``--workers N`` every worker waits on the same listening socket and whichever
gets there first takes a new connection; the event loop then accepts every connection
waiting. Connections opened together -- a renderer's client keeping two requests in
flight on two connections -- so often land in one worker while the others idle
(measured here: 6 of 8 starts put both of a client's connections in one of 2 workers,
and its 65,536-pair batches took 4.2-4.7 ms each instead of 3.3-3.8).

:class:`Acceptor` stands in for the event loop's server on such a shared socket. It
takes one connection per wake-up, and a worker that has ``k`` busy connections -- a
request in progress, or not yet a first answer -- waits ``k`` x :data:`DELAY` seconds
(at most :data:`MAX_DELAY`) before taking a new one, so that a less busy worker takes it
first. Connections idle between requests do not count, so a worker holding many idle
keep-alive connections still accepts at once. Nothing is refused: when every worker is
busy, the least busy accepts after its wait. :func:`new_event_loop` is the loop factory
the service passes to uvicorn (``loop=LOOP_PATH``) when it runs several workers.
"""

from __future__ import annotations

import asyncio
import logging
import socket

log = logging.getLogger("brdf.service")

#: the ``uvicorn.run(loop=...)`` value naming :func:`new_event_loop`
LOOP_PATH = "brdf.service.accept:new_event_loop"
#: seconds a worker waits per busy connection before accepting another (long enough for
#: a sleeping worker to be scheduled on a loaded machine: 2 ms was not, measured here)
DELAY = 0.01
#: longest such wait, seconds
MAX_DELAY = 0.05
#: seconds to stop accepting after an error such as running out of file descriptors
ERROR_PAUSE = 1.0

try:  # uvicorn's default loop where it is installed
    import uvloop

    _BaseLoop = uvloop.Loop
except ImportError:  # pragma: no cover - uvloop is part of uvicorn[standard] on Linux
    _BaseLoop = asyncio.SelectorEventLoop


class Acceptor:
    """Accepts from a listening socket shared with other processes, least busy first.

    Offers what uvicorn uses of :class:`asyncio.Server`: ``sockets``, ``close`` and
    ``wait_closed``.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop, protocol_factory, sock: socket.socket, backlog: int = 100):
        self._loop = loop
        self._factory = protocol_factory
        self._sock = sock
        self._fd = sock.fileno()
        self._connections: dict[asyncio.BaseTransport, asyncio.BaseProtocol] = {}
        self._pending = 0  # accepted, transport not made yet
        self._tasks: set[asyncio.Task] = set()  # the loop keeps only weak references
        self._timer: asyncio.TimerHandle | None = None
        self._waited = False
        self._closed = asyncio.Event()
        self.sockets = [sock]
        sock.setblocking(False)
        sock.listen(backlog)
        loop.add_reader(self._fd, self._readable)

    def busy_connections(self) -> int:
        """Open connections of this process that are not idle between requests (a
        protocol says so with a true ``idle`` attribute)."""
        self._connections = {t: p for t, p in self._connections.items() if not t.is_closing()}
        return self._pending + sum(not getattr(p, "idle", False) for p in self._connections.values())

    def _readable(self) -> None:
        busy = self.busy_connections()
        if busy and not self._waited:  # let a less busy process take it first
            self._pause(min(busy * DELAY, MAX_DELAY))
            return
        self._waited = False
        try:
            conn, _ = self._sock.accept()
        except (BlockingIOError, InterruptedError):  # another process took it
            return
        except OSError as e:  # e.g. out of file descriptors: try again a little later
            log.warning("accept failed (%s); accepting again in %g s", e, ERROR_PAUSE)
            self._pause(ERROR_PAUSE)
            return
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._pending += 1
        task = self._loop.create_task(self._connect(conn))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    def _pause(self, seconds: float) -> None:
        self._loop.remove_reader(self._fd)
        self._timer = self._loop.call_later(seconds, self._resume)

    def _resume(self) -> None:
        self._timer = None
        if not self._closed.is_set():
            self._waited = True
            self._loop.add_reader(self._fd, self._readable)

    async def _connect(self, conn: socket.socket) -> None:
        try:
            transport, protocol = await self._loop.connect_accepted_socket(self._factory, conn)
        except OSError as e:  # the peer went away before the transport was set up
            log.debug("accepted connection lost: %s", e)
            conn.close()
            return
        else:
            self._connections[transport] = protocol
        finally:
            self._pending -= 1

    def close(self) -> None:
        """Stop accepting (open connections stay; the socket is its owner's to close)."""
        if self._closed.is_set():
            return
        self._closed.set()
        if self._timer is not None:
            self._timer.cancel()
        self._loop.remove_reader(self._fd)

    def is_serving(self) -> bool:
        return not self._closed.is_set()

    async def wait_closed(self) -> None:
        await self._closed.wait()


class Loop(_BaseLoop):
    """uvicorn's event loop, serving a socket passed in (the workers' shared one) through
    an :class:`Acceptor`."""

    async def create_server(self, protocol_factory, host=None, port=None, *, sock=None, ssl=None, **kwargs):
        if sock is None or ssl is not None:
            return await super().create_server(protocol_factory, host, port, sock=sock, ssl=ssl, **kwargs)
        return Acceptor(self, protocol_factory, sock, kwargs.get("backlog", 100))


def new_event_loop() -> asyncio.AbstractEventLoop:
    return Loop()
