"""Routes against closed forms: a Lambertian catalog whose answers are known exactly
(f = albedo / pi, pdf = cos theta_i / pi, sample weight = albedo)."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from fastapi.testclient import TestClient

from brdf.service.app import create_app
from brdf.service.catalog import Catalog
from brdf.service.deps import get_catalog, get_settings
from brdf.service.settings import Settings
from brdf.service.testing import metric_values

ALBEDO = [0.2, 0.5, 0.9]
TOKEN = "s3cret"
OCTET = {"Content-Type": "application/octet-stream"}
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def lambert_catalog(**kw) -> Catalog:
    return Catalog([
        {"id": "white", "spec": {"model": "lambert", "albedo": 0.8}, "description": "white"},
        {"id": "rgb", "spec": {"model": "lambert", "albedo": ALBEDO}, "description": "coloured"},
        {"id": "grey", "spec": {"model": "lambert", "albedo": 0.5}, "description": "grey"},
    ], **kw)


@pytest.fixture
def settings():
    return Settings(builtin=False, api_token=TOKEN, max_batch=1000, max_upload_mb=40)


@pytest.fixture
def catalog():
    return lambert_catalog()


@pytest.fixture
def client(settings, catalog):
    app = create_app(Settings(builtin=False))
    app.dependency_overrides[get_settings] = lambda: settings
    app.dependency_overrides[get_catalog] = lambda: catalog
    app.state.catalog = catalog  # read by /readyz and /metrics through the same object
    with TestClient(app) as c:
        yield c


def hemisphere(rng, n):
    w = rng.normal(size=(n, 3))
    w[:, 2] = np.abs(w[:, 2]) + 1e-3
    return w / np.linalg.norm(w, axis=1, keepdims=True)


def binary(*cols) -> bytes:
    return np.concatenate([np.asarray(c, np.float64).reshape(len(c), -1) for c in cols], axis=1).astype("<f4").tobytes()


def rows(content: bytes, n: int) -> np.ndarray:
    return np.frombuffer(content, "<f4").reshape(n, -1)


# -- health, models, catalog -----------------------------------------------------------
def test_health_ready_and_metrics_count_requests(client):
    assert client.get("/healthz").json() == {"status": "ok"}
    assert client.get("/readyz").json()["status"] == "ready"
    client.post("/v1/materials/white/eval", json={"wi": [[0, 0, 1]] * 5, "wo": [[0, 0, 1]] * 5})
    got = metric_values(client.get("/metrics").text)
    eval_route = (("method", "POST"), ("route", "/v1/materials/{material_id}/eval"), ("status", "200"))
    assert got[("brdf_http_requests_total", eval_route)] == 1
    assert got[("brdf_queries_total", (("op", "eval"),))] == 5
    assert got[("brdf_materials_loaded", ())] == 1
    assert got[("brdf_materials", ())] == 3
    assert got[("brdf_http_request_duration_seconds_count", (("route", "/healthz"),))] == 1


def test_models_lists_registry_with_parameter_schemas(client):
    by_name = {m["model"]: m for m in client.get("/v1/models").json()}
    params = {p["name"]: p for p in by_name["lambert"]["parameters"]}
    assert params["albedo"]["range"] == [0.0, 1.0]


def test_materials_listed_lazily_and_detailed_with_albedo(client):
    listed = {m["id"]: m for m in client.get("/v1/materials").json()}
    assert set(listed) == {"white", "rgb", "grey"}
    assert not any(m["loaded"] for m in listed.values())
    assert listed["rgb"] == {"id": "rgb", "model": "lambert", "description": "coloured", "channels": 3, "loaded": False}
    detail = client.get("/v1/materials/rgb").json()
    assert detail["spec"] == {"model": "lambert", "albedo": ALBEDO}
    for row in detail["statistics"]["albedo"]:  # the directional albedo of a Lambertian is its albedo
        np.testing.assert_allclose(row["value"], ALBEDO, rtol=1e-12)
    assert detail["statistics"]["memory_bytes"] > 0
    assert client.get("/v1/materials").json()[1]["loaded"] is True


def test_unknown_material_is_404_everywhere(client):
    assert client.get("/v1/materials/nope").status_code == 404
    for op in ("eval", "pdf", "sample"):
        r = client.post(f"/v1/materials/nope/{op}", content=b"", headers=OCTET)
        assert r.status_code == 404 and "nope" in r.json()["detail"]
    assert client.get("/v1/materials/nope/table").status_code == 404


@pytest.mark.parametrize("bad", ["..", "a" * 65, "a b", "x%2Fy"])
def test_bad_ids_are_refused_without_touching_files(client, bad):
    r = client.get(f"/v1/materials/{bad}")
    assert r.status_code in (404, 422)


# -- eval / pdf / sample ---------------------------------------------------------------
def test_json_eval_is_albedo_over_pi_and_cosine_option(client, rng):
    wi, wo = hemisphere(rng, 50), hemisphere(rng, 50)
    value = np.array(client.post("/v1/materials/rgb/eval", json={"wi": wi.tolist(), "wo": wo.tolist()}).json()["value"])
    np.testing.assert_allclose(value, np.tile(np.array(ALBEDO) / np.pi, (50, 1)), rtol=1e-12)
    cos = np.array(client.post("/v1/materials/rgb/eval?cosine=true",
                               json={"wi": (3 * wi).tolist(), "wo": wo.tolist()}).json()["value"])
    np.testing.assert_allclose(cos, np.array(ALBEDO) / np.pi * wi[:, 2:3], rtol=1e-12)


def test_binary_eval_matches_closed_form_and_headers(client, rng):
    wi, wo = hemisphere(rng, 100), hemisphere(rng, 100)
    wi[:10, 2] *= -1  # below the horizon: 0
    r = client.post("/v1/materials/rgb/eval", content=binary(wi, wo), headers=OCTET)
    assert r.status_code == 200
    assert r.headers["x-count"] == "100" and r.headers["x-channels"] == "3"
    f = rows(r.content, 100)
    expect = np.tile(np.float32(np.array(ALBEDO) / np.pi), (100, 1))
    expect[:10] = 0
    np.testing.assert_allclose(f, expect, rtol=1e-6)


def test_binary_eval_with_cosine_is_f_times_cos_theta_i(client, rng):
    """?cosine=true over the binary transport: f cos theta_i of the (unnormalised) wi,
    0 below the horizon."""
    wi, wo = 2.5 * hemisphere(rng, 1000), hemisphere(rng, 1000)
    wi[:7, 2] *= -1
    r = client.post("/v1/materials/rgb/eval?cosine=true", content=binary(wi, wo), headers=OCTET)
    assert r.status_code == 200 and r.headers["x-count"] == "1000"
    w32 = wi.astype(np.float32).astype(np.float64)
    cos = np.maximum(w32[:, 2] / np.linalg.norm(w32, axis=1), 0.0)
    np.testing.assert_allclose(rows(r.content, 1000), np.array(ALBEDO) / np.pi * cos[:, None], rtol=1e-6, atol=0)


def test_pdf_both_transports_is_cosine_over_pi(client, rng):
    wi, wo = hemisphere(rng, 40), hemisphere(rng, 40)
    p = client.post("/v1/materials/white/pdf", json={"wi": wi.tolist(), "wo": wo.tolist()}).json()["pdf"]
    np.testing.assert_allclose(p, wi[:, 2] / np.pi, rtol=1e-12)
    r = client.post("/v1/materials/white/pdf", content=binary(wi, wo), headers=OCTET)
    assert r.headers["x-channels"] == "1"
    np.testing.assert_allclose(rows(r.content, 40)[:, 0], wi[:, 2] / np.pi, rtol=1e-5)


def test_sample_binary_layout_and_agreement_with_pdf_route(client, rng):
    wo, u = hemisphere(rng, 64), rng.random((64, 3))
    r = client.post("/v1/materials/rgb/sample", content=binary(wo, u), headers=OCTET)
    out = rows(r.content, 64)
    assert out.shape == (64, 3 + 1 + 3)
    wi, pdf, weight = out[:, :3], out[:, 3], out[:, 4:]
    np.testing.assert_allclose(np.linalg.norm(wi, axis=1), 1, rtol=1e-6)
    assert np.all(wi[:, 2] > 0)
    np.testing.assert_allclose(pdf, wi[:, 2] / np.pi, rtol=1e-5)  # cosine-weighted sampling
    np.testing.assert_allclose(weight, np.tile(ALBEDO, (64, 1)), rtol=1e-6)  # f cos / pdf = albedo
    p = client.post("/v1/materials/rgb/pdf", content=binary(wi, wo), headers=OCTET)
    np.testing.assert_allclose(rows(p.content, 64)[:, 0], pdf, rtol=1e-5)


def test_sample_json_with_u_or_seed(client, rng):
    u = rng.random((8, 3))
    a = client.post("/v1/materials/white/sample", json={"wo": [[0, 0, 1]] * 8, "u": u.tolist()}).json()
    assert set(a) == {"wi", "pdf", "weight"} and len(a["pdf"]) == 8
    np.testing.assert_allclose(a["weight"], 0.8, rtol=1e-12)
    s1 = client.post("/v1/materials/white/sample", json={"wo": [[0, 0, 1]], "seed": 7, "count": 16}).json()
    s2 = client.post("/v1/materials/white/sample", json={"wo": [[0, 0, 1]], "seed": 7, "count": 16}).json()
    assert s1 == s2 and len(s1["wi"]) == 16
    s3 = client.post("/v1/materials/white/sample", json={"wo": [[0, 0, 1]], "seed": 8, "count": 16}).json()
    assert s3["wi"] != s1["wi"]


@pytest.mark.parametrize("body, field", [
    ({"wo": [[0, 0, 1]]}, "u or seed"),
    ({"wo": [[0, 0, 1]], "u": [[0.5, 0.5, 0.5]], "seed": 1}, "u or seed"),
    ({"wo": [[0, 0, 1]], "u": [[0.5, 0.5]]}, "u"),
    ({"wo": [[0, 0, 1]] * 2, "seed": 1, "count": 3}, "wo"),
])
def test_sample_json_errors_name_the_problem(client, body, field):
    r = client.post("/v1/materials/white/sample", json=body)
    assert r.status_code == 422
    assert field in str(r.json()["detail"])


def test_nan_inf_and_zero_directions_give_zero_never_500(client):
    bad = np.array([[np.nan, 0, 1], [np.inf, 0, 1], [0, 0, 0], [0, 0, 1]])
    wo = np.tile([0.0, 0.0, 1.0], (4, 1))
    f = rows(client.post("/v1/materials/white/eval", content=binary(bad, wo), headers=OCTET).content, 4)
    np.testing.assert_array_equal(f[:3], 0)
    assert f[3, 0] == pytest.approx(0.8 / np.pi, rel=1e-6)
    p = rows(client.post("/v1/materials/white/pdf", content=binary(wo, bad), headers=OCTET).content, 4)
    np.testing.assert_array_equal(p[:3, 0], 0)
    s = rows(client.post("/v1/materials/white/sample", content=binary(bad, np.full((4, 3), 0.5)),
                         headers=OCTET).content, 4)
    np.testing.assert_array_equal(s[:3, 3:], 0)  # pdf 0 and weight 0
    assert np.all(np.isfinite(s))
    # JSON NaN / Infinity literals are read the same way
    r = client.post("/v1/materials/white/eval", content=b'{"wi": [[NaN, 0, 1], [Infinity, 0, 1]], "wo": [[0, 0, 1]]}',
                    headers={"Content-Type": "application/json"})
    assert r.status_code == 200 and r.json()["value"] == [[0.0] * 3] * 2


def test_binary_body_not_whole_rows_is_400_naming_the_row_size(client):
    r = client.post("/v1/materials/white/eval", content=b"\0" * 25, headers=OCTET)
    assert r.status_code == 400 and "24 bytes per row" in r.json()["detail"]


def test_batch_over_max_batch_is_413(client):
    wo = np.tile([0.0, 0.0, 1.0], (1001, 1))
    r = client.post("/v1/materials/white/eval", content=binary(wo, wo), headers=OCTET)
    assert r.status_code == 413 and "1000" in r.json()["detail"]
    r = client.post("/v1/materials/white/pdf", json={"wi": wo.tolist(), "wo": [[0, 0, 1]]})
    assert r.status_code == 413
    r = client.post("/v1/materials/white/sample", json={"wo": [[0, 0, 1]], "seed": 1, "count": 1001})
    assert r.status_code == 413
    ok = client.post("/v1/materials/white/eval", content=binary(wo[:1000], wo[:1000]), headers=OCTET)
    assert ok.status_code == 200


@pytest.mark.parametrize("body, needle", [
    ({"wi": [[0, 0, 1]]}, "wo"),
    ({"wi": [[0, 0, 1, 4]], "wo": [[0, 0, 1]]}, "wi"),
    ({"wi": [["a", 0, 1]], "wo": [[0, 0, 1]]}, "wi"),
    ({"wi": [[0, 0, 1]] * 2, "wo": [[0, 0, 1]] * 3}, "same number of rows"),
    ({"wi": [[0, 0, 1]], "wo": [[0, 0, 1]], "extra": 1}, "extra"),
])
def test_wrong_json_shapes_are_422_naming_the_field(client, body, needle):
    r = client.post("/v1/materials/white/eval", json=body)
    assert r.status_code == 422
    assert needle in str(r.json()["detail"])


def test_malformed_json_is_400_and_unknown_media_type_415(client):
    r = client.post("/v1/materials/white/eval", content=b"{", headers={"Content-Type": "application/json"})
    assert r.status_code in (400, 422) and "detail" in r.json()
    r = client.post("/v1/materials/white/eval", content=b"x", headers={"Content-Type": "text/plain"})
    assert r.status_code == 415


def test_empty_batches_answer_empty(client):
    r = client.post("/v1/materials/white/eval", content=b"", headers=OCTET)
    assert r.status_code == 200 and r.content == b"" and r.headers["x-count"] == "0"
    assert client.post("/v1/materials/white/eval", json={"wi": [], "wo": []}).json() == {"value": []}


def test_model_work_runs_off_the_event_loop(settings):
    """An eval held in its model call does not hold up /healthz (the handler waits in a
    worker thread): the eval is released only once /healthz has been answered, so were it
    on the event loop, /healthz would wait for the release's 30 s timeout and the eval would
    see it run out. Ordered by events, not by sleeping."""
    started, release, released = threading.Event(), threading.Event(), []

    class Held(type(lambert_catalog().brdf("white"))):
        def eval(self, wi, wo):
            started.set()
            released.append(release.wait(30))
            return super().eval(wi, wo)

    catalog = lambert_catalog()
    brdf = catalog.brdf("white")
    brdf.__class__ = Held
    app = create_app(Settings(builtin=False))
    app.dependency_overrides[get_catalog] = lambda: catalog
    answers = []
    with TestClient(app) as c:
        t = threading.Thread(target=lambda: answers.append(
            c.post("/v1/materials/white/eval", json={"wi": [[0, 0, 1]], "wo": [[0, 0, 1]]}).status_code))
        t.start()
        assert started.wait(60)
        assert c.get("/healthz").status_code == 200
        release.set()
        t.join(60)
    assert released == [True] and answers == [200]


# -- writes ------------------------------------------------------------------------------
def test_writes_need_the_token(client):
    body = {"id": "new", "spec": {"model": "lambert", "albedo": 0.3}}
    assert client.post("/v1/materials", json=body).status_code == 401
    assert client.post("/v1/materials", json=body, headers={"Authorization": "Bearer wrong"}).status_code == 403
    assert client.delete("/v1/materials/white").status_code == 401
    r = client.post("/v1/materials", json=body, headers=AUTH)
    assert r.status_code == 201 and r.json()["id"] == "new"
    f = client.post("/v1/materials/new/eval", json={"wi": [[0, 0, 1]], "wo": [[0, 0, 1]]}).json()["value"]
    np.testing.assert_allclose(f, [[0.3 / np.pi] * 3], rtol=1e-12)
    assert client.post("/v1/materials", json=body, headers=AUTH).status_code == 409
    assert client.delete("/v1/materials/new", headers=AUTH).status_code == 204
    assert client.get("/v1/materials/new").status_code == 404
    r = client.delete("/v1/materials/white", headers=AUTH)  # catalog materials are configuration
    assert r.status_code == 409 and "catalog" in r.json()["detail"]


def test_writes_refused_when_no_token_configured(catalog):
    app = create_app(Settings(builtin=False))
    app.dependency_overrides[get_catalog] = lambda: catalog
    with TestClient(app) as c:
        r = c.post("/v1/materials", json={"id": "x", "spec": {"model": "lambert"}}, headers=AUTH)
        assert r.status_code == 403 and "BRDF_API_TOKEN" in r.json()["detail"]


@pytest.mark.parametrize("spec, needle", [
    ({"model": "lambert", "albedo": 2.0}, "lambert.albedo"),
    ({"model": "no-such-model"}, "no-such-model"),
    ({"model": "lambert", "colour": 1}, "lambert.colour"),
    ({"albedo": 1}, "spec.model"),
])
def test_bad_specs_are_422_naming_the_field(client, spec, needle):
    r = client.post("/v1/materials", json={"id": "bad", "spec": spec}, headers=AUTH)
    assert r.status_code == 422 and needle in r.json()["detail"]
    assert client.get("/v1/materials/bad").status_code == 404


def test_create_with_bad_id_is_422(client):
    r = client.post("/v1/materials", json={"id": "../etc", "spec": {"model": "lambert"}}, headers=AUTH)
    assert r.status_code == 422


# -- tables and uploads --------------------------------------------------------------------
def test_table_export_round_trips_through_upload(client, rng):
    exr = client.get("/v1/materials/rgb/table", params={"format": "exr", "shape": "8,8,16"})
    assert exr.status_code == 200 and exr.content[:4] == b"\x76\x2f\x31\x01"
    r = client.post("/v1/materials", data={"id": "from-exr"}, files={"file": ("whatever.bin", exr.content)},
                    headers=AUTH)
    assert r.status_code == 201, r.text
    wi, wo = hemisphere(rng, 30), hemisphere(rng, 30)
    f = np.array(client.post("/v1/materials/from-exr/eval", json={"wi": wi.tolist(), "wo": wo.tolist()}).json()["value"])
    np.testing.assert_allclose(f, np.tile(np.array(ALBEDO) / np.pi, (30, 1)), rtol=1e-3)


def test_merl_upload_uses_the_merl_scales(client):
    """A constant MERL file (stored value 300) reads as 300 x (1, 1.15, 1.66) / 1500."""
    header = np.array([90, 90, 180], "<i4").tobytes()
    data = header + np.full(3 * 90 * 90 * 180, 300.0, "<f8").tobytes()
    r = client.post("/v1/materials", data={"id": "merl-const"}, files={"file": ("x.binary", data)}, headers=AUTH)
    assert r.status_code == 201, r.text
    f = client.post("/v1/materials/merl-const/eval", json={"wi": [[0.3, 0.1, 0.9]], "wo": [[-0.2, 0.4, 0.8]]}).json()
    np.testing.assert_allclose(f["value"][0], [0.2, 0.23, 0.332], rtol=1e-6)


def test_unrecognised_or_oversized_upload(client, settings):
    r = client.post("/v1/materials", data={"id": "junk"}, files={"file": ("x.binary", b"not a brdf")}, headers=AUTH)
    assert r.status_code == 422 and "MERL" in r.json()["detail"]
    big = b"\0" * int(settings.max_upload_mb * 2**20 + 128 * 1024)
    r = client.post("/v1/materials", data={"id": "big"}, files={"file": ("x.binary", big)}, headers=AUTH)
    assert r.status_code == 413
    r = client.post("/v1/materials", data={"id": "nofile"}, files={"other": ("a", b"x")}, headers=AUTH)
    assert r.status_code == 422


@pytest.mark.parametrize("shape", ["1,2", "0,4,4", "a,b,c", "2000,1,1"])
def test_table_bad_shape_is_422(client, shape):
    r = client.get("/v1/materials/white/table", params={"shape": shape})
    assert r.status_code == 422 and "shape" in r.json()["detail"]


# -- scenes and the memory budget ------------------------------------------------------------
def test_scene_loads_exactly_the_named_materials(client):
    r = client.post("/v1/scenes", json={"materials": ["rgb"], "needs": ["eval"]})
    assert r.status_code == 200
    report = r.json()
    assert [m["id"] for m in report["materials"]] == ["rgb"] and report["loaded"] == ["rgb"]
    loaded = {m["id"]: m["loaded"] for m in client.get("/v1/materials").json()}
    assert loaded == {"white": False, "rgb": True, "grey": False}


def test_scene_with_wavelengths_answers_one_channel_per_wavelength(client):
    r = client.post("/v1/scenes", json={"materials": ["white"], "channels": [450, 550, 650, 700]})
    (report,) = r.json()["materials"]
    assert report["channels"] == 4 and report["base"] == "white" and report["id"] != "white"
    out = client.post(f"/v1/materials/{report['id']}/eval", content=binary([[0, 0, 1]], [[0, 0, 1]]), headers=OCTET)
    assert out.headers["x-channels"] == "4"
    np.testing.assert_allclose(rows(out.content, 1), 0.8 / np.pi, rtol=1e-6)
    assert client.get("/v1/materials/white").json()["channels"] == 3  # a scene changes no material


def test_scene_unknown_material_is_404_and_nothing_loads(client):
    r = client.post("/v1/scenes", json={"materials": ["white", "nope"]})
    assert r.status_code == 404
    assert not any(m["loaded"] for m in client.get("/v1/materials").json())


def test_lru_budget_evicts_least_recently_used():
    from brdf import models
    from brdf.service.catalog import estimate_nbytes

    sizes = {estimate_nbytes(models.from_spec(e.spec)) for e in lambert_catalog()._entries.values()}
    assert len(sizes) == 1 and min(sizes) > 0  # the three Lambertians hold alike
    catalog = lambert_catalog(budget_bytes=2.5 * min(sizes))  # room for two of the three
    catalog.brdf("white")
    catalog.brdf("rgb")
    catalog.brdf("white")  # most recent now
    catalog.brdf("grey")   # over budget: "rgb" goes
    loaded = {m["id"] for m in catalog.list() if m["loaded"]}
    assert loaded == {"white", "grey"} and catalog.cache.evictions == 1
    np.testing.assert_allclose(catalog.brdf("rgb").eval([0, 0, 1], [0, 0, 1]), [np.array(ALBEDO) / np.pi])


@pytest.mark.parametrize("spec, needle", [
    ({"model": "table", "path": "/etc/passwd"}, "spec.path"),
    ({"model": "table", "source": {"model": "lambert"}, "shape": [1024, 1024, 1024]}, "spec.shape"),
])
def test_specs_may_not_name_server_files_or_huge_tables(client, spec, needle):
    r = client.post("/v1/materials", json={"id": "sneaky", "spec": spec}, headers=AUTH)
    assert r.status_code == 422 and needle in r.json()["detail"]


def test_openapi_document_and_docs_are_served(client):
    doc = client.get("/openapi.json").json()
    for path in ("/healthz", "/readyz", "/metrics", "/v1/models", "/v1/materials", "/v1/materials/{material_id}",
                 "/v1/materials/{material_id}/eval", "/v1/materials/{material_id}/pdf",
                 "/v1/materials/{material_id}/sample", "/v1/materials/{material_id}/table", "/v1/scenes"):
        assert path in doc["paths"], path
    body = doc["paths"]["/v1/materials/{material_id}/eval"]["post"]["requestBody"]["content"]
    assert set(body) == {"application/json", "application/octet-stream"}
    assert client.get("/docs").status_code == 200


def test_workers_sharing_a_store_see_the_same_created_materials(tmp_path):
    """Two catalogs on one folder (two workers or replicas): creates and deletes of one
    are seen by the other; catalog materials are untouched."""
    a, b = (Catalog([{"id": "white", "spec": {"model": "lambert"}}], store=tmp_path) for _ in range(2))
    a.add("made", {"model": "lambert", "albedo": 0.25})
    assert "made" in {m["id"] for m in b.list()}
    np.testing.assert_allclose(b.brdf("made").eval([0, 0, 1], [0, 0, 1]), [[0.25 / np.pi] * 3])
    with pytest.raises(Exception, match="exists already"):
        b.add("made", {"model": "lambert"})
    b.remove("made")
    assert "made" not in a and {m["id"] for m in a.list()} == {"white"}
    assert not any(p.name.startswith("made") for p in tmp_path.iterdir())  # names are hashed, not ids
