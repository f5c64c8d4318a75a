"""An in-memory asyncio transport for driving HTTP protocols without sockets."""

from __future__ import annotations

import asyncio


class Transport(asyncio.Transport):
    """What a protocol writes (``written``) and whether it closed the connection."""

    def __init__(self):
        super().__init__()
        self.written = bytearray()
        self.closed = False

    def get_extra_info(self, name, default=None):
        return {"peername": ("127.0.0.1", 5), "sockname": ("127.0.0.1", 8000)}.get(name, default)

    def write(self, data):
        self.written += data

    def is_closing(self):
        return self.closed

    def close(self):
        self.closed = True

    def pause_reading(self):
        pass

    def resume_reading(self):
        pass

    def set_write_buffer_limits(self, high=None, low=None):
        pass


def feed(protocol, data: bytes, read_size: int | None = None) -> None:
    """Hand ``data`` to ``protocol`` as an event loop's transport does: a buffered protocol
    gets it copied into the buffers it offers, at most ``read_size`` bytes a read (and no
    more than a buffer holds); any other gets it through ``data_received``."""
    if not isinstance(protocol, asyncio.BufferedProtocol):
        protocol.data_received(data)
        return
    view = memoryview(data)
    while view:
        buf = protocol.get_buffer(-1)
        n = min(len(buf), len(view), read_size or len(view))
        assert n > 0, "get_buffer returned an empty buffer"
        buf[:n] = view[:n]
        view = view[n:]
        protocol.buffer_updated(n)
