"""The blocking client."""

from __future__ import annotations

import json
import threading
from concurrent.futures import ThreadPoolExecutor
from functools import partial

import numpy as np

from . import _common as common
from . import wire
from ._http import HTTP


class Client:
    """Blocking client on one urllib3 pool manager (kept-alive connections, proxies from
    the environment).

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
    max_answer_mb : most MiB of an answer other than a query's (the catalog, a table
        file; 256, the server's default bound): a larger one is a ProtocolError, refused
        before its body is read when its length is declared. A query's answer must be
        exactly the rows asked for.
    """

    def __init__(self, url: str, token: str | None = None, timeout: float = 60.0, retries: int = common.RETRIES,
                 chunk_rows: int = wire.DEFAULT_CHUNK, concurrency: int = 2,
                 max_answer_mb: float = common.ANSWER_LIMIT / (1 << 20)):
        if int(chunk_rows) < 1 or int(concurrency) < 1:
            raise ValueError(f"chunk_rows ({chunk_rows}) and concurrency ({concurrency}) must be at least 1")
        self.chunk_rows, self.concurrency = int(chunk_rows), int(concurrency)
        self._http = HTTP(url, token, timeout, retries, self.concurrency, common.answer_limit(max_answer_mb))
        self._pool: ThreadPoolExecutor | None = None
        self._pool_lock = threading.Lock()

    def close(self) -> None:
        with self._pool_lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True)
        self._http.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _query(self, op: str, material: str, a, b, params=None):
        a, b, n = common.query_sides(op, a, b)
        path = common.query_path(material, op)
        answer = wire.Answer(op, n)
        spans = wire.spans(n, self.chunk_rows)
        lanes = min(self.concurrency, len(spans))
        stop = threading.Event()  # set by a lane that failed: the others send no more

        def lane(k: int) -> None:
            """Spans k, k + lanes, ... one after another, each packed while the server works
            on the one before (into two arrays in turn, reused by the lane's requests: a
            request sent again after a failed answer still finds its rows)."""
            mine = spans[k::lanes]
            memory = [np.empty((mine[0][1] - mine[0][0], 6), dtype="<f4") for _ in mine[:2]]
            rows = wire.pack_span(a, b, *mine[0], memory[0])
            for j, span in enumerate(mine):
                ahead = []

                def pack_next(j=j):
                    if j + 1 < len(mine) and not ahead:
                        ahead.append(wire.pack_span(a, b, *mine[j + 1], memory[(j + 1) % 2]))

                def body(rows=rows, pack_next=pack_next):
                    yield wire.as_bytes(rows)  # no copy of ours
                    pack_next()  # resumed once urllib3 has written the rows, before the answer is read

                if stop.is_set():
                    return
                try:
                    self._http.request("POST", path, partial(common.Reading, slot=partial(answer.slot, span)),
                                   body=body, params=params, headers=common.rows_headers(len(rows)))
                except BaseException:
                    stop.set()
                    raise
                pack_next()  # if the request went out without reading its body to the end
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

    def eval_pdf(self, material: str, wi, wo, cosine: bool = False):
        """``(f, pdf)``: :meth:`eval` (with ``cosine`` as there) and :meth:`pdf` of the same
        pairs in one round trip, as a renderer doing multiple importance sampling wants them."""
        return self._query("eval_pdf", material, wi, wo, {"cosine": "true"} if cosine else None)

    def sample(self, material: str, wo, u) -> wire.Sample:
        """Importance-sample ``wi`` for each ``wo`` from uniforms ``u`` (N, 3)."""
        return self._query("sample", material, wo, u)

    # -- catalog ------------------------------------------------------------------------
    def health(self) -> dict:
        return json.loads(self._http.request("GET", "/healthz"))

    def models(self) -> list[dict]:
        return json.loads(self._http.request("GET", "/v1/models"))

    def materials(self) -> list[dict]:
        return json.loads(self._http.request("GET", "/v1/materials"))

    def material(self, material: str) -> dict:
        return json.loads(self._http.request("GET", f"/v1/materials/{common.quote(material)}"))

    def create(self, material_id: str, spec: dict | None = None, file=None, filename: str | None = None,
               description: str = "") -> dict:
        """Create a material from a ``spec``, or from a ``file`` (path, bytes or binary file)."""
        kw = common.create_request(material_id, spec, file, filename, description)
        return json.loads(self._http.request("POST", "/v1/materials", retry_all=False, **kw))

    def delete(self, material_id: str) -> None:
        self._http.request("DELETE", f"/v1/materials/{common.quote(material_id)}", retry_all=False)

    def scene(self, materials, needs=("eval", "sample", "pdf"), channels="rgb") -> dict:
        """Prepare exactly these materials for these operations; returns the server's report."""
        return json.loads(self._http.request("POST", "/v1/scenes", **common.json_body(common.scene_body(materials, needs,
                                                                                                 channels))))

    def table(self, material: str, format: str = "exr", shape=None, path=None) -> bytes:
        """The material as a table file (``exr`` or ``merl``); written to ``path`` if given."""
        data = self._http.request("GET", f"/v1/materials/{common.quote(material)}/table",
                             params=common.table_params(format, shape))
        return common.write_table(data, path)
