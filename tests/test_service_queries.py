"""The query routes (eval, pdf, eval_pdf, sample) against the models themselves: every
answer of :func:`query_requests.requests` is compared with the BRDF's own methods on the
directions read from the request with plain numpy (not the service's codec), every error
is a 4xx with a JSON detail; eval_pdf against the separate eval and pdf routes, and
against closed forms on a Lambertian material."""

from __future__ import annotations

import asyncio
import json
import logging

import numpy as np
import pytest
from fastapi.testclient import TestClient

from brdf import models

from query_requests import JSON, OCTET, requests, rows, service_app

F32_MAX = float(np.finfo(np.float32).max)
#: two results that agree to a few float64 ulps (eval_pdf may share work that eval and pdf
#: do apart) can round to neighbouring float32 values: one float32 ulp, relative 2^-23;
#: the bound leaves one more
F32_RTOL = 2.0**-22
#: JSON carries float64 as it is: the same few float64 ulps
F64_RTOL = 1e-13


@pytest.fixture(scope="module")
def client():
    with TestClient(service_app()) as c:
        yield c


@pytest.fixture(scope="module")
def brdfs():
    return {e["id"]: models.from_spec(e["spec"]) for e in [
        {"id": "white", "spec": {"model": "lambert", "albedo": 0.8}},
        {"id": "ggx", "spec": {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "ior": "Au"}}]}


def _f32(x) -> np.ndarray:
    """numpy's float32 rounding of values clipped to the float32 range (the wire format)."""
    return np.clip(np.asarray(x, np.float64), -F32_MAX, F32_MAX).astype(np.float32)


def _cos(wi) -> np.ndarray:
    """cos theta_i of the unit wi, 0 below the horizon or for an invalid row (numpy)."""
    wi = np.asarray(wi, np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = wi[:, 2] / np.linalg.norm(wi, axis=1)
    return np.where(np.isfinite(c) & (c > 0), c, 0.0)


def _expected(brdf, op, cosine, wi, wo):
    """The fields of an eval / pdf / eval_pdf answer from the model's separate methods."""
    f = brdf.eval(wi, wo) * (_cos(wi)[:, None] if cosine else 1.0)
    p = brdf.pdf(wi, wo)
    return {"eval": {"value": f}, "pdf": {"pdf": p}, "eval_pdf": {"value": f, "pdf": p}}[op]


def _cosine(q: str) -> bool:
    return q.lower() in ("cosine=true", "cosine=yes")


def test_every_request_is_answered_as_the_model_answers_or_refused_with_a_detail(client, brdfs):
    answered = 0
    for mat, op, q, body, headers in requests():
        url = f"/v1/materials/{mat}/{op}" + (f"?{q}" if q else "")
        r = client.post(url, content=body, headers=headers)
        where = f"{url} {headers} {body[:40]!r}"
        assert r.status_code < 500, where
        if r.status_code != 200:
            assert 400 <= r.status_code < 500 and "detail" in r.json(), where
            continue
        answered += 1
        brdf = brdfs[mat]
        if r.headers["content-type"] == OCTET["Content-Type"]:
            sent = np.frombuffer(body, "<f4").reshape(-1, 6).astype(np.float64)
            got = np.frombuffer(r.content, "<f4").reshape(int(r.headers["x-count"]), -1)
            assert got.shape[0] == len(sent), where
            if op == "sample":
                s = brdf.sample(sent[:, :3], sent[:, 3:])
                want = np.concatenate([s.wi, s.pdf[:, None], s.weight], axis=1)
                assert int(r.headers["x-channels"]) == s.weight.shape[1], where
            else:
                fields = _expected(brdf, op, _cosine(q), sent[:, :3], sent[:, 3:])
                want = np.concatenate([np.reshape(a, (len(sent), -1)) for a in fields.values()], axis=1)
                assert int(r.headers["x-channels"]) == (1 if op == "pdf" else brdf.channels), where
            np.testing.assert_allclose(got, _f32(want), rtol=F32_RTOL, atol=0, err_msg=where)
        else:
            doc, sent = r.json(), json.loads(body)
            if op == "sample":
                assert set(doc) == {"wi", "pdf", "weight"} and len(doc["pdf"]) == sent.get("count", 1), where
                continue
            fields = _expected(brdf, op, _cosine(q), np.array(sent["wi"]), np.array(sent["wo"]))
            assert set(doc) == set(fields), where
            for name, want in fields.items():
                np.testing.assert_allclose(doc[name], want, rtol=F64_RTOL, atol=0, err_msg=where)
    assert answered >= 20


@pytest.mark.parametrize("cosine", [False, True])
def test_eval_pdf_binary_is_the_eval_and_pdf_routes_side_by_side(client, rng, cosine):
    body = rows(rng, 60)
    body[::9, 2] = -body[::9, 2]  # below the horizon: f = 0 and pdf = 0 in both
    body[::13, :3] = 0.0          # zero-length wi
    body[::17, 4] = np.nan
    q = "?cosine=true" if cosine else ""
    both = client.post(f"/v1/materials/ggx/eval_pdf{q}", content=body.tobytes(), headers=OCTET)
    f = client.post(f"/v1/materials/ggx/eval{q}", content=body.tobytes(), headers=OCTET)
    p = client.post("/v1/materials/ggx/pdf", content=body.tobytes(), headers=OCTET)
    assert both.status_code == f.status_code == p.status_code == 200
    assert both.headers["x-count"] == "60" and both.headers["x-channels"] == "3"
    got = np.frombuffer(both.content, "<f4").reshape(60, 4)
    np.testing.assert_allclose(got[:, :3], np.frombuffer(f.content, "<f4").reshape(60, 3), rtol=F32_RTOL, atol=0)
    np.testing.assert_allclose(got[:, 3], np.frombuffer(p.content, "<f4"), rtol=F32_RTOL, atol=0)
    bad = (body[:, 2] < 0) | np.all(body[:, :3] == 0, axis=1) | np.isnan(body[:, 4])
    assert np.all(got[bad] == 0) and np.all(got[~bad, 3] > 0)


def test_eval_pdf_json_broadcasts_one_row_and_matches_closed_forms(client, rng):
    """Lambert (albedo 0.8): f = 0.8 / pi, pdf = cos theta_i / pi; a single wi row
    broadcasts against every wo, and the reverse."""
    w = rng.normal(size=(5, 3))
    w[:, 2] = np.abs(w[:, 2]) + 0.1
    one = [[0.0, 0.6, 0.8]]
    for wi, wo in ((one, w.tolist()), (w.tolist(), one)):
        r = client.post("/v1/materials/white/eval_pdf", json={"wi": wi, "wo": wo})
        assert r.status_code == 200
        doc = r.json()
        cos_i = np.broadcast_to(_cos(np.array(wi)), (5,))
        np.testing.assert_allclose(doc["value"], np.full((5, 3), 0.8 / np.pi), rtol=1e-15)
        np.testing.assert_allclose(doc["pdf"], cos_i / np.pi, rtol=1e-15)
    r = client.post("/v1/materials/white/eval_pdf?cosine=true", json={"wi": w.tolist(), "wo": one})
    np.testing.assert_allclose(r.json()["value"], (0.8 / np.pi * _cos(w))[:, None].repeat(3, 1), rtol=1e-15)


@pytest.mark.parametrize("body, headers, status, needle", [
    (b"\x00" * 25, OCTET, 400, "whole number of rows"),
    (np.zeros((65, 6), "<f4").tobytes(), OCTET, 413, "BRDF_MAX_BATCH"),
    (json.dumps({"wi": [[0, 0, 1]] * 2, "wo": [[0, 0, 1]] * 3}).encode(), JSON, 422, "wi"),
    (json.dumps({"wi": [[0, 0, 1]]}).encode(), JSON, 422, "wo"),
    (b"{", JSON, 422, "Invalid JSON"),
    (b"x", {"Content-Type": "text/plain"}, 415, "Content-Type"),
])
def test_eval_pdf_errors_name_the_problem(client, body, headers, status, needle):
    r = client.post("/v1/materials/ggx/eval_pdf", content=body, headers=headers)
    assert r.status_code == status and needle in json.dumps(r.json()["detail"])
    assert client.post("/v1/materials/nope/eval_pdf", json={"wi": [[0, 0, 1]], "wo": [[0, 0, 1]]}).status_code == 404


def test_eval_pdf_is_published_with_both_transports(client):
    doc = client.get("/openapi.json").json()
    route = doc["paths"]["/v1/materials/{material_id}/eval_pdf"]["post"]
    assert set(route["requestBody"]["content"]) == {"application/json", "application/octet-stream"}
    assert set(route["responses"]["200"]["content"]) == {"application/json", "application/octet-stream"}
    assert "C + 1" in route["responses"]["200"]["content"]["application/octet-stream"]["schema"]["description"]
    assert {p["name"] for p in route["parameters"]} == {"material_id", "cosine"}


def test_queries_are_counted_in_the_metrics_by_route_and_rows(client):
    from brdf.service.testing import metric_values

    before = metric_values(client.get("/metrics").text)
    for _ in range(3):
        client.post("/v1/materials/white/eval_pdf", json={"wi": [[0, 0, 1]] * 2, "wo": [[0, 0, 1]] * 2})
    client.post("/v1/materials/nope/pdf", json={"wi": [[0, 0, 1]], "wo": [[0, 0, 1]]})
    after = metric_values(client.get("/metrics").text)

    def grew(key):
        return after.get(key, 0) - before.get(key, 0)

    route = "/v1/materials/{material_id}/"
    assert grew(("brdf_http_requests_total", (("method", "POST"), ("route", route + "eval_pdf"), ("status", "200")))) == 3
    assert grew(("brdf_http_requests_total", (("method", "POST"), ("route", route + "pdf"), ("status", "404")))) == 1
    assert grew(("brdf_queries_total", (("op", "eval_pdf"),))) == 6


def test_a_client_leaving_mid_body_breaks_nothing(caplog):
    """The body's first chunk, then a disconnect: no server error is answered or logged,
    and the application answers the next request."""
    app = service_app()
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

    with caplog.at_level(logging.ERROR):
        asyncio.run(run())
    assert all(m.get("status", 400) < 500 for m in sent)
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]
    with TestClient(app) as c:
        assert c.post("/v1/materials/white/eval", content=rows(np.random.default_rng(1), 2).tobytes(),
                      headers=OCTET).status_code == 200

