"""The blocking client."""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor
from urllib.parse import urlencode

import httpx

from . import _common as common
from . import wire
from ._lean import RETRYABLE, QueryTransport
from .errors import TransportError, from_answer

#: errors after which a request is sent again (connection refused or dropped)
_RETRYABLE = (httpx.ConnectError, httpx.ConnectTimeout, httpx.RemoteProtocolError, httpx.ReadError,
              httpx.WriteError)


class Client:
    """Blocking client: queries on a lean kept-alive connection per thread
    (:mod:`brdf_client._lean`), catalog calls on one reused httpx connection pool.

    Parameters
    ----------
    url : base URL of the service, e.g. ``http://127.0.0.1:8000``.
    token : bearer token for writes (``BRDF_API_TOKEN`` of the server).
    timeout : seconds for connect / read / write of one request.
    retries : extra attempts after a connection error (with a short backoff).
    chunk_rows : batches larger than this are split into several requests.
    concurrency : requests of one split batch in flight at a time, each on its own
        connection, so that packing, transport and the server's work of consecutive
        requests overlap (1: one after another).
    """

    def __init__(self, url: str, token: str | None = None, timeout: float = 60.0, retries: int = common.RETRIES,
                 chunk_rows: int = wire.DEFAULT_CHUNK, concurrency: int = 2):
        if int(chunk_rows) < 1 or int(concurrency) < 1:
            raise ValueError(f"chunk_rows ({chunk_rows}) and concurrency ({concurrency}) must be at least 1")
        self.retries, self.chunk_rows, self.concurrency = int(retries), int(chunk_rows), int(concurrency)
        self._http = httpx.Client(base_url=url.rstrip("/"), headers=common.headers(token), timeout=timeout)
        self._queries = QueryTransport(url.rstrip("/"), common.headers(token), timeout)
        self._pool: ThreadPoolExecutor | None = None
        self._pool_lock = threading.Lock()

    def close(self) -> None:
        with self._pool_lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True)
        self._queries.close()
        self._http.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _request(self, method: str, path: str, retry_all: bool = True, **kw) -> httpx.Response:
        attempt = 0
        while True:
            try:
                return common.check(self._http.request(method, path, **kw))
            except _RETRYABLE as e:
                retryable = retry_all or isinstance(e, (httpx.ConnectError, httpx.ConnectTimeout))
                if not retryable or attempt >= self.retries:
                    raise TransportError(f"{method} {path}: {e!r}") from e
                time.sleep(common.BACKOFF_S * 2**attempt)
                attempt += 1

    def _post_rows(self, path: str, body, into=None, sent=None):
        """One binary query on the lean transport, retried after connection errors;
        ``sent()`` is called once the request has left (see ``QueryTransport.post``)."""
        attempt = 0
        while True:
            try:
                status, headers, content = self._queries.post(path, body, {"Content-Type": wire.MEDIA_TYPE},
                                                              into, sent)
                break
            except TimeoutError as e:
                raise TransportError(f"POST {path}: {e!r}") from e
            except (RETRYABLE + (OSError,)) as e:
                if attempt >= self.retries:
                    raise TransportError(f"POST {path}: {e!r}") from e
                time.sleep(common.BACKOFF_S * 2**attempt)
                attempt += 1
        if status >= 400:
            raise from_answer(status, content, "POST", path.split("?")[0])
        return headers, content

    def _query(self, op: str, material: str, a, b, params=None):
        a, b, n = common.query_sides(op, a, b)
        path = common.query_path(material, op) + (f"?{urlencode(params)}" if params else "")
        answer = wire.Answer(op, n)
        spans = wire.spans(n, self.chunk_rows)
        lanes = min(self.concurrency, len(spans))
        stop = threading.Event()  # set by a lane that failed: the others send no more

        def lane(k: int) -> None:
            """Spans k, k + lanes, ... one after another on this thread's connection, each
            packed while the server works on the one before (into two sets of packing
            arrays in turn, reused by the lane's requests: a request sent again after a
            failed answer still finds its rows)."""
            mine = spans[k::lanes]
            scratch = (wire.Scratch(), wire.Scratch())
            rows = wire.pack_span(a, b, *mine[0], scratch[0])
            for j, span in enumerate(mine):
                ahead = []

                def pack_next(j=j):
                    if j + 1 < len(mine) and not ahead:
                        ahead.append(wire.pack_span(a, b, *mine[j + 1], scratch[(j + 1) % 2]))

                if stop.is_set():
                    return
                try:
                    headers, content = self._post_rows(path, memoryview(rows).cast("B"),  # no copy
                                                       lambda h, length, span=span: answer.slot(span, h, length),
                                                       pack_next)
                except BaseException:
                    stop.set()
                    raise
                if content is not None:  # a 200 without a length: read whole, then placed
                    answer.slot(span, headers, len(content))[:] = content
                pack_next()  # if the request went out without calling it
                rows = ahead[0] if ahead else None

        if lanes == 1:
            lane(0)
        else:
            futures = [self._executor().submit(lane, k) for k in range(lanes)]
            try:
                for f in futures:
                    f.result()
            finally:
                stop.set()  # after an error, the requests not yet sent are not sent
        return wire.finish(op, answer.rows)

    def _executor(self) -> ThreadPoolExecutor:
        with self._pool_lock:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(self.concurrency, thread_name_prefix="brdf-client")
            return self._pool

    # -- queries (binary transport) ----------------------------------------------------
    def eval(self, material: str, wi, wo, cosine: bool = False):
        """f_r(wi, wo), (N, C) float32 in 1/sr (times cos theta_i when ``cosine``)."""
        return self._query("eval", material, wi, wo, {"cosine": "true"} if cosine else None)

    def pdf(self, material: str, wi, wo):
        """Solid-angle density of sampling ``wi`` given ``wo``, (N,) float32."""
        return self._query("pdf", material, wi, wo)

    def sample(self, material: str, wo, u) -> wire.Sample:
        """Importance-sample ``wi`` for each ``wo`` from uniforms ``u`` (N, 3)."""
        return self._query("sample", material, wo, u)

    # -- catalog ------------------------------------------------------------------------
    def health(self) -> dict:
        return self._request("GET", "/healthz").json()

    def models(self) -> list[dict]:
        return self._request("GET", "/v1/models").json()

    def materials(self) -> list[dict]:
        return self._request("GET", "/v1/materials").json()

    def material(self, material: str) -> dict:
        return self._request("GET", f"/v1/materials/{common.quote(material)}").json()

    def create(self, material_id: str, spec: dict | None = None, file=None, filename: str | None = None,
               description: str = "") -> dict:
        """Create a material from a ``spec``, or from a ``file`` (path, bytes or binary file)."""
        kw = common.create_request(material_id, spec, file, filename, description)
        return self._request("POST", "/v1/materials", retry_all=False, **kw).json()

    def delete(self, material_id: str) -> None:
        self._request("DELETE", f"/v1/materials/{common.quote(material_id)}", retry_all=False)

    def scene(self, materials, needs=("eval", "sample", "pdf"), channels="rgb") -> dict:
        """Prepare exactly these materials for these operations; returns the server's report."""
        return self._request("POST", "/v1/scenes", json=common.scene_body(materials, needs, channels)).json()

    def table(self, material: str, format: str = "exr", shape=None, path=None) -> bytes:
        """The material as a table file (``exr`` or ``merl``); written to ``path`` if given."""
        data = self._request("GET", f"/v1/materials/{common.quote(material)}/table",
                             params=common.table_params(format, shape)).content
        if path is not None:
            with open(path, "wb") as fh:
                fh.write(data)
        return data
