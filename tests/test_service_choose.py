"""Scenes with an error budget (POST /v1/scenes max_error, budgets, optimize): each material
answers as a derived material in the representation chosen within its budget, the choice is
shown (the scene's answer, GET /v1/materials/{id}), stored in the data folder, and a second
start of the same scene measures and bakes nothing but the chosen representation."""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pytest
from fastapi.testclient import TestClient

from brdf import models
from brdf.service.app import create_app
from brdf.service.catalog import Catalog
from brdf.service.deps import get_catalog, get_settings
from brdf.service.settings import Settings
from brdf.tabulate import choose, metrics

GOLD = {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "ior": "Au"}
WHITE = {"model": "lambert", "albedo": 0.8}
MERL_ID = "merl-gold-metallic-paint"
MERL = next(e["spec"] for e in json.loads(resources.files("brdf.service").joinpath("data/catalog.json").read_text(
    encoding="utf-8"))["materials"] if e["id"] == MERL_ID)


def make_catalog(data, merl=False) -> Catalog:
    entries = [{"id": "gold", "spec": GOLD}, {"id": "white", "spec": WHITE}]
    if merl:
        entries.append({"id": MERL_ID, "spec": MERL})
    return Catalog(entries, store=data / "materials")


def app_for(cat: Catalog):
    settings = Settings(builtin=False, api_token="s3cret")
    app = create_app(Settings(builtin=False))
    app.dependency_overrides[get_settings] = lambda: settings
    app.dependency_overrides[get_catalog] = lambda: cat
    app.state.catalog = cat
    return app


@pytest.fixture(autouse=True)
def fresh_chooser(monkeypatch):
    """Nothing remembered from another test; no analytic fits (tens of seconds each, and
    tested with the chooser itself in test_choose)."""
    monkeypatch.setattr(choose, "FIT_MODELS", ())
    choose.forget_memory()
    yield
    choose.set_default_cache_dir(None)
    choose.forget_memory()


@pytest.fixture
def counted(monkeypatch):
    """Every representation the chooser builds (its spec), and every E it measures."""
    calls = {"builds": [], "measures": 0}
    real_build, real_measure = choose.build, choose.measure

    def build(spec):
        calls["builds"].append(spec)
        return real_build(spec)

    def measure(brdf, reference):
        calls["measures"] += 1
        return real_measure(brdf, reference)

    monkeypatch.setattr(choose, "build", build)
    monkeypatch.setattr(choose, "measure", measure)
    return calls


AUTH = {"Authorization": "Bearer s3cret"}  # the token of app_for's settings


def scene(client, body, headers=AUTH) -> list[dict]:
    r = client.post("/v1/scenes", json={"needs": ["eval"], **body}, headers=headers)
    assert r.status_code == 200, r.text
    return r.json()["materials"]


def eval_json(client, material_id, wi, wo) -> np.ndarray:
    r = client.post(f"/v1/materials/{material_id}/eval", json={"wi": wi.tolist(), "wo": wo.tolist()})
    assert r.status_code == 200, r.text
    return np.array(r.json()["value"])


def test_each_material_answers_within_its_budget_and_says_what_was_chosen(tmp_path):
    cat = make_catalog(tmp_path, merl=True)
    wi, wo = metrics.random_pairs(32, seed=4)
    with TestClient(app_for(cat)) as c:
        before = eval_json(c, "gold", wi, wo)
        got = scene(c, {"materials": ["gold", "white", MERL_ID], "max_error": 0.01, "budgets": {MERL_ID: 0.02}})
        budgets = {"gold": 0.01, "white": 0.01, MERL_ID: 0.02}
        for m in got:
            assert m["derived"] and m["id"].startswith(m["base"] + ".auto-")
            choice = m["choice"]
            assert choice["max_error"] == budgets[m["base"]] and choice["optimize"] == "eval"
            assert choice["error"] <= choice["error_upper"] <= choice["max_error"]
            assert choice["bytes"] > 0 and choice["rate_M_per_s"]["eval"] > 0 and m["choose_seconds"] >= 0
            # re-measured here on fresh pairs, against the base's own spec
            brdf = cat.brdf(m["id"])
            fresh = metrics.projected_rmse(brdf, models.from_spec(cat.entry(m["base"]).spec), n=1 << 20, seed=77)
            assert fresh <= choice["max_error"]
            detail = c.get(f"/v1/materials/{m['id']}").json()
            assert detail["spec"]["model"] == "auto" and detail["spec"]["max_error"] == budgets[m["base"]]
            shown = detail["choice"]
            assert shown["representation"] == choice["representation"] and shown["bytes"] == choice["bytes"]
            assert shown["error_upper"] == choice["error_upper"] and shown["confidence"] == 0.95
            assert any(x["status"] == "within budget" for x in shown["considered"])
        by_base = {m["base"]: m["choice"] for m in got}
        assert by_base["white"]["representation"] == "exact"  # Lambert: nothing is faster
        assert by_base["gold"]["representation"] == "table"  # faster than GGX by the benchmark's figures
        assert by_base[MERL_ID]["representation"] == "table"  # as fast as the measured table, and smaller
        assert by_base[MERL_ID]["bytes"] < models.from_spec(MERL).values.nbytes
        # the named materials answer as before, for every client
        assert np.array_equal(eval_json(c, "gold", wi, wo), before)
        assert c.get("/v1/materials/gold").json()["choice"] is None
        assert not any(".auto-" in m["id"] for m in c.get("/v1/materials").json())


def test_a_second_start_of_the_scene_builds_only_the_chosen_representation(tmp_path, counted):
    body = {"materials": ["gold"], "max_error": 0.004}
    with TestClient(app_for(make_catalog(tmp_path))) as c:
        (first,) = scene(c, body)
        assert counted["measures"] >= 2 and not first["choice"]["cached"]
        chosen = c.get(f"/v1/materials/{first['id']}").json()["choice"]["spec"]
        assert chosen["model"] == "table"
        counted["builds"].clear(), counted.update(measures=0)
        (second,) = scene(c, body)
        assert second["id"] == first["id"] and second["choice"]["cached"]
        assert counted == {"builds": [], "measures": 0}  # the same worker: held already
    # a new start (a new process: nothing in memory) on the same data folder
    choose.forget_memory()
    with TestClient(app_for(make_catalog(tmp_path))) as c:
        (again,) = scene(c, body)
    assert again["id"] == first["id"] and again["choice"]["cached"]
    assert counted["measures"] == 0 and counted["builds"] == [chosen]
    assert {k: v for k, v in again["choice"].items() if k != "cached"} == {
        k: v for k, v in first["choice"].items() if k != "cached"}


def test_another_budget_or_cost_is_chosen_anew(tmp_path, counted):
    with TestClient(app_for(make_catalog(tmp_path))) as c:
        (a,) = scene(c, {"materials": ["gold"], "max_error": 0.004})
        for body in ({"max_error": 0.02}, {"max_error": 0.004, "optimize": "sample"}):
            counted.update(measures=0)
            (b,) = scene(c, {"materials": ["gold"], **body})
            assert b["id"] != a["id"] and not b["choice"]["cached"]
            assert counted["measures"] >= 1 or b["choice"]["representation"] == "exact"
        assert len(list((tmp_path / "choices").glob("*.json"))) == 3


def test_another_worker_answers_a_budgeted_material_from_the_records(tmp_path, counted):
    with TestClient(app_for(make_catalog(tmp_path))) as c:
        (m,) = scene(c, {"materials": ["gold"], "max_error": 0.01})
    choose.forget_memory()
    counted.update(measures=0)
    with TestClient(app_for(make_catalog(tmp_path))) as other:
        r = other.get(f"/v1/materials/{m['id']}")
    assert r.status_code == 200, r.text
    assert r.json()["choice"]["cached"] and counted["measures"] == 0


@pytest.mark.parametrize("change", [
    {"max_error": 0}, {"max_error": 1}, {"max_error": -1}, {"max_error": "x"}, {"max_error": 1e309},
    {"optimize": "speed"}, {"budgets": {"gold": 0}}, {"budgets": {"gold": "x"}}, {"budgets": {"other": 0.1}},
    {"budgets": {"white": 0.1}},
])
def test_bad_budgets_are_4xx_with_a_json_detail(tmp_path, change):
    with TestClient(app_for(make_catalog(tmp_path))) as c:
        body = json.dumps({"materials": ["gold"], "max_error": 0.1, **change})  # inf as Infinity
        r = c.post("/v1/scenes", content=body, headers={"Content-Type": "application/json"})
        assert 400 <= r.status_code < 500, r.text
        assert r.json()["detail"]
        assert not list((tmp_path / "choices").glob("*.json"))


@pytest.mark.parametrize("headers", [{}, {"Authorization": "Bearer wrong"}])
def test_a_budget_not_chosen_yet_needs_the_token(tmp_path, counted, headers):
    """Without the token (or with a wrong one) a new budget is 401 / 403, naming the material,
    and nothing is measured, built or stored; once a writer's scene has chosen it, the same
    budget is open to every client and builds only the chosen representation."""
    body = {"materials": ["gold"], "max_error": 0.02}
    with TestClient(app_for(make_catalog(tmp_path))) as c:
        r = c.post("/v1/scenes", json=body, headers=headers)
        assert r.status_code in (401, 403) and "'gold'" in r.json()["detail"] and "token" in r.json()["detail"], r.text
        assert counted == {"builds": [], "measures": 0}
        assert not list((tmp_path / "choices").glob("*.json"))
        (chosen,) = scene(c, body)
        counted.update(builds=[], measures=0)
        (again,) = scene(c, body, headers=headers)
        assert again["id"] == chosen["id"] and again["choice"]["cached"]
        assert counted["measures"] == 0
        r = c.post("/v1/scenes", json={**body, "max_error": 0.03}, headers=headers)  # another budget
        assert r.status_code in (401, 403), r.text


def test_a_corrupted_stored_choice_is_chosen_again_not_a_crash(tmp_path, counted):
    body = {"materials": ["gold"], "max_error": 0.01}
    with TestClient(app_for(make_catalog(tmp_path))) as c:
        (first,) = scene(c, body)
    (path,) = (tmp_path / "choices").glob("*.json")
    path.write_text('{"key": 1, "chosen": ')
    choose.forget_memory()
    counted.update(measures=0)
    with TestClient(app_for(make_catalog(tmp_path))) as c:
        (again,) = scene(c, body)
    assert counted["measures"] >= 1 and not again["choice"]["cached"]
    assert again["choice"]["representation"] == first["choice"]["representation"]
    assert json.loads(path.read_text())["chosen"]["kind"] == first["choice"]["representation"]


def test_the_choice_of_a_file_material_shows_no_server_path(tmp_path):
    """A budgeted material made from a table file: its choice names the file as the
    material's spec does, by name, never by its folder on the server."""
    from brdf.tabulate.tables.bake import bake
    from brdf.tabulate.tables.io import save

    files = tmp_path / "secret-folder"
    files.mkdir()
    save(bake(GOLD, shape=(32, 32, 64), error_pairs=0), files / "gold.exr")
    cat = Catalog([{"id": "filed", "spec": {"model": "table", "path": str(files / "gold.exr")}}],
                  store=tmp_path / "materials")
    with TestClient(app_for(cat)) as c:
        (m,) = scene(c, {"materials": ["filed"], "max_error": 0.05})
        r = c.get(f"/v1/materials/{m['id']}")
    assert r.status_code == 200 and r.json()["choice"]["representation"] == "table"
    assert r.json()["choice"]["spec"]["source"]["file"]["name"] == "gold.exr"
    assert "secret-folder" not in r.text and "secret-folder" not in json.dumps(m)


def test_a_start_up_scene_with_a_budget_prepares_its_derived_materials(tmp_path):
    catalog = tmp_path / "catalog.json"
    catalog.write_text(json.dumps({"materials": [{"id": "gold", "spec": GOLD}]}))
    path = tmp_path / "scene.json"
    path.write_text(json.dumps({"materials": ["gold"], "max_error": 0.02, "needs": ["eval"]}))
    app = create_app(Settings(builtin=False, catalog=str(catalog), scene=str(path), data_dir=str(tmp_path / "data")))
    with TestClient(app) as c:
        assert app.state.ready.wait(120), app.state.startup_error
        (m,) = app.state.scene_report["materials"]
        assert m["id"].startswith("gold.auto-") and m["choice"]["error_upper"] <= 0.02
        assert c.get(f"/v1/materials/{m['id']}").json()["choice"]["representation"] == m["choice"]["representation"]
        assert c.get("/v1/materials/gold").json()["choice"] is None
    assert list((tmp_path / "data" / "choices").glob("*.json"))
