"""brdf_client's lean query transport against a scripted HTTP server: what it sends, and
every way RFC 9112 lets an answer come back (a length, chunks, the connection closing,
interim answers, HTTP/1.0, bytes trickled one at a time), and the errors of answers
that are not HTTP or stop short. The answers are written out by hand here."""

from __future__ import annotations

import shutil
import socket
import ssl
import subprocess
import threading
import time

import numpy as np
import pytest

from brdf_client._lean import HEAD_LIMIT, ProtocolError, QueryTransport

pytestmark = pytest.mark.timeout(60)


class Script:
    """A server on 127.0.0.1 that reads each request whole (by its Content-Length) and
    answers it with the next scripted answer: (bytes, piece size or None, close after)."""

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
            if self.tls is not None:
                conn = self.tls.wrap_socket(conn, server_side=True)
            with conn, conn.makefile("rb") as f:  # both closed: the peer sees the end
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                while self.answers:
                    head = b""
                    while not head.endswith(b"\r\n\r\n"):
                        line = f.readline()
                        if not line:
                            break
                        head += line
                    if not head:
                        break
                    length = int(next(v for k, _, v in (ln.partition(b":") for ln in head.split(b"\r\n"))
                                      if k.lower() == b"content-length"))
                    self.requests.append((head, f.read(length)))
                    data, piece, close = self.answers.pop(0)
                    for i in range(0, len(data), piece or max(1, len(data))):
                        conn.sendall(data[i:i + (piece or len(data))])
                        if piece:
                            time.sleep(0.0005)
                    if close:
                        break

    def close(self):
        self.sock.close()


@pytest.fixture
def script():
    made = []

    def make(*answers):
        s = Script(answers)
        made.append(s)
        return s, QueryTransport(f"http://127.0.0.1:{s.port}/base/", {"Authorization": "Bearer t"}, 5.0)

    yield make
    for s in made:
        s.close()


def ok(body: bytes, extra: str = "") -> bytes:
    return (f"HTTP/1.1 200 OK\r\nContent-Length: {len(body)}\r\nX-Count: 2\r\n{extra}\r\n").encode() + body


def test_a_request_is_its_head_and_its_rows(script, rng):
    """Request line under the URL's path, Host with the port, the length, the client's and
    the call's headers; a 2.4 MB body arrives byte for byte (sent in one sendmsg call,
    possibly in parts)."""
    s, t = script((ok(b"abc"), None, False))
    rows = rng.random((100_000, 6)).astype("<f4")
    t.post("/v1/materials/m/eval?cosine=true", memoryview(rows).cast("B"), {"Content-Type": "application/octet-stream"})
    head, body = s.requests[0]
    lines = head.decode("latin-1").split("\r\n")
    assert lines[0] == "POST /base/v1/materials/m/eval?cosine=true HTTP/1.1"
    fields = {k.lower(): v.strip() for k, _, v in (ln.partition(":") for ln in lines[1:] if ln)}
    assert fields == {"host": f"127.0.0.1:{s.port}", "content-length": str(rows.nbytes),
                      "authorization": "Bearer t", "content-type": "application/octet-stream"}
    assert body == rows.tobytes()


@pytest.mark.parametrize("piece", [None, 1, 7])
def test_an_answer_with_a_length_is_read_into_the_callers_buffer(script, piece):
    payload = bytes(range(256)) * (4 if piece == 1 else 40)
    s, t = script((ok(payload, "Server: x\r\nx-channels:  3 \r\n"), piece, False),
                  (b"HTTP/1.1 404 Not Found\r\nContent-Length: 18\r\n\r\n{\"detail\":\"nope\"}\n", piece, False))
    seen = {}
    out = bytearray(len(payload))

    def into(headers, length):
        seen.update(headers=headers, length=length)
        return out

    status, headers, content = t.post("/q", b"x" * 10, {}, into)
    assert (status, content) == (200, None) and bytes(out) == payload
    assert seen["length"] == len(payload) and headers["x-channels"] == "3" and headers["server"] == "x"
    status, headers, content = t.post("/q", b"", {}, into)  # an error: read whole, not into the buffer
    assert status == 404 and content == b'{"detail":"nope"}\n'
    assert s.connections == 1  # kept alive


@pytest.mark.parametrize("piece", [None, 1])
def test_a_chunked_answer_with_extensions_and_trailers(script, piece):
    chunked = (b"HTTP/1.1 200 OK\r\nTransfer-Encoding: chunked\r\n\r\n"
               b"5;ext=1\r\nhello\r\n1A\r\n" + b"z" * 26 + b"\r\n0\r\nTrailer: yes\r\n\r\n")
    s, t = script((chunked, piece, False), (ok(b"next"), None, False))
    status, _, content = t.post("/q", b"", {}, lambda h, n: pytest.fail("a chunked answer has no length"))
    assert (status, content) == (200, b"hello" + b"z" * 26)
    assert t.post("/q", b"", {})[2] == b"next" and s.connections == 1


def test_interim_answers_are_skipped(script):
    s, t = script((b"HTTP/1.1 100 Continue\r\n\r\nHTTP/1.1 103 Early Hints\r\nLink: </a>\r\n\r\n" + ok(b"done"), 3, False))
    assert t.post("/q", b"1", {})[::2] == (200, b"done")


def test_connection_close_http_1_0_and_close_delimited_answers_drop_the_connection(script):
    s, t = script((ok(b"a", "Connection: close\r\n"), None, True),
                  (b"HTTP/1.0 200 OK\r\nContent-Length: 1\r\n\r\nb", None, True),
                  (b"HTTP/1.0 200 OK\r\nConnection: keep-alive\r\nContent-Length: 1\r\n\r\nc", None, False),
                  (b"HTTP/1.1 200 OK\r\n\r\nuntil the end", 4, True),
                  (b"HTTP/1.1 204 No Content\r\n\r\n", None, False),
                  (ok(b"f"), None, False))
    got = [t.post("/q", b"", {})[2] for _ in range(6)]
    assert got == [b"a", b"b", b"c", b"until the end", b"", b"f"]
    assert s.connections == 4  # new after each closing answer; kept after keep-alive 1.0 and 204


@pytest.mark.parametrize("answer,message", [
    (b"HTTP/1.1 2000 OK\r\n\r\n", "status line"),
    (b"SMTP 200 OK\r\n\r\n", "status line"),
    (b"HTTP/1.1 200 OK\r\nno colon\r\n\r\n", "header line"),
    (b"HTTP/1.1 200 OK\r\nContent-Length: 1x\r\n\r\n", "Content-Length"),
    (b"HTTP/1.1 200 OK\r\nTransfer-Encoding: chunked\r\n\r\nzz\r\n", "chunk size"),
    (b"HTTP/1.1 200 OK\r\nTransfer-Encoding: chunked\r\n\r\n2\r\nabc\r\n0\r\n\r\n", "longer than its size"),
    (b"HTTP/1.1 200 OK\r\nContent-Length: 10\r\n\r\nabc", "closed the connection 3 bytes into a body of 10"),
    (b"HTTP/1.1 200 OK\r\nContent-Le", "closed the connection before"),
    (b"HTTP/1.1 200 OK\r\nX: " + b"a" * HEAD_LIMIT + b"\r\n\r\n", "longer than"),
])
def test_answers_that_are_not_http_or_stop_short_are_protocol_errors(script, answer, message):
    s, t = script((answer, None, True), (ok(b"fine"), None, False))
    with pytest.raises(ProtocolError, match=message) as e:
        t.post("/q", b"", {})
    assert isinstance(e.value, ConnectionError)  # what the client retries after
    assert t.post("/q", b"", {})[2] == b"fine" and s.connections == 2  # on a new connection


def test_no_answer_times_out(script):
    s = Script([])  # accepts, never answers
    t = QueryTransport(f"http://127.0.0.1:{s.port}", {}, 0.3)
    t0 = time.perf_counter()
    with pytest.raises(TimeoutError):
        t.post("/q", b"", {})
    assert time.perf_counter() - t0 < 3
    s.close()


def test_urls_other_than_http_are_refused():
    for url in ("ftp://h", "http://", "h:1"):
        with pytest.raises(ValueError, match="expected http"):
            QueryTransport(url, {}, 1.0)


def test_a_retried_request_of_a_split_batch_resends_its_own_rows(rng):
    """The client packs request k + 1 while request k is answered; when k's answer fails
    and k is sent again, its rows are still k's (two sets of packing arrays in turn)."""
    from brdf_client import Client

    def pdf_answer(n):
        return (f"HTTP/1.1 200 OK\r\nContent-Length: {4 * n}\r\nX-Count: {n}\r\nX-Channels: 1\r\n\r\n").encode() \
            + np.arange(n, dtype="<f4").tobytes()

    s = Script([(pdf_answer(100), None, False), (b"", None, True),  # the second: no answer
                (pdf_answer(100), None, False), (pdf_answer(100), None, False)])
    wi, wo = rng.random((300, 3)), rng.random((300, 3))
    with Client(f"http://127.0.0.1:{s.port}", chunk_rows=100, concurrency=1) as c:
        p = c.pdf("m", wi, wo)
    s.close()
    sent = [body for _, body in s.requests]
    rows = np.concatenate([wi, wo], axis=1).astype("<f4")
    assert sent == [rows[:100].tobytes(), rows[100:200].tobytes(), rows[100:200].tobytes(), rows[200:].tobytes()]
    np.testing.assert_array_equal(p, np.tile(np.arange(100, dtype="<f4"), 3))


def test_https_sends_the_same_request_and_reads_the_answer(tmp_path, rng, monkeypatch):
    """Over TLS the request is sent in two writes (no sendmsg on TLS sockets); the server
    gets the same bytes and the answer is read as over plain TCP."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl is needed to make a test certificate")
    key, cert = tmp_path / "key.pem", tmp_path / "cert.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out",
                    str(cert), "-days", "1", "-subj", "/CN=127.0.0.1", "-addext", "subjectAltName=IP:127.0.0.1"],
                   check=True, capture_output=True)
    server_tls = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    server_tls.load_cert_chain(cert, key)
    client_tls = ssl.create_default_context(cafile=str(cert))
    monkeypatch.setattr(ssl, "create_default_context", lambda: client_tls)
    payload = bytes(range(256)) * 300
    s = Script([(ok(payload), None, False), (ok(b"again"), 5, False)], tls=server_tls)
    t = QueryTransport(f"https://127.0.0.1:{s.port}", {}, 5.0)
    rows = rng.random((50_000, 6)).astype("<f4")
    out = bytearray(len(payload))
    assert t.post("/q", memoryview(rows).cast("B"), {}, lambda h, n: out)[::2] == (200, None)
    assert bytes(out) == payload and s.requests[0][1] == rows.tobytes()
    assert t.post("/q", b"", {})[2] == b"again" and s.connections == 1
    assert isinstance(t._local.conn.sock, ssl.SSLSocket) and not t._local.conn.vectored
    t.close()
    s.close()
