"""The query fast path (service.fastpath) against FastAPI's own routes as the reference:
the same requests to an app without the fast path must get the same status, body and
shape headers; plus what only the fast path does (inline small batches of a warm
material, metrics, disconnects)."""

from __future__ import annotations

import asyncio
import json

import numpy as np
import pytest
from fastapi.testclient import TestClient

from brdf.service import fastpath
from brdf.service.app import create_app
from brdf.service.settings import Settings

from query_requests import JSON, OCTET, catalog as _catalog, requests as _requests, rows as _rows, service_app


def _client(fast: bool, max_batch: int = 64) -> TestClient:
    return TestClient(service_app(fast, max_batch))


@pytest.mark.parametrize("repeat", [1, 2])  # the second round runs inline (warm, small)
def test_fast_path_answers_like_fastapi_routes(repeat):
    with _client(True) as fast, _client(False) as ref:
        for _ in range(repeat):
            for mat, op, q, body, headers in _requests():
                url = f"/v1/materials/{mat}/{op}" + (f"?{q}" if q else "")
                a = fast.post(url, content=body, headers=headers)
                b = ref.post(url, content=body, headers=headers)
                where = f"{url} {headers} {body[:40]!r}"
                assert a.status_code == b.status_code, where
                assert a.headers.get("content-type") == b.headers.get("content-type"), where
                assert a.headers.get("x-count") == b.headers.get("x-count"), where
                assert a.headers.get("x-channels") == b.headers.get("x-channels"), where
                assert a.content == b.content, where


def test_unlisted_methods_and_paths_reach_fastapi():
    with _client(True) as c:
        assert c.get("/v1/materials/white/eval").status_code == 405
        assert c.post("/v1/materials/white/evaluate", json={}).status_code == 404
        assert c.get("/healthz").json() == {"status": "ok"}


def test_first_use_and_large_batches_run_in_the_pool_small_warm_ones_inline(monkeypatch):
    calls = []
    real = fastpath.run_in_threadpool

    async def counting(fn, *a, **kw):
        calls.append(fn)
        return await real(fn, *a, **kw)

    monkeypatch.setattr(fastpath, "run_in_threadpool", counting)
    rng = np.random.default_rng(0)
    with _client(True, max_batch=1000) as c:
        small = _rows(rng, 4).tobytes()
        c.post("/v1/materials/ggx/eval", content=small, headers=OCTET)
        assert len(calls) == 1  # first use: pool
        c.post("/v1/materials/ggx/eval", content=small, headers=OCTET)
        assert len(calls) == 1  # warm and small: inline
        c.post("/v1/materials/ggx/pdf", content=small, headers=OCTET)
        assert len(calls) == 2  # another operation's first use: pool
        c.post("/v1/materials/ggx/eval", content=_rows(rng, fastpath.INLINE_ROWS + 1).tobytes(), headers=OCTET)
        assert len(calls) == 3  # more than INLINE_ROWS: pool
        c.post("/v1/materials/ggx/sample", content=json.dumps({"wo": [[0, 0, 1]], "seed": 1, "count": 2}), headers=JSON)
        c.post("/v1/materials/ggx/sample", content=json.dumps({"wo": [[0, 0, 1]], "seed": 1, "count": 2}), headers=JSON)
        assert len(calls) == 5  # JSON sample with a count never runs inline


def test_fast_path_requests_are_counted_in_metrics():
    with _client(True) as c:
        for _ in range(3):
            c.post("/v1/materials/white/eval", json={"wi": [[0, 0, 1]] * 2, "wo": [[0, 0, 1]] * 2})
        c.post("/v1/materials/nope/pdf", json={"wi": [[0, 0, 1]], "wo": [[0, 0, 1]]})
        text = c.get("/metrics").text
    assert 'brdf_http_requests_total{route="/v1/materials/{material_id}/eval",method="POST",status="200"} 3' in text
    assert 'brdf_http_requests_total{route="/v1/materials/{material_id}/pdf",method="POST",status="404"} 1' in text
    assert 'brdf_queries_total{op="eval"} 6' in text


def test_a_client_leaving_mid_body_gets_no_answer_and_breaks_nothing():
    app = create_app(Settings(builtin=False))
    app.state.catalog = _catalog()
    sent = []

    async def run():
        messages = iter([{"type": "http.request", "body": b"\x00" * 24, "more_body": True},
                         {"type": "http.disconnect"}])

        async def receive():
            return next(messages)

        async def send(m):
            sent.append(m)

        scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "POST",
                 "scheme": "http", "path": "/v1/materials/white/eval", "raw_path": b"/v1/materials/white/eval",
                 "query_string": b"", "root_path": "", "headers": [(b"content-type", b"application/octet-stream")],
                 "client": ("127.0.0.1", 1), "server": ("127.0.0.1", 80)}
        await app(scope, receive, send)

    asyncio.run(run())
    assert sent == []


def test_idle_thread_pools_are_quieted_without_overriding_the_environment(monkeypatch):
    from brdf.service import tuning

    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    monkeypatch.setenv("OPENBLAS_THREAD_TIMEOUT", "12")
    tuning.quiet_idle_threads()
    import os

    assert os.environ["OMP_WAIT_POLICY"] == "PASSIVE"
    assert os.environ["OPENBLAS_THREAD_TIMEOUT"] == "12"
