"""brdf_client against a real server started here on 127.0.0.1 (a Lambertian catalog,
so every answer has a closed form)."""

from __future__ import annotations

import asyncio
import json

import numpy as np
import pytest

from brdf_client import APIError, AsyncClient, Client, NotFoundError, TransportError
from brdf.service.testing import free_port, running_server

TOKEN = "client-token"
ALBEDO = np.array([0.2, 0.5, 0.9])

pytestmark = pytest.mark.timeout(180)


@pytest.fixture(scope="module")
def url(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("client")
    catalog = tmp / "catalog.json"
    catalog.write_text(json.dumps([
        {"id": "rgb", "spec": {"model": "lambert", "albedo": ALBEDO.tolist()}, "description": "coloured"},
        {"id": "white", "spec": {"model": "lambert", "albedo": 0.8}},
    ]))
    env = {"BRDF_API_TOKEN": TOKEN, "BRDF_DATA_DIR": str(tmp / "data"), "BRDF_MAX_BATCH": "5000"}
    with running_server(["--no-builtin", "--catalog", str(catalog)], env=env, timeout=90) as server:
        yield server.url


def hemisphere(rng, n):
    w = rng.normal(size=(n, 3))
    w[:, 2] = np.abs(w[:, 2]) + 1e-3
    return w / np.linalg.norm(w, axis=1, keepdims=True)


def test_eval_pdf_sample_closed_forms(url, rng):
    wi, wo = hemisphere(rng, 300), hemisphere(rng, 300)
    with Client(url) as c:
        f = c.eval("rgb", wi, wo)
        assert f.shape == (300, 3) and f.dtype == np.float32
        np.testing.assert_allclose(f, np.tile(ALBEDO / np.pi, (300, 1)), rtol=1e-6)
        np.testing.assert_allclose(c.eval("rgb", wi, wo, cosine=True), ALBEDO / np.pi * wi[:, 2:3], rtol=1e-5)
        np.testing.assert_allclose(c.pdf("rgb", wi, [0, 0, 1]), wi[:, 2] / np.pi, rtol=1e-5)
        s = c.sample("rgb", wo, rng.random((300, 3)))
        np.testing.assert_allclose(s.weight, np.tile(ALBEDO, (300, 1)), rtol=1e-6)
        np.testing.assert_allclose(s.pdf, s.wi[:, 2] / np.pi, rtol=1e-5)
        assert c.eval("rgb", np.zeros((0, 3)), [0, 0, 1]).shape == (0, 3)  # an empty batch: one empty request


def test_large_batches_are_split_and_joined_in_order(url, rng):
    """12,345 rows with chunks of 1,000 (and the server's limit of 5,000 rows)."""
    wi, wo = rng.normal(size=(12345, 3)), hemisphere(rng, 12345)
    with Client(url, chunk_rows=1000) as c:
        p = c.pdf("white", wi, wo)
    expect = np.where(wi[:, 2] > 0, wi[:, 2] / np.linalg.norm(wi, axis=1), 0) / np.pi
    np.testing.assert_allclose(p, expect, rtol=1e-5, atol=1e-7)
    with Client(url, chunk_rows=10000) as c, pytest.raises(APIError) as e:
        c.pdf("white", wi, wo)  # one request over the server's limit
    assert e.value.status == 413 and "5000" in str(e.value)


@pytest.mark.parametrize("concurrency", [1, 2, 5])
def test_split_batches_in_flight_come_back_in_order(url, rng, concurrency):
    """Requests of one split batch sent ``concurrency`` at a time, each on its own
    connection: the answer is the same as one request's, row for row."""
    wi, wo = rng.normal(size=(4321, 3)), hemisphere(rng, 4321)
    u = rng.random((4321, 3))
    with Client(url, chunk_rows=500, concurrency=concurrency) as c:
        p = c.pdf("white", wi, wo)
        s = c.sample("rgb", wo, u)
        whole = c.sample("rgb", wo[:4000], u[:4000])  # a smaller split: same rows, same answers
    expect = np.where(wi[:, 2] > 0, wi[:, 2] / np.linalg.norm(wi, axis=1), 0) / np.pi
    np.testing.assert_allclose(p, expect, rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(s.wi[:4000], whole.wi)
    np.testing.assert_allclose(s.pdf, s.wi[:, 2] / np.pi, rtol=1e-5)


def test_each_request_is_packed_while_the_server_answers_the_one_before(url, rng, monkeypatch):
    """On one connection, the rows of request k + 1 are packed after request k is sent and
    before its answer arrives (so packing overlaps the server's work), in two arrays used
    in turn: the answer is still right row for row. A request's rows are marked sent when
    urllib3 takes them from the request's body, an answer's head received when its slot
    is asked for."""
    from brdf_client import wire

    events = []
    real_pack, real_as_bytes, real_slot = wire.pack_span, wire.as_bytes, wire.Answer.slot

    def pack_span(a, b, start, stop, out=None):
        events.append(f"pack {start}")
        return real_pack(a, b, start, stop, out)

    def as_bytes(rows):
        if rows.shape[1:] == (6,):  # a request's rows (the slot of a pdf answer is one column)
            events.append("send")
        return real_as_bytes(rows)

    def slot(self, span, headers, declared):
        events.append("answer")
        return real_slot(self, span, headers, declared)

    wi, wo = rng.normal(size=(4000, 3)), hemisphere(rng, 4000)
    with Client(url, chunk_rows=1000, concurrency=1) as c:
        monkeypatch.setattr(wire, "pack_span", pack_span)
        monkeypatch.setattr(wire, "as_bytes", as_bytes)
        monkeypatch.setattr(wire.Answer, "slot", slot)
        p = c.pdf("white", wi, wo)
        monkeypatch.undo()
    assert events == ["pack 0", "send", "pack 1000", "answer", "send", "pack 2000", "answer",
                      "send", "pack 3000", "answer", "send", "answer"]
    expect = np.where(wi[:, 2] > 0, wi[:, 2] / np.linalg.norm(wi, axis=1), 0) / np.pi
    np.testing.assert_allclose(p, expect, rtol=1e-5, atol=1e-7)


def test_eval_pdf_is_eval_and_pdf_in_one_round_trip(url, rng):
    """Against the service: the same f and pdf as the eval and pdf calls (the same float32
    rows, bit for bit), and Lambert's closed forms; split batches, cosine and the async
    client alike."""
    wi, wo = rng.normal(size=(2345, 3)), hemisphere(rng, 2345)
    with Client(url, chunk_rows=1000) as c:
        f, p = c.eval_pdf("rgb", wi, wo)
        np.testing.assert_array_equal(f, c.eval("rgb", wi, wo))
        np.testing.assert_array_equal(p, c.pdf("rgb", wi, wo))
        fc, pc = c.eval_pdf("rgb", wi, wo, cosine=True)
        np.testing.assert_array_equal(fc, c.eval("rgb", wi, wo, cosine=True))
        np.testing.assert_array_equal(pc, p)
    above = wi[:, 2] > 0
    cos_i = np.where(above, wi[:, 2] / np.linalg.norm(wi, axis=1), 0)
    assert f.shape == (2345, 3) and p.shape == (2345,) and f.dtype == p.dtype == np.float32
    np.testing.assert_allclose(f, np.where(above[:, None], ALBEDO / np.pi, 0), rtol=1e-6)
    np.testing.assert_allclose(p, cos_i / np.pi, rtol=1e-5, atol=1e-7)

    async def run():
        async with AsyncClient(url, chunk_rows=700, concurrency=2) as c:
            return await c.eval_pdf("rgb", wi, wo)

    fa, pa = asyncio.run(run())
    np.testing.assert_array_equal(fa, f)
    np.testing.assert_array_equal(pa, p)


def test_an_error_in_a_split_batch_is_raised_and_the_client_stays_usable(url, rng):
    wi, wo = hemisphere(rng, 3000), hemisphere(rng, 3000)
    with Client(url, chunk_rows=400, concurrency=3) as c:
        with pytest.raises(NotFoundError, match="'nope' not found"):
            c.eval("nope", wi, wo)
        np.testing.assert_allclose(c.eval("white", wi, wo), 0.8 / np.pi, rtol=1e-6)
    with pytest.raises(ValueError, match="at least 1"):
        Client(url, concurrency=0)


def test_errors_carry_the_server_message(url):
    with Client(url) as c:
        with pytest.raises(NotFoundError, match="'nope' not found"):
            c.eval("nope", [0, 0, 1], [0, 0, 1])
        with pytest.raises(APIError) as e:
            c.create("bad", spec={"model": "lambert", "albedo": 3})
        assert e.value.status == 401
        with pytest.raises(ValueError, match="same number of rows"):
            c.eval("white", np.zeros((2, 3)), np.zeros((3, 3)))


def test_catalog_writes_scene_and_table(url, rng):
    with Client(url, token=TOKEN) as c:
        ids = {m["id"] for m in c.materials()}
        assert ids == {"rgb", "white"}
        assert c.create("half", spec={"model": "lambert", "albedo": 0.5}, description="half")["id"] == "half"
        with pytest.raises(APIError) as e:
            c.create("bad", spec={"model": "lambert", "albedo": 3})
        assert e.value.status == 422 and "lambert.albedo" in str(e.value.detail)
        report = c.scene(["half"], needs=["eval"], channels=[500, 600])
        assert report["materials"][0]["channels"] == 2
        spectral = report["materials"][0]["id"]  # a derived material: "half" keeps its channels
        np.testing.assert_allclose(c.eval(spectral, [0, 0, 1], [0, 0, 1]), [[0.5 / np.pi] * 2], rtol=1e-6)
        exr = c.table("white", format="exr", shape=(4, 4, 8))
        c.create("white-table", file=exr, filename="white.exr")
        wi, wo = hemisphere(rng, 20), hemisphere(rng, 20)
        np.testing.assert_allclose(c.eval("white-table", wi, wo), 0.8 / np.pi, rtol=1e-3)
        c.delete("half")
        c.delete("white-table")
        with pytest.raises(NotFoundError):
            c.material("half")


def test_async_client_matches_sync(url, rng):
    wi, wo = hemisphere(rng, 2500), hemisphere(rng, 2500)

    async def run():
        async with AsyncClient(url, chunk_rows=1000, concurrency=3) as c:
            f, p, models = await asyncio.gather(c.eval("rgb", wi, wo), c.pdf("rgb", wi, wo), c.models())
            with pytest.raises(NotFoundError):
                await c.sample("nope", wo, rng.random((2500, 3)))
            return f, p, models

    f, p, models = asyncio.run(run())
    np.testing.assert_allclose(f, np.tile(ALBEDO / np.pi, (2500, 1)), rtol=1e-6)
    np.testing.assert_allclose(p, wi[:, 2] / np.pi, rtol=1e-5)
    assert any(m["model"] == "lambert" for m in models)


def test_connection_errors_are_retried_then_raised():
    dead = f"http://127.0.0.1:{free_port()}"
    with Client(dead, retries=2, timeout=2) as c, pytest.raises(TransportError):
        c.materials()


def test_retries_reach_a_server_that_comes_up_late(tmp_path):
    """The first attempts are refused; the client keeps trying until the server answers."""
    import threading

    port = free_port()
    result = {}

    def call():
        with Client(f"http://127.0.0.1:{port}", retries=10) as c:  # backoff sums to ~100 s
            result["health"] = c.health()

    t = threading.Thread(target=call)
    t.start()
    with running_server(["--no-builtin"], port=port, timeout=90, env={"BRDF_DATA_DIR": str(tmp_path)}):
        t.join(60)
    assert result.get("health") == {"status": "ok"}


def test_two_workers_answer_alike(tmp_path, rng):
    """``--workers 2``: settings reach every worker through the environment, created
    materials through the shared data folder."""
    catalog = tmp_path / "catalog.json"
    catalog.write_text(json.dumps([{"id": "white", "spec": {"model": "lambert", "albedo": 0.8}}]))
    env = {"BRDF_MAX_BATCH": "64", "BRDF_API_TOKEN": TOKEN}
    with running_server(["--no-builtin", "--catalog", str(catalog), "--workers", "2"], env=env,
                        timeout=120) as server:
        wi, wo = hemisphere(rng, 64), hemisphere(rng, 64)
        for _ in range(3):  # fresh connections, spread over the workers
            with Client(server.url) as c:
                np.testing.assert_allclose(c.eval("white", wi, wo), 0.8 / np.pi, rtol=1e-6)
                with pytest.raises(APIError) as e:
                    c.eval("white", np.vstack([wi, wi]), np.vstack([wo, wo]))
                assert e.value.status == 413
        with Client(server.url, token=TOKEN) as c:
            c.create("made", spec={"model": "lambert", "albedo": 0.25})
        for _ in range(4):  # every worker knows it (they share the data folder)
            with Client(server.url) as c:
                np.testing.assert_allclose(c.eval("made", [0, 0, 1], [0, 0, 1]), [[0.25 / np.pi] * 3], rtol=1e-6)
        with Client(server.url, token=TOKEN) as c:
            c.delete("made")
        for _ in range(4):
            with Client(server.url) as c, pytest.raises(NotFoundError):
                c.eval("made", [0, 0, 1], [0, 0, 1])


def test_queries_survive_a_server_restart_and_fail_cleanly_when_it_is_gone(tmp_path, rng):
    """Queries reuse one kept-alive connection; when the server behind it restarts, the
    stale connection is dropped and the query sent again; with no server at all the
    client raises TransportError after its retries."""
    catalog = tmp_path / "catalog.json"
    catalog.write_text(json.dumps([{"id": "rgb", "spec": {"model": "lambert", "albedo": ALBEDO.tolist()}}]))
    port = free_port()
    wi, wo = hemisphere(rng, 10), hemisphere(rng, 10)
    args = ["--no-builtin", "--catalog", str(catalog)]
    with Client(f"http://127.0.0.1:{port}", retries=3, timeout=10) as c:
        for _ in range(2):
            with running_server(args, port=port, timeout=90, env={"BRDF_DATA_DIR": str(tmp_path)}):
                np.testing.assert_allclose(c.eval("rgb", wi, wo), np.broadcast_to(ALBEDO / np.pi, (10, 3)), rtol=1e-6)
                np.testing.assert_allclose(c.eval("rgb", wi, wo), np.broadcast_to(ALBEDO / np.pi, (10, 3)), rtol=1e-6)
        with pytest.raises(TransportError):
            c.eval("rgb", wi, wo)
