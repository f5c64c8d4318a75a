"""The blocking client."""

from __future__ import annotations

import time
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
    """

    def __init__(self, url: str, token: str | None = None, timeout: float = 60.0, retries: int = common.RETRIES,
                 chunk_rows: int = wire.DEFAULT_CHUNK):
        self.retries, self.chunk_rows = int(retries), int(chunk_rows)
        self._http = httpx.Client(base_url=url.rstrip("/"), headers=common.headers(token), timeout=timeout)
        self._queries = QueryTransport(url.rstrip("/"), common.headers(token), timeout)

    def close(self) -> None:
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

    def _post_rows(self, path: str, body):
        """One binary query on the lean transport, retried after connection errors."""
        attempt = 0
        while True:
            try:
                status, headers, content = self._queries.post(path, body, {"Content-Type": wire.MEDIA_TYPE})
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
        rows = common.query_rows(op, a, b)
        path = common.query_path(material, op) + (f"?{urlencode(params)}" if params else "")
        parts = []
        for chunk in wire.chunks(rows, self.chunk_rows) if len(rows) else [rows]:
            headers, content = self._post_rows(path, memoryview(chunk).cast("B"))  # no copy
            parts.append(wire.unpack(op, content, headers, len(chunk)))
        return wire.finish(op, wire.join(parts))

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
