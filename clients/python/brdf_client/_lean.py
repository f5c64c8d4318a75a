"""A lean keep-alive HTTP/1.1 transport for the blocking client's query calls.

eval, pdf and sample are what a renderer sends thousands of times: through httpx one small
request costs about a millisecond of client CPU, through ``http.client`` a tenth of that.
One connection per thread (``http.client`` connections are not thread-safe), reused while
the server keeps it open, with ``TCP_NODELAY`` so a small request leaves at once. Requests
go to the service directly (no proxy from the environment, unlike the httpx calls).
"""

from __future__ import annotations

import http.client
import socket
import threading
from urllib.parse import urlsplit

#: failures after which a query is sent again on a fresh connection (queries are pure)
RETRYABLE = (ConnectionError, http.client.HTTPException, BrokenPipeError)


class _NoDelay:
    def connect(self):
        super().connect()
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


class _HTTP(_NoDelay, http.client.HTTPConnection):
    pass


class _HTTPS(_NoDelay, http.client.HTTPSConnection):
    pass


class QueryTransport:
    """POST bodies to ``url`` + path on a per-thread kept-alive connection."""

    def __init__(self, url: str, headers: dict[str, str], timeout: float):
        parts = urlsplit(url)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise ValueError(f"url {url!r}: expected http://host[:port] or https://host[:port]")
        self._cls = _HTTPS if parts.scheme == "https" else _HTTP
        self._host, self._port = parts.hostname, parts.port
        self._prefix = parts.path.rstrip("/")
        self._headers = dict(headers)
        self._timeout = timeout
        self._local = threading.local()
        self._open: set = set()
        self._lock = threading.Lock()

    def _connection(self):
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = self._cls(self._host, self._port, timeout=self._timeout)
            self._local.conn = conn
            with self._lock:
                self._open.add(conn)
        return conn

    def _drop(self, conn) -> None:
        conn.close()
        self._local.conn = None
        with self._lock:
            self._open.discard(conn)

    def post(self, path: str, body: bytes, headers: dict[str, str], into=None):
        """(status, lower-case headers, content) of one POST; raises ``RETRYABLE`` errors
        (or ``TimeoutError``) with the connection dropped.

        ``into(headers, length)``, when given, returns the writable buffer a successful
        answer's body is read into (content is then None); it may raise to refuse the
        answer.
        """
        conn = self._connection()
        try:
            conn.request("POST", self._prefix + path, body=body, headers={**self._headers, **headers})
            r = conn.getresponse()
            answer_headers = {k.lower(): v for k, v in r.getheaders()}
            if into is not None and r.status == 200 and r.length is not None:
                _read_into(r, into(answer_headers, r.length))
                content = None
            else:
                content = r.read()
        except BaseException:
            self._drop(conn)
            raise
        if r.will_close:
            self._drop(conn)
        return r.status, answer_headers, content

    def close(self) -> None:
        with self._lock:
            conns, self._open = list(self._open), set()
        for conn in conns:
            conn.close()


def _read_into(response, view: memoryview) -> None:
    """Fill ``view`` from the response body (which holds exactly its length)."""
    got = 0
    while got < len(view):
        k = response.readinto(view[got:])
        if not k:
            raise http.client.IncompleteRead(bytes(view[:got]), len(view) - got)
        got += k
