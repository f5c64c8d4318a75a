"""The asyncio client: the methods of :class:`brdf_client.Client` as coroutines, each
request sent and read by the same blocking code in a worker thread
(:func:`asyncio.to_thread`), so that both clients have one HTTP stack."""

from __future__ import annotations

import asyncio
import json
from functools import partial

from . import _common as common
from . import wire
from ._http import HTTP


class AsyncClient:
    """Asynchronous client (``async with AsyncClient(url) as c: f = await c.eval(...)``)
    on one urllib3 pool manager; the parameters are :class:`brdf_client.Client`'s.

    At most ``concurrency`` requests are in flight at a time, each in a worker thread on
    its own kept-alive connection; the parts of a split batch are sent concurrently.
    """

    def __init__(self, url: str, token: str | None = None, timeout: float = 60.0, retries: int = common.RETRIES,
                 chunk_rows: int = wire.DEFAULT_CHUNK, concurrency: int = 4,
                 max_answer_mb: float = common.ANSWER_LIMIT / (1 << 20)):
        if int(chunk_rows) < 1 or int(concurrency) < 1:
            raise ValueError(f"chunk_rows ({chunk_rows}) and concurrency ({concurrency}) must be at least 1")
        self.chunk_rows = int(chunk_rows)
        self._limit = asyncio.Semaphore(int(concurrency))
        self._http = HTTP(url, token, timeout, retries, int(concurrency), common.answer_limit(max_answer_mb))

    async def aclose(self) -> None:
        self._http.close()

    async def __aenter__(self):
        return self

    async def __aexit__(self, *exc):
        await self.aclose()

    async def _request(self, method: str, path: str, reading=common.Reading, retry_all: bool = True,
                       **kw) -> bytes:
        """:meth:`brdf_client._http.HTTP.request` in a worker thread, once a place among
        the ``concurrency`` in flight is free."""
        async with self._limit:
            return await asyncio.to_thread(self._http.request, method, path, reading, retry_all, **kw)

    async def _query(self, op: str, material: str, a, b, params=None):
        a, b, n = common.query_sides(op, a, b)
        path = common.query_path(material, op)
        answer = wire.Answer(op, n)

        async def one(span):  # packed in the worker thread, once the request may go
            await self._request("POST", path, partial(common.Reading, slot=partial(answer.slot, span)),
                                body=lambda: wire.as_bytes(wire.pack_span(a, b, *span)), params=params,
                                headers=common.rows_headers(span[1] - span[0]))

        await asyncio.gather(*(one(s) for s in wire.spans(n, self.chunk_rows)))
        return wire.finish(op, answer.rows)

    async def eval(self, material: str, wi, wo, cosine: bool = False):
        return await self._query("eval", material, wi, wo, {"cosine": "true"} if cosine else None)

    async def pdf(self, material: str, wi, wo):
        return await self._query("pdf", material, wi, wo)

    async def eval_pdf(self, material: str, wi, wo, cosine: bool = False):
        return await self._query("eval_pdf", material, wi, wo, {"cosine": "true"} if cosine else None)

    async def sample(self, material: str, wo, u) -> wire.Sample:
        return await self._query("sample", material, wo, u)

    async def health(self) -> dict:
        return json.loads(await self._request("GET", "/healthz"))

    async def models(self) -> list[dict]:
        return json.loads(await self._request("GET", "/v1/models"))

    async def materials(self) -> list[dict]:
        return json.loads(await self._request("GET", "/v1/materials"))

    async def material(self, material: str) -> dict:
        return json.loads(await self._request("GET", f"/v1/materials/{common.quote(material)}"))

    async def create(self, material_id: str, spec: dict | None = None, file=None, filename: str | None = None,
                     description: str = "") -> dict:
        kw = common.create_request(material_id, spec, file, filename, description)
        return json.loads(await self._request("POST", "/v1/materials", retry_all=False, **kw))

    async def delete(self, material_id: str) -> None:
        await self._request("DELETE", f"/v1/materials/{common.quote(material_id)}", retry_all=False)

    async def scene(self, materials, needs=("eval", "sample", "pdf"), channels="rgb") -> dict:
        body = common.json_body(common.scene_body(materials, needs, channels))
        return json.loads(await self._request("POST", "/v1/scenes", **body))

    async def table(self, material: str, format: str = "exr", shape=None, path=None) -> bytes:
        data = await self._request("GET", f"/v1/materials/{common.quote(material)}/table",
                                   params=common.table_params(format, shape))
        return common.write_table(data, path)
