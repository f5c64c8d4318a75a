"""The asyncio client: the methods of :class:`brdf_client.Client` as coroutines."""

from __future__ import annotations

import asyncio

import httpx

from . import _common as common
from . import wire
from ._sync import _RETRYABLE
from .errors import TransportError


class AsyncClient:
    """Asynchronous client (``async with AsyncClient(url) as c: f = await c.eval(...)``).

    Split batches are sent concurrently, at most ``concurrency`` at a time.
    """

    def __init__(self, url: str, token: str | None = None, timeout: float = 60.0, retries: int = common.RETRIES,
                 chunk_rows: int = wire.DEFAULT_CHUNK, concurrency: int = 4):
        self.retries, self.chunk_rows = int(retries), int(chunk_rows)
        self._limit = asyncio.Semaphore(concurrency)
        self._http = httpx.AsyncClient(base_url=url.rstrip("/"), headers=common.headers(token), timeout=timeout)

    async def aclose(self) -> None:
        await self._http.aclose()

    async def __aenter__(self):
        return self

    async def __aexit__(self, *exc):
        await self.aclose()

    async def _request(self, method: str, path: str, retry_all: bool = True, **kw) -> httpx.Response:
        attempt = 0
        while True:
            try:
                return common.check(await self._http.request(method, path, **kw))
            except _RETRYABLE as e:
                retryable = retry_all or isinstance(e, (httpx.ConnectError, httpx.ConnectTimeout))
                if not retryable or attempt >= self.retries:
                    raise TransportError(f"{method} {path}: {e!r}") from e
                await asyncio.sleep(common.BACKOFF_S * 2**attempt)
                attempt += 1

    async def _query(self, op: str, material: str, a, b, params=None):
        a, b, n = common.query_sides(op, a, b)
        path = common.query_path(material, op)

        async def one(span):
            async with self._limit:
                rows = wire.pack_span(a, b, *span)
                r = await self._request("POST", path, content=rows.tobytes(), params=params,
                                        headers={"Content-Type": wire.MEDIA_TYPE})
            return wire.unpack(op, r.content, r.headers, len(rows))

        parts = await asyncio.gather(*(one(s) for s in wire.spans(n, self.chunk_rows)))
        return wire.finish(op, wire.join(list(parts)))

    async def eval(self, material: str, wi, wo, cosine: bool = False):
        return await self._query("eval", material, wi, wo, {"cosine": "true"} if cosine else None)

    async def pdf(self, material: str, wi, wo):
        return await self._query("pdf", material, wi, wo)

    async def sample(self, material: str, wo, u) -> wire.Sample:
        return await self._query("sample", material, wo, u)

    async def health(self) -> dict:
        return (await self._request("GET", "/healthz")).json()

    async def models(self) -> list[dict]:
        return (await self._request("GET", "/v1/models")).json()

    async def materials(self) -> list[dict]:
        return (await self._request("GET", "/v1/materials")).json()

    async def material(self, material: str) -> dict:
        return (await self._request("GET", f"/v1/materials/{common.quote(material)}")).json()

    async def create(self, material_id: str, spec: dict | None = None, file=None, filename: str | None = None,
                     description: str = "") -> dict:
        kw = common.create_request(material_id, spec, file, filename, description)
        return (await self._request("POST", "/v1/materials", retry_all=False, **kw)).json()

    async def delete(self, material_id: str) -> None:
        await self._request("DELETE", f"/v1/materials/{common.quote(material_id)}", retry_all=False)

    async def scene(self, materials, needs=("eval", "sample", "pdf"), channels="rgb") -> dict:
        return (await self._request("POST", "/v1/scenes", json=common.scene_body(materials, needs, channels))).json()

    async def table(self, material: str, format: str = "exr", shape=None, path=None) -> bytes:
        data = (await self._request("GET", f"/v1/materials/{common.quote(material)}/table",
                                    params=common.table_params(format, shape))).content
        if path is not None:
            with open(path, "wb") as fh:
                fh.write(data)
        return data
