"""service.protocol under a real server: request bodies arrive whole however they are cut
(one large body, many tiny chunks of a chunked upload, a body trickled in pieces)."""

from __future__ import annotations

import asyncio
import http.client
import json
import os
import socket
import time

import numpy as np
import pytest

from brdf.service.protocol import IMPORT_PATH, BodyChunkProtocol, BufferedHttpProtocol
from brdf.service.testing import running_server

from fake_transport import Transport, feed

pytestmark = pytest.mark.timeout(180)
ALBEDO = 0.6


@pytest.fixture(scope="module")
def port(tmp_path_factory):
    catalog = tmp_path_factory.mktemp("protocol") / "catalog.json"
    catalog.write_text(json.dumps([{"id": "white", "spec": {"model": "lambert", "albedo": ALBEDO}}]))
    with running_server(["--no-builtin", "--catalog", str(catalog)], timeout=90) as server:
        yield int(server.url.rsplit(":", 1)[1])


def rows(rng, n):
    """(n, 6) float32 rows whose wi points below the horizon for every third pair, so
    the answer depends on each row landing where it was sent."""
    w = rng.normal(size=(n, 6))
    w[:, 5] = np.abs(w[:, 5]) + 0.1
    w[:, 2] = np.abs(w[:, 2]) + 0.1
    w[::3, 2] *= -1
    return w.astype("<f4")


def expected_pdf(r):
    wi = r[:, :3].astype(np.float64)
    return np.where(wi[:, 2] > 0, wi[:, 2] / np.linalg.norm(wi, axis=1), 0.0) / np.pi


def answer(conn):
    resp = conn.getresponse()
    data = resp.read()
    assert resp.status == 200, data
    return np.frombuffer(data, "<f4")


def test_a_large_body_arrives_whole(port, rng):
    r = rows(rng, 200_000)  # 4.8 MB: many reads of the socket
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
    conn.request("POST", "/v1/materials/white/pdf", body=r.tobytes(),
                 headers={"Content-Type": "application/octet-stream"})
    np.testing.assert_allclose(answer(conn), expected_pdf(r), rtol=2e-6, atol=1e-7)
    conn.close()


def test_many_tiny_chunks_of_a_chunked_upload_arrive_whole(port, rng):
    r = rows(rng, 3000)
    raw = r.tobytes()
    pieces = [raw[i:i + 7] for i in range(0, len(raw), 7)]  # 7-byte chunks: rows cut anywhere
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
    conn.request("POST", "/v1/materials/white/pdf", body=iter(pieces), encode_chunked=True,
                 headers={"Content-Type": "application/octet-stream", "Transfer-Encoding": "chunked"})
    np.testing.assert_allclose(answer(conn), expected_pdf(r), rtol=2e-6, atol=1e-7)
    conn.close()


def test_a_body_trickled_in_pieces_then_the_next_request_on_the_connection(port, rng):
    r1, r2 = rows(rng, 500), rows(rng, 40)
    raw = r1.tobytes()
    with socket.create_connection(("127.0.0.1", port), timeout=60) as s:
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        head = (f"POST /v1/materials/white/pdf HTTP/1.1\r\nHost: x\r\nContent-Type: application/octet-stream\r\n"
                f"Content-Length: {len(raw)}\r\n\r\n").encode()
        s.sendall(head)
        for i in range(0, len(raw), 1001):
            s.sendall(raw[i:i + 1001])
            time.sleep(0.002)
        raw2 = r2.tobytes()
        s.sendall(head.replace(str(len(raw)).encode(), str(len(raw2)).encode()) + raw2)  # kept alive
        f = s.makefile("rb")
        for r in (r1, r2):
            status = f.readline()
            assert b" 200 " in status, status
            length = None
            while (line := f.readline()) not in (b"\r\n", b""):
                name, _, value = line.decode().partition(":")
                if name.lower() == "content-length":
                    length = int(value)
            got = np.frombuffer(f.read(length), "<f4")
            np.testing.assert_allclose(got, expected_pdf(r), rtol=2e-6, atol=1e-7)


class _Stub:
    def __init__(self, **kw):
        self.__dict__.update(kw)


def test_a_chunk_is_held_as_received_and_a_second_one_appended():
    """uvicorn's ``on_body`` under this protocol: the first chunk is held as the same
    object (what ``bytes()`` then hands to the application without a copy), a chunk
    arriving before the application read the first is appended."""
    events = []
    proto = object.__new__(BodyChunkProtocol)
    proto.parser = _Stub(should_upgrade=lambda: False)
    proto.flow = _Stub(pause_reading=lambda: events.append("pause"))
    proto.cycle = _Stub(body=bytearray(), response_complete=False,
                        message_event=_Stub(set=lambda: events.append("set")))
    first, second = b"a" * 70_000, b"b" * 10
    proto.on_body(first)
    assert proto.cycle.body is first and bytes(proto.cycle.body) is first
    assert events == ["pause", "set"]  # over uvicorn's high-water mark: reading pauses
    proto.on_body(second)
    assert type(proto.cycle.body) is bytearray and proto.cycle.body == first + second
    proto.cycle.body = bytearray()  # what receive() leaves
    proto.on_body(second)
    assert proto.cycle.body is second


def test_uvicorn_loads_the_protocol_by_the_path_the_cli_gives(monkeypatch, tmp_path):
    import uvicorn

    from brdf.service import cli

    given = {}
    monkeypatch.setattr(uvicorn, "run", lambda *a, **kw: given.update(kw))
    monkeypatch.setenv("BRDF_DATA_DIR", str(tmp_path))
    saved = dict(os.environ)
    try:
        assert cli.main(["serve", "--no-builtin"]) == 0
    finally:  # serve passes its settings to workers through the environment
        os.environ.clear()
        os.environ.update(saved)
    assert given["http"] == IMPORT_PATH
    config = uvicorn.Config("brdf.service.app:create_app", factory=True, http=given["http"])
    config.load()
    assert config.http_protocol_class is BufferedHttpProtocol


def test_a_connection_is_busy_until_answered_and_idle_between_requests():
    """``idle``, which service.accept counts by: False for a new connection and while a
    request is in progress, True once it is answered."""
    import uvicorn
    from uvicorn.server import ServerState

    gate = asyncio.Event()

    async def app(scope, receive, send):
        if scope["type"] != "http":
            return
        await gate.wait()
        await send({"type": "http.response.start", "status": 200, "headers": [(b"content-length", b"2")]})
        await send({"type": "http.response.body", "body": b"ok"})

    async def main():
        config = uvicorn.Config(app, http=IMPORT_PATH, lifespan="off", log_level="warning")
        config.load()
        proto = BufferedHttpProtocol(config=config, server_state=ServerState(), app_state={})
        transport = Transport()
        proto.connection_made(transport)
        assert proto.idle is False  # new: busy until its first answer
        for _ in range(2):
            feed(proto, b"GET / HTTP/1.1\r\nHost: x\r\n\r\n")
            await asyncio.sleep(0.01)
            assert proto.idle is False  # the request is in progress
            gate.set()
            for _ in range(100):
                if proto.idle:
                    break
                await asyncio.sleep(0.005)
            assert proto.idle is True and transport.written.endswith(b"ok")
            gate.clear()
        proto.connection_lost(None)

    asyncio.run(main())


def test_uvloop_reads_into_the_protocols_buffers(monkeypatch, rng):
    """uvloop treats a protocol as buffered only when it is not an ``asyncio.Protocol``:
    served by uvloop, the service's protocol gets its bytes through ``get_buffer`` /
    ``buffer_updated``, and a large warm query's body straight into its own buffer."""
    uvloop = pytest.importorskip("uvloop")
    import uvicorn
    from uvicorn.server import ServerState

    from query_requests import service_app

    calls = {"buffer_updated": 0, "received": 0}
    real_update, real_receive = BodyChunkProtocol.buffer_updated, BodyChunkProtocol._receive

    def counting_update(self, n):
        calls["buffer_updated"] += 1
        real_update(self, n)

    def counting_receive(self, cycle):
        took = real_receive(self, cycle)
        calls["received"] += took
        return took

    monkeypatch.setattr(BodyChunkProtocol, "buffer_updated", counting_update)
    monkeypatch.setattr(BodyChunkProtocol, "_receive", counting_receive)
    r = rows(rng, 50_000)  # 1.2 MB

    async def main():
        config = uvicorn.Config(service_app(True, 100_000), http=IMPORT_PATH, lifespan="off", log_level="warning")
        config.load()
        state = ServerState()
        loop = asyncio.get_running_loop()
        server = await loop.create_server(lambda: config.http_protocol_class(config=config, server_state=state,
                                                                             app_state={}), "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]

        def client():
            conn = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
            out = []
            for _ in range(3):  # the first warms the material, the others are received
                conn.request("POST", "/v1/materials/white/pdf", body=r.tobytes(),
                             headers={"Content-Type": "application/octet-stream"})
                out.append(answer(conn))
            conn.close()
            return out

        got = await loop.run_in_executor(None, client)
        server.close()
        for connection in list(state.connections):
            connection.shutdown()
        await server.wait_closed()
        return got

    loop = uvloop.new_event_loop()
    try:
        got = loop.run_until_complete(main())
    finally:
        loop.close()
    for g in got:
        np.testing.assert_allclose(g, expected_pdf(r), rtol=2e-6, atol=1e-7)
    assert calls["received"] == 2 and calls["buffer_updated"] > 3
