"""brdf_client over HTTP/1.1 against a scripted server on 127.0.0.1: what a query sends,
every way RFC 9112 lets an answer come back (a length, chunks, the connection closing,
interim answers, HTTP/1.0, bytes trickled one at a time), connections kept alive, proxies
and certificates from the environment, and the careful reading of answers: error bodies
read up to a bound (however they are framed), answers other than the rows asked for
refused, ambiguous, repeated or malformed framing a protocol error, heads read within
bounds, and a connection with bytes left unread (or arriving unasked) never reused. The
answers are written out by hand here."""

from __future__ import annotations

import asyncio
import contextlib
import shutil
import socket
import ssl
import subprocess
import threading
import time

import numpy as np
import pytest

from brdf_client import APIError, AsyncClient, Client, NotFoundError, ProtocolError, TransportError
from brdf_client._common import ERROR_BODY_LIMIT

pytestmark = pytest.mark.timeout(60)


@pytest.fixture(autouse=True)
def no_proxy_settings(monkeypatch):
    """The tests that want proxy settings set their own."""
    for name in ("HTTP_PROXY", "HTTPS_PROXY", "ALL_PROXY", "NO_PROXY"):
        monkeypatch.delenv(name, raising=False)
        monkeypatch.delenv(name.lower(), raising=False)


class Script:
    """A server on 127.0.0.1 that reads each request whole (by its Content-Length) and
    answers it with the next scripted answer: (bytes, piece size or None, close after).
    A connection the client drops ends that connection only."""

    def __init__(self, answers, tls=None):
        self.answers = list(answers)
        self.tls = tls  # a server-side ssl.SSLContext: the connections are TLS
        self.requests: list[tuple[bytes, bytes]] = []  # (head, body)
        self.connections = 0
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        while self.answers:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.connections += 1
            try:
                if self.tls is not None:
                    conn = self.tls.wrap_socket(conn, server_side=True)
                with conn, conn.makefile("rb") as f:  # both closed: the peer sees the end
                    self._answer(conn, f)
            except OSError:
                pass  # the client dropped the connection

    def _answer(self, conn, f):
        while self.answers:
            head = b""
            while not head.endswith(b"\r\n\r\n"):
                line = f.readline()
                if not line:
                    return
                head += line
            fields = {k.strip().lower(): v.strip() for k, _, v in (ln.partition(b":") for ln in head.split(b"\r\n")[1:])}
            self.requests.append((head, f.read(int(fields.get(b"content-length", b"0")))))
            data, piece, close = self.answers.pop(0)
            for i in range(0, len(data), piece or max(1, len(data))):
                conn.sendall(data[i:i + (piece or len(data))])
                if piece:
                    time.sleep(0.0005)
            if close:
                return

    def close(self):
        self.sock.close()


@pytest.fixture
def script():
    made = []

    def make(*answers, **kw):
        s = Script(answers)
        made.append(s)
        return s, Client(f"http://127.0.0.1:{s.port}/base/", token="t", timeout=5, **kw)

    yield make
    for s in made:
        s.close()


def answer(values, channels: int = 1, status: str = "200 OK", extra: str = "", length: int | None = None) -> bytes:
    """An answer of float32 ``values`` (rows x columns) with its shape headers."""
    body = np.asarray(values, dtype="<f4").tobytes()
    rows = np.asarray(values).shape[0]
    n = len(body) if length is None else length
    return (f"HTTP/1.1 {status}\r\nContent-Length: {n}\r\nX-Count: {rows}\r\nX-Channels: {channels}\r\n"
            f"{extra}\r\n").encode() + body


def shaped(head: str, body: bytes) -> bytes:
    return head.encode() + b"\r\n" + body


PDF = [[0.5], [0.25]]  # a pdf answer for 2 rows
ROWS = (np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]]), np.array([[0.0, 0.6, 0.8], [0.0, 0.0, 1.0]]))


def fields(head: bytes) -> tuple[str, dict[str, str]]:
    lines = head.decode("latin-1").split("\r\n")
    return lines[0], {k.lower(): v.strip() for k, _, v in (ln.partition(":") for ln in lines[1:] if ln)}


def test_a_query_is_one_request_of_its_rows(script, rng):
    """The request line under the URL's path, the length of the rows (not chunked), the
    token, identity coding; the body is the rows, float32 ``wi.xyz, wo.xyz``."""
    s, c = script((answer(rng.random((1000, 3)), 3), None, False), (answer(PDF), None, False))
    wi, wo = rng.normal(size=(1000, 3)), rng.normal(size=(1000, 3))
    with c:
        c.eval("m/x", wi, wo, cosine=True)
        c.pdf("m", *ROWS)
    line, head = fields(s.requests[0][0])
    assert line == "POST /base/v1/materials/m%2Fx/eval?cosine=true HTTP/1.1"
    assert head["host"] == f"127.0.0.1:{s.port}" and head["content-length"] == str(1000 * 24)
    assert "transfer-encoding" not in head
    assert (head["authorization"], head["content-type"], head["accept-encoding"]) == \
        ("Bearer t", "application/octet-stream", "identity")
    assert s.requests[0][1] == np.hstack([wi, wo]).astype("<f4").tobytes()
    assert fields(s.requests[1][0])[0] == "POST /base/v1/materials/m/pdf HTTP/1.1"
    assert s.connections == 1  # kept alive


@pytest.mark.parametrize("piece", [None, 1, 7])
def test_answers_framed_every_way_http_allows(script, piece):
    """By a length, by chunks with extensions and trailers, by the connection closing
    (HTTP/1.0, or no length), after ``100 Continue``, no body after 204; ``Connection:
    close`` honoured."""
    chunked = np.array([0.5, 0.25], "<f4").tobytes()
    s, c = script(
        (answer(PDF, extra="Server: x\r\n"), piece, False),
        (shaped("HTTP/1.1 200 OK\r\nTransfer-Encoding: chunked\r\nX-Count: 2\r\nX-Channels: 1\r\n",
                b"3;ext=1\r\n" + chunked[:3] + b"\r\n5\r\n" + chunked[3:] + b"\r\n0\r\nTrailer: yes\r\n\r\n"), piece, False),
        (b"HTTP/1.1 100 Continue\r\n\r\n" + answer(PDF), piece, False),
        (answer(PDF, extra="Connection: close\r\n"), piece, True),
        (shaped("HTTP/1.0 200 OK\r\nX-Count: 2\r\nX-Channels: 1\r\n", chunked), piece, True),
        (shaped("HTTP/1.1 200 OK\r\nX-Count: 2\r\nX-Channels: 1\r\n", chunked), piece, True),
        (answer(PDF), piece, False),
        (b"HTTP/1.1 204 No Content\r\n\r\n", piece, False),  # a delete's answer: no body
        (answer(PDF), piece, False))
    with c:
        for _ in range(7):
            np.testing.assert_array_equal(c.pdf("m", *ROWS), [0.5, 0.25])
        c.delete("m")
        np.testing.assert_array_equal(c.pdf("m", *ROWS), [0.5, 0.25])
    assert s.connections == 4  # a new one after each answer that closed its connection, not after 204


def test_a_split_batch_is_sent_on_one_kept_alive_connection(script, rng):
    s, c = script(*[(answer(np.full((100, 1), k)), None, False) for k in range(6)], chunk_rows=100, concurrency=1)
    with c:
        p = c.pdf("m", rng.random((600, 3)), rng.random((600, 3)))
    np.testing.assert_array_equal(p, np.repeat(np.arange(6), 100))
    assert s.connections == 1 and len(s.requests) == 6


def test_an_empty_batch_is_one_empty_request(script):
    s, c = script((answer(np.zeros((0, 3)), 3), None, False))
    with c:
        f = c.eval("m", np.zeros((0, 3)), [0.0, 0.0, 1.0])
    assert f.shape == (0, 3) and f.dtype == np.float32
    assert fields(s.requests[0][0])[1]["content-length"] == "0" and s.requests[0][1] == b""


def test_eval_pdf_is_one_request_per_span_and_splits_f_from_the_pdf(script, rng):
    """eval_pdf answers rows of C + 1 floats: f's C channels, then the pdf."""
    rows = [rng.random((2, 3)).astype("<f4"), rng.random((2, 3)).astype("<f4"), rng.random((1, 3)).astype("<f4")]
    s, c = script(*[(answer(r, 2), None, False) for r in rows], chunk_rows=2, concurrency=1)
    wi, wo = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    with c:
        f, pdf = c.eval_pdf("m", wi, wo)
    whole = np.concatenate(rows)
    assert f.shape == (5, 2) and pdf.shape == (5,)
    np.testing.assert_array_equal(f, whole[:, :2])
    np.testing.assert_array_equal(pdf, whole[:, 2])
    assert [fields(h)[0] for h, _ in s.requests] == ["POST /base/v1/materials/m/eval_pdf HTTP/1.1"] * 3
    assert b"".join(body for _, body in s.requests) == np.hstack([wi, wo]).astype("<f4").tobytes()


def test_the_async_client_reads_alike(rng):
    rows = rng.random((3, 4)).astype("<f4")
    s = Script([(answer(rows, 3), 5, False), (answer(PDF), None, False),
                (b"HTTP/1.1 404 Not Found\r\nContent-Length: 18\r\n\r\n{\"detail\":\"nope\"}\n", None, False),
                (answer(PDF, length=12), None, False), (answer(PDF), None, False)])

    async def run():
        async with AsyncClient(f"http://127.0.0.1:{s.port}", concurrency=1, timeout=5) as c:
            f, pdf = await c.eval_pdf("m", rng.random((3, 3)), rng.random((3, 3)))
            p = await c.pdf("m", *ROWS)
            with pytest.raises(NotFoundError, match="nope"):
                await c.pdf("m", *ROWS)
            with pytest.raises(ProtocolError, match="2 rows were sent"):
                await c.pdf("m", *ROWS)
            np.testing.assert_array_equal(await c.pdf("m", *ROWS), [0.5, 0.25])
            return f, pdf, p

    f, pdf, p = asyncio.run(run())
    s.close()
    np.testing.assert_array_equal(f, rows[:, :3])
    np.testing.assert_array_equal(pdf, rows[:, 3])
    np.testing.assert_array_equal(p, [0.5, 0.25])
    assert s.connections == 2  # the refused answer's connection was not reused


OK_BODY = np.array([0.5, 0.25], "<f4").tobytes()


@pytest.mark.parametrize("bad,message", [
    (answer(PDF, length=12), "answer of 12 bytes for 2 rows of 1"),  # longer than 2 rows
    (answer([[1.0], [2.0], [3.0]]), "2 rows were sent"),
    (shaped("HTTP/1.1 200 OK\r\nX-Count: 2\r\nX-Count: 2\r\nX-Channels: 1\r\nContent-Length: 8\r\n", OK_BODY),
     "x-count: expected one decimal number"),
    (shaped("HTTP/1.1 200 OK\r\nX-Count: 2\r\nX-Channels: one\r\nContent-Length: 8\r\n", OK_BODY),
     "x-channels: expected one decimal number"),
    (shaped("HTTP/1.1 200 OK\r\nX-Count: 2\r\nX-Channels: 1\r\nContent-Length: 8\r\nTransfer-Encoding: chunked\r\n",
            b"8\r\n" + OK_BODY + b"\r\n0\r\n\r\n"), "both Transfer-Encoding and Content-Length"),
    (shaped("HTTP/1.1 200 OK\r\nX-Count: 2\r\nX-Channels: 1\r\nTransfer-Encoding: chunked\r\n",
            b"c\r\n" + OK_BODY + b"more\r\n0\r\n\r\n"), "longer than the 8 bytes"),
    (shaped("HTTP/1.1 200 OK\r\nX-Count: 2\r\nX-Channels: 1\r\n", OK_BODY + b"more"), "longer than the 8 bytes"),
    (shaped("HTTP/1.1 200 OK\r\nX-Count: 2\r\nX-Channels: 1\r\nContent-Length: 8\r\nContent-Encoding: gzip\r\n",
            OK_BODY), "content coding"),
    (shaped("HTTP/1.1 302 Found\r\nLocation: /elsewhere\r\nContent-Length: 0\r\n", b""), "a query answered 302"),
    # urllib3 (http.client) skips 100 Continue only: after another interim answer it reads no final one
    (b"HTTP/1.1 103 Early Hints\r\nLink: </a>\r\n\r\n" + answer(PDF), "interim answer 103"),
    (shaped("HTTP/1.1 200 OK\r\nX-Count: 2\r\nX-Channels: 1\r\nTransfer-Encoding: gzip, chunked\r\n",
            b"8\r\n" + OK_BODY + b"\r\n0\r\n\r\n"), "transfer coding other than chunked"),
])
def test_answers_other_than_the_rows_asked_for_are_refused(script, bad, message):
    """Refused before or while the body is read, not sent again; the connection is not
    reused (what is left of the answer is never read as the next one)."""
    s, c = script((bad, None, False), (answer(PDF), None, False))
    with c:
        with pytest.raises(ProtocolError, match=message):
            c.pdf("m", *ROWS)
        np.testing.assert_array_equal(c.pdf("m", *ROWS), [0.5, 0.25])
    assert len(s.requests) == 2 and s.connections == 2


def test_an_answer_whose_http_message_is_whole_but_short_is_refused_and_its_connection_kept(script):
    s, c = script((shaped("HTTP/1.1 200 OK\r\nX-Count: 2\r\nX-Channels: 1\r\nTransfer-Encoding: chunked\r\n",
                          b"4\r\n" + OK_BODY[:4] + b"\r\n0\r\n\r\n"), None, False), (answer(PDF), None, False))
    with c:
        with pytest.raises(ProtocolError, match="answer of 4 bytes, 8 expected"):
            c.pdf("m", *ROWS)
        np.testing.assert_array_equal(c.pdf("m", *ROWS), [0.5, 0.25])
    assert s.connections == 1  # read to its end: nothing is left on the connection


@pytest.mark.parametrize("bad", [
    b"HTTP/1.1 2000 OK\r\n\r\n",
    b"SMTP 200 OK\r\n\r\n",
    b"HTTP/1.1 200 OK\r\nno colon\r\n\r\n",
    shaped("HTTP/1.1 200 OK\r\nX-Count: 2\r\nX-Channels: 1\r\nContent-Length: 8x\r\n", OK_BODY),
    shaped("HTTP/1.1 200 OK\r\nX-Count: 2\r\nX-Channels: 1\r\nContent-Length: 8\r\nContent-Length: 9\r\n", OK_BODY),
    shaped("HTTP/1.1 200 OK\r\nX-Count: 2\r\nX-Channels: 1\r\nContent-Length: 8, 9\r\n", OK_BODY),
    shaped("HTTP/1.1 200 OK\r\nX-Count: 2\r\nX-Channels: 1\r\nTransfer-Encoding: gzip, chunked\r\n", b""),
    shaped("HTTP/1.1 200 OK\r\nX-Count: 2\r\nX-Channels: 1\r\nTransfer-Encoding: chunked\r\n", b"zz\r\n"),
    shaped("HTTP/1.1 200 OK\r\nX-Count: 2\r\nX-Channels: 1\r\nContent-Length: 8\r\n", OK_BODY[:3]),  # cut short
    b"HTTP/1.1 200 OK\r\nContent-Le",
])
def test_answers_that_are_not_http_are_protocol_errors(script, bad):
    """Malformed, conflicting or cut-short framing (what urllib3 refuses, raised as the
    client's ProtocolError once the retries are spent, or the checks after it)."""
    s, c = script((bad, None, True), (answer(PDF), None, False), retries=0)
    with c:
        with pytest.raises(ProtocolError):
            c.pdf("m", *ROWS)
        np.testing.assert_array_equal(c.pdf("m", *ROWS), [0.5, 0.25])
    assert s.connections == 2


def test_error_bodies_are_read_up_to_a_bound(script):
    """A short error body is read whole (the connection kept); of a 3 MiB one only the
    first MiB is read and the connection is dropped with the rest unread."""
    huge = b"x" * (3 << 20)
    s, c = script((b'HTTP/1.1 422 Unprocessable\r\nContent-Length: 19\r\n\r\n{"detail":"broken"}', None, False),
                  (b"HTTP/1.1 500 Internal\r\nContent-Length: %d\r\n\r\n" % len(huge) + huge, None, False),
                  (answer(PDF), None, False))
    with c:
        with pytest.raises(APIError, match="broken") as e:
            c.pdf("m", *ROWS)
        assert e.value.status == 422 and s.connections == 1
        with pytest.raises(APIError) as e:
            c.materials()
        assert e.value.status == 500 and e.value.detail == "x" * ERROR_BODY_LIMIT + f" [error body cut at {ERROR_BODY_LIMIT} bytes]"
        np.testing.assert_array_equal(c.pdf("m", *ROWS), [0.5, 0.25])
    assert s.connections == 2


def test_catalog_and_table_answers_are_read_up_to_max_answer_mb(script):
    """With ``max_answer_mb=1``: a table answer declaring 3 MiB is refused from its head (the
    connection dropped, the body never read), a chunked one is refused once it passes 1 MiB,
    one of exactly 1 MiB is kept whole; then a query on a new connection is answered."""
    big = b"t" * (3 << 20)
    within = b"k" * (1 << 20)
    piece = b"c" * (512 << 10)
    chunked_body = b"".join(b"%x\r\n%s\r\n" % (len(piece), piece) for _ in range(4)) + b"0\r\n\r\n"
    s, c = script((b"HTTP/1.1 200 OK\r\nContent-Length: %d\r\n\r\n" % len(big) + big, None, False),
                  (b"HTTP/1.1 200 OK\r\nTransfer-Encoding: chunked\r\n\r\n" + chunked_body, None, False),
                  (b"HTTP/1.1 200 OK\r\nContent-Length: %d\r\n\r\n" % len(within) + within, None, False),
                  (answer(PDF), None, False), max_answer_mb=1)
    with c:
        with pytest.raises(ProtocolError, match="max_answer_mb"):
            c.table("m", format="merl")
        with pytest.raises(ProtocolError, match="max_answer_mb"):
            c.table("m", format="merl")
        assert c.table("m", format="merl") == within
        np.testing.assert_array_equal(c.pdf("m", *ROWS), [0.5, 0.25])
    assert s.connections == 3  # the two refused answers' connections were dropped


@pytest.mark.parametrize("bad", [0, -1, "x", float("inf"), float("nan"), None])
def test_max_answer_mb_must_be_a_positive_number(bad):
    for cls in (Client, AsyncClient):
        with pytest.raises(ValueError, match="max_answer_mb"):
            cls("http://127.0.0.1:1", max_answer_mb=bad)


def test_bytes_after_a_complete_answer_are_never_read_as_an_answer(script):
    """The server sends more than the answer's length (here what looks like a second
    answer, with a count that is no number). urllib3 reads no answer it did not ask for:
    the bytes go with the answer's own read buffer, or, still on the socket, make urllib3
    drop the connection before reusing it; either way each query after gets its own
    answer, and the junk is never one."""
    s, c = script((answer(PDF) + b"HTTP/1.1 200 junk\r\nX-Count: nope\r\n\r\n", None, False),
                  (answer([[1.0], [2.0]]), None, False), (answer([[3.0], [4.0]]), None, False))
    with c:
        np.testing.assert_array_equal(c.pdf("m", *ROWS), [0.5, 0.25])
        np.testing.assert_array_equal(c.pdf("m", *ROWS), [1.0, 2.0])
        np.testing.assert_array_equal(c.pdf("m", *ROWS), [3.0, 4.0])
    assert len(s.requests) == 3


def test_proxy_settings_of_the_environment_are_honoured(monkeypatch):
    """With HTTP_PROXY set, queries and catalog calls go to the proxy in absolute form;
    hosts in NO_PROXY are reached directly."""
    proxy = Script([(answer(PDF), None, False), (b"HTTP/1.1 200 OK\r\nContent-Length: 2\r\n\r\n[]", None, False)])
    monkeypatch.setenv("HTTP_PROXY", f"http://127.0.0.1:{proxy.port}")
    with Client("http://brdf.invalid:8123", timeout=5) as c:
        np.testing.assert_array_equal(c.pdf("m", *ROWS), [0.5, 0.25])
        assert c.materials() == []
    assert [fields(h)[0] for h, _ in proxy.requests] == [
        "POST http://brdf.invalid:8123/v1/materials/m/pdf HTTP/1.1", "GET http://brdf.invalid:8123/v1/materials HTTP/1.1"]
    proxy.close()
    direct = Script([(answer(PDF), None, False)])
    monkeypatch.setenv("NO_PROXY", "127.0.0.1")
    with Client(f"http://127.0.0.1:{direct.port}", timeout=5) as c:  # the proxy is gone: direct or nothing
        np.testing.assert_array_equal(c.pdf("m", *ROWS), [0.5, 0.25])
    assert fields(direct.requests[0][0])[0] == "POST /v1/materials/m/pdf HTTP/1.1"
    direct.close()


def test_all_proxy_is_used_when_no_proxy_for_the_scheme_is_set(monkeypatch):
    proxy = Script([(answer(PDF), None, False)])
    monkeypatch.setenv("ALL_PROXY", f"http://127.0.0.1:{proxy.port}")
    with Client("http://brdf.invalid:8123", timeout=5) as c:
        np.testing.assert_array_equal(c.pdf("m", *ROWS), [0.5, 0.25])
    assert fields(proxy.requests[0][0])[0] == "POST http://brdf.invalid:8123/v1/materials/m/pdf HTTP/1.1"
    proxy.close()


def test_no_answer_times_out():
    s = Script([(b"", None, False)])  # reads the request, never answers
    with Client(f"http://127.0.0.1:{s.port}", timeout=0.3) as c:
        t0 = time.perf_counter()
        with pytest.raises(TransportError, match="Timeout"):
            c.pdf("m", *ROWS)
        assert time.perf_counter() - t0 < 3
    s.close()


def test_urls_other_than_http_are_refused():
    for url in ("ftp://h", "http://", "h:1"):
        with pytest.raises(ValueError, match="expected http"):
            Client(url)


def test_a_retried_request_of_a_split_batch_resends_its_own_rows(rng):
    """The client packs request k + 1 while request k is answered; when k's answer fails
    and k is sent again, its rows are still k's (two packing arrays in turn)."""
    s = Script([(answer(np.arange(100)[:, None]), None, False), (b"", None, True),  # the second: no answer
                (answer(np.arange(100)[:, None]), None, False), (answer(np.arange(100)[:, None]), None, False)])
    wi, wo = rng.random((300, 3)), rng.random((300, 3))
    with Client(f"http://127.0.0.1:{s.port}", chunk_rows=100, concurrency=1) as c:
        p = c.pdf("m", wi, wo)
    s.close()
    sent = [body for _, body in s.requests]
    rows = np.concatenate([wi, wo], axis=1).astype("<f4")
    assert sent == [rows[:100].tobytes(), rows[100:200].tobytes(), rows[100:200].tobytes(), rows[200:].tobytes()]
    np.testing.assert_array_equal(p, np.tile(np.arange(100, dtype="<f4"), 3))


def test_https_with_a_certificate_from_the_environment(tmp_path, rng, monkeypatch):
    """Over TLS (a self-signed certificate trusted through SSL_CERT_FILE) the server gets
    the same rows and the answers are read as over TCP, on one connection."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl is needed to make a test certificate")
    key, cert = tmp_path / "key.pem", tmp_path / "cert.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out",
                    str(cert), "-days", "1", "-subj", "/CN=127.0.0.1", "-addext", "subjectAltName=IP:127.0.0.1"],
                   check=True, capture_output=True)
    server_tls = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    server_tls.load_cert_chain(cert, key)
    monkeypatch.setenv("SSL_CERT_FILE", str(cert))
    values = rng.random((50_000, 3)).astype("<f4")
    s = Script([(answer(values, 3), None, False), (answer(PDF), 5, False)], tls=server_tls)
    wi, wo = rng.random((50_000, 3)), rng.random((50_000, 3))
    with Client(f"https://127.0.0.1:{s.port}", timeout=5) as c:
        np.testing.assert_array_equal(c.eval("m", wi, wo), values)
        np.testing.assert_array_equal(c.pdf("m", *ROWS), [0.5, 0.25])
    assert s.requests[0][1] == np.hstack([wi, wo]).astype("<f4").tobytes() and s.connections == 1
    s.close()


# -- a hostile server: what the cases above leave out -------------------------------------


@pytest.mark.parametrize("bad,message", [
    (shaped("HTTP/1.1 200 OK\r\nX-Count: 2\r\nX-Channels: 1\r\nContent-Length: 8\r\nContent-Length: 8\r\n", OK_BODY),
     "malformed Content-Length"),  # one value twice: urllib3 takes it, the client does not
    (shaped("HTTP/1.1 200 OK\r\nX-Count: 2\r\nX-Channels: 1\r\nContent-Length: +8\r\n", OK_BODY),
     "malformed Content-Length"),
    (shaped("HTTP/1.1 200 OK\r\nX-Count: 2\r\nX-Channels: 1\r\nContent-Length: -1\r\n", OK_BODY),
     "malformed Content-Length"),  # http.client would read it as no length: up to the close
    (shaped("HTTP/1.1 200 OK\r\nX-Count: 2\r\nX-Channels: 1\r\nTransfer-Encoding: chunked\r\n"
            "Transfer-Encoding: chunked\r\n", b"8\r\n" + OK_BODY + b"\r\n0\r\n\r\n"),
     "transfer coding other than chunked"),
    (shaped("HTTP/1.1 200 OK\r\nX-Count: 2\r\nX-Channels: 1\r\nX-Channels: 1\r\nContent-Length: 8\r\n", OK_BODY),
     "x-channels: expected one decimal number"),
    (shaped("HTTP/1.1 200 OK\r\nX-Count: +2\r\nX-Channels: 1\r\nContent-Length: 8\r\n", OK_BODY),
     "x-count: expected one decimal number"),
    (shaped("HTTP/1.1 200 OK\r\nX-Count: 0000000000002\r\nX-Channels: 1\r\nContent-Length: 8\r\n", OK_BODY),
     "x-count: expected one decimal number"),
])
def test_repeated_or_signed_framing_headers_are_refused(script, bad, message):
    """Framing that urllib3 (http.client) would read one way and another reader another:
    refused, and the connection not reused."""
    s, c = script((bad, None, False), (answer(PDF), None, False))
    with c:
        with pytest.raises(ProtocolError, match=message):
            c.pdf("m", *ROWS)
        np.testing.assert_array_equal(c.pdf("m", *ROWS), [0.5, 0.25])
    assert len(s.requests) == 2 and s.connections == 2


@pytest.mark.parametrize("bad", [
    b"HTTP/1.1 200 OK\r\n" + b"X-A: b\r\n" * 1000 + b"\r\n",  # more header lines than http.client reads
    b"HTTP/1.1 200 OK\r\nX-Long: " + b"a" * (100 << 10) + b"\r\n\r\n",  # a line over its 64 KiB
    b"HTTP/1.1 200 " + b"O" * (100 << 10) + b"\r\n\r\n",  # a status line over it
])
def test_heads_without_bound_are_protocol_errors(script, bad):
    """A head is read no further than http.client's bounds (100 fields, 64 KiB a line)."""
    s, c = script((bad, None, True), (answer(PDF), None, False), retries=0)
    with c:
        with pytest.raises(ProtocolError):
            c.pdf("m", *ROWS)
        np.testing.assert_array_equal(c.pdf("m", *ROWS), [0.5, 0.25])
    assert s.connections == 2


def _chunks(data: bytes, size: int = 1 << 16) -> bytes:
    return b"".join(b"%x\r\n%s\r\n" % (len(data[i:i + size]), data[i:i + size])
                    for i in range(0, len(data), size)) + b"0\r\n\r\n"


@pytest.mark.parametrize("framing", ["chunked", "to the close"])
def test_error_bodies_without_a_length_are_read_up_to_the_bound(script, framing):
    """A 3 MiB error body in chunks, or delimited by the connection closing: the first MiB
    is read, the rest left unread with its connection."""
    huge = b"y" * (3 << 20)
    if framing == "chunked":
        bad = b"HTTP/1.1 503 Busy\r\nTransfer-Encoding: chunked\r\n\r\n" + _chunks(huge)
    else:
        bad = b"HTTP/1.1 503 Busy\r\n\r\n" + huge
    s, c = script((bad, None, framing != "chunked"), (answer(PDF), None, False))
    with c:
        with pytest.raises(APIError) as e:
            c.pdf("m", *ROWS)
        assert e.value.status == 503
        assert e.value.detail == "y" * ERROR_BODY_LIMIT + f" [error body cut at {ERROR_BODY_LIMIT} bytes]"
        np.testing.assert_array_equal(c.pdf("m", *ROWS), [0.5, 0.25])
    assert s.connections == 2


def test_the_async_client_reads_error_bodies_and_framing_alike(rng):
    huge = b"z" * (3 << 20)
    s = Script([(b"HTTP/1.1 500 Internal\r\nContent-Length: %d\r\n\r\n" % len(huge) + huge, None, False),
                (shaped("HTTP/1.1 200 OK\r\nX-Count: 2\r\nX-Channels: 1\r\nContent-Length: 8\r\nContent-Length: 8\r\n",
                        OK_BODY), None, False),
                (answer(PDF), None, False)])

    async def run():
        async with AsyncClient(f"http://127.0.0.1:{s.port}", concurrency=1, timeout=5) as c:
            with pytest.raises(APIError) as e:
                await c.pdf("m", *ROWS)
            assert e.value.detail.endswith(f" [error body cut at {ERROR_BODY_LIMIT} bytes]")
            assert len(e.value.detail) == ERROR_BODY_LIMIT + len(f" [error body cut at {ERROR_BODY_LIMIT} bytes]")
            with pytest.raises(ProtocolError, match="malformed Content-Length"):
                await c.pdf("m", *ROWS)
            return await c.pdf("m", *ROWS)

    np.testing.assert_array_equal(asyncio.run(run()), [0.5, 0.25])
    s.close()
    assert s.connections == 3  # neither refused answer's connection was reused


def test_an_error_body_cut_short_on_an_open_connection_times_out_and_is_not_reused():
    """422 declares 100 bytes, sends 18 and keeps the connection open: the read times out
    (a TransportError, not a hang), and the next query goes on a new connection."""
    s = Script([(b'HTTP/1.1 422 Unprocessable\r\nContent-Length: 100\r\n\r\n{"detail":"short"}', None, False),
                (answer(PDF), None, False), (answer(PDF), None, False)])
    with Client(f"http://127.0.0.1:{s.port}", timeout=0.5, retries=0) as c:
        with pytest.raises(TransportError):
            c.pdf("m", *ROWS)
        np.testing.assert_array_equal(c.pdf("m", *ROWS), [0.5, 0.25])
    s.close()
    assert s.connections == 2


def test_bytes_that_arrive_on_an_idle_kept_alive_connection_are_never_an_answer():
    """Once the client has read a whole answer, the server sends, unasked, what looks like
    an answer of other values; the client's next query must not take it as its own: the
    kept-alive connection with bytes waiting on it is dropped and the query sent on a new
    one (a query on the old one would be answered too, so only the junk can fail it)."""
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    read_first, sent_junk = threading.Event(), threading.Event()
    connections = []

    def handle(conn, first):
        with conn, conn.makefile("rb") as f, contextlib.suppress(OSError):  # the client drops it
            while True:
                head = b""
                while not head.endswith(b"\r\n\r\n"):
                    line = f.readline()
                    if not line:
                        return
                    head += line
                f.read(int(fields(head)[1].get("content-length", "0")))
                if first:
                    first = False
                    conn.sendall(answer(PDF))
                    read_first.wait(5)
                    conn.sendall(answer([[9.0], [9.0]]))  # unasked
                    sent_junk.set()
                else:
                    conn.sendall(answer([[0.125], [0.0625]]))

    def serve():
        while True:
            try:
                conn, _ = listener.accept()
            except OSError:
                return
            connections.append(conn)
            threading.Thread(target=handle, args=(conn, len(connections) == 1), daemon=True).start()

    threading.Thread(target=serve, daemon=True).start()
    with Client(f"http://127.0.0.1:{port}", timeout=5, retries=0) as c:
        np.testing.assert_array_equal(c.pdf("m", *ROWS), [0.5, 0.25])
        read_first.set()
        assert sent_junk.wait(5)
        np.testing.assert_array_equal(c.pdf("m", *ROWS), [0.125, 0.0625])
    listener.close()
    assert len(connections) == 2
