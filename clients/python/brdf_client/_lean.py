"""A lean keep-alive HTTP/1.1 transport for the blocking client's query calls.

eval, pdf and sample are what a renderer sends thousands of times, and a large batch is a
megabyte or more each way. Through httpx one small request costs about a millisecond of
client CPU; through ``http.client`` a tenth of that, but a 65,536-pair query still cost
0.8 ms of client CPU, a third of it ``http.client``'s own work (its header parsing goes
through the ``email`` package). Here a request is its head and its rows sent in one
``sendmsg`` (no copy of the rows), and an answer's head is parsed from one buffer and its
body read straight into the caller's array: 0.5 ms of client CPU for the same query,
measured on the same machine.

What it reads is HTTP/1.1 (RFC 9112) as a server or a proxy in front of it may send it:
a body delimited by ``Content-Length``, chunked, or by the connection closing;
interim 1xx answers skipped; ``Connection: close`` and HTTP/1.0 honoured. One connection
per thread, reused while the server keeps it open, with ``TCP_NODELAY`` so that a small
request leaves at once. Requests go to the service directly (no proxy from the
environment, unlike the httpx calls).
"""

from __future__ import annotations

import socket
import ssl
import threading
from urllib.parse import urlsplit


class ProtocolError(ConnectionError):
    """An answer that is not HTTP/1.1 as expected, or that stops short; the connection is
    dropped and the query may be sent again (queries are pure)."""


#: failures after which a query is sent again on a fresh connection
RETRYABLE = (ConnectionError,)
#: largest answer head read (status line and headers)
HEAD_LIMIT = 1 << 16
#: answers without a body whatever their headers say (RFC 9110, 6.4.1)
_NO_BODY = (204, 304)


class _Connection:
    """One kept-alive connection and the bytes read past the last answer."""

    def __init__(self, host: str, port: int, timeout: float, tls: ssl.SSLContext | None):
        sock = socket.create_connection((host, port), timeout=timeout)
        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            if tls is not None:
                sock = tls.wrap_socket(sock, server_hostname=host)
        except BaseException:
            sock.close()
            raise
        self.sock = sock
        self.vectored = tls is None  # sendmsg is for plain sockets
        self.buf = bytearray(HEAD_LIMIT)
        self.view = memoryview(self.buf)
        self.start = self.end = 0  # buf[start:end]: read, not yet used

    def close(self) -> None:
        self.sock.close()

    # -- sending ------------------------------------------------------------------------
    def send(self, head: bytes, body) -> None:
        body = memoryview(body).cast("B")
        if not self.vectored:
            self.sock.sendall(head)
            self.sock.sendall(body)
            return
        parts = [memoryview(head), body]
        while parts:
            sent = self.sock.sendmsg(parts)
            while parts and sent >= len(parts[0]):
                sent -= len(parts[0])
                parts.pop(0)
            if parts:
                parts[0] = parts[0][sent:]

    # -- reading ------------------------------------------------------------------------
    def _fill(self) -> None:
        """Read more bytes into the buffer (moving what is unread to its start first)."""
        if self.start:
            held = self.end - self.start
            self.buf[:held] = self.buf[self.start:self.end]
            self.start, self.end = 0, held
        if self.end == len(self.buf):
            raise ProtocolError(f"answer head or chunk line longer than {HEAD_LIMIT} bytes")
        k = self.sock.recv_into(self.view[self.end:])
        if not k:
            raise ProtocolError("the server closed the connection before the answer was complete")
        self.end += k

    def _until(self, marker: bytes) -> bytes:
        """The bytes up to ``marker`` (consumed with it)."""
        while True:
            i = self.buf.find(marker, self.start, self.end)
            if i >= 0:
                line = bytes(self.view[self.start:i])
                self.start = i + len(marker)
                return line
            self._fill()

    def head(self) -> tuple[int, bool, dict[str, str]]:
        """(status, HTTP/1.1 or later, lower-case headers) of the next final answer."""
        while True:
            lines = self._until(b"\r\n\r\n").split(b"\r\n")
            version, _, rest = lines[0].partition(b" ")
            code = rest[:3]
            if not (version.startswith(b"HTTP/") and len(code) == 3 and code.isdigit() and rest[3:4] in (b"", b" ")):
                raise ProtocolError(f"not an HTTP status line: {lines[0][:80]!r}")
            headers = {}
            for line in lines[1:]:
                name, sep, value = line.partition(b":")
                if not sep or not name or name != name.strip():
                    raise ProtocolError(f"malformed answer header line: {line[:80]!r}")
                headers[name.decode("latin-1").lower()] = value.strip().decode("latin-1")
            status = int(code)
            if 100 <= status < 200:  # interim (100 Continue, 103 Early Hints): the final one follows
                continue
            return status, version != b"HTTP/1.0", headers

    def read_into(self, view: memoryview) -> None:
        """Fill ``view`` with the next body bytes."""
        held = min(self.end - self.start, len(view))
        view[:held] = self.view[self.start:self.start + held]
        self.start += held
        got = held
        while got < len(view):
            k = self.sock.recv_into(view[got:])
            if not k:
                raise ProtocolError(f"the server closed the connection {got} bytes into a body of {len(view)}")
            got += k

    def read_chunked(self) -> bytes:
        parts = []
        while True:
            size = self._until(b"\r\n").split(b";", 1)[0].strip()
            try:
                n = int(size, 16)
            except ValueError:
                raise ProtocolError(f"malformed chunk size line: {size[:80]!r}") from None
            if n == 0:
                while self._until(b"\r\n"):  # trailer fields, up to the empty line
                    pass
                return b"".join(parts)
            chunk = bytearray(n)
            self.read_into(memoryview(chunk))
            parts.append(chunk)
            if self._until(b"\r\n"):
                raise ProtocolError("a chunk is longer than its size line says")

    def read_to_close(self) -> bytes:
        parts = [bytes(self.view[self.start:self.end])]
        self.start = self.end = 0
        while True:
            data = self.sock.recv(1 << 16)
            if not data:
                return b"".join(parts)
            parts.append(data)


class QueryTransport:
    """POST bodies to ``url`` + path on a per-thread kept-alive connection."""

    def __init__(self, url: str, headers: dict[str, str], timeout: float):
        parts = urlsplit(url)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise ValueError(f"url {url!r}: expected http://host[:port] or https://host[:port]")
        self._tls = ssl.create_default_context() if parts.scheme == "https" else None
        self._host = parts.hostname
        self._port = parts.port or (443 if self._tls else 80)
        self._prefix = parts.path.rstrip("/")
        host = f"[{self._host}]" if ":" in self._host else self._host
        self._authority = host if parts.port is None else f"{host}:{self._port}"
        self._headers = dict(headers)
        self._timeout = timeout
        self._local = threading.local()
        self._open: set = set()
        self._lock = threading.Lock()

    def _connection(self) -> _Connection:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = _Connection(self._host, self._port, self._timeout, self._tls)
            self._local.conn = conn
            with self._lock:
                self._open.add(conn)
        return conn

    def _drop(self, conn) -> None:
        conn.close()
        self._local.conn = None
        with self._lock:
            self._open.discard(conn)

    def _head(self, path: str, length: int, headers: dict[str, str]) -> bytes:
        lines = [f"POST {self._prefix}{path} HTTP/1.1", f"Host: {self._authority}", f"Content-Length: {length}"]
        lines += [f"{k}: {v}" for k, v in {**self._headers, **headers}.items()]
        return ("\r\n".join(lines) + "\r\n\r\n").encode("latin-1")

    def post(self, path: str, body, headers: dict[str, str], into=None, sent=None):
        """(status, lower-case headers, content) of one POST; raises ``RETRYABLE`` errors
        (or ``TimeoutError``) with the connection dropped.

        ``into(headers, length)``, when given, returns the writable buffer a successful
        answer's body is read into (content is then None); it may raise to refuse the
        answer. ``sent()``, when given, is called once the request has been handed to the
        socket, before the answer is awaited (the caller's work meanwhile).
        """
        body = memoryview(body).cast("B")
        conn = self._connection()
        try:
            conn.send(self._head(path, len(body), headers), body)
            if sent is not None:
                sent()
            status, keep_alive, answer_headers = conn.head()
            connection = answer_headers.get("connection", "").lower()
            keep_alive = ("keep-alive" in connection) if not keep_alive else ("close" not in connection)
            content = None
            length = answer_headers.get("content-length")
            if status in _NO_BODY:
                content = b""
            elif "chunked" in answer_headers.get("transfer-encoding", "").lower():
                content = conn.read_chunked()
            elif length is not None:
                if not length.isdigit():
                    raise ProtocolError(f"malformed Content-Length: {length[:40]!r}")
                n = int(length)
                if into is not None and status == 200:
                    conn.read_into(memoryview(into(answer_headers, n)).cast("B"))
                else:
                    data = bytearray(n)
                    conn.read_into(memoryview(data))
                    content = bytes(data)
            else:  # delimited by the connection closing
                content = conn.read_to_close()
                keep_alive = False
        except BaseException:
            self._drop(conn)
            raise
        if not keep_alive:
            self._drop(conn)
        return status, answer_headers, content

    def close(self) -> None:
        with self._lock:
            conns, self._open = list(self._open), set()
        for conn in conns:
            conn.close()
