"""Direct answers of service.protocol: raw HTTP through the protocol on a fake transport.

The reference is the same request through uvicorn's own protocol to an application
without the fast path (FastAPI's routes): status, headers and body must be the same, and
every small query of a warm material must be answered without an ASGI task. Plus the
connection's life around them: pipelined requests in order, HTTP/1.0 and
``Connection: close``, ``Expect: 100-continue``, chunked bodies, bodies cut anywhere.
"""

from __future__ import annotations

import asyncio
import json
import logging
from urllib.parse import quote

import numpy as np
import pytest
import uvicorn
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol
from uvicorn.server import ServerState

from brdf.service import fastpath
from brdf.service.protocol import IMPORT_PATH, BufferedHttpProtocol, inline_queries

from fake_transport import Transport, feed
from query_requests import OCTET, requests, rows, service_app

pytestmark = pytest.mark.timeout(120)
DEFAULT_HEADERS = [(b"server", b"test"), (b"date", b"Mon, 14 Dec 2026 00:00:00 GMT")]


def _app(fast: bool = True):
    return service_app(fast)


def request(mat, op, q="", body=b"", headers=None, version="1.1", extra=(), length=True) -> bytes:
    url = f"/v1/materials/{quote(mat)}/{op}" + (f"?{q}" if q else "")
    lines = [f"POST {url} HTTP/{version}", "Host: test"]
    lines += [f"Content-Length: {len(body)}"] if length else []
    lines += [f"{k}: {v}" for k, v in (headers or {}).items()] + list(extra)
    return ("\r\n".join(lines) + "\r\n\r\n").encode() + body


def responses(buf: bytes) -> list[tuple[int, dict, bytes]]:
    """The complete responses in ``buf``: (status, headers by lower-case name, body)."""
    out, i = [], 0
    while (j := buf.find(b"\r\n\r\n", i)) >= 0:
        head = buf[i:j].decode("latin-1").split("\r\n")
        status = int(head[0].split()[1])
        headers = {k.lower(): v for k, v in (h.split(": ", 1) for h in head[1:])}
        if status == 100:
            out.append((100, headers, b""))
            i = j + 4
            continue
        n = int(headers["content-length"])
        if len(buf) < j + 4 + n:
            break
        out.append((status, headers, bytes(buf[j + 4:j + 4 + n])))
        i = j + 4 + n
    return out


class Connection:
    """One connection to ``app`` through ``protocol`` (a class) on a fake transport, its
    bytes read ``read_size`` at most at a time."""

    def __init__(self, app, protocol=BufferedHttpProtocol, read_size: int | None = None):
        config = uvicorn.Config(app, http=IMPORT_PATH, lifespan="off", log_level="warning")
        config.load()
        state = ServerState()
        state.default_headers = list(DEFAULT_HEADERS)
        self.proto = protocol(config=config, server_state=state, app_state={})
        self.transport = Transport()
        self.proto.connection_made(self.transport)
        self.read_size = read_size

    async def send(self, *pieces: bytes, count: int = 1) -> list:
        """Feed ``pieces`` and wait for ``count`` responses in all on this connection."""
        for piece in pieces:
            feed(self.proto, piece, self.read_size)
            await asyncio.sleep(0)
        for _ in range(4000):
            got = responses(bytes(self.transport.written))
            if len(got) >= count:
                return got
            await asyncio.sleep(0.0025)
        raise AssertionError(f"{len(got)} of {count} responses: {bytes(self.transport.written)[-300:]!r}")


@pytest.fixture
def tasks(monkeypatch):
    """Counts the ASGI tasks the service's protocol starts (it starts them through
    uvicorn's ``_start_asgi_task``)."""
    started = []
    real = HttpToolsProtocol._start_asgi_task

    def counting(self, cycle, app):
        started.append(cycle.scope["path"])
        real(self, cycle, app)

    monkeypatch.setattr(HttpToolsProtocol, "_start_asgi_task", counting)
    return started


def _inline(op, q, body, headers) -> bool:
    """Whether a request that succeeds is one the service answers inline: small, and no
    query string but a single ``cosine`` flag on eval (others are FastAPI's to read)."""
    kind = "binary" if headers == OCTET else "json"
    flag = q.partition("=")
    plain = q == "" or (op == "eval" and flag[0] == "cosine" and "&" not in q
                        and flag[2].lower() in ("true", "false", "1", "0", "yes", "no", "on", "off"))
    return plain and len(body) <= fastpath._INLINE_BYTES[kind] and not (op == "sample" and b"count" in body)


def test_direct_answers_are_the_applications_answers(tasks):
    async def run():
        direct, ref = Connection(_app(True)), Connection(_app(False), HttpToolsProtocol)
        reqs = requests()
        raws = [request(m, op, q, body, h) for m, op, q, body, h in reqs]
        n = 0
        for raw in raws:  # first use of every material and operation: not direct
            n += 1
            await direct.send(raw, count=n)
        answered_directly = 0
        for raw, (mat, op, q, body, h) in zip(raws, reqs):
            before = len(tasks)
            n += 1
            a = (await direct.send(raw, count=n))[-1]
            was_direct = len(tasks) == before
            b = (await ref.send(raw, count=n - len(raws)))[-1]
            where = f"{raw[:120]!r}"
            assert a == b, where
            assert was_direct == (a[0] == 200 and _inline(op, q, body, h)), where
            answered_directly += was_direct
        assert answered_directly >= 10  # every material and operation, besides the odd ones
        assert a[1]["server"] == "test"  # uvicorn's default headers are sent too
    asyncio.run(run())


def test_direct_answers_are_counted_in_the_metrics(tasks):
    async def run():
        app = _app()
        c = Connection(app)
        body = rows(np.random.default_rng(1), 5).tobytes()
        for k in range(4):
            await c.send(request("white", "eval", body=body, headers=OCTET), count=k + 1)
        assert len(tasks) == 1  # only the first
        metrics = app.state.metrics
        assert metrics.requests[("/v1/materials/{material_id}/eval", "POST", 200)] == 4
        assert metrics.queries["eval"] == 20
    asyncio.run(run())


def test_pipelined_requests_are_answered_in_order(tasks):
    rng = np.random.default_rng(2)

    async def run():
        c = Connection(_app())
        small = rows(rng, 3).tobytes()
        await c.send(request("white", "eval", body=small, headers=OCTET),
                     request("white", "pdf", body=small, headers=OCTET), count=2)  # warm
        batch = [request("ggx", "eval", body=rows(rng, 50).tobytes(), headers=OCTET),  # first use: a task
                 request("white", "eval", body=rows(rng, 4).tobytes(), headers=OCTET),
                 request("white", "pdf", body=rows(rng, 5).tobytes(), headers=OCTET),
                 request("white", "eval", body=b"\x00" * 25, headers=OCTET),  # 400
                 request("white", "eval", body=rows(rng, 6).tobytes(), headers=OCTET)]
        got = (await c.send(b"".join(batch), count=7))[2:]
        assert [r[0] for r in got] == [200, 200, 200, 400, 200]
        assert [r[1].get("x-count") for r in got] == ["50", "4", "5", None, "6"]
        assert "whole number of rows" in json.loads(got[3][2])["detail"]
    asyncio.run(run())
    assert len(tasks) == 4  # two first uses, the cold material, the error


def test_a_long_pipeline_behind_a_slow_request_is_answered_in_order(tasks):
    """Requests queued behind one in progress are answered one by one as it completes --
    each in a turn of the loop, not from within the answer before it (which would recurse
    as deep as the pipeline is long)."""
    rng = np.random.default_rng(7)

    async def run():
        c = Connection(_app())
        small = rows(rng, 2).tobytes()
        await c.send(request("white", "eval", body=small, headers=OCTET))  # warm
        counts = [1 + k % 9 for k in range(3000)]
        batch = [request("ggx", "eval", body=rows(rng, 60).tobytes(), headers=OCTET)]  # first use: a task
        batch += [request("white", "eval", body=rows(rng, n).tobytes(), headers=OCTET) for n in counts]
        got = (await c.send(b"".join(batch), count=len(batch) + 1))[1:]
        assert [r[0] for r in got] == [200] * len(batch)
        assert [int(r[1]["x-count"]) for r in got] == [60] + counts
    asyncio.run(run())
    assert len(tasks) == 2  # the two first uses


@pytest.mark.parametrize("version,extra", [("1.0", ()), ("1.1", ("Connection: close",))])
def test_a_connection_the_client_closes_is_closed_after_a_direct_answer(tasks, version, extra):
    body = rows(np.random.default_rng(3), 2).tobytes()

    async def run():
        app = _app()
        c = Connection(app)
        await c.send(request("white", "eval", body=body, headers=OCTET))  # warm, kept alive
        assert not c.transport.closed
        c2 = Connection(app)
        got = await c2.send(request("white", "eval", body=body, headers=OCTET, version=version, extra=extra))
        assert got[0][0] == 200 and got[0][1]["connection"] == "close" and got[0][1]["x-count"] == "2"
        assert c2.transport.closed
    asyncio.run(run())
    assert len(tasks) == 1


def test_expect_100_continue_and_chunked_bodies_go_through_the_application(tasks):
    body = rows(np.random.default_rng(4), 2).tobytes()

    async def run():
        c = Connection(_app())
        await c.send(request("white", "eval", body=body, headers=OCTET))  # warm
        head = request("white", "eval", body=body, headers=OCTET, extra=("Expect: 100-continue",))[:-len(body)]
        got = await c.send(head, count=2)
        assert got[1][0] == 100  # the application asked for the body
        got = await c.send(body, count=3)
        assert got[2][0] == 200 and got[2][1]["x-count"] == "2"
        chunked = request("white", "eval", headers=OCTET, length=False, extra=("Transfer-Encoding: chunked",))
        chunked += b"%x\r\n" % len(body) + body + b"\r\n0\r\n\r\n"
        got = await c.send(chunked, count=4)
        assert got[3][0] == 200 and got[3][2] == got[2][2]
    asyncio.run(run())
    assert len(tasks) == 3


def test_a_request_cut_anywhere_is_answered_directly(tasks):
    body = rows(np.random.default_rng(5), 7).tobytes()
    raw = request("white", "pdf", body=body, headers=OCTET)

    async def run():
        c = Connection(_app())
        first = (await c.send(raw))[0]
        for k, cut in enumerate([1, 30, raw.index(b"\r\n\r\n") + 2, raw.index(b"\r\n\r\n") + 4, len(raw) - 1]):
            got = await c.send(raw[:cut], raw[cut:], count=k + 2)
            assert got[-1] == first
    asyncio.run(run())
    assert len(tasks) == 1


def test_direct_answers_only_for_the_service_with_its_fast_path():
    app = _app()
    assert inline_queries(app) is app.inline_queries
    config = uvicorn.Config(app, http=IMPORT_PATH, lifespan="off")
    config.load()
    assert inline_queries(config.loaded_app) is app.inline_queries  # inside uvicorn's wrappers
    assert inline_queries(_app(False)) is None
    assert inline_queries(lambda scope, receive, send: None) is None


def test_direct_answers_write_uvicorns_access_log_line(tasks):
    body = rows(np.random.default_rng(6), 2).tobytes()
    lines = []

    class Lines(logging.Handler):
        def emit(self, record):
            lines.append(record.getMessage())

    async def run():
        c = Connection(_app())  # uvicorn's logging set-up: its access logger writes
        access = logging.getLogger("uvicorn.access")
        access.addHandler(handler)
        access.setLevel(logging.INFO)
        for k in range(2):
            await c.send(request("white", "eval", "cosine=true", body=body, headers=OCTET), count=k + 1)

    handler = Lines()
    try:
        asyncio.run(run())
    finally:
        logging.getLogger("uvicorn.access").removeHandler(handler)
        logging.getLogger("uvicorn.access").setLevel(logging.WARNING)
    assert lines == ['127.0.0.1:5 - "POST /v1/materials/white/eval?cosine=true HTTP/1.1" 200'] * 2
    assert len(tasks) == 1  # the second was direct


# -- large queries received into their own buffer ------------------------------------------
BIG_BATCH = 100_000


def _big(rng, n, cols=6):
    """n query rows: enough for a body over the inline size, so received, not inline."""
    return rows(rng, n, cols).tobytes()


def _large_requests(rng) -> list[bytes]:
    uni = np.concatenate([rows(rng, 3000)[:, :3], rng.random((3000, 3)).astype("<f4")], axis=1).tobytes()
    return [request("white", "eval", body=_big(rng, 100), headers=OCTET),  # just over the inline size
            request("white", "eval", "cosine=true", body=_big(rng, 2000), headers=OCTET),
            request("ggx", "eval", body=_big(rng, 30_000), headers=OCTET),  # 720 KB: many reads
            request("ggx", "eval", "cosine=1", body=_big(rng, 3000), headers=OCTET),
            request("white", "pdf", body=_big(rng, 2500), headers=OCTET),
            request("ggx", "pdf", body=_big(rng, 4000), headers=OCTET),
            request("ggx", "sample", body=uni, headers=OCTET)]


@pytest.mark.parametrize("read_size", [None, 997, 65536])
def test_large_queries_are_received_whole_and_answered_as_the_application_does(tasks, read_size):
    """Large binary queries of warm materials: the same status, headers and body as
    FastAPI's routes, answered without an ASGI task, however the socket's reads cut them
    (None: up to the protocol's buffer, which may end inside a body or hold a whole
    request)."""
    rng = np.random.default_rng(11)

    async def run():
        direct = Connection(service_app(True, BIG_BATCH), read_size=read_size)
        ref = Connection(service_app(False, BIG_BATCH), HttpToolsProtocol)
        raws = _large_requests(rng)
        n = 0
        for raw in raws:  # first uses (each material and operation): through the application
            n += 1
            await direct.send(raw, count=n)
        for raw in raws:
            n += 1
            before = len(tasks)
            a = (await direct.send(raw, count=n))[-1]
            assert len(tasks) == before, raw[:100]  # warm: no ASGI task
            b = (await ref.send(raw, count=n - len(raws)))[-1]
            assert a[0] == 200 and a == b, raw[:100]
    asyncio.run(run())


@pytest.mark.parametrize("read_size", [None, 4000])
def test_received_queries_pipelined_with_others_are_answered_in_order(tasks, read_size):
    """Large received queries, small direct ones and errors sent back to back on one
    connection: answered in order, each as the application answers it. The parser that
    saw only a received body's start is replaced, so the requests after it parse."""
    rng = np.random.default_rng(12)

    async def run():
        app = service_app(True, BIG_BATCH)
        c = Connection(app, read_size=read_size)
        ref = Connection(service_app(False, BIG_BATCH), HttpToolsProtocol)
        warm = [request("white", "eval", body=_big(rng, 200), headers=OCTET),
                request("white", "pdf", body=_big(rng, 200), headers=OCTET)]
        await c.send(*warm, count=2)
        batch = [request("white", "eval", body=_big(rng, 5000), headers=OCTET),
                 request("white", "eval", body=_big(rng, 3), headers=OCTET),  # small: direct
                 request("white", "pdf", body=_big(rng, 9000), headers=OCTET),
                 request("white", "eval", body=b"\x01" * 2501, headers=OCTET),  # not whole rows: 400
                 request("white", "eval", body=_big(rng, BIG_BATCH + 1), headers=OCTET),  # 413
                 request("nope", "eval", body=_big(rng, 200), headers=OCTET),  # 404
                 request("white", "eval", "cosine=true", body=_big(rng, 2000), headers=OCTET)]
        before = len(tasks)
        got = (await c.send(b"".join(batch), count=2 + len(batch)))[2:]
        # the first is received, the small one after it answered directly; a request whose
        # body was read while the one before was in progress is the application's
        assert tasks[before] == "/v1/materials/white/pdf"
        assert [r[0] for r in got] == [200, 200, 200, 400, 413, 404, 200]
        for raw, answer in zip(batch, got):
            assert answer == (await ref.send(raw, count=1 + batch.index(raw)))[-1]
        assert app.state.metrics.queries["eval"] >= 200 + 5000 + 3 + 2000
    asyncio.run(run())


def test_received_answers_are_counted_and_close_when_the_client_asks(tasks):
    rng = np.random.default_rng(13)
    body = _big(rng, 4000)

    async def run():
        app = service_app(True, BIG_BATCH)
        c = Connection(app)
        for k in range(3):
            await c.send(request("white", "eval", body=body, headers=OCTET), count=k + 1)
        metrics = app.state.metrics
        assert metrics.requests[("/v1/materials/{material_id}/eval", "POST", 200)] == 3
        assert metrics.queries["eval"] == 12_000
        assert not c.transport.closed
        c2 = Connection(app, read_size=5000)
        got = await c2.send(request("white", "eval", body=body, headers=OCTET, version="1.0"))
        assert got[0][0] == 200 and got[0][1]["connection"] == "close" and got[0][1]["x-count"] == "4000"
        assert c2.transport.closed
    asyncio.run(run())
    assert len(tasks) == 1  # the first use only


def test_a_client_gone_during_a_received_query_gets_nothing_and_breaks_nothing(tasks):
    rng = np.random.default_rng(14)
    raw = request("white", "eval", body=_big(rng, 20_000), headers=OCTET)

    async def run():
        app = service_app(True, BIG_BATCH)
        c = Connection(app)
        await c.send(raw)  # warm
        for cut in (len(raw) // 2, len(raw)):  # mid-body; whole, while the answer is worked out
            gone = Connection(app, read_size=3000)
            feed(gone.proto, raw[:cut], gone.read_size)
            gone.proto.connection_lost(None)
            await asyncio.sleep(0.2)
            assert gone.transport.written == b""
        assert (await c.send(raw, count=2))[-1] == (await c.send(raw, count=3))[-1]  # the service is fine
    asyncio.run(run())


def test_a_received_query_whose_material_was_replaced_meanwhile_is_the_applications(tasks):
    """The material is looked up again once the body is in: replaced (deleted and created
    anew, so cold) while its body arrived, the query goes to the application and gets the
    new material's answer."""
    rng = np.random.default_rng(15)
    body = _big(rng, 3000)
    raw = request("x", "eval", body=body, headers=OCTET)

    async def run():
        app = service_app(True, BIG_BATCH)
        catalog = app.state.catalog
        catalog.add("x", {"model": "lambert", "albedo": 0.2})
        c = Connection(app)
        await c.send(raw)  # warm
        before = len(tasks)
        feed(c.proto, raw[:len(raw) // 2])  # received, half of it so far
        catalog.remove("x")
        catalog.add("x", {"model": "lambert", "albedo": 0.6})
        got = await c.send(raw[len(raw) // 2:], count=2)
        assert got[0][0] == got[1][0] == 200
        values = np.frombuffer(got[1][2], "<f4").reshape(-1, 3)
        ok = np.frombuffer(body, "<f4").reshape(-1, 6)[:, [2, 5]].min(axis=1) > 0
        np.testing.assert_allclose(values[ok], 0.6 / np.pi, rtol=1e-6)
        assert len(tasks) == before + 1  # the application answered it
    asyncio.run(run())
