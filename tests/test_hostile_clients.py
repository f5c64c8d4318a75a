"""Hostile clients over raw sockets against a real server (``brdf serve --workers 2`` on
127.0.0.1, small limits set through the environment so that every case is cheap).

Each case of issue 18: an unauthenticated scene does not change another client's answers;
answers over ``BRDF_MAX_ANSWER_MB`` and JSON over ``BRDF_MAX_JSON_ROWS`` are 413, a tiny
sample request with a huge ``count`` included; stalled and trickled bodies are closed;
declared lengths with little data behind them buffer nothing beyond the body budget;
connections that send nothing, heads over 64 KiB and clients that pipeline without
reading leave the service answering others. Then request smuggling (Content-Length with
Transfer-Encoding, two Content-Lengths, bad chunk sizes), truncated bodies, NaN and Inf
rows (answered 0, never NaN: the API description in :mod:`brdf.service.app`), batches
over the limit, malformed MERL, OpenEXR and ONNX uploads, traversal-like ids, and a
material re-created under its id.

After every case the service still answers ``/healthz`` and a query whose value is known
in closed form (Lambert: f = albedo / pi), from the same two worker processes (none was
killed or restarted). Every wait is a socket timeout; nothing is timed.
"""

from __future__ import annotations

import json
import os
import select
import time

import numpy as np
import pytest

from brdf.service.testing import running_server
from hostile import (JSON, OCTET, Conn, chunked, exr_file, exr_zip_bomb, json_query, merl_file, multipart,
                     onnx_custom_domain, onnx_loop, query, request, rows_bytes, rss_bytes, upload)

pytestmark = pytest.mark.timeout(300)

TOKEN = "hostile-suite-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
ALBEDO = 0.6
BODY_TIMEOUT_S = 2
MAX_BATCH = 400_000  # rows: a binary body of up to 9.6 MB
BODY_BUDGET_MB = 4
MAX_JSON_ROWS = 1000
MAX_ANSWER = 1 << 20  # BRDF_MAX_ANSWER_MB=1
LIMITS = {
    "BRDF_API_TOKEN": TOKEN,
    "BRDF_BODY_TIMEOUT_S": str(BODY_TIMEOUT_S),
    "BRDF_HEAD_TIMEOUT_S": str(BODY_TIMEOUT_S),  # if the service has one (10 s by the issue otherwise)
    "BRDF_MAX_ANSWER_MB": "1",
    "BRDF_MAX_JSON_ROWS": str(MAX_JSON_ROWS),
    "BRDF_MAX_JSON_MB": "1",
    "BRDF_MAX_BATCH": str(MAX_BATCH),
    "BRDF_BODY_BUDGET_MB": str(BODY_BUDGET_MB),
    "BRDF_MAX_UPLOAD_MB": "1",
}
#: seconds any one read may wait: far beyond every timeout the server is given above
WAIT_S = 40
#: growth of a worker's resident memory that no hostile case here may cause (the body
#: budget is 4 MiB, an answer at most 1 MiB, and the issue's pipelining bound 4 MiB)
RSS_SLACK = 96 << 20
#: float32 rounding of the float64 value, and one ulp more for the float64 arithmetic
RTOL = 2.0**-22

CATALOG = [
    {"id": "white", "spec": {"model": "lambert", "albedo": ALBEDO}},
    {"id": "gold", "spec": {"model": "microfacet", "distribution": "ggx", "alpha": 0.15, "ior": "Au"}},
]


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    """The server's data folder, alone in a folder of its own."""
    return tmp_path_factory.mktemp("hostile") / "data"


@pytest.fixture(scope="module")
def server(data_dir):
    catalog = data_dir.parent / "catalog.json"
    catalog.write_text(json.dumps(CATALOG))
    env = {**LIMITS, "BRDF_DATA_DIR": str(data_dir)}
    with running_server(["--no-builtin", "--catalog", str(catalog), "--workers", "2"], env=env, timeout=240) as s:
        yield s


@pytest.fixture(scope="module")
def port(server):
    return int(server.url.rsplit(":", 1)[1])


@pytest.fixture(scope="module")
def workers(server):
    pids = server.worker_pids()
    assert len(pids) == 2, pids
    return pids


@pytest.fixture(autouse=True)
def still_serving(server, port, workers):
    """After each case: ``/healthz`` and a Lambert eval answered correctly on a new
    connection, by the same two workers as at the start."""
    yield
    check_service(port)
    assert server.process.poll() is None, "the server exited"
    assert server.worker_pids() == workers, "a worker died and was replaced"


# -- what a well-behaved client gets ----------------------------------------------------------

WI = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [0.0, 0.6, -0.8], [0.48, 0.6, 0.64]])
WO = np.array([[0.0, 0.0, 1.0], [0.0, 0.6, 0.8], [0.6, 0.0, 0.8], [0.0, -0.28, 0.96]])
WHITE = np.where((WI[:, 2] > 0) & (WO[:, 2] > 0), ALBEDO / np.pi, 0.0)


def exchange(port: int, data: bytes, timeout: float = WAIT_S):
    with Conn(port, timeout) as c:
        c.send(data)
        return c.response()


def check_service(port: int) -> None:
    r = exchange(port, request("GET", "/healthz"))
    assert (r.status, r.json()) == (200, {"status": "ok"}), r
    check_white(exchange(port, query("white", "eval", rows_bytes(WI, WO))))


def check_white(r, wi=WI, wo=WO) -> None:
    """A binary eval answer of ``white``: 3 channels of albedo / pi where both directions
    are above the horizon, 0 elsewhere."""
    assert r.status == 200, r
    assert (r.header("x-count"), r.header("x-channels")) == (str(len(wi)), "3")
    want = np.where((wi[:, 2] > 0) & (wo[:, 2] > 0), ALBEDO / np.pi, 0.0)
    np.testing.assert_allclose(r.floats(), np.repeat(want[:, None], 3, axis=1), rtol=RTOL, atol=0)


def detail(r) -> str:
    """The ``detail`` of an error answer (which must be JSON with one)."""
    assert (r.header("content-type") or "").startswith("application/json"), r
    return str(r.json()["detail"])


def lit_rows(rng, n: int) -> tuple[np.ndarray, np.ndarray]:
    wi, wo = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]) + 0.05, np.abs(wo[:, 2]) + 0.05
    return wi, wo


def rss(pids) -> dict[int, int]:
    return {p: rss_bytes(p) for p in pids}


def assert_rss_bounded(before: dict[int, int], polls: int = 6) -> None:
    """Each worker's resident memory stays within :data:`RSS_SLACK` of ``before`` (polled
    a few times: memory a worker buffers shows while the hostile client is connected)."""
    for _ in range(polls):
        now = rss(before)
        grown = {p: (now[p] - before[p]) >> 20 for p in before}
        assert all(now[p] - before[p] < RSS_SLACK for p in before), f"worker RSS grew (MiB): {grown}"
        time.sleep(0.5)


def ended(c: Conn, budget: bool = False) -> list:
    """The responses on ``c`` until the server closes it (4xx ones only: a hostile request
    is never answered 2xx or 5xx here, but 503 with Retry-After where ``budget``, the
    body budget refusing it); :class:`TimeoutError` if it stays open."""
    out = c.responses()
    for r in out:
        if budget and r.status == 503:
            assert r.header("retry-after") is not None, r
            continue
        assert 400 <= r.status < 500, r
    return out


# -- answer sizes ---------------------------------------------------------------------------


def test_answers_over_the_cap_are_413_and_those_under_it_answered(port, rng):
    """gold has 3 channels: eval answers 12 bytes a row, eval_pdf 16, sample 28; the cap
    is 1 MiB, far below the 400,000-row batch limit."""
    for op, columns in (("eval", 3), ("eval_pdf", 4), ("sample", 7)):
        over = MAX_ANSWER // (4 * columns) + 1
        wi, wo = lit_rows(rng, over)
        r = exchange(port, query("gold", op, rows_bytes(wi, wo)))
        assert r.status == 413, (op, r)
        detail(r)
        r = exchange(port, query("gold", op, rows_bytes(wi[:over - 1], wo[:over - 1])))
        assert r.status == 200 and r.header("x-count") == str(over - 1), (op, r)
        assert len(r.body) == (over - 1) * columns * 4 <= MAX_ANSWER
        assert np.all(np.isfinite(r.floats()))


def test_json_rows_over_their_cap_are_413(port, rng):
    wi, wo = lit_rows(rng, MAX_JSON_ROWS + 1)
    for doc in ({"wi": wi.tolist(), "wo": wo.tolist()}, {"wi": wi[:1].tolist(), "wo": wo.tolist()}):
        r = exchange(port, json_query("white", "eval", doc))
        assert r.status == 413, r
        detail(r)
    r = exchange(port, json_query("white", "eval", {"wi": wi[:-1].tolist(), "wo": wo[:-1].tolist()}))
    assert r.status == 200, r
    np.testing.assert_allclose(r.json()["value"], np.full((MAX_JSON_ROWS, 3), ALBEDO / np.pi), rtol=1e-12)


@pytest.mark.parametrize("count", [MAX_JSON_ROWS + 1, 10**9, 2**62])
def test_a_tiny_json_sample_asking_for_a_huge_count_is_413(port, count):
    r = exchange(port, json_query("white", "sample", {"wo": [[0.0, 0.0, 1.0]], "seed": 1, "count": count}))
    assert r.status == 413, r
    detail(r)


def test_a_json_sample_of_the_row_cap_is_answered(port):
    r = exchange(port, json_query("white", "sample", {"wo": [[0.0, 0.0, 1.0]], "seed": 1, "count": MAX_JSON_ROWS}))
    assert r.status == 200, r
    doc = r.json()
    wi, pdf = np.array(doc["wi"]), np.array(doc["pdf"])
    assert wi.shape == (MAX_JSON_ROWS, 3) and np.all(wi[:, 2] > 0)
    np.testing.assert_allclose(pdf, wi[:, 2] / np.linalg.norm(wi, axis=1) / np.pi, rtol=1e-9)  # cosine-weighted
    np.testing.assert_allclose(doc["weight"], ALBEDO, rtol=1e-9)


# -- bodies: slow, stalled, huge, over the limit ----------------------------------------------


def test_a_stalled_body_is_closed(port):
    """100 of 2,400 declared bytes, then nothing: the connection is closed (an answer
    before, if any, is 4xx)."""
    with Conn(port, WAIT_S) as c:
        c.send(query("white", "pdf", b"", headers=[("Content-Length", "2400")]) + b"\0" * 100)
        ended(c)


def test_a_stalled_chunked_body_is_closed(port):
    with Conn(port, WAIT_S) as c:
        c.send(query("white", "pdf", b"", headers=[("Transfer-Encoding", "chunked")]) + b"960\r\n" + b"\0" * 100)
        ended(c)


def test_a_trickled_body_is_closed(port):
    """Two bytes a second of a 24,000-byte body (it would take 3 hours): the server ends
    it, where a stall timer alone, re-armed by each byte, would wait for all of it."""
    with Conn(port, WAIT_S) as c:
        c.send(query("white", "pdf", b"", headers=[("Content-Length", "24000")]))
        sent = 0
        while sent < 2 * 10 * BODY_TIMEOUT_S:  # bytes: ten body timeouts of trickle
            readable, _, _ = select.select([c.sock], [], [], 0.5)
            if readable or not c.send(b"\0"):
                break
            sent += 1
        else:
            pytest.fail(f"the server was still reading a body trickled at 2 bytes/s after {sent} bytes")
        ended(c)


def test_a_huge_declared_length_with_little_data_is_refused_up_front(port):
    """8 MB declared (under the 9.6 MB batch limit, over the 4 MiB body budget), 1 KiB
    sent: answered 503 with Retry-After (or 413) before the body, not held until it stalls."""
    with Conn(port, WAIT_S) as c:
        c.send(query("white", "pdf", b"", headers=[("Content-Length", str(8_000_016))]) + b"\0" * 1024)
        r = c.response()
        assert r.status in (413, 503), r
        if r.status == 503:
            assert r.header("retry-after") is not None, r
        detail(r)


def test_many_declared_bodies_buffer_no_more_than_the_budget(port, workers, rng):
    """Six connections each declare 3.6 MB and send 1 MiB, then stall: each is refused or
    closed (never answered 200), the workers' memory stays bounded, and a query on another
    connection is answered meanwhile."""
    before = rss(workers)
    conns = [Conn(port, WAIT_S) for _ in range(6)]
    try:
        for c in conns:
            c.send(query("white", "pdf", b"", headers=[("Content-Length", str(150_000 * 24))]) + b"\0" * (1 << 20))
        check_service(port)
        assert_rss_bounded(before)
        for c in conns:
            ended(c, budget=True)
    finally:
        for c in conns:
            c.close()


def test_a_binary_batch_over_the_limit_is_413_before_its_body(port):
    """Its declared length is over the limit: 413 without sending a byte of the body."""
    with Conn(port, WAIT_S) as c:
        c.send(query("white", "pdf", b"", headers=[("Content-Length", str((MAX_BATCH + 1) * 24))]))
        r = c.response()
        assert r.status == 413, r
        detail(r)


def test_a_chunked_batch_over_the_limit_is_refused_while_it_streams(port):
    """No declared length: chunks of 256 KiB until the server answers (413, or 503 when the
    body budget runs out first) or closes; it never reads all 16 MiB."""
    with Conn(port, WAIT_S) as c:
        c.send(query("white", "pdf", b"", headers=[("Transfer-Encoding", "chunked")]))
        piece = b"%x\r\n" % (1 << 18) + b"\0" * (1 << 18) + b"\r\n"
        for _ in range(64):
            readable, _, _ = select.select([c.sock], [], [], 0)
            if readable or not c.send(piece):
                break
        else:
            pytest.fail("the server read 16 MiB of a chunked body over a 9.6 MB limit")
        r = c.response()
        assert r.status in (413, 503), r


def test_a_json_body_over_its_limit_is_413(port):
    body = b'{"wi": [' + b"[0.0, 0.0, 1.0], " * 70_000 + b'[0.0, 0.0, 1.0]], "wo": [[0.0, 0.0, 1.0]]}'
    assert len(body) > 1 << 20
    with Conn(port, WAIT_S) as c:
        c.send(query("white", "eval", b"", JSON, headers=[("Content-Length", str(len(body)))]))
        r = c.response()  # refused from its declared length, before the body
        assert r.status == 413, r
        detail(r)


@pytest.mark.parametrize("chunks", [False, True])
def test_a_truncated_body_is_never_answered_200(port, chunks):
    """48 bytes declared, 24 sent, then the client's end of the stream."""
    row = rows_bytes(WI[:1], WO[:1])
    if chunks:
        data = query("white", "pdf", b"", headers=[("Transfer-Encoding", "chunked")]) + b"30\r\n" + row
    else:
        data = query("white", "pdf", b"", headers=[("Content-Length", "48")]) + row
    with Conn(port, WAIT_S) as c:
        c.send(data)
        c.shutdown_write()
        ended(c)


# -- connections that send nothing, too much, or never read -------------------------------


def _idle_and_partial(port):
    """100 connections that send nothing and 20 that stop in the middle of a head."""
    idle = [Conn(port, WAIT_S) for _ in range(100)]
    partial = [Conn(port, WAIT_S) for _ in range(20)]
    for c in partial:
        c.send(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ")
    return idle + partial


def test_connections_that_send_nothing_leave_new_ones_answered(port):
    conns = _idle_and_partial(port)
    try:
        for _ in range(10):
            check_service(port)
    finally:
        for c in conns:
            c.close()


def test_connections_that_send_nothing_are_closed(port):
    """Issue 18: a head not complete within 10 s (a setting) closes the connection."""
    conns = _idle_and_partial(port)
    try:
        for c in conns:
            ended(c)
    finally:
        for c in conns:
            c.close()


@pytest.mark.parametrize("shape", ["one long line", "many lines"])
def test_a_head_over_64_kib_is_431(port, shape):
    if shape == "one long line":
        fields = [("X-Junk", "a" * (100 << 10))]
    else:
        fields = [(f"X-Junk-{i}", "b" * 100) for i in range(1000)]
    with Conn(port, WAIT_S) as c:
        c.send(request("GET", "/healthz", headers=fields))
        r = c.response()
        assert r.status == 431, r


def test_a_head_over_64_kib_trickled_is_431(port):
    """The same head sent in 4 KiB pieces, each read on its own: the limit is on the head
    the server holds, not on one read."""
    head = request("GET", "/healthz", headers=[(f"X-Junk-{i}", "c" * 100) for i in range(700)])
    assert len(head) > 64 << 10
    with Conn(port, WAIT_S) as c:
        for at in range(0, len(head), 4096):
            if not c.send(head[at:at + 4096]):  # refused before the end: fine
                break
            time.sleep(0.005)
        r = c.response()
        assert r.status == 431, r


def test_a_client_that_pipelines_without_reading_holds_bounded_memory(port, workers):
    """3,000 tiny sample requests (1,000 rows each, about 140 KB of JSON answer per 190 bytes
    asked) sent on one connection that never reads, with a small receive window: the
    answers the server would hold are 400 MB; the workers' memory stays bounded and other
    connections are answered meanwhile."""
    one = json_query("white", "sample", {"wo": [[0.0, 0.0, 1.0]], "seed": 7, "count": MAX_JSON_ROWS})
    before = rss(workers)
    with Conn(port, 5, rcvbuf=4096) as c:
        for _ in range(30):
            try:
                if not c.send(one * 100):
                    break
            except TimeoutError:  # the server stopped reading from it: what the issue asks
                break
        assert_rss_bounded(before, polls=10)
        check_service(port)
        c.settimeout(WAIT_S)
        first = c.response()  # what it did answer is whole and right
        assert first.status == 200, first
        assert np.array(first.json()["wi"]).shape == (MAX_JSON_ROWS, 3)


def test_a_client_that_pipelines_tiny_requests_without_reading_holds_bounded_memory(port, workers):
    """8 MiB of pipelined 38-byte heads (about 220,000 requests) on one connection that never
    reads its answers, with a small receive window: once the unsent answers pass a bound
    the server stops reading from it, so the workers' memory stays within RSS_SLACK."""
    one = b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n"
    before = rss(workers)
    with Conn(port, 5, rcvbuf=4096) as c:
        block = one * ((256 << 10) // len(one))
        sent = 0
        while sent < 8 << 20:
            try:
                n = c.send(block)
            except TimeoutError:  # the server stopped reading from it: what the issue asks
                break
            if not n:
                break
            sent += len(block)
        assert_rss_bounded(before, polls=10)
        check_service(port)


# -- request smuggling and malformed framing ------------------------------------------------

ROW = rows_bytes(WI[:1], WO[:1])
SMUGGLED = request("GET", "/v1/materials/gold")
HEAD = b"POST /v1/materials/white/pdf HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/octet-stream\r\n"


def _framed(fields: bytes, body: bytes) -> bytes:
    return HEAD + fields + b"\r\n" + body


SMUGGLING = {
    # Content-Length covers the smuggled request, the chunks end before it (and the reverse)
    "CL.TE": _framed(b"Content-Length: %d\r\nTransfer-Encoding: chunked\r\n" % (len(chunked(ROW)) + len(SMUGGLED)),
                     chunked(ROW) + SMUGGLED),
    "TE.CL": _framed(b"Transfer-Encoding: chunked\r\nContent-Length: 24\r\n", chunked(ROW) + SMUGGLED),
    "two Content-Lengths": _framed(b"Content-Length: 24\r\nContent-Length: %d\r\n" % (24 + len(SMUGGLED)),
                                   ROW + SMUGGLED),
    "a Content-Length list": _framed(b"Content-Length: 24, %d\r\n" % (24 + len(SMUGGLED)), ROW + SMUGGLED),
    "Content-Length sign": _framed(b"Content-Length: +24\r\n", ROW + SMUGGLED),
    "Content-Length negative": _framed(b"Content-Length: -24\r\n", ROW + SMUGGLED),
    "Content-Length hex": _framed(b"Content-Length: 0x18\r\n", ROW + SMUGGLED),
    "Transfer-Encoding not chunked last": _framed(b"Transfer-Encoding: chunked, identity\r\n", chunked(ROW) + SMUGGLED),
    "Transfer-Encoding unknown": _framed(b"Transfer-Encoding: xchunked\r\n", chunked(ROW) + SMUGGLED),
    "Transfer-Encoding twice": _framed(b"Transfer-Encoding: chunked\r\nTransfer-Encoding: chunked\r\n",
                                       chunked(ROW) + SMUGGLED),
    "space before the colon": _framed(b"Transfer-Encoding : chunked\r\nContent-Length: %d\r\n"
                                      % (len(chunked(ROW)) + len(SMUGGLED)), chunked(ROW) + SMUGGLED),
    "chunk size not hex": _framed(b"Transfer-Encoding: chunked\r\n", b"zz\r\n" + ROW + b"\r\n0\r\n\r\n" + SMUGGLED),
    "chunk size negative": _framed(b"Transfer-Encoding: chunked\r\n", b"-18\r\n" + ROW + b"\r\n0\r\n\r\n" + SMUGGLED),
    "chunk size 0x": _framed(b"Transfer-Encoding: chunked\r\n", b"0x18\r\n" + ROW + b"\r\n0\r\n\r\n" + SMUGGLED),
    "chunk size overflowing": _framed(b"Transfer-Encoding: chunked\r\n",
                                      b"1" + b"0" * 16 + b"18\r\n" + ROW + b"\r\n0\r\n\r\n" + SMUGGLED),
    "chunk longer than its size": _framed(b"Transfer-Encoding: chunked\r\n",
                                          b"4\r\n" + ROW + b"\r\n0\r\n\r\n" + SMUGGLED),
    "chunk size with junk": _framed(b"Transfer-Encoding: chunked\r\n", b"18 x\r\n" + ROW + b"\r\n0\r\n\r\n" + SMUGGLED),
}
#: where RFC 9112 lets a server do other than refuse: take Transfer-Encoding alone and close
#: the connection after answering (6.1), or answer 501 to a coding it does not know (6.1)
TE_THEN_CLOSE = {"CL.TE", "TE.CL"}
MAY_BE_501 = {"Transfer-Encoding unknown"}


@pytest.mark.parametrize("name", list(SMUGGLING))
def test_smuggling_attempts_answer_no_smuggled_request(port, name):
    """Each request is refused (4xx) and the connection closed, or where RFC 9112 allows,
    answered by its chunks and then closed, or 501; nothing after its body is ever
    answered as a request of its own (the ``GET /v1/materials/gold`` hidden there)."""
    with Conn(port, WAIT_S) as c:
        c.send(SMUGGLING[name])
        out = c.responses()  # until the server closes the connection
    assert len(out) <= 1 and not any(b'"id":"gold"' in r.body for r in out), out
    for r in out:
        if r.status == 200 and name in TE_THEN_CLOSE:
            np.testing.assert_allclose(r.floats()[:, 0], [1 / np.pi], rtol=RTOL)  # the one row of the chunks
        elif not (r.status == 501 and name in MAY_BE_501):
            assert 400 <= r.status < 500, r


def test_folded_transfer_encoding_is_refused_or_unfolded(port):
    """RFC 9112, 5.2: obs-fold in a request is refused (400) or read as a space."""
    with Conn(port, WAIT_S) as c:
        c.send(_framed(b"Transfer-Encoding:\r\n chunked\r\n", chunked(ROW)))
        r = c.response()
    assert r.status in (200, 400), r
    if r.status == 200:
        np.testing.assert_allclose(r.floats()[:, 0], [1 / np.pi], rtol=RTOL)


def test_identical_content_lengths_are_one_length_or_refused(port):
    """RFC 9110, 8.6: a list of one repeated value may be taken as that value."""
    with Conn(port, WAIT_S) as c:
        c.send(_framed(b"Content-Length: 24\r\nContent-Length: 24\r\n", ROW))
        r = c.response()
    assert r.status in (200, 400), r
    if r.status == 200:
        np.testing.assert_allclose(r.floats()[:, 0], [1 / np.pi], rtol=RTOL)


# -- NaN and Inf ---------------------------------------------------------------------------

BAD_DIRECTIONS = np.array([[np.nan, 0.0, 1.0], [0.0, np.inf, 1.0], [0.0, 0.0, -np.inf], [np.inf, np.inf, np.inf],
                           [0.0, 0.0, 0.0], [3e38, 3e38, 3e38], [0.0, 0.0, np.nan], [-np.inf, 0.0, 1.0]])


@pytest.mark.parametrize("material", ["white", "gold"])
def test_nan_and_inf_rows_are_answered_zero(port, material):
    """Every bad direction on either side: f = 0 and pdf = 0 (3e38 overflows to Inf when
    normalised in float32 arithmetic, or is a valid direction: finite either way); the good
    rows beside them are answered as alone."""
    n = len(BAD_DIRECTIONS)
    good = np.repeat([[0.0, 0.6, 0.8]], n, axis=0)
    wi = np.vstack([BAD_DIRECTIONS, good, WI])
    wo = np.vstack([good, BAD_DIRECTIONS, WO])
    invalid = np.r_[np.ones(2 * n, bool), np.zeros(len(WI), bool)]
    invalid[[5, n + 5]] = False  # the 3e38 rows: finite, compared only for finiteness
    huge = np.zeros(len(wi), bool)
    huge[[5, n + 5]] = True
    body = rows_bytes(wi, wo)
    for op in ("eval", "pdf", "eval_pdf"):
        r = exchange(port, query(material, op, body))
        assert r.status == 200, (op, r)
        got = r.floats()
        assert np.all(np.isfinite(got)) and np.all(got >= 0), (op, got)
        assert np.all(got[invalid & ~huge] == 0), (op, got)
        if material == "white" and op == "eval":
            np.testing.assert_allclose(got[-len(WI):], np.repeat(WHITE[:, None], 3, axis=1), rtol=RTOL)
    # sample: a bad wo, and NaN / Inf uniforms
    u = np.array([[0.5, 0.5, 0.5], [np.nan, 0.5, 0.5], [0.5, np.inf, 0.5], [0.5, 0.5, -np.inf]])
    wo_s = np.vstack([BAD_DIRECTIONS[[0, 1, 4]], [[0.0, 0.0, 1.0]] * 4])
    u_s = np.vstack([u[:1].repeat(3, axis=0), u])
    r = exchange(port, query(material, "sample", rows_bytes(wo_s, u_s)))
    assert r.status == 200, r
    got = r.floats()
    assert np.all(np.isfinite(got)), got
    failed = np.r_[np.ones(3, bool), False, np.ones(3, bool)]
    assert np.all(got[failed, 3:] == 0), got  # pdf and weight
    assert got[3, 3] > 0


def test_nan_in_json_is_refused_or_answered_zero(port):
    body = b'{"wi": [[NaN, 0.0, 1.0], [0.0, Infinity, 1.0], [0.0, 0.0, 1.0]], "wo": [[0.0, 0.0, 1.0]]}'
    r = exchange(port, query("white", "eval", body, JSON))
    assert r.status in (200, 400, 422), r
    if r.status == 200:
        value = np.array(r.json()["value"])
        assert np.all(np.isfinite(value))
        np.testing.assert_allclose(value, [[0.0] * 3, [0.0] * 3, [ALBEDO / np.pi] * 3], rtol=1e-12)
    else:
        detail(r)


# -- uploads --------------------------------------------------------------------------------

_TRUNCATED_EXR = exr_file(4, 4, ["R", "G", "B"])[:40]
BAD_FILES = {
    "MERL header of 2^30 cubed": ("huge.binary", merl_file((1 << 30,) * 3, b"")),
    "MERL truncated": ("cut.binary", merl_file((90, 90, 180), b"\0" * 800)),
    "MERL of 1 x 1 x 1": ("tiny.binary", merl_file((1, 1, 1), b"\0" * 24)),
    "MERL of NaN": ("nan.binary", merl_file((1, 1, 2), np.full(6, np.nan).tobytes())),
    "EXR bad magic": ("bad.exr", b"\x76\x2f\x31\x02" + exr_file(4, 4, ["Y"])[4:]),
    "EXR truncated header": ("cut.exr", _TRUNCATED_EXR),
    "EXR of 1024 channels": ("wide.exr", exr_file(2, 2, [f"c{i}" for i in range(1024)])),
    "EXR window of 2^30 x 2^30": ("window.exr", exr_file(1 << 30, 1 << 30, ["Y"])),
    "EXR zip bomb": ("bomb.exr", exr_zip_bomb()),
    "ONNX garbage": ("junk.onnx", b"\xff" * 1000),
    "ONNX Loop of 2^62": ("loop.onnx", onnx_loop()),
    "ONNX custom domain": ("custom.onnx", onnx_custom_domain()),
    "no format at all": ("x.png", b"\x89PNG\r\n\x1a\n" + b"\0" * 100),
}


def _no_server_path(data_dir, r) -> None:
    text = r.body.decode("utf-8", "replace")
    for path in (str(data_dir), str(data_dir.parent), "/tmp/"):
        assert path not in text, text


@pytest.mark.parametrize("name", list(BAD_FILES))
def test_malformed_uploads_are_refused(data_dir, port, name):
    filename, data = BAD_FILES[name]
    material_id = "up-" + "".join(ch if ch.isalnum() else "-" for ch in name.lower())[:40]
    r = exchange(port, upload(TOKEN, material_id, filename, data))
    assert r.status in (413, 415, 422), r
    detail(r)
    _no_server_path(data_dir, r)
    assert exchange(port, request("GET", f"/v1/materials/{material_id}")).status == 404


def test_an_upload_over_its_limit_is_413(port):
    body, content_type = multipart({"id": "big", "file": ("big.exr", exr_file(4, 4, ["Y"]) + b"\0" * (2 << 20))})
    with Conn(port, WAIT_S) as c:
        c.send(request("POST", "/v1/materials", b"", content_type,
                       [*AUTH.items(), ("Content-Length", str(len(body)))]))
        r = c.response()
    assert r.status == 413, r
    detail(r)


MULTIPART_BAD = {
    "no closing boundary": lambda b: b[: b.rindex(b"--hostileboundary7d3f--")],
    "boundary not in the body": lambda b: b.replace(b"hostileboundary7d3f", b"otherboundary"),
    "part head without its end": lambda b: b.split(b"\r\n\r\n")[0],
    "forty fields": lambda b: multipart({f"f{i}": "x" for i in range(40)})[0],
    "two files": lambda b: multipart({"id": "two", "file": ("a.exr", b"a"), "file2": ("b.exr", b"b")})[0],
}


@pytest.mark.parametrize("name", list(MULTIPART_BAD))
def test_malformed_multipart_is_4xx(data_dir, port, name):
    body, content_type = multipart({"id": "mp", "file": ("t.exr", exr_file(4, 4, ["Y"]))})
    body = MULTIPART_BAD[name](body)
    r = exchange(port, request("POST", "/v1/materials", body, content_type, AUTH))
    assert 400 <= r.status < 500, r
    detail(r)
    _no_server_path(data_dir, r)
    assert exchange(port, request("GET", "/v1/materials/mp")).status == 404


def test_an_upload_shows_no_server_path(data_dir, port, tmp_path):
    from brdf.tabulate.tables.table import HalfAngleTable

    t = HalfAngleTable(np.full((6, 5, 8, 3), 0.25))
    t.save(tmp_path / "t.exr")
    r = exchange(port, upload(TOKEN, "uploaded", "mine.exr", (tmp_path / "t.exr").read_bytes()))
    assert r.status == 201, r
    try:
        for path in ("/v1/materials/uploaded", "/v1/materials"):
            got = exchange(port, request("GET", path))
            assert got.status == 200
            _no_server_path(data_dir, got)
            assert ".exr" not in got.body.decode().replace("mine.exr", ""), got
    finally:
        exchange(port, request("DELETE", "/v1/materials/uploaded", headers=AUTH))


# -- ids -------------------------------------------------------------------------------------

PATH_IDS = ["..", "%2e%2e", "%2E%2E", ".", "...", "a%2F..%2Fb", "..%2F..%2Fetc", "white%0A", "white%0D%0A",
            "%00", "white%00"]


@pytest.mark.parametrize("material", PATH_IDS)
def test_traversal_like_ids_in_the_path_are_404_or_422(port, material):
    for data in (request("GET", f"/v1/materials/{material}"), query(material, "eval", ROW),
                 request("GET", f"/v1/materials/{material}/table"),
                 request("DELETE", f"/v1/materials/{material}", headers=AUTH)):
        r = exchange(port, data)
        assert r.status in (404, 422), (data[:60], r)


def test_a_raw_dot_dot_path_is_not_a_material(port):
    """``/v1/materials/../eval`` as sent (no client normalises it here)."""
    for path in ("/v1/materials/../eval", "/v1/materials/./eval", "/v1/materials/a/../white/eval"):
        r = exchange(port, request("POST", path, ROW, OCTET))
        assert r.status in (404, 405, 422) and b"value" not in r.body, (path, r)


BAD_IDS = [".", "..", "...", "a/../b", "../x", "white\n", "abc\n", "x\r", "a b", "", "x" * 65, "é"]


@pytest.mark.parametrize("material_id", BAD_IDS)
def test_bad_ids_cannot_be_created(data_dir, port, material_id):
    """Over JSON and over multipart (issue 18: the full string matches the pattern, and ids
    made only of dots are refused); nothing appears in the data folder."""
    spec = {"id": material_id, "spec": {"model": "lambert", "albedo": 0.3}}
    r = exchange(port, request("POST", "/v1/materials", json.dumps(spec).encode(), JSON, AUTH))
    assert r.status == 422, r
    detail(r)
    exr = exr_file(4, 4, ["Y"])
    body, content_type = multipart({"id": material_id, "file": ("t.exr", exr)})
    r = exchange(port, request("POST", "/v1/materials", body, content_type, AUTH))
    assert r.status == 422, r
    listed = exchange(port, request("GET", "/v1/materials"))
    assert listed.status == 200, listed
    assert material_id not in [m["id"] for m in listed.json()]
    for root, dirs, files in os.walk(data_dir):
        for name in dirs + files:
            assert name.strip(".") and "\n" not in name, os.path.join(root, name)
    assert not any(p.name.startswith(".") for p in data_dir.parent.iterdir()), list(data_dir.parent.iterdir())


def test_description_limits_are_the_same_for_json_and_multipart(port, tmp_path):
    """Issue 18: 2,000 characters are taken both ways, 2,001 refused both ways."""
    from brdf.tabulate.tables.table import HalfAngleTable

    HalfAngleTable(np.full((6, 5, 8, 3), 0.25)).save(tmp_path / "t.exr")
    exr = (tmp_path / "t.exr").read_bytes()

    def json_create(text):
        doc = {"id": "described", "spec": {"model": "lambert", "albedo": 0.3}, "description": text}
        return exchange(port, request("POST", "/v1/materials", json.dumps(doc).encode(), JSON, AUTH))

    def multipart_create(text):
        body, content_type = multipart({"id": "described", "description": text, "file": ("t.exr", exr)})
        return exchange(port, request("POST", "/v1/materials", body, content_type, AUTH))

    for create in (json_create, multipart_create):
        r = create("d" * 2001)
        assert r.status == 422, (create.__name__, r)
        detail(r)
        r = create("d" * 2000)
        assert r.status == 201, (create.__name__, r)
        r = exchange(port, request("DELETE", "/v1/materials/described", headers=AUTH))
        assert r.status == 204, r


# -- coherent across workers ----------------------------------------------------------------


def test_a_material_recreated_under_its_id_is_the_new_one_on_every_connection(port):
    """Created (albedo 0.2), read on 12 new connections (either worker), deleted (and no
    longer listed, the listing still answered), created again (albedo 0.4): the 12
    connections after all answer the new one."""
    def create(albedo):
        doc = {"id": "again", "spec": {"model": "lambert", "albedo": albedo}}
        r = exchange(port, request("POST", "/v1/materials", json.dumps(doc).encode(), JSON, AUTH))
        assert r.status == 201, r

    body = rows_bytes(WI[:2], WO[:2])
    create(0.2)
    try:
        for _ in range(12):
            r = exchange(port, query("again", "eval", body))
            np.testing.assert_allclose(r.floats(), 0.2 / np.pi, rtol=RTOL)
        r = exchange(port, request("DELETE", "/v1/materials/again", headers=AUTH))
        assert r.status == 204, r
        for _ in range(12):  # the workers that held it list the others, without it
            listed = exchange(port, request("GET", "/v1/materials"))
            assert listed.status == 200, listed
            ids = {m["id"] for m in listed.json()}
            assert "again" not in ids and {"white", "gold"} <= ids, ids
        create(0.4)
        for _ in range(12):
            r = exchange(port, query("again", "eval", body))
            assert r.status == 200, r
            np.testing.assert_allclose(r.floats(), 0.4 / np.pi, rtol=RTOL)
    finally:
        exchange(port, request("DELETE", "/v1/materials/again", headers=AUTH))


def test_concurrent_queries_are_answered_or_refused_503(port, rng):
    """40 connections each send a 20,000-row eval at once: each gets its right answer or
    503 with Retry-After (a bounded queue), nothing else."""
    wi, wo = lit_rows(rng, 20_000)
    data = query("white", "eval", rows_bytes(wi, wo))
    conns = [Conn(port, WAIT_S * 3) for _ in range(40)]
    try:
        for c in conns:
            c.send(data)
        for c in conns:
            r = c.response()
            if r.status == 503:
                assert r.header("retry-after") is not None, r
                continue
            assert r.status == 200, r
            np.testing.assert_allclose(r.floats(), ALBEDO / np.pi, rtol=RTOL)
    finally:
        for c in conns:
            c.close()


# -- shared state changes only with the token (last: a failure here changes gold for what follows)


def test_an_unauthenticated_scene_with_wavelengths_leaves_other_clients_answers(port, rng):
    """``gold`` answered on one connection (one worker), then a scene asking for 4 and
    for 256 wavelengths without the token on that connection, then ``gold`` again: the same
    3 channels and values, there and on new connections. A scene that is answered names
    derived materials with the wavelengths' channels (issue 18: "ids returned in the answer")."""
    wi, wo = lit_rows(rng, 64)
    body = rows_bytes(wi, wo)
    with Conn(port, WAIT_S) as c:
        c.send(query("gold", "eval", body))
        before = c.response()
        assert before.status == 200 and before.header("x-channels") == "3", before
        for wavelengths in ([450.0, 500.0, 550.0, 600.0], list(np.linspace(360.0, 830.0, 256))):
            c.send(request("POST", "/v1/scenes", json.dumps({"materials": ["gold"], "channels": wavelengths}).encode(),
                           JSON))
            scene = c.response()
            assert scene.status in (200, 401, 403, 413, 422), scene
            c.send(query("gold", "eval", body))
            after = c.response()
            assert after.status == 200 and after.header("x-channels") == "3", (after, scene)
            assert after.body == before.body
            c.send(request("GET", "/v1/materials/gold"))
            assert c.response().json()["channels"] == 3
            if scene.status != 200:
                detail(scene)
                continue
            for m in scene.json()["materials"]:
                if m["channels"] != 3:
                    assert m["id"] != "gold", scene
                    c.send(query(m["id"], "eval", body))
                    derived = c.response()
                    assert derived.status == 200 and derived.header("x-channels") == str(len(wavelengths)), derived
    for _ in range(8):  # new connections, on either worker
        r = exchange(port, query("gold", "eval", body))
        assert r.status == 200 and r.body == before.body, r
