"""Scenes sent over the API change no material's answers: a scene asking for wavelengths
gets derived materials (``<id>.nm<C>-<hash>``) answering one channel per wavelength, checked
against the model built here from the spec with those wavelengths; the named ids answer
for every other client exactly as before. Derived materials are bounded (wavelengths per
scene, records per worker, the cache budget) and follow their base; start-up scenes
(operator configuration) still set the catalog materials' own channels."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from fastapi.testclient import TestClient

from brdf import models
from brdf.service.app import create_app
from brdf.service.catalog import ID_PATTERN, Catalog
from brdf.service.catalog.scenes import MAX_SCENE_WAVELENGTHS
from brdf.service.deps import get_catalog, get_settings
from brdf.service.settings import Settings

TOKEN = "s3cret"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
OCTET = {"Content-Type": "application/octet-stream"}
GOLD = {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "ior": "Au"}
WHITE = {"model": "lambert", "albedo": 0.8}
W4 = [450.0, 550.0, 650.0, 700.0]
F32_MAX = float(np.finfo(np.float32).max)


def make_catalog(**kw) -> Catalog:
    return Catalog([{"id": "gold", "spec": GOLD}, {"id": "white", "spec": WHITE}], **kw)


def app_for(cat: Catalog):
    settings = Settings(builtin=False, api_token=TOKEN)
    app = create_app(Settings(builtin=False))
    app.dependency_overrides[get_settings] = lambda: settings
    app.dependency_overrides[get_catalog] = lambda: cat
    app.state.catalog = cat
    return app


@pytest.fixture
def app():
    return app_for(make_catalog())


@pytest.fixture
def clients(app):
    """Two clients of one server: a hostile one without the token, and a renderer."""
    with TestClient(app) as hostile, TestClient(app) as renderer:
        yield hostile, renderer


def directions(n=64, seed=5) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    w = rng.normal(size=(2 * n, 3))
    w[:, 2] = np.abs(w[:, 2]) + 0.05
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    return w[:n].astype("<f4"), w[n:].astype("<f4")


def eval_rows(client, material_id, wi, wo) -> tuple[np.ndarray, str]:
    r = client.post(f"/v1/materials/{material_id}/eval", content=np.concatenate([wi, wo], axis=1).tobytes(),
                    headers=OCTET)
    assert r.status_code == 200, r.text
    return np.frombuffer(r.content, "<f4").reshape(len(wi), -1), r.headers["x-channels"]


def expected(spec, wi, wo) -> np.ndarray:
    """The model built here from the spec, on the same float32 directions, as wire float32."""
    f = models.from_spec(spec).eval(wi.astype(np.float64), wo.astype(np.float64))
    return np.clip(f, -F32_MAX, F32_MAX).astype(np.float32)


def test_unauthenticated_scene_leaves_other_clients_answers_unchanged(clients):
    hostile, renderer = clients
    wi, wo = directions()
    before, channels = eval_rows(renderer, "gold", wi, wo)
    detail = renderer.get("/v1/materials/gold").json()
    assert channels == "3"
    wavelengths = list(np.linspace(400, 800, 256))[:MAX_SCENE_WAVELENGTHS]
    r = hostile.post("/v1/scenes", json={"materials": ["gold", "white"], "channels": wavelengths})
    assert r.status_code == 200, r.text
    after, channels = eval_rows(renderer, "gold", wi, wo)
    assert channels == "3"
    np.testing.assert_array_equal(after, before)
    np.testing.assert_allclose(after, expected(GOLD, wi, wo), rtol=2.0**-22, atol=0)
    now = renderer.get("/v1/materials/gold").json()
    assert now["channels"] == 3 and now["spec"] == detail["spec"] and now["active_spec"] is None
    assert {m["id"] for m in renderer.get("/v1/materials").json()} == {"gold", "white"}


def test_derived_material_answers_with_the_asked_channels(clients):
    hostile, renderer = clients
    r = hostile.post("/v1/scenes", json={"materials": ["gold"], "channels": W4, "needs": ["eval", "sample"]})
    assert r.status_code == 200, r.text
    (report,) = r.json()["materials"]
    assert report["base"] == "gold" and report["derived"] and report["channels"] == 4
    derived = report["id"]
    assert re.fullmatch(ID_PATTERN, derived) and re.fullmatch(r"gold\.nm4-[0-9a-f]{12}", derived)
    wi, wo = directions(seed=9)
    got, channels = eval_rows(renderer, derived, wi, wo)
    assert channels == "4"
    np.testing.assert_allclose(got, expected({**GOLD, "wavelengths": W4}, wi, wo), rtol=2.0**-22, atol=0)
    # the spectral answer is not the RGB one: the channels really are the wavelengths'
    assert not np.allclose(got[:, :3], expected(GOLD, wi, wo), rtol=1e-3)
    detail = renderer.get(f"/v1/materials/{derived}").json()
    assert detail["channels"] == 4 and detail["spec"] == {**GOLD, "wavelengths": W4}


def test_derived_ids_are_deterministic_and_name_their_wavelengths(clients):
    hostile, renderer = clients

    def scene(materials, channels):
        r = hostile.post("/v1/scenes", json={"materials": materials, "channels": channels, "needs": ["eval"]})
        assert r.status_code == 200, r.text
        return [m["id"] for m in r.json()["materials"]]

    first = scene(["gold", "white"], W4)
    assert scene(["gold", "white"], W4) == first
    assert scene(["gold"], [450, 550, 650, 701])[0] != first[0]
    assert scene(["gold"], "rgb") == ["gold"]
    # a scene naming a derived material derives from its base
    assert scene([first[0]], [500.0, 600.0]) == scene(["gold"], [500.0, 600.0])
    assert scene([first[0]], "rgb") == [first[0]]
    # an independent app with the same catalog gives the same ids (another worker, a restart)
    with TestClient(app_for(make_catalog())) as other:
        r = other.post("/v1/scenes", json={"materials": ["gold", "white"], "channels": W4, "needs": ["eval"]})
        assert [m["id"] for m in r.json()["materials"]] == first


def test_scene_with_a_material_s_own_wavelengths_uses_it_as_it_is():
    spectral = {"model": "lambert", "albedo": 0.5, "wavelengths": W4}
    cat = Catalog([{"id": "spectral", "spec": spectral}])
    with TestClient(app_for(cat)) as c:
        r = c.post("/v1/scenes", json={"materials": ["spectral"], "channels": W4})
        (report,) = r.json()["materials"]
        assert report["id"] == "spectral" and not report["derived"] and report["channels"] == 4
        assert len(cat.derived) == 0


def test_wavelengths_per_scene_are_capped(clients):
    hostile, renderer = clients
    over = [400.0 + i for i in range(MAX_SCENE_WAVELENGTHS + 1)]
    r = hostile.post("/v1/scenes", json={"materials": ["white"], "channels": over})
    assert r.status_code == 422 and "detail" in r.json()
    r = hostile.post("/v1/scenes", json={"materials": ["white"], "channels": over[:-1], "needs": ["eval"]})
    assert r.status_code == 200 and r.json()["materials"][0]["channels"] == MAX_SCENE_WAVELENGTHS
    r = hostile.post("/v1/scenes", json={"materials": ["white"], "channels": [300.0]})
    assert r.status_code == 422


def test_derived_form_ids_cannot_be_created(clients):
    hostile, renderer = clients
    derived = hostile.post("/v1/scenes", json={"materials": ["white"], "channels": W4}).json()["materials"][0]["id"]
    for material_id in (derived, "mine.nm3-0123456789ab"):
        r = renderer.post("/v1/materials", json={"id": material_id, "spec": WHITE}, headers=AUTH)
        assert r.status_code in (409, 422) and "detail" in r.json(), r.text
    assert renderer.post("/v1/materials", json={"id": "mine.nm3", "spec": WHITE}, headers=AUTH).status_code == 201


def test_derived_materials_follow_their_base(clients):
    hostile, renderer = clients
    assert renderer.post("/v1/materials", json={"id": "mine", "spec": WHITE}, headers=AUTH).status_code == 201
    derived = hostile.post("/v1/scenes", json={"materials": ["mine"], "channels": W4}).json()["materials"][0]["id"]
    assert renderer.get(f"/v1/materials/{derived}").status_code == 200
    assert renderer.delete("/v1/materials/mine", headers=AUTH).status_code in (200, 204)
    assert renderer.get(f"/v1/materials/{derived}").status_code == 404
    # re-created with another spec: another derived id, never the old answers
    grey = {"model": "lambert", "albedo": 0.25}
    assert renderer.post("/v1/materials", json={"id": "mine", "spec": grey}, headers=AUTH).status_code == 201
    assert renderer.get(f"/v1/materials/{derived}").status_code == 404
    again = hostile.post("/v1/scenes", json={"materials": ["mine"], "channels": W4}).json()["materials"][0]["id"]
    assert again != derived
    wi, wo = directions(8)
    got, _ = eval_rows(renderer, again, wi, wo)
    np.testing.assert_allclose(got, 0.25 / np.pi, rtol=1e-6)


def test_derived_materials_are_bounded_and_evictable():
    cat = make_catalog()
    cat.derived.limit = 3
    with TestClient(app_for(cat)) as c:
        sets = [[400.0 + 10 * k, 500.0, 600.0, 700.0] for k in range(5)]
        ids = []
        for w in sets:
            r = c.post("/v1/scenes", json={"materials": ["white"], "channels": w, "needs": ["eval"]})
            assert r.status_code == 200, r.text
            ids.append(r.json()["materials"][0]["id"])
        assert len(set(ids)) == 5 and len(cat.derived) == 3
        # the least recently prepared are forgotten (404) until a scene asks again
        assert [c.get(f"/v1/materials/{i}").status_code for i in ids] == [404, 404, 200, 200, 200]
        r = c.post("/v1/scenes", json={"materials": ["white"], "channels": sets[0], "needs": ["eval"]})
        assert r.json()["materials"][0]["id"] == ids[0]
        wi, wo = directions(4)
        np.testing.assert_allclose(eval_rows(c, ids[0], wi, wo)[0], 0.8 / np.pi, rtol=1e-6)

    # under the memory budget: derived materials are held, evicted and rebuilt like any other
    probe = make_catalog()
    probe.brdf(probe.derive("white", W4))
    one = probe.entry(probe.derive("white", W4)).nbytes
    assert one > 0
    cat = make_catalog(budget_bytes=2.5 * one)
    derived = [cat.derive("white", [400.0 + k, 500.0, 600.0, 700.0]) for k in range(4)]
    for material_id in derived:
        cat.brdf(material_id)
    assert cat.cache.evictions >= 2 and cat.cache.nbytes() <= 2.5 * one
    assert not cat.entry(derived[0]).brdf  # evicted, still known
    np.testing.assert_allclose(cat.brdf(derived[0]).eval([0, 0, 1], [0, 0, 1]), [[0.8 / np.pi] * 4])


def test_derived_material_over_the_cache_budget_is_413():
    cat = make_catalog(budget_bytes=1)  # any derived material would hold more
    with TestClient(app_for(cat)) as c:
        r = c.post("/v1/scenes", json={"materials": ["white"], "channels": W4})
        assert r.status_code == 413 and "BRDF_CACHE_MB" in r.json()["detail"]
        assert c.get("/v1/materials/white").json()["channels"] == 3


def test_startup_scene_sets_the_catalog_material_s_own_channels(tmp_path):
    catalog = tmp_path / "catalog.json"
    catalog.write_text(json.dumps({"materials": [{"id": "white", "spec": WHITE}]}))
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({"materials": ["white"], "channels": W4, "needs": ["eval"]}))
    app = create_app(Settings(builtin=False, catalog=str(catalog), scene=str(scene)))
    with TestClient(app) as c:
        assert app.state.ready.wait(60)
        assert [m["id"] for m in app.state.scene_report["materials"]] == ["white"]
        assert c.get("/v1/materials/white").json()["channels"] == 4
        wi, wo = directions(4)
        got, channels = eval_rows(c, "white", wi, wo)
        assert channels == "4"
        np.testing.assert_allclose(got, expected({**WHITE, "wavelengths": W4}, wi, wo), rtol=2.0**-22)


def test_derived_materials_are_shared_by_workers_using_one_data_folder(tmp_path):
    store = tmp_path / "materials"
    worker_a, worker_b = make_catalog(store=store), make_catalog(store=store)  # two workers' catalogs
    derived = worker_a.prepare_scene(["gold"], ["eval"], W4)["materials"][0]["id"]
    assert worker_b.derived.get(derived) is None  # nothing in worker b's memory yet
    wi, wo = directions(16)
    want = expected({**GOLD, "wavelengths": W4}, wi, wo)
    got = np.clip(worker_b.brdf(derived).eval(wi, wo), -F32_MAX, F32_MAX).astype(np.float32)
    np.testing.assert_allclose(got, want, rtol=2.0**-22, atol=0)
    assert worker_b.brdf("gold").channels == 3 and worker_a.brdf("gold").channels == 3
    # naming the shared derived id in a scene on worker b derives from its base
    assert worker_b.derive(derived, [500.0, 600.0]) == worker_a.derive("gold", [500.0, 600.0])
    # a record that does not match its base's spec is ignored
    record = next((tmp_path / "derived").glob("*.json"))
    assert oct(record.stat().st_mode & 0o777) == "0o600"
    other = Catalog([{"id": "gold", "spec": {**GOLD, "alpha": 0.5}}], store=store)  # another catalog file
    with pytest.raises(KeyError):
        other.entry(derived)
    # records on disk are bounded like those in memory
    worker_a.derived.limit = 2
    for k in range(4):
        worker_a.derive("white", [400.0 + k])
    assert len(list((tmp_path / "derived").glob("*.json"))) == 2


def test_a_created_material_s_derived_record_follows_it_across_workers(tmp_path):
    store = tmp_path / "materials"
    worker_a, worker_b = make_catalog(store=store), make_catalog(store=store)
    worker_a.add("mine", WHITE)
    derived = worker_a.derive("mine", W4)
    assert worker_b.brdf(derived).channels == 4
    worker_a.remove("mine")
    with pytest.raises(KeyError):
        worker_b.entry(derived)
    with pytest.raises(KeyError):
        worker_a.entry(derived)
