"""Bounded memory and time per connection, proven over raw sockets on 127.0.0.1 against a
started server (``brdf serve``), and in-process where a test must hold a thread on purpose.

* a body that sends nothing for ``BRDF_BODY_TIMEOUT_S``, or is trickled slower than
  ``BODY_MIN_RATE``, is answered 408 with ``Connection: close`` and the connection is
  closed, however the route reads its body (binary rows, chunked framing, a multipart
  upload, a FastAPI body model);
* request-body bytes in flight in a worker stay within ``BRDF_BODY_BUDGET_MB``: a declared
  Content-Length beyond what is left is refused before its body is read, a body without one
  is refused once its bytes pass the budget (503, ``Retry-After``, JSON detail), and the bytes
  are given back however the request ended (answered, refused, abandoned);
* queries waiting for a thread are at most ``BRDF_MAX_QUEUED`` (503 beyond);
* a worker serves at most ``BRDF_MAX_CONNECTIONS`` connections at once (granian's
  backpressure: a further one waits until one closes); connections that send nothing do
  not keep new ones from being answered.

Every wait has a deadline; the only times asserted are generous ones ("answered within 10 s").
After each group the server still answers ``/healthz`` and a query correctly.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import select
import socket
import threading
import time
import tracemalloc

import anyio.to_thread
import httpx
import numpy as np
import pytest

from brdf.service.app import create_app
from brdf.service.deps import BODY_MIN_RATE, get_catalog
from brdf.service.settings import Settings
from brdf.service.testing import running_server

pytestmark = pytest.mark.timeout(300)
ALBEDO = 0.6
TOKEN = "s3cret"
#: the most seconds any answer is waited for: far beyond what any of them needs
DEADLINE_S = 10.0
#: a query's answer may wait for its kernels to compile (seconds on a busy machine, once)
QUERY_S = 120.0
MiB = 2**20


def _catalog(tmp_path_factory, name):
    path = tmp_path_factory.mktemp(name) / "catalog.json"
    path.write_text(json.dumps([{"id": "white", "spec": {"model": "lambert", "albedo": ALBEDO}}]))
    return path


def _port(server) -> int:
    return int(server.url.rsplit(":", 1)[1])


@pytest.fixture(scope="module")
def stalls(tmp_path_factory):
    """A server that gives a stalled body 1 s."""
    args = ["--no-builtin", "--catalog", str(_catalog(tmp_path_factory, "stalls"))]
    env = {"BRDF_BODY_TIMEOUT_S": "1", "BRDF_API_TOKEN": TOKEN}
    with running_server(args, env=env, timeout=240) as server:
        yield _warm(_port(server))


@pytest.fixture(scope="module")
def budget(tmp_path_factory):
    """A server whose worker holds at most 2 MiB of request bodies."""
    args = ["--no-builtin", "--catalog", str(_catalog(tmp_path_factory, "budget"))]
    with running_server(args, env={"BRDF_BODY_BUDGET_MB": "2"}, timeout=240) as server:
        yield _warm(_port(server))


def _warm(port: int) -> int:
    """``port`` once a first query has compiled its kernels (so that no later wait does)."""
    status, _, body = _query(port, _rows(np.random.default_rng(0), 10))
    assert status == 200, body
    return port


# --- raw HTTP/1.1 over sockets ------------------------------------------------------------

def _connect(port: int, timeout: float = DEADLINE_S) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port), timeout=timeout)
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return s


def _head(path: str, length: int | None = None, media: str = "application/octet-stream", extra: str = "") -> bytes:
    framing = "Transfer-Encoding: chunked\r\n" if length is None else f"Content-Length: {length}\r\n"
    return f"POST {path} HTTP/1.1\r\nHost: x\r\nContent-Type: {media}\r\n{extra}{framing}\r\n".encode()


def _read_answer(s: socket.socket) -> tuple[int, dict, bytes]:
    """One answer (status, headers with lower-case names, body) read from ``s``."""
    f = s.makefile("rb")
    status = f.readline()
    assert status.startswith(b"HTTP/1.1 "), status
    headers = {}
    while (line := f.readline()) not in (b"\r\n", b""):
        name, _, value = line.decode("latin-1").partition(":")
        headers[name.strip().lower()] = value.strip()
    body = f.read(int(headers.get("content-length", 0)))
    return int(status.split()[1]), headers, body


def _closed_by_server(s: socket.socket) -> bool:
    """True when the server closed ``s`` (EOF or reset) within the deadline."""
    s.settimeout(DEADLINE_S)
    try:
        while s.recv(65536):
            pass
        return True
    except ConnectionResetError:
        return True
    except socket.timeout:
        return False


def _rows(rng, n):
    w = rng.normal(size=(n, 6))
    w[:, 2] = np.abs(w[:, 2]) + 0.1
    w[:, 5] = np.abs(w[:, 5]) + 0.1
    return w.astype("<f4")


def _expected_pdf(r):
    wi = r[:, :3].astype(np.float64)
    return wi[:, 2] / np.linalg.norm(wi, axis=1) / np.pi


def _query(port: int, r) -> tuple[int, dict, bytes]:
    raw = r.tobytes()
    with _connect(port, QUERY_S) as s:
        s.sendall(_head("/v1/materials/white/pdf", len(raw)) + raw)
        return _read_answer(s)


def _still_serves(port: int, rng) -> None:
    with _connect(port) as s:
        s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        assert _read_answer(s)[0] == 200
    r = _rows(rng, 100)
    status, _, body = _query(port, r)
    assert status == 200, body
    np.testing.assert_allclose(np.frombuffer(body, "<f4"), _expected_pdf(r), rtol=2.0**-22)


def _is_refused_for_budget(status, headers, body) -> bool:
    if status != 503:
        return False
    assert headers.get("retry-after", "").isdigit(), headers
    assert "BRDF_BODY_BUDGET_MB" in json.loads(body)["detail"]
    return True


def _until(predicate, what: str):
    """Call ``predicate`` until it returns something true (its value), within the deadline."""
    deadline = time.monotonic() + QUERY_S
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"not within {QUERY_S} s: {what}")


# --- a stalled body: 408 and the connection closed -----------------------------------------

MULTIPART = "multipart/form-data; boundary=b0undary"
STALLED = {
    "binary rows, part sent": (_head("/v1/materials/white/pdf", 24_000) + b"\0" * 1000),
    "binary rows, nothing sent": _head("/v1/materials/white/pdf", 24_000),
    "chunked, one chunk sent": _head("/v1/materials/white/pdf") + b"18\r\n" + b"\0" * 24 + b"\r\n",
    "JSON body model (scenes)": (_head("/v1/scenes", 500, "application/json") + b'{"materials": ["wh'),
    "multipart upload": (_head("/v1/materials", 100_000, MULTIPART, f"Authorization: Bearer {TOKEN}\r\n")
                         + b'--b0undary\r\nContent-Disposition: form-data; name="id"\r\n\r\nnew\r\n'
                         + b'--b0undary\r\nContent-Disposition: form-data; name="file"; filename="a.binary"\r\n\r\n'
                         + b"\0" * 2000),
}


@pytest.mark.parametrize("sent", STALLED.values(), ids=STALLED.keys())
def test_a_stalled_body_is_answered_408_and_the_connection_closed(stalls, sent):
    with _connect(stalls) as s:
        s.sendall(sent)
        status, headers, body = _read_answer(s)  # within DEADLINE_S (the socket's timeout)
        assert status == 408, body
        assert headers["connection"] == "close"
        assert "BRDF_BODY_TIMEOUT_S" in json.loads(body)["detail"]
        assert _closed_by_server(s)


def test_the_stall_server_still_serves(stalls, rng):
    _still_serves(stalls, rng)


def _scope(declared: int) -> dict:
    """An ASGI HTTP scope of a binary pdf query declaring ``declared`` body bytes."""
    return {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "POST",
            "scheme": "http", "path": "/v1/materials/white/pdf", "raw_path": b"/v1/materials/white/pdf",
            "root_path": "", "query_string": b"", "server": ("127.0.0.1", 80), "client": ("127.0.0.1", 1),
            "headers": [(b"content-type", b"application/octet-stream"), (b"content-length", b"%d" % declared)]}


def _run_app(app, scope, receive) -> list:
    """What ``app`` sent for ``scope`` and ``receive`` (ASGI, in this process)."""
    sent = []

    async def send(message):
        sent.append(message)

    asyncio.run(asyncio.wait_for(app(scope, receive, send), DEADLINE_S))
    return sent


def test_a_body_is_never_buffered_from_its_declared_length(tmp_path_factory):
    """In process (tracemalloc sees this process only): a body that declares 96 MiB, sends
    1 MiB and stalls is answered 408 and costs about the 1 MiB that arrived."""
    catalog = _catalog(tmp_path_factory, "declared")
    app = create_app(Settings(builtin=False, catalog=str(catalog), body_timeout_s=0.5))
    messages = [{"type": "http.request", "body": b"\0" * MiB, "more_body": True}]

    async def receive():
        if messages:
            return messages.pop()
        await asyncio.sleep(3600)  # the client stalls

    tracemalloc.start()
    try:
        sent = _run_app(app, _scope(96 * MiB), receive)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert sent[0]["status"] == 408
    assert peak < 8 * MiB, peak  # 96 MiB if a buffer had been sized from the declaration
    assert app.state.body_budget.held == 0


def test_a_body_trickled_below_the_least_rate_is_408(tmp_path_factory):
    """A byte every 50 ms never stalls for the 0.5 s timeout, but falls behind the least
    rate (BODY_MIN_RATE bytes/s beyond the first 0.5 s): 408, naming the rate."""
    catalog = _catalog(tmp_path_factory, "trickle")
    app = create_app(Settings(builtin=False, catalog=str(catalog), body_timeout_s=0.5))
    trickled = []

    async def receive():
        await asyncio.sleep(0.05)
        trickled.append(1)
        return {"type": "http.request", "body": b"\0", "more_body": True}

    sent = _run_app(app, _scope(24_000), receive)
    assert sent[0]["status"] == 408
    assert b"slower than %d bytes/s" % BODY_MIN_RATE in sent[1]["body"]
    assert len(trickled) < 24_000


def test_a_trickled_body_is_closed(stalls):
    """Over a socket: a byte every 0.2 s (under the 1 s stall timeout) is still ended, 408."""
    with _connect(stalls) as s:
        s.sendall(_head("/v1/materials/white/pdf", 24_000))
        for _ in range(200):  # 40 s of trickle at most
            readable, _, _ = select.select([s], [], [], 0.2)
            if readable:
                break
            s.sendall(b"\0")
        else:
            pytest.fail("the server was still reading a body trickled at 5 bytes/s after 40 s")
        status, headers, body = _read_answer(s)
        assert status == 408, body
        assert headers["connection"] == "close"
        assert _closed_by_server(s)


# --- the worker's budget of body bytes in flight -------------------------------------------

def test_a_declared_length_beyond_the_budget_is_refused_before_its_body(budget):
    with _connect(budget) as s:
        s.sendall(_head("/v1/materials/white/pdf", 3 * MiB))  # under the batch limit, over the budget
        status, headers, body = _read_answer(s)
        assert _is_refused_for_budget(status, headers, body), (status, body)
        assert headers["connection"] == "close"


@contextlib.contextmanager
def _holding(port: int, declared: int, sent: int):
    """A connection that has sent ``sent`` of a ``declared``-byte body and waits."""
    s = _connect(port)
    try:
        s.sendall(_head("/v1/materials/white/pdf", declared) + b"\0" * sent)
        yield s
    finally:
        s.close()


def _try_declared(port: int, rng, rows: int):
    """A whole query of ``rows`` rows: its answer, or None when refused for the budget."""
    r = _rows(rng, rows)
    status, headers, body = _query(port, r)
    if _is_refused_for_budget(status, headers, body):
        return None
    assert status == 200, body
    np.testing.assert_allclose(np.frombuffer(body, "<f4"), _expected_pdf(r), rtol=2.0**-22)
    return True


def test_body_bytes_are_held_as_they_arrive_and_given_back_on_every_path(budget, rng):
    big = 50_000  # rows: 1.2 MB, more than the budget leaves while 1 MiB of another body is held
    declared = 65_536 * 24  # 1.5 MiB
    with _holding(budget, declared, MiB) as held:
        # once the held connection's 1 MiB has arrived, a body that no longer fits is refused
        _until(lambda: _try_declared(budget, rng, big) is None, "a 1.2 MB body refused beside 1 MiB held")
        # a chunked body (no declared length) is refused once its bytes pass the budget
        with _connect(budget) as s:
            s.sendall(_head("/v1/materials/white/pdf"))
            piece = b"\0" * (240 * 1024)
            with contextlib.suppress(OSError):  # the server may close before all is sent
                for _ in range(8):  # 1.9 MB
                    s.sendall(b"%x\r\n%s\r\n" % (len(piece), piece))
            status, headers, body = _read_answer(s)
            assert _is_refused_for_budget(status, headers, body), (status, body)
        # answered: the held body completes, and its bytes come back
        rest = _rows(rng, 65_536).tobytes()[MiB:]  # whole rows with the first 1 MiB of zeros
        held.sendall(rest)
        status, _, body = _read_answer(held)
        assert status == 200, body
    _until(lambda: _try_declared(budget, rng, big), "a 1.2 MB body served once the held one was answered")
    # abandoned: a client that goes away mid-body gives its bytes back
    with _holding(budget, declared, MiB):
        _until(lambda: _try_declared(budget, rng, big) is None, "refused beside a held body")
    _until(lambda: _try_declared(budget, rng, big), "served once the held body was abandoned")
    # refused: a body answered 400 (not whole rows) gives its bytes back
    with _connect(budget) as s:
        s.sendall(_head("/v1/materials/white/pdf", declared + 1) + b"\0" * (declared + 1))
        assert _read_answer(s)[0] == 400
    assert _try_declared(budget, rng, big)
    assert _try_declared(budget, rng, 80_000)  # 1.9 MB: nearly all of the budget, so all came back


def test_the_budget_server_still_serves(budget, rng):
    _still_serves(budget, rng)


# --- the query queue ------------------------------------------------------------------------

class _GatedCatalog:
    """The app's catalog whose ``brdf`` (called in the worker thread) waits for ``gate``."""

    def __init__(self, catalog):
        self.catalog, self.gate, self.entered = catalog, threading.Event(), threading.Event()

    def entry(self, material_id):
        return self.catalog.entry(material_id)

    def brdf(self, material_id):
        self.entered.set()
        assert self.gate.wait(DEADLINE_S)
        return self.catalog.brdf(material_id)


async def _wait_for(predicate, what):
    deadline = time.monotonic() + DEADLINE_S
    while not predicate():
        assert time.monotonic() < deadline, f"not within {DEADLINE_S} s: {what}"
        await asyncio.sleep(0.01)


def test_queries_waiting_for_a_thread_are_bounded(tmp_path_factory):
    """One thread, at most one query waiting: with one query running and one waiting, a
    third is refused 503 with Retry-After; the two admitted are answered correctly."""
    settings = Settings(builtin=False, catalog=str(_catalog(tmp_path_factory, "queue")), threads=1, max_queued=1)
    app = create_app(settings)
    gated = _GatedCatalog(app.state.catalog)

    async def gated_catalog():  # async: FastAPI would run a plain function in the thread pool
        return gated

    app.dependency_overrides[get_catalog] = gated_catalog
    queue = app.state.query_queue
    body = {"wi": [[0, 0, 1]], "wo": [[0, 0, 1]]}

    async def scenario():
        anyio.to_thread.current_default_thread_limiter().total_tokens = 1  # as the lifespan sets it
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://test") as client:
            def post():
                return asyncio.create_task(client.post("/v1/materials/white/eval", json=body))

            running = post()
            await _wait_for(lambda: gated.entered.is_set() and queue.waiting == 0, "the first query runs")
            waiting = post()
            await _wait_for(lambda: queue.waiting == 1, "the second query waits")
            refused = await client.post("/v1/materials/white/eval", json=body)
            assert queue.waiting == 1
            gated.gate.set()
            return refused, await running, await waiting

    refused, *served = asyncio.run(asyncio.wait_for(scenario(), QUERY_S))  # kernels may compile
    assert refused.status_code == 503
    assert refused.headers["retry-after"].isdigit()
    assert "BRDF_MAX_QUEUED" in refused.json()["detail"]
    for r in served:
        assert r.status_code == 200, r.text
        np.testing.assert_allclose(r.json()["value"], [[ALBEDO / np.pi] * 3], rtol=1e-6)
    assert queue.waiting == 0


# --- connections: granian's backpressure, idle connections ---------------------------------

def test_idle_connections_do_not_keep_new_ones_from_being_answered(stalls, rng):
    idle = [_connect(stalls) for _ in range(12)]  # they send nothing
    try:
        for _ in range(20):
            with _connect(stalls) as s:  # each answered within DEADLINE_S
                s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
                assert _read_answer(s)[0] == 200
        _still_serves(stalls, rng)
    finally:
        for s in idle:
            s.close()


def test_a_connection_beyond_max_connections_waits_until_one_closes(tmp_path_factory, rng):
    """granian's backpressure: a worker serves ``BRDF_MAX_CONNECTIONS`` connections at once
    and accepts no further one until one of them closes; the further one waits in the
    listening socket's backlog (not refused), then is answered."""
    args = ["--no-builtin", "--catalog", str(_catalog(tmp_path_factory, "connections"))]
    with running_server(args, env={"BRDF_MAX_CONNECTIONS": "4"}, timeout=240) as server:
        port = _port(server)
        idle = [_connect(port) for _ in range(3)]  # they send nothing, and count
        try:
            with _connect(port) as s:  # the 4th connection is served (and the 3 before it accepted)
                s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
                assert _read_answer(s)[0] == 200
                with _connect(port) as fifth:
                    fifth.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
                    # not answered while four are open (the wait is a poll, not a timing)
                    assert select.select([fifth], [], [], 1.0)[0] == []
                    idle.pop().close()
                    status, _, body = _read_answer(fifth)  # within DEADLINE_S once one closed
                    assert (status, body) == (200, b'{"status":"ok"}')
        finally:
            for s in idle:
                s.close()

        def healthy():
            with _connect(port) as s:
                s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
                return _read_answer(s)[0] == 200

        _until(healthy, "served again once the idle connections closed")
        _still_serves(port, rng)
