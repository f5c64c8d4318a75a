"""The asyncio client: the methods of :class:`brdf_client.Client` as coroutines."""

from __future__ import annotations

import asyncio
import json
from functools import partial

import httpx

from . import _common as common
from . import wire


class AsyncClient:
    """Asynchronous client (``async with AsyncClient(url) as c: f = await c.eval(...)``)
    on one httpx connection pool; the parameters are :class:`brdf_client.Client`'s.

    Split batches are sent concurrently, at most ``concurrency`` at a time.
    """

    def __init__(self, url: str, token: str | None = None, timeout: float = 60.0, retries: int = common.RETRIES,
                 chunk_rows: int = wire.DEFAULT_CHUNK, concurrency: int = 4):
        if int(chunk_rows) < 1 or int(concurrency) < 1:
            raise ValueError(f"chunk_rows ({chunk_rows}) and concurrency ({concurrency}) must be at least 1")
        self.retries, self.chunk_rows = int(retries), int(chunk_rows)
        self._limit = asyncio.Semaphore(int(concurrency))
        self._http = httpx.AsyncClient(base_url=common.base_url(url), headers=common.headers(token),
                                       timeout=timeout)

    async def aclose(self) -> None:
        await self._http.aclose()

    async def __aenter__(self):
        return self

    async def __aexit__(self, *exc):
        await self.aclose()

    async def _request(self, method: str, path: str, reading=common.Reading, retry_all: bool = True,
                       **kw) -> bytes:
        """As :meth:`brdf_client.Client._request`."""
        attempt = 0
        while True:
            try:
                async with self._http.stream(method, path, **kw) as response:
                    answer = reading(response)
                    async for chunk in response.aiter_raw():
                        if not answer.feed(chunk):
                            break
                    return answer.result()
            except httpx.TransportError as e:
                await asyncio.sleep(common.backoff(e, attempt, self.retries, retry_all, method, path))
                attempt += 1

    async def _query(self, op: str, material: str, a, b, params=None):
        a, b, n = common.query_sides(op, a, b)
        path = common.query_path(material, op)
        answer = wire.Answer(op, n)

        async def one(span):
            async with self._limit:
                rows = wire.pack_span(a, b, *span)
                await self._request("POST", path, lambda r: common.Reading(r, partial(answer.slot, span)),
                                    content=rows.tobytes(), params=params, headers=common.rows_headers(rows))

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
        return json.loads(await self._request("POST", "/v1/scenes",
                                              json=common.scene_body(materials, needs, channels)))

    async def table(self, material: str, format: str = "exr", shape=None, path=None) -> bytes:
        data = await self._request("GET", f"/v1/materials/{common.quote(material)}/table",
                                   params=common.table_params(format, shape))
        return common.write_table(data, path)
