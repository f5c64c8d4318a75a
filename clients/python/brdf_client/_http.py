"""The one HTTP stack of both clients: a urllib3 pool manager per client, and one request
sent, read and (after connection errors) sent again.

urllib3 keeps connections alive in its pools; the environment's proxy settings
(``HTTP_PROXY``, ``HTTPS_PROXY``, ``ALL_PROXY``, ``NO_PROXY``, read by
:func:`urllib.request.getproxies` and :func:`urllib.request.proxy_bypass`) choose a
:class:`urllib3.ProxyManager`, and TLS verifies against :func:`ssl.create_default_context`'s
certificates, which OpenSSL takes from ``SSL_CERT_FILE`` / ``SSL_CERT_DIR`` when set.
urllib3's own retries and redirects are off: the retry policy is :func:`backoff`'s, and an
answer is read by :class:`~brdf_client._common.Reading`, which refuses what it should not
take. An answer not read to its end closes its connection, which is then not reused.
"""

from __future__ import annotations

import ssl
import time
import urllib.request
from http.client import HTTPException
from urllib.parse import urlencode, urlsplit

import urllib3
from urllib3 import exceptions as u3

from . import _common as common
from .errors import ProtocolError, TransportError

#: urllib3 errors after which any request is sent again: no connection was made
_REFUSED = (u3.NewConnectionError, u3.ConnectTimeoutError, u3.ProxyError)
#: and after which a query (pure) is: the connection dropped before the answer was whole,
#: as a kept-alive connection the server has closed does
_DROPPED = (u3.ProtocolError,)
#: urllib3 errors that are the server's breach of HTTP/1.1
_MALFORMED = (u3.InvalidHeader, u3.HeaderParsingError)
#: connections kept alive at least (more when a client's concurrency asks for more), so
#: that a client called from several threads of its own keeps them too
KEEP_ALIVE = 10


def pool_manager(url: str, connections: int) -> urllib3.PoolManager:
    """The pool manager for requests to ``url``: through the proxy the environment names
    for its scheme (or ``ALL_PROXY``) unless ``NO_PROXY`` exempts its host; up to
    ``connections`` (at least :data:`KEEP_ALIVE`) connections kept alive."""
    parts = urlsplit(url)
    kw = {"maxsize": max(connections, KEEP_ALIVE), "retries": False}
    if parts.scheme == "https":  # one context for the pool's connections (reading the certificates once)
        kw["ssl_context"] = ssl.create_default_context()
    proxies = urllib.request.getproxies()
    proxy = proxies.get(parts.scheme) or proxies.get("all")
    if not proxy or urllib.request.proxy_bypass(parts.netloc):
        return urllib3.PoolManager(**kw)
    if proxy.lower().startswith("socks"):
        from urllib3.contrib.socks import SOCKSProxyManager  # needs PySocks

        return SOCKSProxyManager(proxy, **kw)
    return urllib3.ProxyManager(proxy, **kw)


def backoff(error: urllib3.exceptions.HTTPError, attempt: int, retries: int, retry_all: bool, method: str,
            path: str) -> float:
    """Seconds to wait before sending a request again after urllib3's ``error`` on attempt
    ``attempt`` (0 first); raises the client's error when it is not sent again."""
    again = isinstance(error, _REFUSED) or (retry_all and isinstance(error, _DROPPED))
    if again and attempt < retries:
        return common.BACKOFF_S * 2**attempt
    cause = error.args[-1] if error.args else None
    breach = isinstance(error, _MALFORMED) or (isinstance(error, u3.ProtocolError) and isinstance(cause, HTTPException))
    raise (ProtocolError if breach else TransportError)(f"{method} {path}: {error!r}") from error


class HTTP:
    """Requests to one base URL, each sent and read in the calling thread (the async
    client calls it from worker threads)."""

    def __init__(self, url: str, token: str | None, timeout: float, retries: int, connections: int,
                 answer_limit: int = common.ANSWER_LIMIT):
        self.base, self.retries, self.answer_limit = common.base_url(url), int(retries), int(answer_limit)
        self.headers = common.headers(token)
        self.timeout = urllib3.Timeout(connect=timeout, read=timeout)
        self.manager = pool_manager(self.base, connections)

    def close(self) -> None:
        self.manager.clear()

    def request(self, method: str, path: str, reading=common.Reading, retry_all: bool = True, body=None,
                params=None, headers=None) -> bytes:
        """Send one request, again after connection errors (``body()`` makes its content
        for each attempt: bytes, or an iterable of them framed by the ``Content-Length``
        of ``headers``), and read its answer through ``reading(response, method, path)``."""
        url = self.base + path + (f"?{urlencode(params)}" if params else "")
        fields = {**self.headers, **(headers or {})}
        attempt = 0
        while True:
            try:
                response = self.manager.urlopen(method, url, body=None if body is None else body(), headers=fields,
                                                timeout=self.timeout, retries=False, redirect=False,
                                                preload_content=False, decode_content=False)
                try:
                    return reading(response, method, path, limit=self.answer_limit).read(response)
                except BaseException:
                    response.close()  # with its connection: what is left unread is never read as an answer
                    raise
                finally:
                    response.release_conn()
            except urllib3.exceptions.HTTPError as e:
                time.sleep(backoff(e, attempt, self.retries, retry_all, method, path))
                attempt += 1
